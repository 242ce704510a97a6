"""Text tables of one run for TensorBoard's Text tab: accuracy per category, and what every method chose.

:func:`per_category_table` gives each method's mean accuracy per category (the numbers behind the
per-category bar chart); :func:`choices_table` gives, per method and category, the kernel weights
η, the ridge λ and the bandwidth scales the fit used, λ and the scales also as log10 (they span
many decades where they run away). Both are Markdown, built from ``metrics.json``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from .table import load_metrics, method_label, ordered_methods

__all__ = ["per_category_table", "choices_table"]


def _num(v, digits: int = 2) -> str:
    if v is None or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        return "–" if v is None else str(v)
    return f"{float(v):.{digits}f}"


def _log10(v) -> str:
    if v is None:
        return "–"
    v = float(v)
    if v <= 0 or not math.isfinite(v):
        return str(v)
    return f"{math.log10(v):+.2f}"


def per_category_table(metrics: Mapping[str, Any] | str, digits: int = 2) -> str:
    """Mean pose accuracy (%) per category (rows) and method (columns).

    Example:
        >>> m = {"methods": {"gsGB": {"median": 1, "mean": 1, "std_over_categories": 0,
        ...                           "per_category": {"cup": {"mean": 80.0}}}}}
        >>> print(per_category_table(m))
        | category | gsGB (RGB) |
        | --- | ---: |
        | cup | 80.00 |
    """
    metrics = load_metrics(metrics)
    methods = ordered_methods(list(metrics["methods"]))
    cats = sorted({c for m in methods for c in (metrics["methods"][m].get("per_category") or {})})
    lines = ["| category | " + " | ".join(method_label(m) for m in methods) + " |",
             "| --- |" + " ---: |" * len(methods)]
    for c in cats:
        cells = [_num(((metrics["methods"][m].get("per_category") or {}).get(c) or {}).get("mean"), digits)
                 for m in methods]
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def choices_table(metrics: Mapping[str, Any] | str) -> str:
    """Per method and category: η_rgb, η_depth, λ, the visual and depth bandwidth scales (log10 beside).

    Example:
        >>> m = {"methods": {"MKL-F": {"median": 1, "mean": 1, "std_over_categories": 0}},
        ...      "hyperparameters": {"MKL-F": {"cup": {"alpha": 0.01, "rgb_scale": 1.0,
        ...      "depth_scale": 2.0, "weights": [0.7, 0.3]}}}}
        >>> print(choices_table(m).splitlines()[2])
        | MKL-F (RGB+D) | cup | 0.700 | 0.300 | 0.01 (-2.00) | 1 (+0.00) | 2 (+0.30) |
    """
    metrics = load_metrics(metrics)
    hp = metrics.get("hyperparameters") or {}
    lines = ["| method | category | η_rgb | η_depth | λ (log10) | rgb scale (log10) | depth scale (log10) |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: |"]
    for m in ordered_methods(list(hp)):
        for cat, h in sorted(hp[m].items()):
            w = h.get("weights")
            eta = (_num(w[0], 3), _num(w[1], 3)) if w is not None and len(w) == 2 else ("–", "–")
            vals = [f"{h[k]:.3g} ({_log10(h[k])})" if h.get(k) is not None else "–"
                    for k in ("alpha", "rgb_scale", "depth_scale")]
            lines.append(f"| {method_label(m)} | {cat} | {eta[0]} | {eta[1]} | " + " | ".join(vals) + " |")
    return "\n".join(lines)
