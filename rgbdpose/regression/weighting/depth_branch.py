"""The depth branch learned end to end: from the dHOG descriptor through the eigenmap to the pose loss.

The closed-form depth branch embeds the training images' dHOG descriptors with a Laplacian
eigenmap (an RBF graph at the median-heuristic bandwidth), maps held-out and test images into
it by an affinity-weighted mean, and puts an RBF kernel G on the coordinates. Here all of it is
one differentiable function of two learned log-scales, ``a`` of the graph's bandwidth and ``b``
of G's, and of λ (and of the descriptors themselves):

    sigma_graph = median_p<q ||x_p - x_q|| * exp(a)          (per fold, its training images)
    W = exp(-||x_p - x_q||^2 / 2 sigma_graph^2)  (p != q),  Y = eigenmap(W)   (d = 75 [paper])
    y(x) = softmax_b(-||x - x_b||^2 / 2 sigma_graph^2) @ Y   (held-out / test images)
    sigma_G = median_p<q ||y_p - y_q|| * exp(b),  G = exp(-||y - y'||^2 / 2 sigma_G^2)

then kernel ridge (alone, or on ``η_1 K + η_2 G`` with a fixed visual kernel K) and the held-out
loss. The eigenmap's backward is :func:`rgbdpose.embedding.subspace.subspace_eigh`'s: G depends
on the embedding only through distances, i.e. through the kept eigenspace, so the gradient is
exact and stays finite when kept eigenvalues coincide (functions in
:mod:`rgbdpose.embedding.dense_eigenmap`). Both medians are differentiable, so the start
(``a = b = log 1`` times the start scales) is exactly the closed-form branch, and the bandwidth
of G follows the coordinates as the graph changes.

Are dHOG's own parameters worth making tensors? Not its depth normalisation.
:func:`rgbdpose.features.hog.dhog` multiplies the depth by ``depth_scale`` (metres to
millimetres) and then L2-Hys-normalises every cell (1x1 blocks); a positive factor on the depth
scales every gradient magnitude of a cell alike and cancels in its norm, up to the norm's
eps = 1e-5 against magnitudes of millimetres. The descriptor is flat in ``depth_scale``
(``tests/test_regression_depth_branch.py`` measures a relative change below 1e-6 for a 10 %
change), so a tensor there would only add a zero gradient. Its other parameters are integers
(the 9x9 cell grid, 9 bins) or the conventional L2-Hys clip (0.2); the
orientation binning is already soft (linear), so a gradient could reach the depth pixels, but
nothing upstream of them is learned. What changes the geometry the pose regression sees is the
graph's bandwidth, learned here downstream of the descriptor at the cost of one eigensolve per
step. So dHOG stays fixed and cached; these functions still take the descriptors as tensors,
and their gradient in them is checked, should a learned descriptor come later.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import torch
from torch import Tensor

from rgbdpose.embedding.dense_eigenmap import (dense_eigenmap, image_affinity, median_distance,
                                               weighted_mean_out_of_sample)
from rgbdpose.distances import scaled_sq_dist
from rgbdpose.settings import optional_positive_int, positive, positive_int, setting, validate

from rgbdpose.regression.weighting.early_stopping import GuardSettings, check_monitor, guarded_descent, split_loss
from rgbdpose.regression.heldout.paths import fold_residuals
from rgbdpose.regression.kernel_sum import simplex_logits, weighted_sum

__all__ = [
    "DepthFold",
    "DepthBranchSettings",
    "DepthBranchStart",
    "DepthBranchResult",
    "depth_branch_kernels",
    "depth_branch_objective",
    "learn_depth_branch",
]


@dataclass
class DepthFold:
    """One held-out fold of the depth branch: indices and raw dHOG descriptors of both parts."""

    train_index: Tensor
    heldout_index: Tensor
    x_train: Tensor
    x_heldout: Tensor
    #: ``(p,)`` training poses in degrees (for the graph's pose prior), or None.
    poses_train: Tensor | None = None


@dataclass(frozen=True)
class DepthBranchSettings:
    """The end-to-end depth branch: the embedding's settings it mirrors, and its optimiser."""

    guard: GuardSettings = field(default_factory=GuardSettings)
    #: d of the dHOG eigenmap (75 [paper]; must be < the training images of a fold).
    n_components: int = setting(75, check=positive_int)
    #: The graph's pose prior (the embedding's ``dhog_pose_prior``) and its bandwidth in degrees.
    pose_prior: bool = False
    sigma_theta: float = setting(30.0, check=positive)
    #: Out-of-sample weights over this many most similar training images (None: all; the
    #: embedding's ``dhog_oos_neighbors``, checked as there).
    oos_neighbors: Optional[int] = setting(None, check=optional_positive_int)
    learn_alpha: bool = True
    #: ``"subspace"`` or ``"eigh"`` (the latter only to compare: see dense_eigenmap).
    eig_backward: str = "subspace"

    def __post_init__(self) -> None:
        if self.eig_backward not in ("subspace", "eigh"):
            raise ValueError(f"expected eig_backward 'subspace' or 'eigh', got {self.eig_backward!r}")
        validate(self, "regression.depth_branch")


@dataclass(frozen=True)
class DepthBranchStart:
    """The start: the closed-form branch's scales (1 = the median heuristics), λ and η (with K)."""

    graph_scale: float = 1.0
    kernel_scale: float = 1.0
    alpha: float = 1e-2
    weights: tuple = (0.5, 0.5)


@dataclass(frozen=True)
class DepthBranchResult:
    """What :func:`learn_depth_branch` returns: the learned scales, λ, η (None without K), the history."""

    graph_scale: float
    kernel_scale: float
    alpha: float
    weights: Tensor | None
    history: dict


def depth_branch_kernels(x_train: Tensor, x_rows: Tensor | None, graph_scale: Tensor | float,
                         kernel_scale: Tensor | float, n_components: int, *, poses: Tensor | None = None,
                         sigma_theta: float = 30.0, oos_neighbors: int | None = None,
                         eig_backward: str = "subspace") -> tuple[Tensor, Tensor | None]:
    """G of the training images and of ``x_rows`` against them, from the raw descriptors.

    Differentiable in ``x_train``, ``x_rows`` and the two scales (see the module docstring).

    Args:
        x_train: ``(p, D)`` training descriptors (dHOG), float64 preferred.
        x_rows: ``(q, D)`` held-out or test descriptors, or None.
        graph_scale: the graph bandwidth relative to the median pairwise descriptor distance.
        kernel_scale: G's bandwidth relative to the median pairwise embedding distance.
        n_components: d of the eigenmap; capped at ``p - 1`` for a smaller training part (a
            held-out fold of a small category or instance), as ``embedding.dhog_dim=auto``
            caps the fold embeddings of the kernel stage.
        poses: ``(p,)`` training poses (degrees) for the pose prior, or None.
        sigma_theta: the prior's bandwidth.
        oos_neighbors: out-of-sample neighbours (None: all training images).
        eig_backward: ``"subspace"`` or ``"eigh"``.

    Returns:
        ``(G_train (p, p), G_rows (q, p) or None)``.
    """
    sig = median_distance(x_train) * graph_scale
    d = min(int(n_components), x_train.shape[0] - 1)
    y, _ = dense_eigenmap(image_affinity(x_train, sig, poses, sigma_theta), d, eig_backward)
    gamma = 1.0 / (2.0 * (median_distance(y) * kernel_scale) ** 2)
    G_tr = torch.exp(-scaled_sq_dist(y, y) * gamma)
    if x_rows is None:
        return G_tr, None
    z = weighted_mean_out_of_sample(x_rows, x_train, y, sig, oos_neighbors)
    return G_tr, torch.exp(-scaled_sq_dist(z, y) * gamma)


def depth_branch_objective(folds: Sequence[DepthFold], targets: Tensor, graph_scale, kernel_scale, alpha, *,
                           settings: DepthBranchSettings = DepthBranchSettings(),
                           visual: Sequence[tuple[Tensor, Tensor]] | None = None, weights: Tensor | None = None,
                           monitor: Tensor | None = None) -> tuple[Tensor, Tensor | None]:
    """The held-out loss of ridge on G (or on ``weights[0] K + weights[1] G``), from the descriptors on.

    Args:
        folds: :class:`DepthFold` per fold; held-out indices cover the ``n`` training images.
        targets: ``(n, 2)`` unit-circle targets.
        graph_scale, kernel_scale, alpha: scalars (tensors for gradients).
        settings: :class:`DepthBranchSettings` (d, prior, out-of-sample neighbours, loss).
        visual: per fold the fixed visual kernels ``(K_tr (p, p), K_ho (q, p))``, or None.
        weights: ``(2,)`` η with ``visual``.
        monitor: ``(n,)`` bool unseen split, or None.

    Returns:
        ``(objective, monitor loss or None)`` as :func:`rgbdpose.regression.weighting.ard.ard_objective`.
    """
    if (visual is None) != (weights is None):
        raise ValueError("expected visual kernels and weights together, or neither")
    V = targets.to(torch.float64)
    check_monitor(monitor, V.shape[0])
    pairs = []
    for j, f in enumerate(folds):
        prior = f.poses_train if settings.pose_prior else None
        G_tr, G_ho = depth_branch_kernels(f.x_train, f.x_heldout, graph_scale, kernel_scale, settings.n_components,
                                          poses=prior, sigma_theta=settings.sigma_theta,
                                          oos_neighbors=settings.oos_neighbors, eig_backward=settings.eig_backward)
        G_tr, G_ho = G_tr.double(), G_ho.double()
        if visual is not None:
            K_tr, K_ho = visual[j]
            G_tr = weighted_sum([K_tr.double(), G_tr], weights)
            G_ho = weighted_sum([K_ho.double(), G_ho], weights)
        pairs.append((f.train_index, f.heldout_index, G_tr, G_ho))
    return split_loss(fold_residuals(pairs, V, alpha), V, monitor, settings.guard.loss)


def learn_depth_branch(folds: Sequence[DepthFold], targets: Tensor, *, start: DepthBranchStart = DepthBranchStart(),
                       settings: DepthBranchSettings = DepthBranchSettings(),
                       visual: Sequence[tuple[Tensor, Tensor]] | None = None,
                       monitor: Tensor | None = None) -> DepthBranchResult:
    """The two log-scales, λ (and η with ``visual``) by Adam on :func:`depth_branch_objective`, guarded.

    Weight decay (``settings.guard.weight_decay``) pulls the two log-scales toward the start;
    with a monitor the result is at its best evaluation (:func:`guarded_descent`).
    """
    V = targets.detach().to(torch.float64)
    dev, f64 = V.device, torch.float64
    a0, b0 = math.log(start.graph_scale), math.log(start.kernel_scale)
    a = torch.tensor(a0, dtype=f64, device=dev, requires_grad=True)
    b = torch.tensor(b0, dtype=f64, device=dev, requires_grad=True)
    log_alpha = torch.tensor(math.log(start.alpha), dtype=f64, device=dev, requires_grad=settings.learn_alpha)
    params = [a, b] + ([log_alpha] if settings.learn_alpha else [])
    logits = None
    if visual is not None:
        logits = simplex_logits(torch.as_tensor(start.weights, dtype=f64, device=dev), 2).detach().requires_grad_(True)
        params.append(logits)

    def alpha() -> Tensor:
        return log_alpha.exp() if settings.learn_alpha else torch.tensor(float(start.alpha), dtype=f64, device=dev)

    def evaluate():
        eta = None if logits is None else torch.softmax(logits, 0)
        objective, mon = depth_branch_objective(folds, V, a.exp(), b.exp(), alpha(), settings=settings,
                                                visual=visual, weights=eta, monitor=monitor)
        penalty = settings.guard.weight_decay * ((a - a0).square() + (b - b0).square()) / 2.0
        return objective, mon, penalty

    def snapshot() -> dict:
        out = {"graph_scale": float(a.detach().exp()), "kernel_scale": float(b.detach().exp()),
               "alpha": float(alpha().detach())}
        if logits is not None:
            out["weights"] = torch.softmax(logits, 0).detach().cpu().tolist()
        return out

    res = guarded_descent(params, evaluate, snapshot, settings.guard)
    return DepthBranchResult(graph_scale=float(a.detach().exp()), kernel_scale=float(b.detach().exp()),
                             alpha=float(alpha().detach()),
                             weights=None if logits is None else torch.softmax(logits, 0).detach().cpu(),
                             history=res.history)
