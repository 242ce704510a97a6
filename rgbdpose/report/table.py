"""The results table in the layout of the paper's Table 1, as plain text and as Markdown.

Both formatters read the ``metrics.json`` schema written by :mod:`rgbdpose.experiment`::

    {"methods": {"<method>": {"median": %, "mean": %, "std_over_categories": %,
                              "per_category": {"<cat>": {"median": %, "mean": %, "n": int}},
                              "symmetry_aware": {"median": %, "mean": %}}},
     "weights": {...}, "protocol": {...}, "timing_s": {...}, "timing_cpu_s": {...}}

Only ``methods`` is required; ``per_category``, ``symmetry_aware`` and ``protocol`` are used when
present. Accuracies are percent, per image ``1 - delta / 180`` (docs/method.md §1).
"""

from __future__ import annotations

import json
import math
import os
import textwrap
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from rgbdpose.regression.registry import LABELS, TABLE_ORDER

__all__ = [
    "METHOD_ORDER",
    "METHOD_LABELS",
    "format_collapse",
    "format_selection",
    "PAPER_TABLE1",
    "PAPER_CAPTION",
    "LEGEND",
    "load_metrics",
    "method_label",
    "ordered_methods",
    "format_table",
    "format_markdown_table",
]

#: Rows in the registry's order first (the paper's Table 1 plus MKL-learned); any other
#: method follows in the order it appears.
METHOD_ORDER: tuple[str, ...] = TABLE_ORDER

#: Display names with the modality in brackets, as in the paper's Table 1 (from the registry;
#: the baselines, whose modality is not fixed by their name, are shown as given).
METHOD_LABELS: dict[str, str] = LABELS

#: The paper's Table 1 (El-Gaaly et al., ICPR 2012), numbers as printed there, so "77.8" stays
#: "77.8". Rows: (label, median, mean, std). "[8]" in the paper is Lai et al. 2011.
PAPER_TABLE1: tuple[tuple[str, str, str, str], ...] = (
    ("dHOG (Depth)", "51.25", "50.62", "5.16"),
    ("gsGB (RGB)", "77.8", "72.06", "14.39"),
    ("MKR (RGB+D)", "85.0", "74.58", "13.69"),
    ("MKL-F (RGB+D)", "86.3", "75.50", "12.71"),
    ("MKL-M (RGB+D)", "86.7", "74.76", "14.21"),
    ("Lai et al. 2011", "71.40", "56.80", "–"),
)

PAPER_CAPTION = (
    "Paper (El-Gaaly et al. 2012, Table 1, real RGB-D Object dataset — a different dataset)"
)

LEGEND = (
    "Accuracy per image = 1 − Δ/180, in %. Median and mean are over all pooled test images; "
    "St. Dev. is the standard deviation across categories of the per-category mean. "
    "Symmetry-aware: the error is taken to the nearest equivalent angle of a symmetric object."
)

_DASH = "–"
_REQUIRED = ("median", "mean", "std_over_categories")


def load_metrics(metrics: Mapping[str, Any] | str | os.PathLike) -> dict[str, Any]:
    """Return the metrics dict, reading ``metrics.json`` when given a path, and check its shape.

    Args:
        metrics: a metrics dict or a path to a ``metrics.json`` file.

    Returns:
        The metrics dict (the caller's mapping itself when one was given; it is not modified).

    Raises:
        TypeError: when ``metrics`` is neither a mapping nor a path, or a number is not a number.
        ValueError: when ``methods`` is missing or empty, or a method lacks a required key.
    """
    if isinstance(metrics, (str, os.PathLike)):
        with open(metrics, encoding="utf-8") as fh:
            metrics = json.load(fh)
    if not isinstance(metrics, Mapping):
        raise TypeError(
            f"expected a metrics mapping or a path to metrics.json, got {type(metrics).__name__}"
        )
    methods = metrics.get("methods")
    if not isinstance(methods, Mapping) or len(methods) == 0:
        raise ValueError(
            "expected metrics['methods'] to be a non-empty mapping of method -> summary, "
            f"got {type(methods).__name__ if methods is not None else 'no methods key'}"
        )
    for name, summary in methods.items():
        if not isinstance(summary, Mapping):
            raise TypeError(
                f"expected metrics['methods'][{name!r}] to be a mapping, "
                f"got {type(summary).__name__}"
            )
        missing = [k for k in _REQUIRED if k not in summary]
        if missing:
            raise ValueError(
                f"expected metrics['methods'][{name!r}] to have keys {list(_REQUIRED)}, "
                f"missing {missing}"
            )
        for k in _REQUIRED:
            _check_number(summary[k], f"metrics['methods'][{name!r}][{k!r}]")
    return metrics  # type: ignore[return-value]


def _check_number(value: Any, where: str) -> None:
    # bool is an int subclass but a True accuracy is surely a bug upstream.
    if value is None:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"expected a number (percent) at {where}, got {type(value).__name__}")


def method_label(name: str) -> str:
    """Display name of a method key, e.g. ``"gsGB"`` -> ``"gsGB (RGB)"``; unknown keys unchanged."""
    return METHOD_LABELS.get(name, name)


def ordered_methods(names: Sequence[str] | Mapping[str, Any]) -> list[str]:
    """Method keys in the paper's row order, then the others in their given order."""
    names = list(names)
    head = [m for m in METHOD_ORDER if m in names]
    return head + [m for m in names if m not in METHOD_ORDER]


def _fmt(value: Any, digits: int) -> str:
    if value is None:
        return _DASH
    value = float(value)
    if math.isnan(value):
        return _DASH
    return f"{value:.{digits}f}"


def _rows(
    metrics: Mapping[str, Any], methods: Sequence[str] | None, digits: int
) -> list[list[str]]:
    all_methods = metrics["methods"]
    if methods is None:
        names = ordered_methods(all_methods)
    else:
        unknown = [m for m in methods if m not in all_methods]
        if unknown:
            raise ValueError(
                f"expected methods among {list(all_methods)}, got unknown {unknown}"
            )
        names = list(methods)
    rows = []
    for name in names:
        s = all_methods[name]
        sym = s.get("symmetry_aware") or {}
        rows.append(
            [
                method_label(name),
                _fmt(s["median"], digits),
                _fmt(s["mean"], digits),
                _fmt(s["std_over_categories"], digits),
                _fmt(sym.get("median"), digits),
                _fmt(sym.get("mean"), digits),
            ]
        )
    return rows


def _protocol_line(metrics: Mapping[str, Any]) -> str | None:
    proto = metrics.get("protocol")
    if not isinstance(proto, Mapping):
        return None
    parts = []
    if "train_videos" in proto:
        parts.append(f"train videos {list(proto['train_videos'])}")
    if "test_videos" in proto:
        parts.append(f"test videos {list(proto['test_videos'])}")
    if "n_train" in proto:
        parts.append(f"n_train = {proto['n_train']}")
    if "n_test" in proto:
        parts.append(f"n_test = {proto['n_test']}")
    n_cat = _n_categories(metrics)
    if n_cat:
        parts.append(f"{n_cat} categories")
    return "Protocol: " + ", ".join(parts) if parts else None


def _n_categories(metrics: Mapping[str, Any]) -> int:
    cats: set[str] = set()
    for s in metrics["methods"].values():
        cats.update((s.get("per_category") or {}).keys())
    return len(cats)


def _text_grid(header: list[str], rows: list[list[str]]) -> list[str]:
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]

    def line(cells: list[str]) -> str:
        first = cells[0].ljust(widths[0])
        rest = [c.rjust(w) for c, w in zip(cells[1:], widths[1:])]
        return "  ".join([first, *rest]).rstrip()

    rule = "-" * len(line(header))
    return [line(header), rule, *[line(r) for r in rows]]


def format_table(
    metrics: Mapping[str, Any] | str | os.PathLike,
    *,
    methods: Sequence[str] | None = None,
    digits: int = 2,
    symmetry: bool = True,
    paper: bool = True,
    title: str | None = "Pose recognition accuracy (%)",
) -> str:
    """Format the results as plain text in the layout of the paper's Table 1.

    Columns: Method | Median Pose | Avg Pose | St. Dev., then the symmetry-aware median and mean.
    Below, the legend and, clearly labelled, the paper's own Table 1 (a different dataset).

    Args:
        metrics: the ``metrics.json`` dict, or a path to it.
        methods: which method keys to show, in this order. Default: all, paper order first.
        digits: decimals for our numbers (the paper block keeps the paper's own digits).
        symmetry: add the symmetry-aware column pair.
        paper: add the paper's reference block.
        title: a first line; ``None`` for none.

    Returns:
        The table as a multi-line string (no trailing newline).

    Example:
        >>> m = {"methods": {"MKR": {"median": 85.0, "mean": 74.5, "std_over_categories": 13.0}}}
        >>> print(format_table(m, paper=False, symmetry=False, title=None).splitlines()[2])
        MKR (RGB+D)        85.00     74.50     13.00
    """
    metrics = load_metrics(metrics)
    header = ["Method", "Median Pose", "Avg Pose", "St. Dev."]
    if symmetry:
        header += ["Sym. Median", "Sym. Avg"]
    rows = [r[: len(header)] for r in _rows(metrics, methods, digits)]

    out: list[str] = []
    if title:
        out.append(title)
    out += _text_grid(header, rows)
    width = max(78, len(out[-1]))
    legend = LEGEND if symmetry else LEGEND.rsplit(" Symmetry-aware", 1)[0]
    out += textwrap.wrap(legend, width, break_on_hyphens=False)
    proto = _protocol_line(metrics)
    if proto:
        out += textwrap.wrap(proto, width, break_on_hyphens=False)
    collapse = format_collapse(metrics, digits)
    if collapse:
        out += textwrap.wrap(collapse, width, break_on_hyphens=False, subsequent_indent="  ")
    if paper:
        out.append("")
        out.append(PAPER_CAPTION)
        out += _text_grid(header[:4], [list(r) for r in PAPER_TABLE1])
    return "\n".join(out)


def format_collapse(metrics: Mapping[str, Any], digits: int = 2) -> str | None:
    """One line on ``metrics["collapse"]`` (:func:`rgbdpose.evaluation.metrics.collapse_flags`), or None
    when the metrics have no such section.

    Example:
        >>> c = {"margin": 2.0, "n_flagged": 1, "flags": [{"category": "mug", "method": "MKL-F",
        ...      "accuracy": 52.7, "worse_single": 71.7, "worse_single_method": "gsGB", "gap": 19.0}]}
        >>> print(format_collapse({"collapse": c}))
        collapse guard: 1 flagged (fused more than 2.0 points below the worse single kernel): mug MKL-F 52.70 vs gsGB 71.70
    """
    c = metrics.get("collapse")
    if not isinstance(c, Mapping):
        return None
    margin = float(c.get("margin", 0.0))
    if c.get("note"):
        return f"collapse guard: {c['note']}"
    flags = c.get("flags") or []
    if not flags:
        return (f"collapse guard: no fused method more than {margin} points below the worse single kernel "
                "in any category")
    items = "; ".join(f"{f['category']} {f['method']} {float(f['accuracy']):.{digits}f} vs "
                      f"{f['worse_single_method']} {float(f['worse_single']):.{digits}f}" for f in flags)
    return (f"collapse guard: {len(flags)} flagged (fused more than {margin} points below the worse single "
            f"kernel): {items}")


def _md_row(cells: Sequence[str]) -> str:
    # A literal "|" in a method name would split the cell.
    return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"


def format_markdown_table(
    metrics: Mapping[str, Any] | str | os.PathLike,
    *,
    methods: Sequence[str] | None = None,
    digits: int = 2,
    symmetry: bool = True,
    paper: bool = True,
) -> str:
    """Format the results as a GitHub Markdown table, for the README.

    The first table is ours (one row per method, same columns as :func:`format_table`); the
    legend follows in italics; with ``paper=True`` a second table holds the paper's Table 1
    under a bold caption saying it is the paper's, on a different dataset.

    Args:
        metrics: the ``metrics.json`` dict, or a path to it.
        methods: which method keys to show, in this order. Default: all, paper order first.
        digits: decimals for our numbers.
        symmetry: add the symmetry-aware column pair.
        paper: add the paper's reference table.

    Returns:
        Markdown text (no trailing newline).
    """
    metrics = load_metrics(metrics)
    header = ["Method", "Median Pose (%)", "Avg Pose (%)", "St. Dev. (%)"]
    if symmetry:
        header += ["Sym.-aware Median (%)", "Sym.-aware Avg (%)"]
    rows = [r[: len(header)] for r in _rows(metrics, methods, digits)]
    align = ["---"] + ["---:"] * (len(header) - 1)
    out = [_md_row(header), _md_row(align), *[_md_row(r) for r in rows], ""]
    out.append("*" + (LEGEND if symmetry else LEGEND.rsplit(" Symmetry-aware", 1)[0]) + "*")
    proto = _protocol_line(metrics)
    if proto:
        out += ["", proto]
    if paper:
        out += ["", f"**{PAPER_CAPTION}**", ""]
        out.append(_md_row(["Method", "Median Pose (%)", "Avg Pose (%)", "St. Dev. (%)"]))
        out.append(_md_row(["---", "---:", "---:", "---:"]))
        out += [_md_row(r) for r in PAPER_TABLE1]
    return "\n".join(out)


def format_selection(metrics: Mapping[str, Any] | str | os.PathLike, digits: int = 2) -> str:
    """The chosen hyperparameters (median over groups), the difference from gsGB and the oracle.

    One row per method: ridge λ, the rgb and depth bandwidth scales, η_rgb, and for a fused
    method the mean-accuracy difference from gsGB with its paired bootstrap 95% interval
    (``*`` when the interval excludes 0). The oracle line is the best fixed η_rgb per group
    chosen on the test video: an upper bound, never a method.

    Example:
        >>> m = {"methods": {"MKR": {"median": 85.0, "mean": 74.5, "std_over_categories": 13.0}}, "hyperparameters": {"MKR": {"a": {"alpha": 0.1, "rgb_scale": 1.0,
        ...      "depth_scale": 2.0, "weights": None}}}, "significance": {"MKR": {"diff": -1.0, "low": -2.0, "high": -0.5}}}
        >>> print(format_selection(m).splitlines()[-1])
        MKR (RGB+D)    0.1          1            2        –        –  -1.00 [-2.00, -0.50] *
    """
    metrics = load_metrics(metrics)
    hyper = metrics.get("hyperparameters") or {}
    if not hyper:
        return ""
    sig = metrics.get("significance") or {}
    header = ["Method", "alpha", "rgb scale", "depth scale", "eta_rgb", "on edge", "mean - gsGB [95% CI]"]
    edges = (metrics.get("selection_edges") or {}).get("per_method", {})
    rows = []
    for key in [k for k in ordered_methods(metrics["methods"]) if k in hyper]:
        vals = list(hyper[key].values())
        med = lambda name: float(np.median([v[name] for v in vals]))  # noqa: E731
        eta = [v["weights"][0] for v in vals if v.get("weights")]
        d = sig.get(key)
        diff = "–" if d is None else (f"{d['diff']:.{digits}f} [{d['low']:.{digits}f}, {d['high']:.{digits}f}]"
                                      + (" *" if d["low"] > 0 or d["high"] < 0 else ""))
        e = edges.get(key, {})
        on = sum(v["on_edge"] for v in e.values())
        rows.append([method_label(key), f"{med('alpha'):.3g}", f"{med('rgb_scale'):.3g}", f"{med('depth_scale'):.3g}",
                     f"{np.median(eta):.2f}" if eta else "–", f"{on}/{sum(v['of'] for v in e.values())}" if e else "–",
                     diff])
    out = ["Chosen on the training videos (median over categories)"] + _text_grid(header, rows)
    total = metrics.get("selection_edges")
    if total and total.get("of"):
        out.append(f"On an edge of the final search axis: {total['on_edge']} of {total['of']} chosen values "
                   f"({100 * total['fraction']:.1f} %; an edge is widened until a hard limit holds)")
    oracle = metrics.get("oracle")
    if oracle:
        out.append(f"Oracle (eta_rgb per category chosen on the TEST video, an upper bound, not a method): "
                   f"median {oracle['median']:.{digits}f}, mean {oracle['mean']:.{digits}f}")
    return "\n".join(out)
