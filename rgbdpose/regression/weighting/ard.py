"""Relevance per embedding dimension: kernel bandwidths learned one per dimension (ARD) on the pose loss.

``mkl-learned`` learns η, λ and one bandwidth scale per kernel. Here every dimension ``c`` of
the visual embedding (d = 100) and of the dHOG embedding (d = 75) gets its own bandwidth
(automatic relevance determination; Neal 1996, Rasmussen & Williams 2006 eq. 5.2):

    K_ab = 1/(n_a n_b) sum_ij exp(-1/2 sum_c (y_ic^a - y_jc^b)^2 / s_c^2)    (mean-map set kernel)
    G_ab = exp(-1/2 sum_c (z_ac - z_bc)^2 / t_c^2)                            (RBF)

with ``s_c = sigma_rgb exp(u_c)`` and ``t_c = sigma_depth exp(w_c)``: ``sigma_rgb`` and
``sigma_depth`` are the median-heuristic bandwidths of the image set at hand (each held-out fold
has its own, like the kernel stage), and the log-scales ``u``, ``w`` are what is learned, with
η = softmax(logits) and λ = exp(log λ) (the parametrisation of :mod:`rgbdpose.regression.weighting.learned`).
The objective is the held-out loss (cosine by default) of kernel ridge on ``η_1 K + η_2 G``
over the folds, differentiated through the exact kernels
(:func:`rgbdpose.kernels.exact_set_kernel_ard`, :func:`rgbdpose.kernels.ard.ard_rbf_kernel`)
and the ridge solve (:func:`rgbdpose.regression.heldout.paths.fold_residuals`); the idea of learning a
kernel through a closed-form ridge head is that of Bertinetto et al., "Meta-learning with
differentiable closed-form solvers", ICLR 2019. It starts where ``mkl-learned`` ended (every
``u_c`` = log of its visual scale, every ``w_c`` = log of its depth scale, its η and λ), so
step 0 evaluates exactly ``mkl-learned``'s kernels.

The guard (:mod:`rgbdpose.regression.weighting.early_stopping`): a pose-sector monitor split of the
held-out images and early stopping on it, and optionally weight decay of ``u``, ``w`` toward
their start.

A caveat the design rests on: dimension ``c`` of a fold's embedding and of the whole training
set's embedding are the c-th Laplacian eigenvectors of two different graphs. The learned
relevances transfer from the folds to the final fit by index; with shared folds
(``FoldKernels.shared``, the folds sliced from the whole set's coordinates) the dimensions are the same ones.

Wiring: :func:`coordinates_of`, :func:`query_coordinates_of` and :func:`fold_coordinates_of` read
the coordinates out of the kernel stage's objects. The method is ``mkl-ard``: its search,
:class:`rgbdpose.regression.search.searches.ARDSearch`, calls :func:`learn_ard`, and
:class:`rgbdpose.regression.pose.PoseRegressor` fits and predicts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Sequence

import torch
from torch import Tensor

from rgbdpose.kernels import exact_set_kernel_ard, exact_set_kernel_diag, normalize_kernel
from rgbdpose.kernels.ard import ard_rbf_kernel
from rgbdpose.settings import validate

from rgbdpose.regression.weighting.early_stopping import GuardSettings, check_monitor, guarded_descent, split_loss
from rgbdpose.regression.heldout.paths import fold_residuals
from rgbdpose.regression.kernel_sum import simplex_logits, weighted_sum

__all__ = [
    "Coordinates",
    "FoldCoordinates",
    "ARDStart",
    "ARDSettings",
    "ARDResult",
    "ard_kernels",
    "ard_fold_pairs",
    "ard_objective",
    "learn_ard",
    "coordinates_of",
    "query_coordinates_of",
    "fold_coordinates_of",
]


@dataclass
class Coordinates:
    """A set of images in both branches' embedded coordinates.

    Attributes:
        y: ``(A, K, dv)`` embedded local features (visual branch).
        valid: ``(A, K)`` bool.
        z: ``(A, dz)`` embedded dHOG (depth branch).
        sigma_rgb, sigma_depth: the median-heuristic bandwidths of this set when it is a
            training set (the kernels' base bandwidths), else None.
    """

    y: Tensor
    valid: Tensor
    z: Tensor
    sigma_rgb: float | None = None
    sigma_depth: float | None = None

    def __post_init__(self) -> None:
        if self.y.dim() != 3 or self.valid.shape != self.y.shape[:2] or self.valid.dtype != torch.bool:
            raise ValueError(f"expected y (A, K, d) with a bool valid (A, K), got {tuple(self.y.shape)} and "
                             f"{self.valid.dtype} {tuple(self.valid.shape)}")
        if self.z.dim() != 2 or self.z.shape[0] != self.y.shape[0]:
            raise ValueError(f"expected z of shape ({self.y.shape[0]}, dz), got {tuple(self.z.shape)}")

    @property
    def is_training(self) -> bool:
        return self.sigma_rgb is not None and self.sigma_depth is not None


@dataclass
class FoldCoordinates:
    """One held-out fold: indices into the training images and both parts' coordinates."""

    train_index: Tensor
    heldout_index: Tensor
    train: Coordinates
    heldout: Coordinates


@dataclass(frozen=True)
class ARDStart:
    """Where the descent starts: ``mkl-learned``'s η, λ and scales (defaults: uniform η, scale 1)."""

    weights: tuple = (0.5, 0.5)
    alpha: float = 1e-2
    rgb_scale: float = 1.0
    depth_scale: float = 1.0

    @classmethod
    def from_result(cls, res) -> "ARDStart":
        """The start from ``mkl-learned``'s :class:`rgbdpose.regression.search.result.SearchResult`."""
        return cls(weights=tuple(float(x) for x in res.weights), alpha=float(res.alpha), rgb_scale=float(res.rgb_scale),
                   depth_scale=float(res.depth_scale))


@dataclass(frozen=True)
class ARDSettings:
    """Settings of the ARD method: its optimiser and guard, λ, and the visual kernel's normalisation."""

    guard: GuardSettings = field(default_factory=GuardSettings)
    learn_alpha: bool = True
    #: As the kernel stage's ``normalize`` (only these two: trace and centring depend on the
    #: whole training kernel, which the folds would have to rebuild at every step).
    normalize: Literal["none", "cosine"] = "none"

    def __post_init__(self) -> None:
        validate(self, "regression.ard")


@dataclass(frozen=True)
class ARDResult:
    """What :func:`learn_ard` returns (detached, on the CPU).

    Attributes:
        weights: ``(2,)`` η of (K, G).
        alpha: λ.
        rgb_log_scales: ``(dv,)`` ``u``: visual bandwidths are ``sigma_rgb * exp(u)``.
        depth_log_scales: ``(dz,)`` ``w``.
        history: per evaluation, see :func:`rgbdpose.regression.weighting.early_stopping.guarded_descent`.
    """

    weights: Tensor
    alpha: float
    rgb_log_scales: Tensor
    depth_log_scales: Tensor
    history: dict

    @property
    def rgb_relevance(self) -> Tensor:
        """``exp(-2 u)``: the weight of each visual dimension in the distance, relative to the scalar kernel at scale 1."""
        return torch.exp(-2.0 * self.rgb_log_scales)

    @property
    def depth_relevance(self) -> Tensor:
        return torch.exp(-2.0 * self.depth_log_scales)


def zero_invalid(y: Tensor, v: Tensor) -> Tensor:
    return torch.where(v[..., None], y, torch.zeros((), dtype=y.dtype, device=y.device))


def ard_kernels(train: Coordinates, rgb_log_scales: Tensor, depth_log_scales: Tensor,
                rows: Coordinates | None = None, normalize: str = "none") -> tuple[Tensor, Tensor]:
    """The ARD kernels ``(K, G)`` of ``rows`` (default: the training set) against ``train``, float64.

    Bandwidths: ``train.sigma_rgb * exp(rgb_log_scales)`` per visual dimension and
    ``train.sigma_depth * exp(depth_log_scales)`` per depth dimension; differentiable in the
    log-scales (and the coordinates). ``normalize="cosine"`` divides K by ``sqrt(K_aa K_bb)``.

    Args:
        train: training :class:`Coordinates` (with bandwidths).
        rgb_log_scales: ``(dv,)``.
        depth_log_scales: ``(dz,)``.
        rows: the row images (held-out or test), or None for the training kernel.
        normalize: ``"none"`` or ``"cosine"``.

    Returns:
        ``K`` and ``G``, each ``(A_rows, A_train)`` float64.
    """
    if not train.is_training:
        raise ValueError("expected training coordinates with their bandwidths (sigma_rgb, sigma_depth)")
    if normalize not in ("none", "cosine"):
        raise ValueError(f"expected normalize 'none' or 'cosine', got {normalize!r}")
    dv, dz = train.y.shape[-1], train.z.shape[-1]
    if rgb_log_scales.shape != (dv,) or depth_log_scales.shape != (dz,):
        raise ValueError(f"expected log-scales of shapes ({dv},) and ({dz},), got {tuple(rgb_log_scales.shape)} "
                         f"and {tuple(depth_log_scales.shape)}")
    s = train.sigma_rgb * rgb_log_scales.exp()
    t = train.sigma_depth * depth_log_scales.exp()
    same = rows is None
    rows = train if same else rows
    ya, va, yb, vb = rows.y, rows.valid, train.y, train.valid
    if same:
        K = exact_set_kernel_ard(yb, vb, yb, vb, s).double()
        G = ard_rbf_kernel(train.z, train.z, t).double()
    else:
        K = exact_set_kernel_ard(ya, va, yb, vb, s).double()
        G = ard_rbf_kernel(rows.z.to(train.z.dtype), train.z, t).double()
    if normalize == "cosine":
        # K(X, X) of the scaled features at bandwidth 1 is the ARD self-similarity
        s_ = s.to(yb.dtype)
        d_cols = exact_set_kernel_diag(zero_invalid(yb, vb) / s_, vb, 1.0).double()
        d_rows = d_cols if same else exact_set_kernel_diag(zero_invalid(ya, va) / s_, va, 1.0).double()
        K = normalize_kernel(K, d_rows, d_cols)
    return K, G


def ard_fold_pairs(folds: Sequence[FoldCoordinates], rgb_log_scales: Tensor, depth_log_scales: Tensor,
                   normalize: str = "none") -> list:
    """Per fold ``(train index, held-out index, [K_tr, G_tr], [K_ho, G_ho])``, as
    :meth:`rgbdpose.regression.heldout.fold_kernels.FoldKernels.pairs` gives them, at the ARD bandwidths."""
    out = []
    for f in folds:
        tr = list(ard_kernels(f.train, rgb_log_scales, depth_log_scales, None, normalize))
        ho = list(ard_kernels(f.train, rgb_log_scales, depth_log_scales, f.heldout, normalize))
        out.append((f.train_index, f.heldout_index, tr, ho))
    return out


def ard_objective(folds: Sequence[FoldCoordinates], targets: Tensor, weights: Tensor, alpha: Tensor | float,
                  rgb_log_scales: Tensor, depth_log_scales: Tensor, *, normalize: str = "none", loss: str = "cosine",
                  monitor: Tensor | None = None) -> tuple[Tensor, Tensor | None]:
    """The held-out loss of kernel ridge on ``weights[0] K + weights[1] G`` at the ARD bandwidths.

    Differentiable in ``weights``, a tensor ``alpha`` and the log-scales (and the coordinates).

    Args:
        folds: the folds' coordinates; their held-out indices cover the ``n`` training images.
        targets: ``(n, 2)`` unit-circle targets.
        weights: ``(2,)`` η of (K, G).
        alpha: ridge λ.
        rgb_log_scales, depth_log_scales: ``(dv,)`` and ``(dz,)`` (see :func:`ard_kernels`).
        normalize: ``"none"`` or ``"cosine"`` (the visual kernel).
        loss: ``"cosine"`` or ``"mse"`` (:func:`rgbdpose.regression.weighting.learned.heldout_loss`).
        monitor: ``(n,)`` bool, images scored apart (the unseen split), or None.

    Returns:
        ``(objective, monitor loss)``: the loss over the images outside ``monitor`` (all without
        one) and, detached, over those inside it (None without a monitor).
    """
    V = targets.to(torch.float64)
    dev = V.device
    check_monitor(monitor, V.shape[0])
    pairs = [(tr.to(dev), ho.to(dev), weighted_sum([k.to(dev) for k in ktr], weights),
              weighted_sum([k.to(dev) for k in kho], weights))
             for tr, ho, ktr, kho in ard_fold_pairs(folds, rgb_log_scales, depth_log_scales, normalize)]
    return split_loss(fold_residuals(pairs, V, alpha), V, monitor, loss)


def learn_ard(folds: Sequence[FoldCoordinates], targets: Tensor, *, start: ARDStart = ARDStart(),
              settings: ARDSettings = ARDSettings(), monitor: Tensor | None = None) -> ARDResult:
    """η, λ and one log-bandwidth per embedding dimension of K and G, by Adam on the held-out loss.

    Args:
        folds: the held-out folds' coordinates (every training image held out once).
        targets: ``(n, 2)`` unit-circle targets of the training images (the folds index them).
        start: :class:`ARDStart`, the values step 0 evaluates (``mkl-learned``'s).
        settings: :class:`ARDSettings`.
        monitor: ``(n,)`` bool, the training images whose held-out residual is left out of the
            objective and scored as the unseen split (early stopping); None for none.

    Returns:
        :class:`ARDResult` at the evaluation of lowest monitor loss (at the last one without a monitor).
    """
    if not folds:
        raise ValueError("expected at least one held-out fold")
    V = targets.detach().to(torch.float64)
    check_monitor(monitor, V.shape[0])
    g = settings.guard
    dev = V.device
    dv, dz = folds[0].train.y.shape[-1], folds[0].train.z.shape[-1]
    w0 = torch.as_tensor(start.weights, dtype=torch.float64, device=dev)
    logits = simplex_logits(w0, 2).detach().clone().requires_grad_(True)
    log_alpha = torch.tensor(math.log(start.alpha), dtype=torch.float64, device=dev, requires_grad=settings.learn_alpha)
    u0 = torch.full((dv,), math.log(start.rgb_scale), dtype=torch.float64, device=dev)
    w0d = torch.full((dz,), math.log(start.depth_scale), dtype=torch.float64, device=dev)
    u, w = u0.clone().requires_grad_(True), w0d.clone().requires_grad_(True)
    params = [logits, u, w] + ([log_alpha] if settings.learn_alpha else [])

    def alpha() -> Tensor:
        return log_alpha.exp() if settings.learn_alpha else torch.tensor(float(start.alpha), dtype=torch.float64, device=dev)

    def evaluate():
        objective, mon = ard_objective(folds, V, torch.softmax(logits, 0), alpha(), u, w,
                                       normalize=settings.normalize, loss=g.loss, monitor=monitor)
        # weight decay toward the start (the closed-form/mkl-learned bandwidths)
        penalty = g.weight_decay * ((u - u0).square().mean() + (w - w0d).square().mean())
        return objective, mon, penalty

    def snapshot() -> dict:
        return {"weights": torch.softmax(logits, 0).detach().cpu().tolist(), "alpha": float(alpha().detach()),
                "rgb_log_scale_mean": float(u.detach().mean()), "depth_log_scale_mean": float(w.detach().mean()),
                "rgb_log_scales": u.detach().cpu().tolist(), "depth_log_scales": w.detach().cpu().tolist()}

    res = guarded_descent(params, evaluate, snapshot, g)
    return ARDResult(weights=torch.softmax(logits, 0).detach().cpu(), alpha=float(alpha().detach()),
                     rgb_log_scales=u.detach().cpu(), depth_log_scales=w.detach().cpu(), history=res.history)


def coordinates_of(kernels) -> Coordinates:
    """The training :class:`Coordinates` of a kernel stage (:class:`rgbdpose.kernels.stage.ImageKernels`)."""
    return Coordinates(kernels.visual_coordinates, kernels.train_valid, kernels.depth_coordinates, float(kernels.sigma_rgb), float(kernels.sigma_depth))


def query_coordinates_of(kernels, features) -> Coordinates:
    """The :class:`Coordinates` of new (held-out or test) images, embedded like the stage's test rows."""
    y, z = kernels.test_coordinates(features)
    return Coordinates(y, features.valid, z)


def fold_coordinates_of(fold_kernels) -> list[FoldCoordinates]:
    """The :class:`FoldCoordinates` of a :class:`rgbdpose.regression.heldout.fold_kernels.FoldKernels` (refit or shared)."""
    out = []
    full = coordinates_of(fold_kernels.full)
    for tr, ho, kern, feats in fold_kernels.folds:
        if kern is None:  # shared folds: slices of the whole set's coordinates (its bandwidths)
            ho_c = Coordinates(full.y[ho], full.valid[ho], full.z[ho])
            tr_c = Coordinates(full.y[tr], full.valid[tr], full.z[tr], full.sigma_rgb, full.sigma_depth)
        else:
            tr_c, ho_c = coordinates_of(kern), query_coordinates_of(kern, feats)
        out.append(FoldCoordinates(tr, ho, tr_c, ho_c))
    return out
