"""The run's metrics, computed once from the group results: the Table 1 summary of every
method, the kernel weights, the protocol, the timings and the pooled kernel-weight sweep."""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from rgbdpose.config import Config
from rgbdpose.regression.registry import BASELINE, spec
from rgbdpose.evaluation.metrics import (
    FUSED_METHODS,
    PredictionTable,
    collapse_flags,
    compare_to_baseline,
    per_category_means,
    pose_accuracy,
    summarize,
)

from .results import GroupResult

__all__ = ["compute_metrics", "weight_sweep", "significance", "selection_edges"]

NOTES = {
    "accuracy": "per image 100*(1 - delta/180), delta the angular error in degrees",
    "median, mean": "over all pooled test images",
    "std_over_categories": "std across categories of the per-category mean",
    "symmetry_aware": "delta to the nearest symmetric-equivalent angle (symmetry.json)",
    "hyperparameters": "per method and group: alpha, the ridge λ (absolute), bandwidth scales, kernel weights, "
    "chosen on the training videos only (regression.tuning)",
    "oracle": "best fixed eta_rgb per group chosen on the TEST video: an upper bound, not a method",
    "kernel_stats": "off-diagonal mean/std/min/max of the training kernels K, G and of the test rows",
    "selection_edges": "chosen values (alpha, scales) on an edge of their final search axis, per method; an "
    "edge is widened until the optimum is interior or a hard limit (rgbdpose.regression.search.grid.SEARCH_LIMITS) holds",
    "significance": "per fused method: mean accuracy difference from gsGB with a paired two-level bootstrap "
    "95% interval (categories, then test images within categories)",
    "collapse": "guard against collapsed fusion: per category, each fused method whose mean accuracy is more "
    "than margin points below the worse of dHOG and gsGB in that category (gap = worse single - accuracy); "
    "a defect symptom, not a result. Not checked (a note says why) unless both single kernels ran",
}


def selection_edges(hyper: dict) -> dict:
    """How many chosen values sit on an edge of their final search axis, per method and axis.

    A grid-searched λ or scale counts when the fit recorded ``on_edge`` for it (the search widens
    an edge until the optimum is interior or a hard limit holds, so an edge here is a limit); a
    learned visual scale counts when its search stopped on ``SEARCH_LIMITS``.
    """
    per_method, edge, total = {}, 0, 0
    for key, per_group in hyper.items():
        counts = {}
        for h in per_group.values():
            for axis, on in (h.get("on_edge") or {}).items():
                if on is None:
                    continue
                c = counts.setdefault(axis, [0, 0])
                c[0] += int(bool(on))
                c[1] += 1
        if counts:
            per_method[key] = {axis: {"on_edge": c[0], "of": c[1]} for axis, c in counts.items()}
            edge += sum(c[0] for c in counts.values())
            total += sum(c[1] for c in counts.values())
    return {"per_method": per_method, "on_edge": edge, "of": total, "fraction": edge / total if total else 0.0}


def significance(results: list[GroupResult], n_boot: int = 2000, seed: int = 0) -> dict:
    """Each fused method against the registry's baseline (gsGB): the mean difference and its paired
    bootstrap interval."""
    keys = [k for k in FUSED_METHODS if all(k in r.predictions for r in results)]
    if not results or not keys or not all(BASELINE in r.predictions for r in results):
        return {}
    table = PredictionTable(
        paths=np.array([p for r in results for p in r.test.paths]),
        categories=np.array([c for r in results for c in r.test.categories]),
        true_deg=np.concatenate([r.test.poses.cpu().numpy() for r in results]),
        pred_deg={k: np.concatenate([r.predictions[k] for r in results]) for k in keys + [BASELINE]},
    )
    return compare_to_baseline(table, BASELINE, keys, n_boot=n_boot, seed=seed)


def weight_sweep(results: list[GroupResult]) -> tuple[dict, dict] | None:
    """The pooled accuracy at each fixed η_rgb of the grid, and the test-video oracle.

    The oracle picks, per group, the η whose *test* accuracy is best: an upper bound on what any
    per-group weighting of these two kernels could reach, never a method.
    """
    sweeps = [r for r in results if r.sweep is not None]
    if not sweeps:
        return None
    eta = np.asarray(sweeps[0].sweep.eta)
    acc = [np.stack([pose_accuracy(p, r.test.poses.cpu().numpy()) for p in r.sweep.pred]) for r in sweeps]
    pooled = np.concatenate(acc, axis=1)  # (len(eta), images)
    best = [int(np.argmax(a.mean(1))) for a in acc]
    oracle_acc = np.concatenate([a[j] for a, j in zip(acc, best)])
    sweep = {"eta_rgb": eta.tolist(), "mean_accuracy": pooled.mean(1).tolist(),
             "median_accuracy": np.median(pooled, 1).tolist()}
    oracle = {"median": float(np.median(oracle_acc)), "mean": float(np.mean(oracle_acc)),
              "eta_rgb": {r.group: float(eta[j]) for r, j in zip(sweeps, best)}}
    if all(r.sweep.heldout is not None for r in sweeps):
        # what the training videos say at each η (the mean over groups of each group's held-out
        # error), and the η each group's held-out error picks: where it sits against the oracle's
        held = np.stack([np.asarray(r.sweep.heldout) for r in sweeps])  # (groups, len(eta))
        sweep["heldout_error_deg"] = held.mean(0).tolist()
        oracle["heldout_eta_rgb"] = {r.group: float(eta[int(np.argmin(h))]) for r, h in zip(sweeps, held)}
    return sweep, oracle


def compute_metrics(
    results: list[GroupResult],
    cfg: Config,
    symmetry: dict,
    n_train: int,
    n_test: int,
    timing: dict,
    timing_cpu: dict | None = None,
    run: dict | None = None,
) -> dict:
    """The ``metrics.json`` dict (see :mod:`rgbdpose.report.table` for its layout).

    Args:
        results: every group's result.
        cfg: the run's config (its methods and protocol).
        symmetry: category -> n-fold symmetry, for the symmetry-aware columns.
        n_train, n_test: image counts of the protocol.
        timing: stage -> wall seconds.
        timing_cpu: stage -> CPU seconds (``metrics.json``'s ``timing_cpu_s``; None: not written).
        run: the commit/device/machine block, or None (eval).
    """
    methods = {}
    weights = defaultdict(dict)
    for key in (spec(m).key for m in cfg.methods):
        preds, trues, cats = [], [], []
        for r in results:
            if key not in r.predictions:
                continue
            preds.append(r.predictions[key])
            trues.append(r.test.poses.cpu().numpy())
            cats += r.test.categories
            if key in r.weights:
                weights[key][r.group] = r.weights[key]
        if preds:
            methods[key] = summarize(np.concatenate(preds), np.concatenate(trues), cats, symmetry)
    hyper = defaultdict(dict)
    for r in results:
        for key, h in r.hyperparameters.items():
            hyper[key][r.group] = h
    metrics = {
        "methods": methods,
        "weights": dict(weights),
        "hyperparameters": dict(hyper),
        "selection_edges": selection_edges(hyper),
        "kernel_stats": {r.group: r.kernel_stats for r in results if r.kernel_stats},
        "protocol": {
            "train_videos": list(cfg.data.train_videos),
            "test_videos": list(cfg.data.test_videos),
            "n_train": int(n_train),
            "n_test": int(n_test),
            "model_level": cfg.data.model_level,
        },
        "timing_s": timing,
        **({"timing_cpu_s": timing_cpu} if timing_cpu is not None else {}),
        "collapse": collapse_flags(per_category_means(methods)),
        "notes": dict(NOTES),
    }
    if run is not None:
        metrics["run"] = run
    sig = significance(results, seed=int(cfg.seed))
    if sig:
        metrics["significance"] = sig
    sweep = weight_sweep(results)
    if sweep is not None:
        metrics["weight_sweep"], metrics["oracle"] = sweep
    return metrics
