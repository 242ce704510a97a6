"""Angular error, pose accuracy and the summaries of the paper's Table 1.

The paper follows the evaluation of Lai et al., AAAI 2011, whose exact loss text we do not
have. We use the reconstruction in docs/method.md §1: the angular error on the circle

    Δ = min(|θ̂ − θ| mod 360, 360 − |θ̂ − θ| mod 360)  ∈ [0°, 180°]

and the per-image pose accuracy ``1 − Δ / 180``, reported in percent. For an object with
n-fold rotational symmetry about the turntable axis, the symmetry-aware variant measures Δ to
the nearest of the n equivalent angles (n = 0 means fully symmetric: every yaw is correct).
The headline figures never use symmetry, as in the paper.

The paper claims a "statistically significant improvement" of fusion over the visual kernel
without naming the test. :func:`paired_bootstrap` gives the mean per-image accuracy difference
of two methods on the same test images with a two-level (hierarchical) percentile bootstrap
interval: categories are resampled, then test images within each resampled category, so that
the interval reflects both the spread between categories and the noise within them (Davison &
Hinkley, "Bootstrap Methods and their Application", 1997, §3.8; percentile interval §5.3.1).
"""

from __future__ import annotations

import csv
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rgbdpose.angles import circular_distance
from rgbdpose.regression.registry import BASELINE, REGISTRY

from .pooled import check_paired, paired_bootstrap  # the bootstraps live with the panel's (re-exported here)

__all__ = [
    "COLLAPSE_MARGIN",
    "FUSED_METHODS",
    "SINGLE_KERNEL_METHODS",
    "PredictionTable",
    "check_paired",
    "angular_error",
    "collapse_flags",
    "compare_to_baseline",
    "paired_bootstrap",
    "per_category_means",
    "pose_accuracy",
    "read_predictions",
    "summarize",
]

#: ``metrics.json`` keys of the methods that regress on both the visual and the depth kernel
#: (read from the method registry; the nearest-pose baselines are not fusion methods).
FUSED_METHODS = tuple(m.key for m in REGISTRY if m.kernels == ("rgb", "depth") and m.regressor.name != "nearest-pose")
#: kernel -> ``metrics.json`` key of the ridge on that one kernel (``depth``: dHOG, ``rgb``:
#: gsGB), from the registry; the nearest-pose baselines are left out.
SINGLE_KERNEL_METHODS: dict[str, str] = {
    m.kernels[0]: m.key for m in REGISTRY if len(m.kernels) == 1 and m.regressor.name == "kernel-ridge"
}
#: Points below the worse single kernel at which :func:`collapse_flags` flags a fused method.
COLLAPSE_MARGIN = 2.0


def angular_error(pred_deg, true_deg, symmetry: int | Sequence[int] = 1) -> np.ndarray:
    """Absolute angular error in degrees, in [0, 180].

    Args:
        pred_deg: predicted yaw angles in degrees, shape (N,).
        true_deg: true yaw angles in degrees, shape (N,).
        symmetry: n-fold rotational symmetry, one int for all or one per image. 1 = none,
            n >= 2 = the error is taken modulo 360/n, 0 = fully symmetric (error 0).

    Returns:
        (N,) float64 errors.

    Example:
        >>> angular_error([350.0, 10.0], [10.0, 350.0]).tolist()
        [20.0, 20.0]
    """
    pred = np.asarray(pred_deg, dtype=np.float64).reshape(-1)
    true = np.asarray(true_deg, dtype=np.float64).reshape(-1)
    if pred.shape != true.shape:
        raise ValueError(f"pred_deg and true_deg must have the same length, got {pred.shape} and {true.shape}")
    if not (np.isfinite(pred).all() and np.isfinite(true).all()):
        raise ValueError("angular_error got non-finite angles")
    sym = np.broadcast_to(np.asarray(symmetry, dtype=np.int64), pred.shape)
    if (sym < 0).any():
        raise ValueError(f"symmetry must be >= 0, got {sym.min()}")
    period = np.where(sym >= 1, 360.0 / np.maximum(sym, 1), 360.0)
    err = circular_distance(np.abs(pred - true), period)
    return np.where(sym == 0, 0.0, err)


def pose_accuracy(pred_deg, true_deg, symmetry: int | Sequence[int] = 1) -> np.ndarray:
    """Per-image pose accuracy in percent: ``100 · (1 − Δ/180)`` (docs/method.md §1, [recon])."""
    return 100.0 * (1.0 - angular_error(pred_deg, true_deg, symmetry) / 180.0)


def summarize(
    pred_deg,
    true_deg,
    categories: Sequence[str],
    symmetry: Mapping[str, int] | None = None,
) -> dict:
    """The Table 1 summary of one method's test predictions.

    ``median`` and ``mean`` pool all test images; ``std_over_categories`` is the standard
    deviation (population, ddof=0) across categories of the per-category mean accuracy.

    Args:
        pred_deg, true_deg: (N,) angles in degrees.
        categories: (N,) category name of each image.
        symmetry: category -> n-fold symmetry for the symmetry-aware variant (missing = 1).

    Returns:
        A dict in the ``metrics.json`` per-method layout (percentages as floats).
    """
    cats = np.asarray(list(categories))
    acc = pose_accuracy(pred_deg, true_deg)
    if acc.size == 0:
        raise ValueError("summarize got no test predictions")
    if cats.shape != acc.shape:
        raise ValueError(f"categories must have one entry per prediction, got {cats.shape} for {acc.shape}")
    sym = np.array([(symmetry or {}).get(c, 1) for c in cats], dtype=np.int64)
    acc_sym = pose_accuracy(pred_deg, true_deg, sym)
    per_category = {}
    for c in sorted(set(cats.tolist())):
        a = acc[cats == c]
        per_category[c] = {"median": float(np.median(a)), "mean": float(np.mean(a)), "n": int(a.size)}
    cat_means = np.array([v["mean"] for v in per_category.values()])
    return {
        "median": float(np.median(acc)),
        "mean": float(np.mean(acc)),
        "std_over_categories": float(np.std(cat_means)),
        "per_category": per_category,
        "symmetry_aware": {"median": float(np.median(acc_sym)), "mean": float(np.mean(acc_sym))},
    }


@dataclass(frozen=True)
class PredictionTable:
    """Every method's test predictions on the same images (one row per image).

    Attributes:
        paths: (N,) image paths (the key that pairs the methods).
        categories: (N,) category of each image.
        true_deg: (N,) true yaw in degrees.
        pred_deg: method key -> (N,) predicted yaw in degrees, rows in ``paths`` order.
    """

    paths: np.ndarray
    categories: np.ndarray
    true_deg: np.ndarray
    pred_deg: dict

    def __post_init__(self) -> None:
        n = len(self.paths)
        for name in ("categories", "true_deg"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"PredictionTable.{name} has {len(getattr(self, name))} rows, paths has {n}")
        for k, v in self.pred_deg.items():
            if len(v) != n:
                raise ValueError(f"PredictionTable.pred_deg[{k!r}] has {len(v)} rows, paths has {n}")

    def accuracy(self, method: str) -> np.ndarray:
        """(N,) per-image pose accuracy of ``method`` in percent."""
        if method not in self.pred_deg:
            raise KeyError(f"method {method!r} is not in the table; it has {', '.join(self.pred_deg)}")
        return pose_accuracy(self.pred_deg[method], self.true_deg)


def compare_to_baseline(
    table: PredictionTable,
    baseline: str = BASELINE,
    methods: Sequence[str] | None = None,
    n_boot: int = 2000,
    seed: int = 0,
    level: float = 0.95,
) -> dict:
    """:func:`paired_bootstrap` of each method against ``baseline`` on the table's images.

    Args:
        table: the predictions of one run.
        baseline: the method every other one is compared with.
        methods: methods to compare; None = those of :data:`FUSED_METHODS` in the table.
        n_boot, seed, level: as in :func:`paired_bootstrap` (the same seed for every method,
            so all comparisons use the same resampled images).

    Returns:
        method -> the :func:`paired_bootstrap` dict (method − baseline), plus ``"baseline"``.
    """
    base = table.accuracy(baseline)
    if methods is None:
        methods = [m for m in FUSED_METHODS if m in table.pred_deg]
    out = {}
    for m in methods:
        if m == baseline:
            raise ValueError(f"method {m!r} is the baseline itself")
        r = paired_bootstrap(table.accuracy(m), base, table.categories, n_boot=n_boot, seed=seed, level=level)
        out[m] = {**r, "baseline": baseline}
    return out


_PREDICTION_COLUMNS = ("path", "category", "instance", "video", "true_deg", "method", "pred_deg")


def read_predictions(run_dir: str | os.PathLike) -> PredictionTable:
    """Read a run folder's ``predictions.csv`` (written by ``rgbdpose.experiment``).

    Args:
        run_dir: the run folder, or the ``predictions.csv`` file itself.

    Returns:
        A :class:`PredictionTable` with the images in the file's first-seen order.

    Raises:
        FileNotFoundError: no ``predictions.csv``.
        ValueError: a missing column, a bad number, an image whose true pose or category
            differs between rows, or a method that lacks some images (all named).
    """
    p = Path(run_dir)
    if p.is_dir():
        p = p / "predictions.csv"
    if not p.is_file():
        raise FileNotFoundError(f"no predictions file {p}")
    with open(p, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        missing = [c for c in _PREDICTION_COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"{p}: missing column(s) {', '.join(missing)}")
        index: dict[str, int] = {}
        cats: list[str] = []
        trues: list[float] = []
        preds: dict[str, dict[int, float]] = {}
        for line, row in enumerate(reader, start=2):
            try:
                true, pred = float(row["true_deg"]), float(row["pred_deg"])
            except ValueError:
                raise ValueError(f"{p}:{line}: true_deg/pred_deg are not numbers") from None
            path = row["path"]
            i = index.setdefault(path, len(index))
            if i == len(cats):
                cats.append(row["category"])
                trues.append(true)
            elif cats[i] != row["category"] or abs(trues[i] - true) > 1e-9:
                raise ValueError(f"{p}:{line}: image {path} has another category or true_deg than before")
            per = preds.setdefault(row["method"], {})
            if i in per:
                raise ValueError(f"{p}:{line}: method {row['method']} predicts {path} twice")
            per[i] = pred
    if not index:
        raise ValueError(f"{p} has no predictions")
    n = len(index)
    pred_deg = {}
    for m, per in preds.items():
        if len(per) != n:
            raise ValueError(f"{p}: method {m} predicts {len(per)} of the {n} images")
        pred_deg[m] = np.array([per[i] for i in range(n)])
    return PredictionTable(np.array(list(index)), np.array(cats), np.array(trues), pred_deg)


def per_category_means(methods: Mapping[str, Mapping]) -> dict[str, dict[str, float]]:
    """method -> category -> per-category mean accuracy, from ``metrics["methods"]``
    (a method or category without a ``mean`` is left out)."""
    out: dict[str, dict[str, float]] = {}
    for key, s in methods.items():
        cats = {c: float(v["mean"]) for c, v in (s.get("per_category") or {}).items() if v.get("mean") is not None}
        if cats:
            out[key] = cats
    return out


def collapse_flags(per_category_mean: Mapping[str, Mapping[str, float]], margin: float = COLLAPSE_MARGIN) -> dict:
    """Flag the fused methods that end far below the worse of their two single kernels.

    A fused method (:data:`FUSED_METHODS`) whose per-category mean accuracy is more than
    ``margin`` points below ``min(dHOG, gsGB)`` of that category has collapsed: a combination of
    two kernels should not do much worse than either alone, so this is a defect symptom, not a
    result. The check needs both single-kernel methods (:data:`SINGLE_KERNEL_METHODS`); without
    them, or without a fused method, nothing is flagged and ``note`` says why.

    Args:
        per_category_mean: method key -> category -> mean accuracy in percent
            (:func:`per_category_means` of ``metrics["methods"]``).
        margin: points below the worse single kernel that a fused method may fall, >= 0.

    Returns:
        ``{"margin": margin, "flags": [{"category", "method", "accuracy", "worse_single",
        "worse_single_method", "gap"}], "n_flagged": N}`` (``gap`` = worse single − accuracy),
        flags by category, then in registry order; plus ``"note"`` when nothing was checked.

    Example:
        >>> r = collapse_flags({"dHOG": {"mug": 75.3}, "gsGB": {"mug": 71.7}, "MKL-F": {"mug": 52.7}})
        >>> r["n_flagged"], r["flags"][0]["worse_single_method"], round(r["flags"][0]["gap"], 1)
        (1, 'gsGB', 19.0)
    """
    margin = float(margin)
    if not (margin >= 0.0 and np.isfinite(margin)):
        raise ValueError(f"margin must be a finite number >= 0, got {margin!r}")
    out: dict = {"margin": margin, "flags": [], "n_flagged": 0}
    singles = [SINGLE_KERNEL_METHODS[k] for k in ("depth", "rgb")]
    missing = [k for k in singles if not per_category_mean.get(k)]
    if missing:
        out["note"] = f"not checked: needs both {' and '.join(singles)}, {' and '.join(missing)} did not run"
        return out
    fused = [k for k in FUSED_METHODS if per_category_mean.get(k)]
    if not fused:
        out["note"] = "not checked: no fused method ran"
        return out
    depth, rgb = (per_category_mean[k] for k in singles)
    for cat in sorted(set(depth) & set(rgb)):
        worse_method = min(singles, key=lambda k: per_category_mean[k][cat])
        worse = float(per_category_mean[worse_method][cat])
        for key in fused:
            acc = per_category_mean[key].get(cat)
            if acc is not None and worse - float(acc) > margin:
                out["flags"].append({"category": cat, "method": key, "accuracy": float(acc), "worse_single": worse,
                                     "worse_single_method": worse_method, "gap": worse - float(acc)})
    out["n_flagged"] = len(out["flags"])
    return out
