"""Held-out schemes on the training images, and held-out ridge predictions for a whole λ grid.

Every use of a held-out error (the M-measure's MSE, the learned weights' loss, the selection
of λ and bandwidths) goes through the scheme object that
:func:`rgbdpose.regression.heldout.schemes.heldout_scheme` builds from the setting (its groups come
from :func:`heldout_groups`), so the three schemes mean the same thing everywhere:

* ``"cross-elevation"``: the groups are the training videos (the 30° and 60° elevations); fit on
  one, predict the other. It matches the test's shift to an unseen elevation (docs/method.md).
* ``"kfold"``: ``cv`` seeded random folds.
* ``"yaw-blocks"``: each training video's yaw circle cut into ``arcs`` equal arcs, arc ``a`` of
  the ``r``-th video going to fold ``(a + r) mod cv``: every fold leaves out about a ``1/cv``
  share of each video, and a held-out image's yaw stays in training at the other elevation (as a
  test image's does), with its own elevation's neighbours beyond its arc's ends. An
  interpolating scheme, between cross-elevation's extrapolation and kfold's random frames.
* ``"loo"``: exact closed-form leave-one-out (no groups).

The λ path uses one eigendecomposition per held-out fit: with ``K_tr = U diag(s) Uᵀ`` the
ridge solution is ``U diag(1 / (s + λ)) Uᵀ V``, so every λ of the grid costs a matrix-vector
product, not a solve (the classic regularisation-path identity, e.g. Hastie, Tibshirani &
Friedman, *Elements of Statistical Learning*, §3.4.1). For leave-one-out,
``diag((K + λI)⁻¹) = Σ_j U_ij² / (s_j + λ)`` gives the residuals ``B_i / [(K + λI)⁻¹]_ii`` for
every λ the same way (see :func:`rgbdpose.regression.ridge.solve.loo_residuals`).
"""

from __future__ import annotations

from typing import Callable, Sequence

import torch
from torch import Tensor

from rgbdpose.angles import circular_distance

from rgbdpose.regression.circular import targets_to_angles
from rgbdpose.regression.ridge.solve import heldout_folds
from rgbdpose.regression.settings import HELDOUT_SCHEMES

__all__ = [
    "HELDOUT_SCHEMES",
    "heldout_groups",
    "kfold_groups",
    "yaw_block_groups",
    "heldout_folds",
    "loo_path_predictions",
    "ridge_path_predictions",
    "fold_path_predictions",
    "fold_residuals",
    "path_angular_error",
    "path_image_errors",
]

def heldout_groups(scheme: str, videos: Tensor, cv: int = 5, seed: int = 0, poses: Tensor | None = None,
                   arcs: int | None = None) -> Tensor:
    """Group label per training image for a grouped ``scheme`` (``"cross-elevation"``, ``"kfold"`` or
    ``"yaw-blocks"``).

    Leave-one-out has no groups: :func:`rgbdpose.regression.heldout.schemes.heldout_scheme` builds
    its object without calling this.

    Args:
        scheme: one of ``HELDOUT_SCHEMES`` other than ``"loo"``.
        videos: ``(n,)`` video id of each training image.
        cv: folds of ``"kfold"`` (2 <= cv <= n) and ``"yaw-blocks"``.
        seed: seeds the ``"kfold"`` permutation.
        poses: ``(n,)`` yaw in degrees, needed by ``"yaw-blocks"``.
        arcs: yaw arcs per video of ``"yaw-blocks"`` (None: ``cv``).

    Example:
        >>> heldout_groups("cross-elevation", torch.tensor([1, 1, 4, 4])).tolist()
        [1, 1, 4, 4]
        >>> heldout_groups("yaw-blocks", torch.tensor([1, 1, 4, 4]), 2, poses=torch.tensor([0., 200., 0., 200.])).tolist()
        [0, 1, 1, 0]
    """
    if scheme not in HELDOUT_SCHEMES:
        raise ValueError(f"heldout must be one of {', '.join(HELDOUT_SCHEMES)}, got {scheme!r}")
    videos = torch.as_tensor(videos)
    n = videos.numel()
    if scheme == "cross-elevation":
        if torch.unique(videos).numel() < 2:
            raise ValueError(
                "heldout='cross-elevation' needs training images from at least two videos; use heldout='loo' or 'kfold'"
            )
        return videos.long()
    if scheme == "kfold":
        if not (isinstance(cv, int) and 2 <= cv <= n):
            raise ValueError(f"regression.cv must be an int in [2, {n}] (training images), got {cv!r}")
        return kfold_groups(n, cv, seed).to(videos.device)
    if scheme == "yaw-blocks":
        return yaw_block_groups(videos, poses, cv, cv if arcs is None else arcs)
    raise ValueError(f"heldout={scheme!r} holds out single images, not groups")


def yaw_block_groups(videos: Tensor, poses: Tensor | None, cv: int, arcs: int) -> Tensor:
    """Fold id per image of ``heldout="yaw-blocks"``: arc ``floor(yaw · arcs / 360)`` of the ``r``-th
    video (videos in increasing id) goes to fold ``(arc + r) mod cv``."""
    if poses is None:
        raise ValueError("heldout='yaw-blocks' needs the training poses")
    videos = torch.as_tensor(videos)
    if torch.unique(videos).numel() < 2:
        raise ValueError("heldout='yaw-blocks' needs training images from at least two videos; use heldout='kfold'")
    if not (isinstance(cv, int) and cv >= 2):
        raise ValueError(f"regression.cv must be an int >= 2 for heldout='yaw-blocks', got {cv!r}")
    yaw = torch.remainder(torch.as_tensor(poses, dtype=torch.float64).cpu(), 360.0)
    if not (isinstance(arcs, int) and arcs >= cv):
        raise ValueError(f"regression.yaw_arcs must be an int >= regression.cv ({cv}), got {arcs!r}")
    arc = torch.clamp(torch.floor(yaw * arcs / 360.0).long(), max=arcs - 1)
    rank = torch.searchsorted(torch.unique(videos).cpu(), videos.cpu())
    groups = torch.remainder(arc + rank, cv)
    if torch.unique(groups).numel() < cv:
        raise ValueError(f"heldout='yaw-blocks' with cv={cv}, yaw_arcs={arcs}: some fold holds no training image (too few views)")
    return groups.to(videos.device)


def kfold_groups(n: int, cv: int, seed: int = 0) -> Tensor:
    """Fold id per sample: a permutation seeded by ``seed``, dealt round-robin into ``cv`` folds.

    The folds differ in size by at most one sample.

    Example:
        >>> torch.bincount(kfold_groups(7, 3)).tolist()
        [3, 2, 2]
    """
    perm = torch.randperm(n, generator=torch.Generator().manual_seed(int(seed)))
    folds = torch.empty(n, dtype=torch.long)
    folds[perm] = torch.arange(n) % cv
    return folds


def _eig(K: Tensor) -> tuple[Tensor, Tensor]:
    # symmetrise against round-off; eigenvalues of a PSD kernel can be slightly negative
    s, U = torch.linalg.eigh(0.5 * (K + K.T))
    return s, U


def _alpha_grid(alphas: Sequence[float] | Tensor) -> Tensor:
    a = torch.as_tensor(alphas, dtype=torch.float64).reshape(-1)
    if a.numel() == 0 or not bool((a > 0).all()):
        raise ValueError(f"expected a non-empty grid of alphas > 0, got {a.tolist()}")
    return a


def loo_path_predictions(K: Tensor, V: Tensor, alphas: Sequence[float] | Tensor) -> Tensor:
    """Exact leave-one-out ridge predictions of every training sample, for every λ of a grid.

    Args:
        K: the ``(n, n)`` training kernel.
        V: ``(n, t)`` targets.
        alphas: ``(L,)`` ridge penalties > 0.

    Returns:
        ``(L, n, t)`` held-out predictions, in the sample order of ``V``.

    Example:
        >>> K = torch.eye(3, dtype=torch.float64)
        >>> loo_path_predictions(K, torch.ones(3, 1, dtype=torch.float64), [0.5]).abs().max().item()
        0.0
    """
    a = _alpha_grid(alphas)
    if callable(K):
        raise ValueError("leave-one-out needs a precomputed kernel matrix, not a fold function")
    V = V.to(torch.float64)
    a = a.to(V.device)
    s, U = _eig(K.to(torch.float64))
    inv = 1.0 / (s[None, :] + a[:, None])  # (L, n)
    UtV = U.T @ V  # (n, t)
    B = torch.einsum("ij,lj,jt->lit", U, inv, UtV)  # (L, n, t)
    diag = torch.einsum("ij,lj->li", U.square(), inv)  # (L, n)
    return V[None] - B / diag[..., None]


def ridge_path_predictions(
    K: Tensor | Callable[[Tensor, Tensor], tuple[Tensor, Tensor]],
    V: Tensor,
    alphas: Sequence[float] | Tensor,
    groups: Tensor,
) -> Tensor:
    """Leave-one-group-out ridge predictions of every training sample, for every λ of a grid.

    Args:
        K: the ``(n, n)`` training kernel, or a function ``(train_idx, heldout_idx) ->
            (K_tr (p, p), K_ho_tr (q, p))`` for kernels that depend on the fold (MKR's
            effective kernel ``K Kᵀ + G Gᵀ`` is built from the fold's training columns).
        V: ``(n, t)`` targets.
        alphas: ``(L,)`` ridge penalties > 0.
        groups: ``(n,)`` labels (leave-one-out is :func:`loo_path_predictions`).

    Returns:
        ``(L, n, t)`` held-out predictions, in the sample order of ``V``.

    Example:
        >>> K = torch.eye(4, dtype=torch.float64)
        >>> V = torch.ones(4, 1, dtype=torch.float64)
        >>> ridge_path_predictions(K, V, [0.1, 1.0], torch.tensor([0, 0, 1, 1])).abs().max().item()
        0.0
    """
    a = _alpha_grid(alphas)
    V = V.to(torch.float64)
    a = a.to(V.device)
    folds = []
    for tr, ho in heldout_folds(groups):
        tr, ho = tr.to(V.device), ho.to(V.device)
        K_tr, K_ho = K(tr, ho) if callable(K) else (K[tr][:, tr], K[ho][:, tr])
        folds.append((tr, ho, K_tr, K_ho))
    return fold_path_predictions(folds, V, a)


def fold_path_predictions(folds, V: Tensor, alphas: Sequence[float] | Tensor) -> Tensor:
    """Held-out ridge predictions for every λ of a grid, from per-fold kernels.

    Args:
        folds: per fold ``(train index (p,), held-out index (q,), K_tr (p, p), K_ho (q, p))``;
            the held-out indices cover the samples once. The fold's kernels may come from
            the fold's own embedding (:class:`rgbdpose.regression.heldout.fold_kernels.FoldKernels`).
        V: ``(n, t)`` targets.
        alphas: ``(L,)`` ridge penalties > 0.

    Returns:
        ``(L, n, t)`` held-out predictions, in the sample order of ``V``.
    """
    a = _alpha_grid(alphas)
    V = V.to(torch.float64)
    a = a.to(V.device)
    out = V.new_zeros(a.numel(), V.shape[0], V.shape[1])
    for tr, ho, K_tr, K_ho in folds:
        K_tr, K_ho = K_tr.to(torch.float64), K_ho.to(torch.float64)
        if a.numel() == 1:  # one λ: a Cholesky solve is cheaper than the eigendecomposition
            L, info = torch.linalg.cholesky_ex(K_tr + a[0] * torch.eye(K_tr.shape[0], dtype=K_tr.dtype, device=K_tr.device))
            if int(info) == 0:
                out[0, ho] = K_ho @ torch.cholesky_solve(V[tr], L)
                continue
            # K_tr + λI is not positive definite (a near-singular kernel at a tiny λ, which a
            # bracketing search may try): the eigendecomposition below, as for a grid of λ
        s, U = _eig(K_tr)
        inv = 1.0 / (s[None, :] + a[:, None])
        out[:, ho] = torch.einsum("qj,lj,jt->lqt", K_ho @ U, inv, U.T @ V[tr])
    return out


def fold_residuals(folds, V: Tensor, alpha: Tensor | float) -> Tensor:
    """Held-out residuals ``v_i − v̂_i`` from per-fold kernels ``(tr, ho, K_tr, K_ho)``, in sample order.

    Differentiable in the fold kernels and a tensor ``alpha`` (the loss of learned MKL).
    """
    V = V.to(torch.float64)
    res = V.new_zeros(V.shape)
    parts, order = [], []
    for tr, ho, K_tr, K_ho in folds:
        A = K_tr + alpha * torch.eye(K_tr.shape[0], dtype=K_tr.dtype, device=K_tr.device)
        parts.append(V[ho] - K_ho @ torch.linalg.solve(A, V[tr]))
        order.append(ho)
    res = torch.cat(parts, 0)
    return res[torch.argsort(torch.cat(order))]


def path_image_errors(pred: Tensor, V: Tensor) -> Tensor:
    """Angular error in degrees of each sample, ``(L, n)``, of ``(L, n, 2)`` predictions against targets ``V``."""
    true = targets_to_angles(V)
    est = targets_to_angles(pred.reshape(-1, 2)).reshape(pred.shape[:-1])
    return circular_distance(est - true[None])


def path_angular_error(pred: Tensor, V: Tensor) -> Tensor:
    """Mean angular error in degrees, ``(L,)``, of ``(L, n, 2)`` predictions against targets ``V``."""
    return path_image_errors(pred, V).mean(-1)
