"""The run report: the printed table, the figures and the TensorBoard events of a run."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np
import torch
from omegaconf import DictConfig

from rgbdpose.data import RGBDObjectDataset, collate
from rgbdpose.methods import ARROW_RGB, ARROW_RGBD, REGISTRY, by_key

from .results import GroupResult

__all__ = ["write_reports", "hparams", "selected_hparams"]


def write_reports(run_dir: Path, results: list[GroupResult], metrics: dict, cfg: DictConfig,
                  train_ds: RGBDObjectDataset, test_ds: RGBDObjectDataset, echo: Callable[[str], None]) -> None:
    """Print the table; write ``figures/*.png`` and ``tb/`` as the report settings ask."""
    from rgbdpose import report

    echo(report.format_table(metrics))
    selection = report.format_selection(metrics)
    if selection:
        echo(selection)
    if not (cfg.report.figures or cfg.report.tensorboard):
        return
    figs = _make_figures(run_dir / "figures", results, metrics, cfg, test_ds) if cfg.report.figures else {}
    if cfg.report.tensorboard:
        _log_tensorboard(run_dir / "tb", results, metrics, cfg, train_ds, figs)
    echo(f"results in {run_dir}: metrics.json, predictions.csv, models/, figures/, tb/")


def hparams(cfg: DictConfig) -> dict:
    """The run's row of TensorBoard's hparams table: the same keys, each of one type, in every run.

    TensorBoard's HParams dashboard takes its columns, with their types, from the first run it
    reads, so every run logs this one fixed list, whatever it sweeps, with a value for each key.
    A setting that may be a number or a word (``gb_dim``: 100 or ``"auto"``; ``dhog_pose_prior``:
    a bool or None) is always logged as a string, so that its column has one type.
    """
    return {
        "methods": ",".join(cfg.methods),
        "normalize": str(cfg.kernels.normalize),
        "heldout": str(cfg.regression.heldout),
        "alpha": float(cfg.regression.alpha),
        "pose_prior": bool(cfg.embedding.pose_prior),
        "gb_dim": str(cfg.embedding.gb_dim),
        "dhog_dim": str(cfg.embedding.dhog_dim),
        "knn": str(cfg.embedding.knn),
        "set_kernel": str(cfg.kernels.set_kernel),
        "rff_frequencies": int(cfg.kernels.rff_frequencies),
        "select": str(cfg.regression.select),
        "train_rows": str(cfg.kernels.train_rows),
        "depth_features": str(cfg.kernels.depth_features),
        "dhog_pose_prior": str(cfg.embedding.dhog_pose_prior),
        "model_level": str(cfg.data.model_level),
        "rgb_degradation": str(cfg.data.turntable.rgb_degradation),
        "turntable_variant": str(cfg.data.turntable.variant),
        "seed": int(cfg.seed),
    }


def selected_hparams(metrics: dict) -> dict:
    """Per method, the median over groups of the chosen λ and scales (TensorBoard hparams metrics)."""
    out = {}
    for key, per_group in (metrics.get("hyperparameters") or {}).items():
        for name in ("alpha", "rgb_scale", "depth_scale"):
            out[f"hparam/{key}/{name}"] = float(np.median([h[name] for h in per_group.values()]))
    for key, d in (metrics.get("significance") or {}).items():
        out[f"hparam/{key}/minus_gsGB"] = float(d["diff"])
    return out


def metric_columns() -> list[str]:
    """Every hparams metric a run may log, for every method of the registry: the same column
    list in every run, whatever its methods (TensorBoard takes it from the first run it reads)."""
    cols = []
    for m in REGISTRY:
        cols.append(f"hparam/{m.key}/mean")
        if m.kernels:
            cols += [f"hparam/{m.key}/{name}" for name in ("alpha", "rgb_scale", "depth_scale")]
        if len(m.kernels) == 2:
            cols.append(f"hparam/{m.key}/minus_gsGB")
    return cols


def _kernel_names(key: str) -> tuple[str, ...]:
    m = by_key(key)
    return m.kernels if m is not None and m.kernels else ("rgb", "depth")


def _log_tensorboard(tb_dir: Path, results, metrics, cfg, train_ds, figs: dict) -> None:
    from rgbdpose import report

    with report.TensorBoardLogger(tb_dir) as tb:
        tb.log_metrics(metrics)
        for r in results:
            for key, hist in r.histories.items():
                tb.log_learning(hist, tag=f"{key}/{r.group}", kernel_names=_kernel_names(key))
        for tag, path in figs.items():
            tb.log_figure(f"figures/{tag}", path)
        hm = {f"hparam/{k}/mean": v["mean"] for k, v in metrics["methods"].items()}
        tb.log_hparams(hparams(cfg), {**hm, **selected_hparams(metrics)}, columns=metric_columns())
        for group, stats in (metrics.get("kernel_stats") or {}).items():
            for kernel, st in stats.items():  # train/test scale or mismatch shows as a gap between the pairs
                for name in ("mean", "std"):
                    tb.writer.add_scalar(f"kernels/{kernel}_{name}/{group}", st[name], 0)
        if cfg.report.projector and results and results[0].projector is not None:
            _log_projector(tb, results[0], train_ds)


def _thumbs(ds: RGBDObjectDataset, paths: list[str], size: int = 32) -> torch.Tensor:
    by_path = {r.path: i for i, r in enumerate(ds.records)}
    return collate([ds[by_path[p]] for p in paths], size=(size, size))["rgb"]


def _log_projector(tb, r: GroupResult, train_ds: RGBDObjectDataset) -> None:
    coords = r.projector
    n = min(len(coords), 300)
    idx = np.linspace(0, len(coords) - 1, n).round().astype(int)
    paths = [r.train_paths[i] for i in idx]
    labels = [p.rsplit("/", 1)[-1] for p in paths]
    tb.log_embedding(coords[idx], labels, _thumbs(train_ds, paths), tag=f"embedding/{r.group}")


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


def _make_figures(fig_dir: Path, results: list[GroupResult], metrics: dict, cfg: DictConfig, test_ds) -> dict:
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
    first = next(((key, hist, r.group) for r in results for key, hist in r.histories.items()), None)
    if first is not None:  # one learning curve: the first group's first history
        key, hist, group = first
        figs["learning"] = fig_dir / f"learning_{key}_{group}.png"
        report.learning_curve_plot(hist, figs["learning"])
    return figs
