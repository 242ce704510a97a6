"""The held-out kernels at one pair of bandwidth scales, the two views a scheme hands a weighting.

:class:`LeaveOneOutKernels` (the whole training kernels, exact leave-one-out) and
:class:`FoldPairs` (each fold's training and held-out blocks) give the held-out ridge predictions
of a whole λ grid on a weighted sum, on one kernel, or on MKR's effective kernel; the ``fold_*``
functions are the differentiable residuals and mean diagonals of per-fold pairs. The schemes that
make them are :mod:`rgbdpose.regression.heldout.schemes` and
:mod:`rgbdpose.regression.heldout.fold_kernels`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch
from torch import Tensor

from rgbdpose.regression.heldout.paths import fold_path_predictions, fold_residuals, loo_path_predictions
from rgbdpose.regression.kernel_sum import combined_mean_diag, fold_sums, weighted_sum
from rgbdpose.regression.ridge.estimators import mean_diag, mkr_effective

__all__ = ["LeaveOneOutKernels", "FoldPairs", "corner", "fold_mixed_residuals", "fold_learning_residuals",
           "fold_fused_mean_diag"]

def corner(w) -> int | None:
    """The kernel a weight vector keeps alone ((1, 0): 0, (0, 1): 1), else None."""
    w = torch.as_tensor(w, dtype=torch.float64)
    single = [m for m in range(2) if float(w[m]) == 1.0 and float(w[1 - m]) == 0.0]
    return single[0] if single else None


@dataclass(frozen=True)
class LeaveOneOutKernels:
    """The whole training kernels ``(K, G)`` at one scale pair, held out one image at a time (exact)."""

    K: Tensor
    G: Tensor

    def path(self, w, V: Tensor, alphas) -> Tensor:
        """Held-out predictions ``(L, n, t)`` of the ridge on ``w``-weighted kernels at every λ of ``alphas``
        (a corner of the weights solves its kernel alone)."""
        m = corner(w)
        Kc = (self.K, self.G)[m] if m is not None else weighted_sum([self.K, self.G], torch.as_tensor(w, dtype=torch.float64).to(self.K.dtype))
        return loo_path_predictions(Kc, V, alphas)

    def relative_path(self, w: Tensor, V: Tensor, rel: Tensor) -> Tensor:
        """:meth:`path` at λ = ``rel`` times the mean diagonal of the whole weighted kernel."""
        Kc = weighted_sum([self.K, self.G], w.to(self.K.dtype))
        return loo_path_predictions(Kc, V, rel * mean_diag(Kc))

    def kernel_path(self, m: int, V: Tensor, alphas) -> Tensor:
        """Held-out predictions of the ridge on kernel ``m`` alone."""
        return loo_path_predictions((self.K, self.G)[m], V, alphas)

    def mkr_path(self, V: Tensor, alphas) -> Tensor:
        """Held-out predictions of MKR (its effective kernel [K | G] [K | G]ᵀ)."""
        return loo_path_predictions(mkr_effective(self.K, self.G), V, alphas)

    def alignment_blocks(self, V: Tensor, name: str) -> list:
        raise ValueError(f"regression.weight_rows=heldout scores the {name!r} weights on held-out folds: "
                         "regression.heldout must be cross-elevation or kfold, not loo")


@dataclass(frozen=True)
class FoldPairs:
    """Per fold ``(train index, held-out index, [K_tr, G_tr], [K_ho, G_ho])`` at one scale pair, and the
    whole training kernels ``(K, G)`` a relative λ is scaled by."""

    pairs: list
    K: Tensor
    G: Tensor

    def path(self, w, V: Tensor, alphas) -> Tensor:
        m = corner(w)
        folds = self._single(m) if m is not None else fold_sums(self.pairs, torch.as_tensor(w, dtype=torch.float64))
        return fold_path_predictions(folds, V, alphas)

    def relative_path(self, w: Tensor, V: Tensor, rel: Tensor) -> Tensor:
        return fold_path_predictions(fold_sums(self.pairs, w), V, rel * combined_mean_diag(self.K, self.G, w))

    def kernel_path(self, m: int, V: Tensor, alphas) -> Tensor:
        return fold_path_predictions(self._single(m), V, alphas)

    def mkr_path(self, V: Tensor, alphas) -> Tensor:
        # MKR's effective kernel on each fold: M Mᵀ with M = [K | G] on the fold's training columns
        folds = []
        for tr, ho, ktr, kho in self.pairs:
            M_tr, M_ho = torch.cat(ktr, 1), torch.cat(kho, 1)
            folds.append((tr, ho, M_tr @ M_tr.T, M_ho @ M_tr.T))
        return fold_path_predictions(folds, V, alphas)

    def alignment_blocks(self, V: Tensor, name: str) -> list:
        """Per fold the held-out-versus-training kernels and the target block ``V_ho V_trᵀ``."""
        V64 = V.to(torch.float64)
        return [((kho[0], kho[1]), V64[ho] @ V64[tr].T) for tr, ho, _, kho in self.pairs]

    def _single(self, m: int) -> list:
        return [(tr, ho, ktr[m], kho[m]) for tr, ho, ktr, kho in self.pairs]


def fold_mixed_residuals(built_rgb, built_depth, w: Tensor, V: Tensor, alpha) -> Tensor:
    """Held-out residuals of the ridge on each fold's ``w[0]`` visual kernel of ``built_rgb`` plus ``w[1]``
    depth kernel of ``built_depth`` (both per-fold pairs)."""
    pairs = [(tr, ho, weighted_sum([kr[0], kd[1]], w), weighted_sum([hr[0], hd[1]], w))
             for (tr, ho, kr, hr), (_, _, kd, hd) in zip(built_rgb, built_depth)]
    return fold_residuals(pairs, V, alpha)


def fold_learning_residuals(built: list, combine: Callable, V: Tensor, alpha) -> Tensor:
    """Held-out residuals of the ridge on each fold's fused kernels (``built``: per-fold pairs)."""
    return fold_residuals([(tr, ho, combine(ktr), combine(kho)) for tr, ho, ktr, kho in built], V, alpha)


def fold_fused_mean_diag(built: list, combine: Callable) -> Tensor:
    return torch.stack([combine(ktr).diagonal().mean() for _, _, ktr, _ in built]).mean()
