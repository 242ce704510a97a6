"""One comparison of several runs (a sweep): a table in Markdown and CSV, and one figure.

Command line::

    python -m rgbdpose.report.compare RUN_DIR... [--baseline RUN|METHOD] [--out DIR]
                                      [--n-boot 2000] [--seed 0]
    python -m rgbdpose.report.compare RUN_DIR... --pool-by data.turntable.seed [--protocol FILE]

With ``--pool-by KEY`` the runs that differ only in ``KEY`` (a panel of renders) are pooled
instead (:mod:`rgbdpose.report.panel`: a row per render, a pooled row from the three-level
bootstrap, Holm's correction; ``panel.md``, ``panel.json``, ``panel.png``).

Each argument is a run folder (it holds ``metrics.json``, ``predictions.csv`` and
``config.yaml``) or a folder above runs (every run folder below it is taken, in sorted order).
For each run the table holds the settings that differ between the runs (from their
``config.yaml``), and per method the median and the mean of ``metrics.json``, a 95 % interval of
the mean and the difference from the baseline with its 95 % interval. Both intervals come from the
paired two-level bootstrap of :func:`rgbdpose.evaluation.metrics.paired_bootstrap` (categories, then test
images within them) on the run's ``predictions.csv``.

The baseline is a method (``--baseline gsGB``: each method against gsGB in the same run, on the
same images) or a run (``--baseline RUN_DIR``, or the run's folder name: each method against the
same method in that run, paired by test image, i.e. by the frame name ``<instance>_<video>_<frame>``,
so two renders of the same scenes pair up). Without ``--baseline`` the first run is the baseline.

Runs whose configs differ only in ``seed`` form a seed group; per group and method the spread of
the mean accuracy over the seeds (:mod:`rgbdpose.report.seeds`) follows the table.

It writes ``compare.md``, ``compare.csv``, ``compare_seeds.csv`` (the seed groups) and
``compare.png`` (mean accuracy against the swept value, one line per method, the intervals as
bands) into ``--out`` (default: the folder given, or the runs' common parent folder).
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import os
import sys
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from rgbdpose.atomic import write_text
from rgbdpose.evaluation.metrics import PredictionTable, paired_bootstrap, read_predictions

from .canvas import method_color, new_figure, save_figure
from .seeds import changed_settings, format_seeds_csv, format_seeds_markdown, seed_groups, seed_spread
from .table import load_metrics, method_label, ordered_methods

__all__ = ["Run", "find_runs", "changed_settings", "compare_runs", "format_compare_markdown",
           "format_compare_csv", "compare_plot", "main"]


@dataclass
class Run:
    """One run folder's results."""

    path: Path
    metrics: dict
    config: dict
    predictions: PredictionTable

    @property
    def name(self) -> str:
        return self.path.name


def _is_run(p: Path) -> bool:
    return (p / "metrics.json").is_file()


def find_runs(paths: Sequence[str | os.PathLike]) -> list[Path]:
    """Run folders named by ``paths``: a run folder itself, or every run folder below a folder.

    Raises:
        FileNotFoundError: a path that does not exist, or a folder with no run below it.
        ValueError: the same run named twice.
    """
    runs: list[Path] = []
    for raw in paths:
        p = Path(raw)
        if not p.exists():
            raise FileNotFoundError(f"run folder {p} does not exist")
        if _is_run(p):
            runs.append(p)
            continue
        found = sorted(m.parent for m in p.rglob("metrics.json"))
        # a run never holds another run; skip anything inside a run already taken
        found = [f for f in found if not any(o != f and o in f.parents for o in found)]
        if not found:
            raise FileNotFoundError(f"no run (a folder with metrics.json) in or below {p}")
        runs.extend(found)
    resolved = [r.resolve() for r in runs]
    if len(set(resolved)) != len(resolved):
        raise ValueError("the same run is named twice: " + ", ".join(str(r) for r in runs))
    return runs


def load_run(path: Path) -> Run:
    """Read ``metrics.json``, ``config.yaml`` and ``predictions.csv`` of one run folder."""
    cfg_path = path / "config.yaml"
    if not cfg_path.is_file():
        raise FileNotFoundError(f"run {path} has no config.yaml")
    config = OmegaConf.to_container(OmegaConf.load(cfg_path), resolve=True)
    return Run(path, load_metrics(path / "metrics.json"), config, read_predictions(path))


def _frame_keys(table: PredictionTable) -> np.ndarray:
    """The frame name of each test image (its path's last part), which pairs images across renders."""
    return np.array([p.replace("\\", "/").rsplit("/", 1)[-1] for p in table.paths])


def _paired(run: Run, base: Run, method: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Accuracies of ``method`` in ``run`` and in ``base`` on their common test images, and categories."""
    ka, kb = _frame_keys(run.predictions), _frame_keys(base.predictions)
    common, ia, ib = np.intersect1d(ka, kb, return_indices=True)
    if common.size == 0:
        raise ValueError(f"runs {run.name} and {base.name} share no test image: they cannot be paired")
    return (run.predictions.accuracy(method)[ia], base.predictions.accuracy(method)[ib],
            run.predictions.categories[ia])


def _resolve_baseline(runs: list[Run], baseline: str | None) -> tuple[str, object]:
    """("method", key) or ("run", Run)."""
    if baseline is None:
        return "run", runs[0]
    methods = {m for r in runs for m in r.metrics["methods"]}
    if baseline in methods:
        return "method", baseline
    p = Path(baseline)
    for r in runs:
        if r.name == baseline or (p.exists() and r.path.resolve() == p.resolve()):
            return "run", r
    raise ValueError(f"--baseline {baseline!r} is neither a method of these runs ({', '.join(sorted(methods))}) "
                     f"nor one of the runs ({', '.join(r.name for r in runs)})")


def compare_runs(runs: Sequence[Run], baseline: str | None = None, n_boot: int = 2000, seed: int = 0,
                 level: float = 0.95) -> dict:
    """The comparison as plain data.

    Returns:
        ``{"baseline": {"kind": "method"|"run", "name": ...}, "settings": {key: [value per run]},
        "methods": [keys], "runs": [{"name", "path", "settings": {key: value}, "methods": {m:
        {"median", "mean", "low", "high", "diff", "diff_low", "diff_high", "n_paired"}}}]}``;
        ``median`` and ``mean`` are those of the run's ``metrics.json``; the interval of the
        mean and the difference (method − baseline, on the paired test images) come from the
        bootstrap; the baseline itself (the method, or every method of the baseline run) and a
        method absent from the baseline run have no difference (None). ``"seeds"`` holds the
        spread over seeds of each group of runs that differ only in ``seed``
        (:func:`rgbdpose.report.seeds.seed_spread`; empty without such runs).
    """
    runs = list(runs)
    if not runs:
        raise ValueError("compare_runs needs at least one run")
    kind, base = _resolve_baseline(runs, baseline)
    settings = changed_settings([r.config for r in runs])
    methods = ordered_methods(list(dict.fromkeys(m for r in runs for m in r.metrics["methods"])))
    rows = []
    for i, r in enumerate(runs):
        per = {}
        for m in methods:
            if m not in r.metrics["methods"]:
                continue
            if m not in r.predictions.pred_deg:
                raise ValueError(f"run {r.name}: {m} is in metrics.json but not in predictions.csv")
            acc = r.predictions.accuracy(m)
            own = paired_bootstrap(acc, np.zeros_like(acc), r.predictions.categories, n_boot, seed, level)
            entry = {"median": float(r.metrics["methods"][m]["median"]), "mean": float(r.metrics["methods"][m]["mean"]),
                     "low": own["low"], "high": own["high"], "diff": None, "diff_low": None, "diff_high": None,
                     "n_paired": None}
            if kind == "method" and m != base and base in r.predictions.pred_deg:
                d = paired_bootstrap(acc, r.predictions.accuracy(base), r.predictions.categories, n_boot, seed, level)
            elif kind == "run" and r is not base and m in base.predictions.pred_deg:
                a, b, cats = _paired(r, base, m)
                d = paired_bootstrap(a, b, cats, n_boot, seed, level)
            else:
                d = None
            if d is not None:
                entry.update(diff=d["diff"], diff_low=d["low"], diff_high=d["high"], n_paired=d["n"])
            per[m] = entry
        rows.append({"name": r.name, "path": str(r.path), "settings": {k: v[i] for k, v in settings.items()},
                     "methods": per})
    base_name = base if kind == "method" else base.name
    groups = seed_groups([r.config for r in runs])
    return {"baseline": {"kind": kind, "name": base_name}, "settings": settings, "methods": methods,
            "runs": rows, "seeds": seed_spread(runs, groups, settings, methods), "n_boot": int(n_boot),
            "level": float(level)}


def _num(v, digits: int = 2, sign: bool = False) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    return f"{v:+.{digits}f}" if sign else f"{v:.{digits}f}"


def _value(v) -> str:
    return "null" if v is None else str(v)


def format_compare_markdown(comp: dict, digits: int = 2) -> str:
    """The comparison as Markdown: one row per run; per method ``median / mean [interval]`` and ``Δ [interval]``.

    With seed groups in ``comp["seeds"]``, the "Across seeds" table follows.
    """
    pct = round(100 * comp["level"])
    base = comp["baseline"]
    against = f"method {base['name']} in the same run" if base["kind"] == "method" else f"run {base['name']}, same method"
    head = ["run", *comp["settings"]]
    for m in comp["methods"]:
        head += [f"{method_label(m)} median / mean [{pct}%]", f"{m} Δ [{pct}%]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join([" --- "] * (1 + len(comp["settings"]))
                                                          + [" ---: "] * (2 * len(comp["methods"]))) + "|"]
    for row in comp["runs"]:
        cells = [row["name"], *(_value(v) for v in row["settings"].values())]
        for m in comp["methods"]:
            e = row["methods"].get(m)
            if e is None:
                cells += ["–", "–"]
                continue
            cells.append(f"{_num(e['median'], digits)} / {_num(e['mean'], digits)} "
                         f"[{_num(e['low'], digits)}, {_num(e['high'], digits)}]")
            cells.append("–" if e["diff"] is None else
                         f"{_num(e['diff'], digits, True)} [{_num(e['diff_low'], digits, True)}, "
                         f"{_num(e['diff_high'], digits, True)}]")
        lines.append("| " + " | ".join(cells) + " |")
    legend = (f"\n*Accuracy per image = 1 − Δθ/180, in %. Median and mean are each run's metrics.json; "
              f"[{pct}%] is a paired two-level bootstrap interval ({comp['n_boot']} replicates: categories, "
              f"then test images within each) of the mean, and Δ is the mean difference from the baseline "
              f"({against}) on the paired test images, with its interval. An interval of Δ that excludes 0 "
              f"is a significant difference at that level.*\n")
    seeds = format_seeds_markdown(comp.get("seeds") or [], digits)
    return "\n".join(lines) + "\n" + legend + ("\n" + seeds if seeds else "")


_CSV_FIELDS = ("median", "mean", "low", "high", "diff", "diff_low", "diff_high", "n_paired")


def format_compare_csv(comp: dict) -> str:
    """The comparison as CSV: one row per run; ``<method>.<field>`` columns (empty where absent)."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["run", "path", *comp["settings"], *(f"{m}.{f}" for m in comp["methods"] for f in _CSV_FIELDS),
                "baseline"])
    for row in comp["runs"]:
        vals = []
        for m in comp["methods"]:
            e = row["methods"].get(m, {})
            vals += ["" if e.get(f) is None else repr(e[f]) if isinstance(e[f], float) else e[f] for f in _CSV_FIELDS]
        w.writerow([row["name"], row["path"], *(_value(v) for v in row["settings"].values()), *vals,
                    f"{comp['baseline']['kind']}:{comp['baseline']['name']}"])
    return buf.getvalue()


def _x_axis(comp: dict) -> tuple[list, list[str], str]:
    """x positions, tick labels and axis title: the swept value when one setting changes, else run names."""
    names = [r["name"] for r in comp["runs"]]
    if len(comp["settings"]) == 1:
        key, values = next(iter(comp["settings"].items()))
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
            return [float(v) for v in values], [str(v) for v in values], key
        return list(range(len(values))), [_value(v) for v in values], key
    if comp["settings"]:
        labels = [", ".join(f"{k.rsplit('.', 1)[-1]}={_value(v)}" for k, v in r["settings"].items())
                  for r in comp["runs"]]
        return list(range(len(names))), labels, "run"
    return list(range(len(names))), names, "run"


def compare_plot(comp: dict, path: str | os.PathLike, *, dpi: int = 110) -> Path:
    """Mean accuracy against the swept value (or the run), one line per method, intervals as bands."""
    x, ticks, title = _x_axis(comp)
    order = np.argsort(x, kind="stable")
    xs = np.asarray(x, dtype=float)[order]
    fig = new_figure(max(7.5, 3.5 + 0.9 * len(xs)), 4.5)
    ax = fig.add_subplot(1, 1, 1)
    for j, m in enumerate(comp["methods"]):
        rows = [comp["runs"][i]["methods"].get(m) for i in order]
        keep = np.array([e is not None for e in rows])
        if not keep.any():
            continue
        mean = np.array([e["mean"] if e else np.nan for e in rows])
        lo = np.array([e["low"] if e else np.nan for e in rows])
        hi = np.array([e["high"] if e else np.nan for e in rows])
        c = method_color(m, j)
        ax.plot(xs[keep], mean[keep], marker="o", color=c, label=method_label(m))
        ax.fill_between(xs[keep], lo[keep], hi[keep], color=c, alpha=0.12, linewidth=0)
    ax.set_xticks(xs)
    ax.set_xticklabels([textwrap.fill(ticks[i], 22) for i in order], rotation=20 if len(xs) > 4 else 0,
                       ha="right" if len(xs) > 4 else "center", fontsize=8)
    ax.margins(x=0.12)
    ax.set_xlabel(title)
    ax.set_ylabel("mean pose accuracy (%)")
    pct = round(100 * comp["level"])
    ax.set_title(f"mean accuracy with {pct}% bootstrap intervals")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    return save_figure(fig, path, dpi=dpi)


def _default_out(args: Sequence[str], runs: list[Path]) -> Path:
    if len(args) == 1 and not _is_run(Path(args[0])):
        return Path(args[0])
    return Path(os.path.commonpath([str(r.resolve().parent) for r in runs]))


def _pool_main(a: argparse.Namespace) -> int:
    """``--pool-by KEY``: the panels' per-render and pooled comparisons (:mod:`rgbdpose.report.panel`)."""
    from .panel import DEFAULT_COMPARISONS, format_panel_markdown, pool_panels, present_comparisons, write_panel

    try:
        paths = find_runs(a.runs)
        runs = [load_run(p) for p in paths]
        available = list(runs[0].predictions.pred_deg)
        comps, opts = present_comparisons(DEFAULT_COMPARISONS, available), dict(n_boot=a.n_boot, seed=a.seed)
        if a.protocol:
            from .panel import load_protocol

            proto = load_protocol(a.protocol)
            comps = proto["comparisons"]
            opts = {k: proto["analysis"][k] for k in ("n_boot", "seed", "level")}
            opts["fwer"] = proto["analysis"]["alpha"]  # the protocol files' key
        elif a.baseline:
            comps = [{"method": m, "baseline": a.baseline} for m in available if m != a.baseline]
        if not comps:
            raise ValueError(f"no comparison of the protocol's family has both its methods in these runs ({available})")
        pooled = pool_panels(runs, comps, key=a.pool_by, **opts)
    except (FileNotFoundError, ValueError, KeyError, TypeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(a.out) if a.out else _default_out(a.runs, paths)
    files = write_panel(pooled, out)
    print(format_panel_markdown(pooled))
    print("wrote " + ", ".join(map(str, files)))
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rgbdpose.report.compare", description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="run folders, or folders above them")
    ap.add_argument("--baseline", default=None, help="a method key (e.g. gsGB) or a run (folder or its name); "
                                                     "default: the first run")
    ap.add_argument("--out", default=None, help="where compare.md, compare.csv, compare_seeds.csv and compare.png go")
    ap.add_argument("--n-boot", type=int, default=2000, help="bootstrap replicates")
    ap.add_argument("--seed", type=int, default=0, help="bootstrap seed")
    ap.add_argument("--pool-by", default=None, metavar="KEY",
                    help="pool runs that differ only in this config key (e.g. data.turntable.seed) into panels: "
                         "per-render and pooled differences, three-level bootstrap, Holm (rgbdpose.report.panel)")
    ap.add_argument("--protocol", default=None, help="with --pool-by: take the comparisons and the analysis "
                                                     "from this protocol file (configs/protocol/)")
    a = ap.parse_args(argv)
    if a.pool_by is not None:
        return _pool_main(a)
    try:
        paths = find_runs(a.runs)
        runs = [load_run(p) for p in paths]
        comp = compare_runs(runs, a.baseline, n_boot=a.n_boot, seed=a.seed)
    except (FileNotFoundError, ValueError, KeyError, TypeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(a.out) if a.out else _default_out(a.runs, paths)
    md = format_compare_markdown(comp)
    write_text(out / "compare.md", md)
    write_text(out / "compare.csv", format_compare_csv(comp))
    write_text(out / "compare_seeds.csv", format_seeds_csv(comp["seeds"]))
    fig = compare_plot(comp, out / "compare.png")
    print(md)
    print(f"wrote {out / 'compare.md'}, {out / 'compare.csv'}, {out / 'compare_seeds.csv'}, {fig}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
