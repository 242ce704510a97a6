"""Closed-form kernel weights η for multi-kernel learning, ``K = Σ_m η_m K_m`` (paper eq. 4).

The sum itself is :mod:`rgbdpose.regression.kernel_sum`.

The closed-form weightings, each returning a `(P,)` tensor on the simplex (formulas and
references in docs/method.md §4; the choices in docs/regression.md "Kernel weights"):

* ``average``: η_m = 1/P.
* ``f-measure`` (Qiu & Lane 2009; as in MKLpy's FHeuristic): η_m ∝ A(K_m, VVᵀ), with the
  *uncentred* alignment A(K₁, K₂) = ⟨K₁, K₂⟩_F / (‖K₁‖_F ‖K₂‖_F).
* ``centered-alignment`` (Cortes, Mohri & Rostamizadeh, JMLR 2012, "align" method): η_m ∝
  A(K_mᶜ, (VVᵀ)ᶜ) with Kᶜ = HKH, H = I − 11ᵀ/n. A centred alignment can be negative; a kernel
  anti-aligned with the targets gets weight 0.
* ``alignf`` (Cortes, Mohri & Rostamizadeh, JMLR 2012, "alignf" method): the non-negative
  weights maximising the centred alignment of the *combined* kernel with the targets, a small
  QP (:mod:`rgbdpose.regression.weighting.alignment`).
* ``m-measure`` (Qiu & Lane 2009): η_m = (Σ_h M_h − M_m) / ((P − 1) Σ_h M_h), with M_m the
  *held-out* MSE of the single-kernel ridge. The training MSE of a ridge fit is ≈ 0 and so
  tells the kernels apart by nothing (docs/method.md §6).

The weights learned by gradient descent are in :mod:`rgbdpose.regression.weighting.learned`.

Kernels are used as given: normalise them first (``normalize_kernel`` in
:mod:`rgbdpose.kernels.image`), since the ridge-based weights depend on each kernel's scale.
"""

from __future__ import annotations

import warnings
from typing import Callable, Sequence

import torch
from torch import Tensor

from rgbdpose.profiling import stage

from rgbdpose.regression.weighting.alignment import alignf_weights, center_kernel
from rgbdpose.regression.heldout.schemes import LeaveOneOut
from rgbdpose.regression.settings import RegressionSettings
from rgbdpose.regression.validation import check_kernels, check_kernels_and_targets, working_dtype

__all__ = [
    "CLOSED_FORM_WEIGHTS",
    "average_weights",
    "f_measure_weights",
    "centered_alignment_weights",
    "m_measure_weights",
    "m_measure_from_mse",
    "kernel_alignment",
]


def _normalise_nonneg(scores: Tensor, what: str) -> Tensor:
    """Clips to >= 0 and normalises to sum 1; uniform (with a warning) if nothing is left."""
    s = scores.clamp_min(0.0)
    total = s.sum()
    if not bool(total > 0):
        warnings.warn(
            f"all {what} scores are <= 0 ({scores.tolist()}); using uniform kernel weights",
            RuntimeWarning,
            stacklevel=3,
        )
        return torch.full_like(scores, 1.0 / scores.numel())
    return s / total


def kernel_alignment(K1: Tensor, K2: Tensor, centered: bool = False) -> Tensor:
    """Kernel alignment ⟨K₁, K₂⟩_F / (‖K₁‖_F ‖K₂‖_F) (Cristianini et al. 2002).

    Args:
        K1: `(n, n)`.
        K2: `(n, n)`.
        centered: centre both first, Kᶜ = HKH with H = I − 11ᵀ/n (Cortes et al. 2012).

    Returns:
        0-d tensor; 0 when either matrix has zero norm.
    """
    if centered:
        K1 = center_kernel(K1)
        K2 = center_kernel(K2)
    denom = torch.linalg.matrix_norm(K1) * torch.linalg.matrix_norm(K2)
    num = (K1 * K2).sum()
    return torch.where(denom > 0, num / torch.where(denom > 0, denom, torch.ones_like(denom)), torch.zeros_like(num))


@stage("kernel_weights")
def average_weights(kernels: Sequence[Tensor], targets: Tensor | None = None) -> Tensor:
    """Uniform weights η_m = 1/P.

    Args:
        kernels: P kernels `(n, n)`.
        targets: ignored (kept for the common interface).

    Returns:
        `(P,)` weights.
    """
    ks = check_kernels(kernels)
    return torch.full((len(ks),), 1.0 / len(ks), dtype=working_dtype(ks[0]), device=ks[0].device)


@stage("kernel_weights")
def f_measure_weights(kernels: Sequence[Tensor], targets: Tensor) -> Tensor:
    """F-measure weights: η_m ∝ uncentred alignment A(K_m, VVᵀ) (Qiu & Lane 2009).

    For PSD kernels the alignment is >= 0; negative values (indefinite kernels) are clipped
    to 0 before normalising, and all-zero scores give uniform weights with a warning.

    Args:
        kernels: P kernels `(n, n)`.
        targets: `(n, 2)` unit-circle targets V.

    Returns:
        `(P,)` weights summing to 1.

    Example:
        >>> V = torch.tensor([[1.0, 0.0], [0.0, 1.0]], dtype=torch.float64)
        >>> f_measure_weights([V @ V.T, torch.ones(2, 2, dtype=torch.float64)], V)
        tensor([0.5858, 0.4142], dtype=torch.float64)
    """
    ks, V = check_kernels_and_targets(kernels, targets)
    dt = working_dtype(ks[0])
    Y = V.to(dt) @ V.to(dt).transpose(0, 1)
    scores = torch.stack([kernel_alignment(k.to(dt), Y) for k in ks])
    return _normalise_nonneg(scores, "F-measure alignment")


@stage("kernel_weights")
def centered_alignment_weights(kernels: Sequence[Tensor], targets: Tensor) -> Tensor:
    """Centred-alignment weights (Cortes, Mohri & Rostamizadeh 2012, the "align" method).

    η_m ∝ max(0, A(K_mᶜ, (VVᵀ)ᶜ)): negative alignments are clipped to 0 before
    normalising; if all are <= 0 the weights are uniform, with a warning.

    Args:
        kernels: P kernels `(n, n)`.
        targets: `(n, 2)` targets V.

    Returns:
        `(P,)` weights summing to 1.
    """
    ks, V = check_kernels_and_targets(kernels, targets)
    dt = working_dtype(ks[0])
    Y = V.to(dt) @ V.to(dt).transpose(0, 1)
    scores = torch.stack([kernel_alignment(k.to(dt), Y, centered=True) for k in ks])
    return _normalise_nonneg(scores, "centred alignment")


@stage("kernel_weights")
def m_measure_weights(
    kernels: Sequence[Tensor],
    targets: Tensor,
    alpha: float = RegressionSettings.alpha,
    *,
    heldout: LeaveOneOut,
    return_mse: bool = False,
) -> Tensor | tuple[Tensor, Tensor]:
    """M-measure weights: η_m = (Σ_h M_h − M_m) / ((P − 1) Σ_h M_h) (Qiu & Lane 2009).

    M_m is the held-out mean squared error, mean_i ‖v_i − v̂_i‖², of kernel ridge on K_m alone,
    under the scheme ``heldout``: :class:`rgbdpose.regression.heldout.schemes.LeaveGroupsOut`
    (e.g. groups = video ids: fit on one elevation, predict the other; or seeded k-fold labels,
    :func:`rgbdpose.regression.heldout.paths.kfold_groups`) or exact closed-form
    :class:`rgbdpose.regression.heldout.schemes.LeaveOneOut`. The paper says "on training data";
    a held-out MSE is used because the training MSE of ridge is ≈ 0. For P = 1 the weight is 1;
    if all M_m are 0 the weights are uniform.

    Args:
        kernels: P kernels `(n, n)`.
        targets: `(n, 2)` targets V.
        alpha: ridge λ of the single-kernel regressors.
        heldout: the held-out scheme.
        return_mse: also return the `(P,)` held-out MSEs.

    Returns:
        `(P,)` weights summing to 1 (and the MSEs if ``return_mse``).
    """
    ks, V = check_kernels_and_targets(kernels, targets)
    dt = working_dtype(ks[0])
    V = V.to(dt)
    with torch.no_grad():
        mse = torch.stack([heldout.kernel_residuals(k.to(dt), V, alpha).pow(2).sum(-1).mean() for k in ks])
    w = m_measure_from_mse(mse)
    return (w, mse) if return_mse else w


def m_measure_from_mse(mse: Tensor) -> Tensor:
    """M-measure weights from held-out MSEs ``(..., P)``: η_m = (Σ_h M_h − M_m) / ((P − 1) Σ_h M_h).

    For P = 1 the weight is 1; where all M_m are 0 the weights are uniform.

    Example:
        >>> m_measure_from_mse(torch.tensor([1.0, 3.0]))
        tensor([0.7500, 0.2500])
    """
    P = mse.shape[-1]
    total = mse.sum(-1, keepdim=True)
    if P == 1:
        return torch.ones_like(mse)
    w = (total - mse) / ((P - 1) * total.clamp_min(torch.finfo(mse.dtype).tiny))
    return torch.where(total > 0, w, torch.full_like(mse, 1.0 / P))


#: The closed-form weightings by name, each called as ``f(kernels, targets, alpha, heldout)`` (``heldout``:
#: the held-out scheme, :mod:`rgbdpose.regression.heldout.schemes`, which only the M-measure reads). The
#: pipeline's methods (``rgbdpose.regression.registry``, column ``weighting``) and learned MKL's ``init``
#: read this one table: a new closed-form scheme is one function and one entry here.
CLOSED_FORM_WEIGHTS: dict[str, Callable[..., Tensor]] = {
    "average": lambda ks, V, alpha, heldout: average_weights(ks, V),
    "f-measure": lambda ks, V, alpha, heldout: f_measure_weights(ks, V),
    "centered-alignment": lambda ks, V, alpha, heldout: centered_alignment_weights(ks, V),
    "alignf": lambda ks, V, alpha, heldout: alignf_weights(ks, V),
    "m-measure": lambda ks, V, alpha, heldout: m_measure_weights(ks, V, alpha=alpha, heldout=heldout),
}
