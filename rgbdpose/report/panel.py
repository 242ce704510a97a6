"""Pooled comparisons of a panel of renders: one row per render, a pooled row, Holm over the family.

A panel is a set of runs whose configurations differ only in the render (by default the render
seed ``data.turntable.seed``; any dotted key can be named). For every comparison ``method −
baseline`` (a method key or a method's config name; ``chance`` is a constant 50 %), each render
gets the two-level paired bootstrap of its own run
(:func:`rgbdpose.evaluation.metrics.paired_bootstrap`) and the panel the three-level one
(:func:`rgbdpose.evaluation.pooled.panel_bootstrap`), whose p-values are corrected together by
Holm's method over the whole family (every panel × every comparison). A render pairs its two
methods on its own test images; renders share no image, so nothing pairs across renders.

Command line (through :mod:`rgbdpose.report.compare`)::

    python -m rgbdpose.report.compare RUN_DIR... --pool-by data.turntable.seed [--protocol FILE]

writes ``panel.md``, ``panel.json`` and ``panel.png`` (the per-render points and the pooled
interval of each comparison).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from omegaconf import OmegaConf

from rgbdpose.atomic import write_text
from rgbdpose.evaluation.metrics import paired_bootstrap
from rgbdpose.evaluation.pooled import holm, panel_bootstrap

from .canvas import method_color, new_figure, save_figure
from .seeds import changed_settings, flatten_config, seed_groups
from .table import method_label

__all__ = ["SPLITS", "load_protocol", "CHANCE", "DEFAULT_COMPARISONS", "RENDER_KEY", "resolve_method", "present_comparisons", "pool_panels", "format_panel_markdown",
           "format_panel_summary", "panel_plot", "write_panel"]

#: The config key that tells one render of a panel from another.
RENDER_KEY = "data.turntable.seed"
#: The baseline name of the constant 50 % accuracy of a uniformly random yaw.
CHANCE = "chance"
#: Each fused method against gsGB and the learned weights against MKL-F (the protocol's family).
DEFAULT_COMPARISONS = tuple({"method": m, "baseline": b} for m, b in (
    ("mkr", "gsgb"), ("mkl-f", "gsgb"), ("mkl-m", "gsgb"), ("mkl-avg", "gsgb"), ("mkl-learned", "gsgb"),
    ("mkl-learned", "mkl-f")))


#: A protocol's render splits: development renders decide, confirmation renders only report.
SPLITS = ("development", "confirmation")


def _renders(n: int) -> str:
    return f"{n} render" + ("" if n == 1 else "s")


def load_protocol(path: str | os.PathLike) -> dict:
    """Read and check a protocol file; errors name the file and the key."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"protocol {path} does not exist")
    proto = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
    for key in ("name", "config", "variants", "comparisons", "analysis"):
        if key not in proto:
            raise ValueError(f"protocol {path}: missing key {key!r}")
    for name, v in proto["variants"].items():
        for split in SPLITS:
            seeds = v.get(split)
            if not isinstance(seeds, list) or not all(isinstance(s, int) for s in seeds):
                raise ValueError(f"protocol {path}: variants.{name}.{split} must be a list of integer seeds")
        dev, conf = set(v["development"]), set(v["confirmation"])
        if dev & conf:
            raise ValueError(f"protocol {path}: variant {name} uses seeds {sorted(dev & conf)} for development and "
                             "confirmation")
    for c in proto["comparisons"]:
        if set(c) != {"method", "baseline"}:
            raise ValueError(f"protocol {path}: each comparison needs exactly 'method' and 'baseline', got {c}")
    proto["path"] = str(path)
    return proto


def resolve_method(name: str, available: Sequence[str]) -> str:
    """The result key (``MKL-F``) of a method named by key or by config name (``mkl-f``), or ``chance``."""
    if name == CHANCE or name in available:
        return name
    from rgbdpose.regression.registry import spec  # the registry maps config names to result keys

    try:
        key = spec(name).key
    except (KeyError, ValueError):
        key = None
    if key is None or key not in available:
        raise ValueError(f"method {name!r} is not in these runs (they have {', '.join(available)})")
    return key


def present_comparisons(comparisons: Sequence[Mapping], available: Sequence[str]) -> list[dict]:
    """The comparisons whose two methods are both among ``available`` (result keys)."""
    keep = []
    for c in comparisons:
        try:
            resolve_method(c["method"], available), resolve_method(c["baseline"], available)
        except ValueError:
            continue
        keep.append(dict(c))
    return keep


def _accuracy(run, key: str) -> np.ndarray:
    if key == CHANCE:
        return np.full(len(run.predictions.paths), 50.0)
    return run.predictions.accuracy(key)


def _panel_name(runs: Sequence, idx: Sequence[int], settings: Mapping[str, Sequence]) -> str:
    """A panel's name: the settings that tell it from the other panels, or its runs' common folder."""
    if settings:
        first = idx[0]
        return ", ".join(f"{k}={settings[k][first]}" for k in settings) or "panel"
    return Path(os.path.commonpath([str(runs[i].path.resolve().parent) for i in idx])).name or "panel"


def pool_panels(runs: Sequence, comparisons: Sequence[Mapping] = DEFAULT_COMPARISONS, key: str = RENDER_KEY,
                n_boot: int = 2000, seed: int = 0, level: float = 0.95, fwer: float = 0.05,
                panels: Mapping[str, Sequence[int]] | None = None,
                extra: Mapping[str, Sequence[Mapping]] | None = None) -> dict:
    """Pool runs that differ only in ``key`` and compare methods per render and pooled.

    Args:
        runs: :class:`rgbdpose.report.compare.Run` objects.
        comparisons: ``{"method", "baseline"}`` mappings, by result key or config name.
        key: the dotted config key that differs between the renders of a panel.
        panels: optional ``{name: run indices}``, instead of grouping by configuration.
        extra: optional ``{panel name: comparisons}`` added to the family for that panel only.
        n_boot, seed, level: the bootstraps' settings; fwer: Holm's family-wise error rate (a
            protocol's ``analysis.alpha``; the result keeps it under ``"alpha"``).

    Returns:
        ``{"key", "level", "alpha", "n_boot", "panels": [{"name", "renders": [values of key],
        "runs": [paths], "comparisons": [{"method", "baseline", "per_render": [{"render", "diff",
        "low", "high"}], "pooled": {panel_bootstrap's result, "p_holm", "significant"}}]}]}``.
    """
    runs = list(runs)
    if not runs:
        raise ValueError("pool_panels needs at least one run")
    if panels is None:
        groups = seed_groups([r.config for r in runs], key=key, min_size=1)
        others = changed_settings([r.config for r in runs])
        others.pop(key, None)
        panels = {_panel_name(runs, g, others): g for g in groups}
    out, family = [], []
    for name, idx in panels.items():
        members = [runs[i] for i in idx]
        renders = [flatten_config(r.config).get(key) for r in members]
        if len(set(map(repr, renders))) != len(renders):
            raise ValueError(f"panel {name}: two runs have the same {key} ({renders}); a panel needs one run per render")
        available = list(dict.fromkeys(m for r in members for m in r.predictions.pred_deg))
        rows = []
        for comp in [*comparisons, *((extra or {}).get(name, ()))]:
            m, b = resolve_method(comp["method"], available), resolve_method(comp["baseline"], available)
            per, acc_a, acc_b, rlab, cats = [], [], [], [], []
            for r, render in zip(members, renders):
                if (m != CHANCE and m not in r.predictions.pred_deg) or (b != CHANCE and b not in r.predictions.pred_deg):
                    raise ValueError(f"run {r.path}: {m} or {b} is missing from predictions.csv")
                a, bb = _accuracy(r, m), _accuracy(r, b)
                d = paired_bootstrap(a, bb, r.predictions.categories, n_boot, seed, level)
                per.append({"render": render, "run": str(r.path), "diff": d["diff"], "low": d["low"], "high": d["high"]})
                acc_a.append(a)
                acc_b.append(bb)
                rlab += [repr(render)] * a.size
                cats.append(r.predictions.categories)
            pooled = panel_bootstrap(np.concatenate(acc_a), np.concatenate(acc_b), rlab, np.concatenate(cats),
                                     n_boot, seed, level)
            row = {"method": m, "baseline": b, "per_render": per, "pooled": pooled}
            rows.append(row)
            family.append(row)
        means = {m: float(np.mean(np.concatenate([r.predictions.accuracy(m) for r in members])))
                 for m in available if all(m in r.predictions.pred_deg for r in members)}
        out.append({"name": name, "renders": renders, "runs": [str(r.path) for r in members], "means": means,
                    "comparisons": rows})
    adj, sig = holm([row["pooled"]["p"] for row in family], fwer)
    for row, p, s in zip(family, adj, sig):
        row["pooled"].update(p_holm=p, significant=s)
    return {"key": key, "level": float(level), "alpha": float(fwer), "n_boot": int(n_boot), "family_size": len(family),
            "panels": out}


def _label(key: str) -> str:
    return "chance (50 %)" if key == CHANCE else key


def format_panel_summary(pooled: dict, comparisons: Sequence[tuple[str, str]] | None = None, digits: int = 2) -> str:
    """One row per panel: its renders, dHOG's and gsGB's pooled mean, and each comparison's pooled Δ [interval].

    ``comparisons``: (method, baseline) result keys for the columns (default: the first panel's).
    A ``*`` marks a Δ significant after Holm's correction over the whole family.
    """
    panels = pooled["panels"]
    if comparisons is None:
        comparisons = [(c["method"], c["baseline"]) for c in panels[0]["comparisons"]]
    pct = round(100 * pooled["level"])
    head = ["panel", "renders", "dHOG", "gsGB", *(f"{method_label(m).split(' ')[0]} − {_label(b)}" for m, b in comparisons)]
    lines = ["| " + " | ".join(head) + " |", "| --- | ---: |" + " ---: |" * (len(head) - 2)]
    for panel in panels:
        by = {(c["method"], c["baseline"]): c["pooled"] for c in panel["comparisons"]}
        cells = [panel["name"], str(len(panel["renders"])),
                 *(f"{panel['means'][k]:.{digits}f}" if k in panel.get("means", {}) else "–" for k in ("dHOG", "gsGB"))]
        for key in comparisons:
            p = by.get(key)
            cells.append("–" if p is None else f"{p['diff']:+.{digits}f} [{p['low']:+.{digits}f}, {p['high']:+.{digits}f}]"
                         + ("*" if p["significant"] else ""))
        lines.append("| " + " | ".join(cells) + " |")
    lines.append(f"\n*Mean accuracy (%) pooled over the panel's test images; Δ = pooled difference with the "
                 f"{pct} % interval of the three-level bootstrap; * = significant after Holm over all "
                 f"{pooled['family_size']} comparisons of the protocol.*")
    return "\n".join(lines) + "\n"


def format_panel_markdown(pooled: dict, digits: int = 2) -> str:
    """One table per panel: a row per comparison with each render's Δ and the pooled Δ [interval], Holm p."""
    pct = round(100 * pooled["level"])
    lines = []
    for panel in pooled["panels"]:
        renders = panel["renders"]
        lines += [f"### {panel['name']} ({_renders(len(renders))}: {pooled['key']} = {', '.join(map(str, renders))})", "",
                  "| comparison | " + " | ".join(f"render {r}" for r in renders)
                  + f" | pooled Δ [{pct}%] | p (Holm) |",
                  "| --- |" + " ---: |" * (len(renders) + 2)]
        for row in panel["comparisons"]:
            p = row["pooled"]
            cells = [f"{r['diff']:+.{digits}f}" for r in row["per_render"]]
            star = " *" if p["significant"] else ""
            lines.append(f"| {_label(row['method'])} − {_label(row['baseline'])} | " + " | ".join(cells)
                         + f" | **{p['diff']:+.{digits}f}** [{p['low']:+.{digits}f}, {p['high']:+.{digits}f}]{star}"
                         + f" | {p['p_holm']:.3f} |")
        lines.append("")
    lines.append(f"*Δ = mean per-image accuracy difference (points of 1 − Δθ/180, %). Per render: that run's own "
                 f"difference. Pooled: the paired three-level bootstrap ({pooled['n_boot']} replicates: renders, "
                 f"categories within a render, images within a category) and its {pct} % percentile interval; "
                 f"p is the two-sided bootstrap p-value after Holm's correction over all {pooled['family_size']} "
                 f"comparisons; * = significant at family-wise {pooled['alpha']:g}.*")
    return "\n".join(lines) + "\n"


def panel_plot(pooled: dict, path: str | os.PathLike, *, dpi: int = 110) -> Path:
    """Per panel, each comparison's per-render differences as dots and the pooled interval as a bar
    (a diamond at the pooled Δ, black-edged where significant after Holm); one subplot a panel."""
    panels = pooled["panels"]
    ncols = min(4, len(panels))
    nrows = -(-len(panels) // ncols)
    n_rows = max(len(p["comparisons"]) for p in panels)
    fig = new_figure(4.4 * ncols, nrows * (0.9 + 0.32 * n_rows))
    for j, panel in enumerate(panels):
        ax = fig.add_subplot(nrows, ncols, j + 1)
        comps = panel["comparisons"]
        for i, row in enumerate(comps):
            y = len(comps) - 1 - i
            c = method_color(row["method"], i)
            p = row["pooled"]
            ax.plot([p["low"], p["high"]], [y, y], color=c, linewidth=4, alpha=0.35, solid_capstyle="butt")
            ax.plot([p["diff"]], [y], marker="D", color=c, markersize=6,
                    markeredgecolor="black" if p["significant"] else c)
            xs = [r["diff"] for r in row["per_render"]]
            jitter = np.linspace(-0.18, 0.18, len(xs)) if len(xs) > 1 else [0.0]
            ax.scatter(xs, np.asarray(jitter) + y, s=10, color=c, alpha=0.8, zorder=3)
        ax.axvline(0.0, color="black", linewidth=0.8)
        ax.set_yticks(range(len(comps)))
        ax.set_yticklabels([f"{r['method']} − {_label(r['baseline'])}" for r in reversed(comps)], fontsize=6)
        ax.set_title(f"{panel['name']} ({_renders(len(panel['renders']))})", fontsize=8)
        ax.set_xlabel("Δ mean accuracy (points)", fontsize=7)
        ax.tick_params(axis="x", labelsize=6)
        ax.grid(axis="x", alpha=0.3)
    fig.suptitle("per-render Δ (dots), pooled Δ (diamond; black edge = significant after Holm) and its 95 % interval",
                 fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path, dpi=dpi)


def write_panel(pooled: dict, out: str | os.PathLike) -> list[Path]:
    """Write ``panel.md``, ``panel.json`` and ``panel.png`` into ``out`` (atomically); returns their paths."""
    out = Path(out)
    md, js = out / "panel.md", out / "panel.json"
    write_text(md, format_panel_summary(pooled) + "\n" + format_panel_markdown(pooled))
    write_text(js, json.dumps(pooled, indent=1, default=str) + "\n")
    return [md, js, panel_plot(pooled, out / "panel.png")]
