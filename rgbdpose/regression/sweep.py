"""The kernel-weight sweep: test predictions at fixed weights η over a grid (the weight-sweep figure)."""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from .circular import angles_to_targets, targets_to_angles
from .estimators import KernelRidge
from .fold_kernels import FoldKernels
from .heldout import heldout_groups, path_angular_error
from .mkl import combine_kernels
from .settings import RegressionSettings
from .weightings import fold_combine, heldout_path, mean_diag

__all__ = ["eta_sweep"]


def eta_sweep(kernels, train, test, eta_grid: Sequence[float], settings: RegressionSettings = RegressionSettings(),
              *, seed: int = 0, folds: FoldKernels | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Test predictions for fixed weights η = (η_rgb, 1 − η_rgb) over a grid, at the fixed scales.

    For each η, λ is chosen on held-out training data (``settings.tuning="grid"``) or fixed;
    only the *reader* of the result may look at test accuracy (the oracle of the weight-sweep
    figure). The held-out errors come from ``folds`` (as in :meth:`PoseRegressor.fit`; None:
    shared folds of ``settings.heldout``) on the relative λ grid as given.

    Returns:
        ``(len(eta_grid), m)`` predicted degrees, and the ``(len(eta_grid),)`` λ used.
    """
    select = settings.tuning
    V = angles_to_targets(train.poses.double()).to(kernels.device)
    K, G = kernels.train()
    Kt, Gt = kernels.test(test)
    if select == "grid" and settings.heldout != "loo" and folds is None:
        groups = heldout_groups(settings.heldout, train.videos, settings.cv, seed)
        folds = FoldKernels.shared(kernels, groups.to(V.device))
    pairs = folds.pairs(None, None) if (select == "grid" and settings.heldout != "loo") else None
    rel = torch.tensor(settings.alpha_grid, dtype=torch.float64)
    preds, alphas = [], []
    for e in eta_grid:
        w = torch.tensor([e, 1.0 - e], dtype=torch.float64, device=K.device)
        Kc = combine_kernels([K, G], w)
        if select == "grid":
            cf = None if pairs is None else fold_combine(pairs, w)
            err = path_angular_error(heldout_path(Kc, cf, V, rel * mean_diag(Kc)), V)
            a = float(rel[int(torch.argmin(err))]) * mean_diag(Kc)
        else:
            a = settings.alpha
        reg = KernelRidge(alpha=a).fit(Kc, V)
        preds.append(targets_to_angles(reg.predict(combine_kernels([Kt, Gt], w))).cpu().numpy())
        alphas.append(a)
    return np.stack(preds), np.asarray(alphas)
