"""Kernel weightings from the MKL literature beyond the paper's F- and M-measure.

* ``alignf`` (Cortes, Mohri & Rostamizadeh, "Algorithms for learning kernels based on centered
  alignment", JMLR 13, 2012, §3.2, Proposition 9): the weights whose combined centred kernel has
  the largest centred alignment with the target kernel. With ``M_kl = ⟨K_kᶜ, K_lᶜ⟩_F`` and
  ``a_k = ⟨K_kᶜ, YYᵀ⟩_F`` the optimum is ``μ = v*/‖v*‖`` with
  ``v* = argmin_{v ≥ 0} vᵀMv − 2vᵀa``, a non-negative quadratic programme
  (:func:`nonneg_quadratic_min`). Here the target kernel is ``VVᵀ`` of the unit-circle pose
  targets ``V = (cos θ, sin θ)``, and μ is rescaled to sum 1 (the common scale of the weights
  trades against the ridge λ, as for every weighting of this project).
* ``pwmk`` (Tanabe, Ho, Nguyen & Kawasaki, "Simple but effective methods for combining kernels in
  computational biology", RIVF 2008; MKLpy's ``PWMK``): each kernel weighted by its own
  held-out performance, ``μ_r ∝ acc_r − δ·min_h acc_h`` (:func:`performance_weights`).
* the one-standard-error selection (Hastie, Tibshirani & Friedman, *Elements of Statistical
  Learning*, §7.10): keep a reference single kernel unless another beats it on held-out data by
  more than ``single_margin`` standard errors of the paired difference, then keep that kernel
  unless a fused one beats it by more than ``margin`` (:func:`one_se_choice`).

The centred alignment itself and the simplex-clipped ``align`` weights are in
:mod:`rgbdpose.regression.weighting.closed_form`.
"""

from __future__ import annotations

import itertools
import math
import warnings
from typing import Sequence

import torch
from torch import Tensor

from rgbdpose.regression.validation import check_kernels_and_targets, working_dtype

__all__ = ["center_kernel", "nonneg_quadratic_min", "alignf_weights", "heldout_alignment_weights",
           "performance_weights", "one_se_choice", "HELDOUT_SCORED"]


def center_kernel(K: Tensor) -> Tensor:
    """``HKH`` with ``H = I − 11ᵀ/n`` (Cortes et al. 2012, eq. 1), without forming H: the row and
    column means are subtracted and the grand mean added back."""
    return K - K.mean(0, keepdim=True) - K.mean(1, keepdim=True) + K.mean()


def nonneg_quadratic_min(M: Tensor, a: Tensor) -> Tensor:
    """``argmin_{v ≥ 0} vᵀMv − 2vᵀa`` for a small symmetric positive semi-definite ``M`` ``(P, P)``.

    Exact: the optimum satisfies the KKT conditions on one support S (``M_SS v_S = a_S``, ``v_S ≥ 0``,
    and ``(Mv − a)_j ≥ 0`` off S), so every support of the P ≤ 12 kernels is tried and the feasible
    one of least objective kept. A singular ``M_SS`` is solved in the least-squares sense.

    Example:
        >>> nonneg_quadratic_min(torch.eye(2, dtype=torch.float64), torch.tensor([1.0, -1.0], dtype=torch.float64))
        tensor([1., 0.], dtype=torch.float64)
    """
    P = a.numel()
    if M.shape != (P, P) or P > 12:
        raise ValueError(f"expected M of shape ({P}, {P}) for at most 12 kernels, got {tuple(M.shape)}")
    best, best_obj = torch.zeros_like(a), 0.0  # v = 0 is always feasible, with objective 0
    scale = float(M.diagonal().abs().max().clamp_min(1e-300))
    for size in range(1, P + 1):
        for support in itertools.combinations(range(P), size):
            S = list(support)
            v_S = torch.linalg.lstsq(M[S][:, S], a[S].unsqueeze(-1)).solution.squeeze(-1)
            if bool((v_S < 0).any()):
                continue
            v = torch.zeros_like(a)
            v[S] = v_S
            obj = float(v @ M @ v - 2 * v @ a)
            if obj < best_obj - 1e-12 * scale * max(1.0, float(v.abs().max()) ** 2):
                best, best_obj = v, obj
    return best


def alignf_weights(kernels: Sequence[Tensor], targets: Tensor) -> Tensor:
    """``alignf`` weights (Cortes, Mohri & Rostamizadeh 2012, Proposition 9), on the simplex.

    Args:
        kernels: P kernels ``(n, n)``.
        targets: ``(n, 2)`` unit-circle targets V; the target kernel is ``VVᵀ``.

    Returns:
        ``(P,)`` weights summing to 1; uniform (with a warning) when no kernel is positively
        aligned with the targets (``v* = 0``).

    Example:
        >>> V = torch.tensor([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]], dtype=torch.float64)
        >>> alignf_weights([V @ V.T, torch.eye(3, dtype=torch.float64)], V)
        tensor([1., 0.], dtype=torch.float64)
    """
    ks, V = check_kernels_and_targets(kernels, targets)
    dt = working_dtype(ks[0])
    Y = V.to(dt) @ V.to(dt).T
    C = torch.stack([center_kernel(k.to(dt)).reshape(-1) for k in ks])  # (P, n²)
    M = C @ C.T
    a = C @ Y.reshape(-1)  # ⟨Kᶜ, Y⟩ = ⟨Kᶜ, Yᶜ⟩: H is idempotent
    v = nonneg_quadratic_min(M, a)
    total = v.sum()
    if not bool(total > 0):
        warnings.warn(f"no kernel is positively aligned with the targets (a = {a.tolist()}); using uniform "
                      "kernel weights", RuntimeWarning, stacklevel=2)
        return torch.full((len(ks),), 1.0 / len(ks), dtype=dt, device=ks[0].device)
    return v / total


#: The alignment weightings that can be scored on held-out rows (``regression.weight_rows=heldout``).
HELDOUT_SCORED = ("f-measure", "centered-alignment", "alignf")


def heldout_alignment_weights(name: str, blocks: Sequence[tuple[Sequence[Tensor], Tensor]]) -> Tensor:
    """An alignment weighting scored on held-out rows instead of the in-sample training kernel.

    Each block is one fold: its P held-out-versus-training kernels ``(q, p)`` (rows embedded like a
    test image) and the target block ``V_ho V_trᵀ`` ``(q, p)``. Inner products are summed over the
    blocks, so one square block ``(K, VVᵀ)`` gives the in-sample weights back. Centring a block is
    ``H_q K H_p``: a cross kernel is centred on each side by its own rows' and columns' means.

    Args:
        name: one of ``HELDOUT_SCORED``: ``f-measure`` (uncentred alignment, clipped at 0),
            ``centered-alignment`` (Cortes et al.'s ``align``) or ``alignf``.
        blocks: ``[(kernels, target)]`` per fold.

    Returns:
        ``(P,)`` weights summing to 1 (uniform, with a warning, when no kernel is aligned).
    """
    if name not in HELDOUT_SCORED:
        raise ValueError(f"expected a weighting in {HELDOUT_SCORED}, got {name!r}")
    centred = name != "f-measure"
    prep = (lambda k: center_kernel(k.to(torch.float64))) if centred else (lambda k: k.to(torch.float64))
    P = len(blocks[0][0])
    M = torch.zeros(P, P, dtype=torch.float64)
    a = torch.zeros(P, dtype=torch.float64)
    yy = torch.zeros((), dtype=torch.float64)
    for ks, Y in blocks:
        C = torch.stack([prep(k).reshape(-1) for k in ks]).cpu()
        y = prep(Y).reshape(-1).cpu()
        M, a, yy = M + C @ C.T, a + C @ y, yy + y @ y
    if name == "alignf":
        v = nonneg_quadratic_min(M, a)
    else:  # per-kernel alignment ⟨K, Y⟩ / (‖K‖ ‖Y‖), clipped at 0
        v = (a / (M.diagonal().sqrt() * yy.sqrt()).clamp_min(1e-300)).clamp_min(0.0)
    total = v.sum()
    if not bool(total > 0):
        warnings.warn(f"no kernel is positively aligned with the held-out targets (a = {a.tolist()}); using "
                      "uniform kernel weights", RuntimeWarning, stacklevel=2)
        return torch.full((P,), 1.0 / P, dtype=torch.float64)
    return v / total


def performance_weights(accuracy: Tensor, delta: float = 0.0) -> Tensor:
    """PWMK weights ``μ_r = (acc_r − δ m) / Σ_h (acc_h − δ m)``, ``m = min_h acc_h`` (Tanabe et al. 2008).

    ``δ = 0`` weights each kernel by its accuracy (MKLpy's default); ``δ = 1`` gives the least
    accurate kernel weight 0 (for two kernels: the better one alone).

    Args:
        accuracy: ``(P,)`` held-out accuracies in [0, 1] (here pose accuracy, 1 − Δθ/180).
        delta: δ in [0, 1].

    Example:
        >>> performance_weights(torch.tensor([0.8, 0.6]), 0.5)
        tensor([0.6250, 0.3750])
    """
    if not 0.0 <= float(delta) <= 1.0:
        raise ValueError(f"expected delta in [0, 1], got {delta!r}")
    if accuracy.ndim != 1 or not bool(torch.isfinite(accuracy).all()) or bool((accuracy < 0).any()):
        raise ValueError(f"expected accuracy as a 1-D tensor of finite values >= 0, got {accuracy.tolist()}")
    w = accuracy - delta * accuracy.min()
    total = w.sum()
    if not bool(total > 0):  # every kernel equally accurate under δ = 1
        return torch.full_like(accuracy, 1.0 / accuracy.numel())
    return w / total


def _paired(errors: Tensor, a: int, b: int) -> tuple[float, float]:
    """Mean and standard error of ``errors[b] − errors[a]`` (> 0 where ``a`` is better)."""
    d = errors[b] - errors[a]
    n = d.numel()
    return float(d.mean()), (float(d.std(correction=1) / math.sqrt(n)) if n > 1 else float("inf"))


def one_se_choice(errors: Tensor, fused: int, singles: Sequence[int], margin: float,
                  single_margin: float = 0.0) -> tuple[int, dict]:
    """The one-standard-error rule between a reference single kernel and a fused one.

    Two steps, each a paired comparison on the same held-out images (the one-standard-error rule of
    Hastie, Tibshirani & Friedman, *Elements of Statistical Learning* §7.10, applied to weightings):

    1. The reference single kernel is ``singles[0]``, unless another single kernel's mean error is
       lower by more than ``single_margin`` standard errors of the paired difference (then the
       lowest of those). ``single_margin = 0`` takes the single kernel of least mean error.
    2. The fused candidate replaces the reference only when its mean error is lower by more than
       ``margin`` standard errors (1: the single kernel unless fusion clearly wins; 0: the lower
       mean error; −1: the fused kernel unless the single one clearly wins).

    Args:
        errors: ``(C, n)`` held-out error of each candidate on each held-out image.
        fused: the row of the fused candidate.
        singles: the rows of the single-kernel candidates, the reference first.
        margin: step 2's margin, in standard errors.
        single_margin: step 1's margin, in standard errors.

    Returns:
        The chosen row, and ``{"gain": mean difference reference − fused, "se": its standard
        error, "single": the reference's row}``.

    Example:
        >>> e = torch.tensor([[10.0, 12.0, 11.0], [50.0, 60.0, 55.0], [9.0, 11.5, 10.0]])
        >>> one_se_choice(e, fused=2, singles=[0, 1], margin=1.0)[0]
        2
        >>> one_se_choice(e, fused=2, singles=[0, 1], margin=10.0)[0]
        0
        >>> one_se_choice(e, fused=2, singles=[1, 0], margin=10.0, single_margin=1.0)[0]  # 0 beats 1 clearly
        0
    """
    for name, m in (("margin", margin), ("single_margin", single_margin)):
        if not math.isfinite(m):
            raise ValueError(f"expected {name} as a finite number, got {m!r}")
    better = []
    for c in singles[1:]:
        gain, se = _paired(errors, c, singles[0])
        if gain > (single_margin * se if single_margin else 0.0):  # 0 · inf SE (one image) is no margin
            better.append(c)
    single = min(better, key=lambda c: float(errors[c].mean())) if better else singles[0]
    gain, se = _paired(errors, fused, single)
    chosen = fused if gain > margin * se else single
    return chosen, {"gain": gain, "se": se, "single": single}
