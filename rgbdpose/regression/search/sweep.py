"""The kernel-weight sweep: test predictions at fixed weights η over a grid (the weight-sweep figure)."""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from rgbdpose.regression.circular import angles_to_targets, targets_to_angles
from rgbdpose.regression.ridge.estimators import KernelRidge
from rgbdpose.regression.heldout.fold_kernels import FoldKernels
from rgbdpose.regression.heldout.paths import path_angular_error
from rgbdpose.regression.heldout.schemes import heldout_scheme
from rgbdpose.regression.kernel_sum import combine_kernels
from rgbdpose.regression.settings import RegressionSettings
from rgbdpose.regression.ridge.estimators import mean_diag

__all__ = ["eta_sweep"]


def eta_sweep(kernels, train, test, eta_grid: Sequence[float], settings: RegressionSettings = RegressionSettings(),
              *, seed: int = 0, folds: FoldKernels | None = None, heldout: bool = False):
    """Test predictions for fixed weights η = (η_rgb, 1 − η_rgb) over a grid, at the fixed scales.

    For each η, λ is chosen on held-out training data (``settings.tuning="grid"``) or fixed;
    only the *reader* of the result may look at test accuracy (the oracle of the weight-sweep
    figure). The held-out errors come from ``folds`` (as in :meth:`PoseRegressor.fit`; None:
    shared folds of ``settings.heldout``) on the relative λ grid as given.

    With ``heldout``, also the held-out training error at each η (the mean angular error, degrees,
    of the held-out folds' predictions at the λ used; ``folds`` where given, else the shared
    folds of ``settings.heldout``, or exact leave-one-out under ``heldout="loo"``): what a choice
    of η on the training videos would read, beside what the test video gives.

    Returns:
        ``(len(eta_grid), m)`` predicted degrees, the ``(len(eta_grid),)`` λ used, and with
        ``heldout`` the ``(len(eta_grid),)`` held-out errors.
    """
    tuning = settings.tuning
    V = angles_to_targets(train.poses.double()).to(kernels.device)
    K, G = kernels.train()
    Kt, Gt = kernels.test(test)
    if tuning == "grid" or heldout:  # the held-out predictions at one scale pair, of the scheme's data
        scheme = heldout_scheme(settings.heldout, train.videos, settings.cv, seed, train.poses, settings.yaw_arcs)
        held = scheme.data(kernels, folds).at(None, None)
    rel = torch.tensor(settings.alpha_grid, dtype=torch.float64)
    preds, alphas, errors = [], [], []
    for e in eta_grid:
        w = torch.tensor([e, 1.0 - e], dtype=torch.float64, device=K.device)
        Kc = combine_kernels([K, G], w)
        if tuning == "grid":
            err = path_angular_error(held.path(w, V, rel * mean_diag(Kc)), V)
            a = float(rel[int(torch.argmin(err))]) * mean_diag(Kc)
        else:
            a = settings.alpha
        if heldout:
            errors.append(float(path_angular_error(held.path(w, V, [a]), V)[0]))
        reg = KernelRidge(alpha=a).fit(Kc, V)
        preds.append(targets_to_angles(reg.predict(combine_kernels([Kt, Gt], w))).cpu().numpy())
        alphas.append(a)
    if heldout:
        return np.stack(preds), np.asarray(alphas), np.asarray(errors)
    return np.stack(preds), np.asarray(alphas)
