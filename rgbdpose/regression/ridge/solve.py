"""Kernel ridge regression on precomputed kernels as functions: the solve and held-out residuals.

The formulas, and why they are computed this way, are in docs/method.md §4 and
docs/regression.md ("Kernel ridge", "Held-out residuals"):

* Kernel ridge, paper eq. 1: ``B = (K + λI)⁻¹ V`` and ``v̂(X) = Σ_j B_j K(X, X_j)``.
* Leave-one-out residuals: ``e_i = (y_i − ŷ_i) / (1 − H_ii)`` with ``H = K (K + λI)⁻¹`` (the
  hat-matrix identity, e.g. Rifkin & Lippert 2007, "Notes on regularized least squares").
  Since ``H = I − λ (K + λI)⁻¹`` this equals ``e_i = B_i / [(K + λI)⁻¹]_ii``, which needs one
  Cholesky factorisation and no refits.
* Grouped held-out residuals: refit without each group and predict it.

Every function is differentiable in ``K``, ``V`` and a tensor ``alpha``: the learned kernel
weights (:mod:`rgbdpose.regression.weighting.learned`) backpropagate through them. The estimators built on
them are in :mod:`rgbdpose.regression.ridge.estimators`.
"""

from __future__ import annotations

import warnings
from typing import Sequence

import torch
from torch import Tensor

from rgbdpose.profiling import stage

from rgbdpose.regression.validation import check_alpha, check_groups, check_matrix, check_targets

__all__ = [
    "RidgeSolveWarning",
    "ridge_solve",
    "loo_residuals",
    "grouped_heldout_residuals",
    "heldout_folds",
]


class RidgeSolveWarning(RuntimeWarning):
    """Cholesky of ``K + λI`` failed and the solve fell back to least squares."""


def _regularised(K: Tensor, alpha: Tensor) -> Tensor:
    """``(K + Kᵀ)/2 + λI`` as a new tensor (the caller's ``K`` is never written to).

    Symmetrising makes Cholesky (which reads one triangle) and the fallback (which reads the
    whole matrix) solve the same system.
    """
    eye = torch.eye(K.shape[0], dtype=K.dtype, device=K.device)
    return 0.5 * (K + K.transpose(0, 1)) + alpha * eye


def _cholesky_or_warn(A: Tensor, alpha: Tensor) -> Tensor | None:
    """Lower Cholesky factor of ``A``, or ``None`` after a :class:`RidgeSolveWarning`."""
    L, info = torch.linalg.cholesky_ex(A)
    if int(info) == 0:
        return L
    warnings.warn(
        f"Cholesky of K + alpha*I failed (leading minor {int(info)} of {A.shape[0]} is not positive, "
        f"alpha={float(alpha.detach()):.3g}); falling back to a least-squares solve. "
        "The kernel is singular or indefinite: raise alpha or check the kernel.",
        RidgeSolveWarning,
        stacklevel=4,
    )
    return None


def _lstsq(A: Tensor, rhs: Tensor) -> Tensor:
    if A.device.type == "cpu":
        # gelsd: SVD-based, gives the minimum-norm solution for a rank-deficient A.
        return torch.linalg.lstsq(A, rhs, driver="gelsd").solution
    # CUDA lstsq only has 'gels' (full rank); the pseudo-inverse is the min-norm solution.
    return torch.linalg.pinv(A, hermitian=True) @ rhs


@stage("ridge_solve")
def solve_regularised(K: Tensor, rhs: Tensor, alpha: Tensor) -> Tensor:
    """Solves ``(sym(K) + λI) X = rhs`` with Cholesky, falling back to least squares.

    No argument checks: :func:`ridge_solve` and the estimators check once and call this.
    ``rhs`` and the 0-d ``alpha`` must already be in ``K``'s dtype and device.
    """
    A = _regularised(K, alpha)
    L = _cholesky_or_warn(A, alpha)
    if L is not None:
        return torch.cholesky_solve(rhs, L)
    return _lstsq(A, rhs)


@stage("ridge_solve")
def _inverse_regularised(K: Tensor, alpha: Tensor) -> Tensor:
    """``(sym(K) + λI)⁻¹`` from the Cholesky factor (pseudo-inverse on failure)."""
    A = _regularised(K, alpha)
    L = _cholesky_or_warn(A, alpha)
    if L is not None:
        return torch.cholesky_inverse(L)
    return torch.linalg.pinv(A, hermitian=True)


def ridge_solve(K: Tensor, V: Tensor, alpha: float | Tensor) -> Tensor:
    """Dual coefficients of kernel ridge regression, ``B = (K + λI)⁻¹ V`` (paper eq. 1).

    Uses ``torch.linalg.cholesky_ex``; if ``K + λI`` is not positive definite it warns
    (:class:`RidgeSolveWarning`) and falls back to a least-squares solve. ``K`` is
    symmetrised first and never modified. Differentiable in ``K``, ``V`` and a tensor
    ``alpha``.

    Args:
        K: training kernel, shape `(n, n)`, symmetric PSD.
        V: targets, shape `(n, t)`.
        alpha: ridge λ >= 0, a float or a scalar tensor (kept in the graph).

    Returns:
        Dual coefficients `B`, shape `(n, t)`, in ``K``'s dtype and device.

    Example:
        >>> K = torch.eye(3, dtype=torch.float64)
        >>> ridge_solve(K, torch.ones(3, 1, dtype=torch.float64), 1.0).flatten()
        tensor([0.5000, 0.5000, 0.5000], dtype=torch.float64)
    """
    K = check_matrix(K, "K")
    V = check_targets(V, K.shape[0])
    a = check_alpha(alpha, K)
    return solve_regularised(K, V.to(K.dtype), a)


def loo_residuals(K: Tensor, V: Tensor, alpha: float | Tensor) -> Tensor:
    """Exact leave-one-out residuals of kernel ridge, in closed form.

    ``e_i = (y_i − ŷ_i) / (1 − H_ii)`` with ``H = K (K + λI)⁻¹``, computed as
    ``e_i = B_i / [(K + λI)⁻¹]_ii`` with ``B = (K + λI)⁻¹ V`` (the same identity, since
    ``I − H = λ (K + λI)⁻¹``). Equals refitting on the n − 1 other samples (same λ) and
    predicting sample i. Differentiable.

    Args:
        K: training kernel, shape `(n, n)`.
        V: targets, shape `(n, t)`.
        alpha: ridge λ > 0 (λ = 0 leaves ``1 − H_ii = 0`` on an interpolating fit).

    Returns:
        Residuals ``y_i − ŷ_{-i}(x_i)``, shape `(n, t)`.

    Example:
        >>> K = torch.eye(2, dtype=torch.float64)   # no sample predicts the other
        >>> loo_residuals(K, torch.tensor([[1.0], [3.0]], dtype=torch.float64), 0.5).flatten()
        tensor([1., 3.], dtype=torch.float64)
    """
    K = check_matrix(K, "K")
    V = check_targets(V, K.shape[0])
    a = check_alpha(alpha, K, positive=True)
    # one inverse gives both B = A⁻¹V and diag(A⁻¹); cheaper to backpropagate than a solve
    # against [V | I].
    A_inv = _inverse_regularised(K, a)
    B = A_inv @ V.to(K.dtype)
    return B / torch.diagonal(A_inv).unsqueeze(-1)


def grouped_heldout_residuals(
    K: Tensor, V: Tensor, alpha: float | Tensor, groups: Sequence[int] | Tensor
) -> Tensor:
    """Held-out residuals with whole groups left out (e.g. leave-one-elevation-out).

    For each group g: fit kernel ridge on the samples of all other groups and predict the
    samples of g. With ``groups`` = the video id (1 and 4, the 30° and 60° elevations) this is
    the cross-elevation objective (docs/method.md §6); with fold ids it is K-fold CV.
    Differentiable in ``K``, ``V`` and a tensor ``alpha``.

    Args:
        K: training kernel, shape `(n, n)`.
        V: targets, shape `(n, t)`.
        alpha: ridge λ >= 0.
        groups: integer group label per sample, shape `(n,)`, at least two distinct labels.

    Returns:
        Residuals ``y_i − ŷ_{-g(i)}(x_i)``, shape `(n, t)`, in the original sample order.

    Example:
        >>> K = torch.ones(4, 4, dtype=torch.float64)
        >>> V = torch.tensor([[0.0], [0.0], [2.0], [2.0]], dtype=torch.float64)
        >>> grouped_heldout_residuals(K, V, 1.0, [0, 0, 1, 1]).flatten()
        tensor([-1.3333, -1.3333,  2.0000,  2.0000], dtype=torch.float64)
    """
    K = check_matrix(K, "K")
    V = check_targets(V, K.shape[0])
    a = check_alpha(alpha, K)
    V = V.to(K.dtype)
    parts, order = [], []
    for train, test in heldout_folds(check_groups(groups, K.shape[0]).to(K.device)):
        B = solve_regularised(K[train][:, train], V[train], a)
        parts.append(V[test] - K[test][:, train] @ B)
        order.append(test)
    res = torch.cat(parts, dim=0)
    inverse = torch.argsort(torch.cat(order))
    return res[inverse]


def heldout_folds(groups: Tensor) -> list[tuple[Tensor, Tensor]]:
    """``(train index, held-out index)`` per distinct label of ``groups``, in label order.

    The indices are on ``groups``' device. At least two labels are needed: with one, nothing
    is left to fit on.
    """
    g = torch.as_tensor(groups)
    labels = torch.unique(g)
    if labels.numel() < 2:
        raise ValueError(
            f"expected at least 2 distinct groups to hold out, got {labels.numel()} ({labels.tolist()})"
        )
    return [(torch.nonzero(g != lab).flatten(), torch.nonzero(g == lab).flatten()) for lab in labels.tolist()]
