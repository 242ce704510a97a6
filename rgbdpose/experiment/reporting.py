"""The run report: the printed table, the figures and the TensorBoard events of a run."""

from __future__ import annotations

from pathlib import Path
from collections.abc import Sequence
from typing import Callable

import numpy as np
import torch

from rgbdpose.config import Config, to_container
from rgbdpose.data import RGBDObjectDataset, collate
from rgbdpose.regression.registry import ARROW_RGB, ARROW_RGBD, REGISTRY, by_key

from .results import GroupResult

__all__ = ["write_reports", "tensorboard_run", "FIGURES_GROUP", "hparams", "hparam_names", "selected_hparams", "metric_columns"]


#: The figures' tag prefix: Time Series sorts its groups by tag, a digit before any letter, so the
#: results' figures come first in the view TensorBoard opens on (before the learning curves).
FIGURES_GROUP = "0_figures"


def tensorboard_run(run_dir: Path) -> Path:
    """The folder of a run's TensorBoard events, ``RUN/tb/<RUN's name>``: ``tensorboard --logdir RUN/tb``
    lists the run under its own name (events directly in the root would be the run ``.``)."""
    run_dir = Path(run_dir).resolve()
    return run_dir / "tb" / run_dir.name


def write_reports(run_dir: Path, results: list[GroupResult], metrics: dict, cfg: Config,
                  train_ds: RGBDObjectDataset, test_ds: RGBDObjectDataset, echo: Callable[[str], None],
                  sweep: dict | None = None) -> None:
    """Print the table; write ``figures/*.png`` and ``tb/`` as the report settings ask.

    ``sweep``: the sweep's :func:`rgbdpose.cli.compose.sweep_info`, for the hparams columns.
    """
    from rgbdpose import report

    echo(report.format_table(metrics))
    selection = report.format_selection(metrics)
    if selection:
        echo(selection)
    if not (cfg.report.figures or cfg.report.tensorboard):
        return
    figs = _make_figures(run_dir / "figures", results, metrics, cfg, test_ds) if cfg.report.figures else {}
    if cfg.report.tensorboard:
        _log_tensorboard(tensorboard_run(run_dir), results, metrics, cfg, train_ds, figs, sweep)
    echo(f"results in {run_dir}: metrics.json, predictions.csv, models/, figures/, tb/"
         + (f" (tensorboard --logdir {run_dir / 'tb'})" if cfg.report.tensorboard else ""))


def _dim(v) -> int:
    """An embedding dimension as a number: ``auto`` is 0 (no embedding has 0 dimensions)."""
    return 0 if v == "auto" else int(v)


#: The hparams every run logs: name -> (config path, how the value is logged), each of one type, a
#: number where the setting is one (the HParams tab filters a number by a range, a string by its values).
_HPARAMS: dict[str, tuple[str, Callable]] = {
    "methods": ("methods", lambda v: ",".join(v)),
    "normalize": ("kernels.normalize", str),
    "heldout": ("regression.heldout", str),
    "alpha": ("regression.alpha", float),
    "pose_prior": ("embedding.pose_prior", bool),
    "gb_dim": ("embedding.gb_dim", _dim),
    "dhog_dim": ("embedding.dhog_dim", _dim),
    "knn": ("embedding.knn", str),
    "set_kernel": ("kernels.set_kernel", str),
    "rff_frequencies": ("kernels.rff_frequencies", int),
    "tuning": ("regression.tuning", str),
    "train_rows": ("kernels.train_rows", str),
    "depth_features": ("kernels.depth_features", str),
    "dhog_pose_prior": ("embedding.dhog_pose_prior", bool),  # null follows pose_prior: resolved in hparams()
    "model_level": ("data.model_level", str),
    "rgb_degradation": ("data.turntable.rgb_degradation", str),
    "turntable_variant": ("data.turntable.variant", str),
    "seed": ("seed", int),
}
#: What a single run ticks in the HParams tab, which shows the first five (marked as differing, they
#: come first): the settings that change a result most.
_HEADLINE_HPARAMS = ("methods", "normalize", "heldout", "gb_dim", "dhog_dim")


def _select(tree: dict, path: str, default=None):
    """The value at a dotted ``path`` of a nested dict, or ``default``."""
    for part in path.split("."):
        if not isinstance(tree, dict) or part not in tree:
            return default
        tree = tree[part]
    return tree


def hparams(cfg: Config, swept: Sequence[str] = ()) -> dict:
    """The run's row of TensorBoard's hparams table: the same keys, each of one type, in every run.

    TensorBoard's HParams dashboard takes its columns, with their types, from the first run it
    reads, so every run logs this one fixed list, whatever it sweeps, with a value for each key.
    Each column has one type: ``gb_dim`` and ``dhog_dim`` are numbers (``auto`` is 0),
    ``dhog_pose_prior`` a bool (null, which follows ``pose_prior``, is logged as ``pose_prior``).

    ``swept``: the config paths a sweep varies (``kernels.normalize``), which come first, in
    that order (the dashboard shows the first columns); a swept path outside the fixed list is
    added under its dotted path, as a string (``embedding.n_neighbors``).
    """
    values = to_container(cfg)
    if _select(values, "embedding.dhog_pose_prior") is None:
        values["embedding"]["dhog_pose_prior"] = _select(values, "embedding.pose_prior")
    by_path = {path: name for name, (path, _) in _HPARAMS.items()}
    out = {}
    for path in swept:
        if path in by_path:
            name = by_path[path]
            out[name] = _HPARAMS[name][1](_select(values, path))
        else:
            v = _select(values, path)
            out[path] = ",".join(map(str, v)) if isinstance(v, list) else str(v)
    for name, (path, conv) in _HPARAMS.items():
        if name not in out:
            out[name] = conv(_select(values, path))
    return out


def hparam_names(swept: Sequence[str]) -> list[str]:
    """The hparams-table names of swept config paths (``kernels.normalize`` -> ``normalize``)."""
    by_path = {path: name for name, (path, _) in _HPARAMS.items()}
    return [by_path.get(p, p) for p in swept]


def selected_hparams(metrics: dict) -> dict:
    """Per method, the median over groups of the chosen λ and scales (TensorBoard hparams metrics)."""
    out = {}
    for key, per_group in (metrics.get("hyperparameters") or {}).items():
        for name in _hparam_choices(key):
            out[f"hparam/{key}/{name}"] = float(np.median([h[name] for h in per_group.values()]))
    for key, d in (metrics.get("significance") or {}).items():
        out[f"hparam/{key}/minus_gsGB"] = float(d["diff"])
    return out


def _hparam_choices(key: str) -> tuple[str, ...]:
    """The chosen values that mean something for a method: λ, and the scale of each kernel it uses
    (dHOG has no visual scale, gsGB no depth scale)."""
    kernels = _kernel_names(key)
    return ("alpha", *(f"{k}_scale" for k in ("rgb", "depth") if k in kernels))


def metric_columns(methods: Sequence[str] | None = None) -> list[str]:
    """The hparams metrics a run may log, for the given ``metrics.json`` keys (None: every
    method of the registry), in registry order.

    The runs of a sweep pass the methods of all its jobs (:func:`rgbdpose.cli.compose.sweep_info`),
    so every run lists the same columns, whatever its own methods (TensorBoard takes them from
    the first run it reads), and no column is of a method no job ran. The means come first (the
    dashboard shows the first five metric columns), then the medians, then the chosen λ and
    scales and the difference from gsGB.
    """
    specs = [m for m in REGISTRY if methods is None or m.key in set(methods)]
    cols = [f"hparam/{m.key}/mean" for m in specs] + [f"hparam/{m.key}/median" for m in specs]
    for m in specs:
        if m.kernels:
            cols += [f"hparam/{m.key}/{name}" for name in _hparam_choices(m.key)]
    cols += [f"hparam/{m.key}/minus_gsGB" for m in specs if len(m.kernels) == 2]
    return cols


def _kernel_names(key: str) -> tuple[str, ...]:
    m = by_key(key)
    return m.kernels if m is not None and m.kernels else ("rgb", "depth")


def log_history(tb, hist: dict, tag: str, kernel_names) -> None:
    """One method's learning history: a guarded descent's objective and monitor curves side by side
    (``mkl-ard``, ``mkl-depth-e2e``; the learned-MKL run ARD started from under ``<tag>/start``),
    else learned MKL's curves."""
    from rgbdpose.report.learning_curves import log_guarded_history

    if "objective" not in hist:
        tb.log_learning(hist, tag=tag, kernel_names=kernel_names)
        return
    log_guarded_history(tb.writer, hist, tag)
    if hist.get("start"):
        tb.log_learning(hist["start"], tag=f"{tag}/start", kernel_names=kernel_names)


def _log_tensorboard(tb_dir: Path, results, metrics, cfg, train_ds, figs: dict, sweep: dict | None = None) -> None:
    """The run's events: curves as scalars; numbers logged once as HParams metrics and text."""
    from rgbdpose import report

    swept = list((sweep or {}).get("keys") or [])
    methods = (sweep or {}).get("methods") or list(metrics["methods"])
    with report.TensorBoardLogger(tb_dir) as tb:
        tb.log_metrics(metrics)  # the table as text; its numbers are the hparams metrics below
        for r in results:
            for key, hist in r.histories.items():
                log_history(tb, hist, f"{key}/{r.group}", _kernel_names(key))
        for tag, path in figs.items():
            tb.log_figure(f"{FIGURES_GROUP}/{tag}", path)
        hm = {f"hparam/{k}/{stat}": v[stat] for k, v in metrics["methods"].items() for stat in ("mean", "median")}
        # the dashboard ticks five keys, the differing first: a sweep's swept keys; a single run's headline settings
        tb.log_hparams(hparams(cfg, swept), {**hm, **selected_hparams(metrics)},
                       columns=metric_columns(methods), differs=hparam_names(swept) if swept else list(_HEADLINE_HPARAMS))
        stats = metrics.get("kernel_stats") or {}
        if stats:  # train/test scale or mismatch shows as a gap between the pairs
            rows = [f"| {group} | {kernel} | {st['mean']:.4g} | {st['std']:.4g} |"
                    for group, per in stats.items() for kernel, st in per.items()]
            tb.writer.add_text("kernels/stats", "| group | kernel | mean | std |\n|---|---|---|---|\n"
                               + "\n".join(rows), 0)
        if cfg.report.projector:
            for step, r in enumerate(r for r in results if r.projector is not None):
                _log_projector(tb, r, train_ds, step)


def _thumbs(ds: RGBDObjectDataset, paths: list[str], size: int = 32) -> torch.Tensor:
    by_path = {r.path: i for i, r in enumerate(ds.records)}
    return collate([ds[by_path[p]] for p in paths], size=(size, size))["rgb"]


def _log_projector(tb, r: GroupResult, train_ds: RGBDObjectDataset, step: int = 0) -> None:
    """One category's training images in the projector, with their frame, instance, video and pose
    (so the points can be coloured by angle)."""
    coords = r.projector
    n = min(len(coords), 300)
    idx = np.linspace(0, len(coords) - 1, n).round().astype(int)
    paths = [r.train_paths[i] for i in idx]
    recs = {rec.path: rec for rec in train_ds.records}
    rows = [[p.rsplit("/", 1)[-1], recs[p].instance, recs[p].video, f"{recs[p].pose:.0f}",
             f"{30 * int(recs[p].pose // 30)}-{30 * int(recs[p].pose // 30) + 30}"] for p in paths]
    tb.log_embedding(coords[idx], rows, _thumbs(train_ds, paths), tag=f"embedding/{r.group}",
                     metadata_header=["frame", "instance", "video", "pose_deg", "pose_bin_30"], step=step)


def _pose_arrows(path: Path, results, trues: np.ndarray, preds: dict, n: int, test_ds) -> bool:
    """The paper's Fig. 1: RGB+D against RGB-only arrows on ``n`` test crops."""
    from rgbdpose import report

    rgbd = next((k for k in ARROW_RGBD if k in preds), None)
    if not (rgbd and ARROW_RGB in preds and n > 0):
        return False
    pick = np.linspace(0, len(trues) - 1, n).round().astype(int)
    all_paths = [p for r in results for p in r.test.paths]
    paths = [all_paths[i] for i in pick]
    report.pose_arrow_grid(_thumbs(test_ds, paths, size=128), trues[pick], preds[rgbd][pick], preds[ARROW_RGB][pick],
                           path, titles=[x.rsplit("/", 1)[-1] for x in paths])
    return True


def _sweep_figure(path: Path, metrics: dict) -> None:
    """The pooled kernel-weight sweep, with every weighted method's mean η_rgb marked on it."""
    from rgbdpose import report

    eta = np.asarray(metrics["weight_sweep"]["eta_rgb"])
    acc = np.asarray(metrics["weight_sweep"]["mean_accuracy"])
    markers = {}
    for key in (m.key for m in REGISTRY if m.sweep_marker):
        w = metrics["weights"].get(key)
        if w:
            e = float(np.mean([v["rgb"] for v in w.values()]))
            markers[key] = (e, float(np.interp(e, eta, acc)))
    report.weight_sweep_plot(eta, acc, markers, path, ylabel="mean pose accuracy over test images (%)")


def _make_figures(fig_dir: Path, results: list[GroupResult], metrics: dict, cfg: Config, test_ds) -> dict:
    """Every figure of the run; returns tag -> PNG path."""
    from rgbdpose import report

    figs = {"per_category": fig_dir / "per_category.png"}
    report.per_category_bar_chart(metrics, figs["per_category"])
    trues = np.concatenate([r.test.poses.cpu().numpy() for r in results])
    preds = {k: np.concatenate([r.predictions[k] for r in results])
             for k in metrics["methods"] if all(k in r.predictions for r in results)}
    if preds:
        figs["polar_predictions"] = fig_dir / "polar_predictions.png"
        report.polar_prediction_plot(trues, preds, figs["polar_predictions"])
    if _pose_arrows(fig_dir / "pose_arrows.png", results, trues, preds, cfg.report.n_arrow_samples, test_ds):
        figs["pose_arrows"] = fig_dir / "pose_arrows.png"
    if "weight_sweep" in metrics:
        figs["weight_sweep"] = fig_dir / "weight_sweep.png"
        _sweep_figure(figs["weight_sweep"], metrics)
    # learned MKL's kind of history (a guarded descent's curves are in TensorBoard)
    first = next(((key, hist, r.group) for r in results for key, hist in r.histories.items()
                  if "objective" not in hist), None)
    if first is not None:  # one learning curve: the first group's first history
        key, hist, group = first
        figs["learning"] = fig_dir / f"learning_{key}_{group}.png"
        report.learning_curve_plot(hist, figs["learning"])
    return figs
