"""The objectives and the ranges of learned kernel hyperparameters (issue 31, docs/learning.md).

* :func:`heldout_loss`: the held-out loss of kernel ridge from its residuals (MSE, or the cosine
  loss that, like the pose error, depends on the direction of a prediction only).
* :func:`marginal_likelihood_loss`: the Gaussian-process evidence of the training targets.
* :data:`LEARNED_RANGES` and :class:`BoundedLog`: where a learned λ or bandwidth may go, and the
  smooth map that keeps it there.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = ["LEARNED_RANGES", "EDGE_FRACTION", "BoundedLog", "marginal_likelihood_loss", "heldout_loss"]


#: The ranges a bounded learned value stays in (``regression.learned.bounded``), and why:
#:
#: * ``alpha_rel``: λ relative to the mean diagonal of the fused training kernel at the start,
#:   1e-4 ... 10, the range of the λ grid every grid-searched method chooses from
#:   (``DEFAULT_ALPHA_GRID``). Below it the ridge interpolates the training targets (the
#:   effective degrees of freedom approach n, and the held-out loss of near-duplicate turntable
#:   frames rewards that); above it every prediction shrinks towards the mean kernel row.
#: * ``scale``: a bandwidth as a multiple of its median heuristic, 1/4 ... 4, the kernel stage's
#:   scale grid. At a scale s the kernel's value at the median distance is exp(−1/(2 s²)):
#:   3.4e-4 at 1/4 (most pairs carry nothing: the kernel tends to the identity, an
#:   interpolator) and 0.969 at 4 (within 3 % of constant over half the pairs: the
#:   near-quadratic regime 1 − d²/2σ², where λ, η and σ trade off along a flat valley).
LEARNED_RANGES = {"alpha_rel": (1e-4, 10.0), "scale": (0.25, 4.0)}

#: A bounded value this close to an end of its range (as a fraction of the log-range) is
#: reported on an edge: not a choice.
EDGE_FRACTION = 0.01


class BoundedLog:
    """A positive value kept in ``[lo, hi]``: ``log x = log lo + (log hi − log lo)·sigmoid(u)``.

    Smooth and monotone in the free parameter ``u``, so gradient descent on ``u`` never leaves
    the range; the value's gradient vanishes only at the ends (where it is reported on an edge).
    A start outside the range is clamped to just inside it.
    """

    def __init__(self, lo: float, hi: float):
        if not (0 < lo < hi and math.isfinite(hi)):
            raise ValueError(f"expected 0 < lo < hi < inf, got lo={lo!r}, hi={hi!r}")
        self.lo, self.hi = math.log(lo), math.log(hi)

    def free(self, x: float) -> float:
        """The ``u`` of a value ``x`` (clamped to 1e-6 of the log-range inside it)."""
        t = (math.log(x) - self.lo) / (self.hi - self.lo)
        t = min(1 - 1e-6, max(1e-6, t))
        return math.log(t / (1 - t))

    def value(self, u: Tensor) -> Tensor:
        return torch.exp(self.lo + (self.hi - self.lo) * torch.sigmoid(u))

    def on_edge(self, x: float) -> bool:
        t = (math.log(x) - self.lo) / (self.hi - self.lo)
        return t <= EDGE_FRACTION or t >= 1 - EDGE_FRACTION


def marginal_likelihood_loss(K: Tensor, V: Tensor, alpha) -> Tensor:
    """The negative log marginal likelihood per target value of a Gaussian process, differentiable.

    The targets' columns are independent outputs with covariance c·(K + λI) and a constant mean
    (the training mean, subtracted); the output scale c takes its maximum-likelihood value
    c* = tr(Yᵀ(K + λI)⁻¹Y) / (n t) in closed form, so the value depends on the kernel's shape
    and on λ relative to it, not on the kernel's magnitude (Rasmussen & Williams 2006, eq. 2.30
    and §5.4.1, with c profiled out). Through a Cholesky factor; a factor that fails raises
    ``torch.linalg.LinAlgError``.

    Returns:
        ``−log p(Y) / (n t)`` at c*: ½ log(2π c*) + ½ + log|K + λI| / (2n).
    """
    Y = V.to(torch.float64)
    Y = Y - Y.mean(0, keepdim=True)
    n, t = Y.shape
    A = K.to(torch.float64) + alpha * torch.eye(n, dtype=torch.float64, device=K.device)
    L, info = torch.linalg.cholesky_ex(0.5 * (A + A.T))
    if int(info) != 0:
        raise torch.linalg.LinAlgError(f"marginal likelihood: K + λI is not positive definite (λ = {float(alpha):.3g})")
    Z = torch.cholesky_solve(Y, L)
    c = (Y * Z).sum() / (n * t)
    logdet = 2.0 * torch.log(torch.diagonal(L)).sum()
    return 0.5 * torch.log(2 * math.pi * c) + 0.5 + logdet / (2 * n)


def heldout_loss(residuals: Tensor, V: Tensor, loss: str = "mse") -> Tensor:
    """The held-out objective from residuals ``v_i − v̂_i`` of unit-circle targets ``V``.

    * ``"mse"``: mean_i ‖v_i − v̂_i‖².
    * ``"cosine"``: mean_i (1 − cos ∠(v̂_i, v_i)) = mean_i (1 − v̂_i·v_i / ‖v̂_i‖), which, like the
      pose error, depends on the direction of v̂ only: a ridge that shrinks its predictions
      (a large λ) pays for it in the MSE but not in the angle.
    """
    if loss == "mse":
        return residuals.pow(2).sum(-1).mean()
    if loss == "cosine":
        pred = V.to(residuals.dtype) - residuals
        eps = torch.finfo(pred.dtype).tiny ** 0.5
        # ‖v̂‖ with a finite gradient where v̂ = 0 (a held-out image whose kernel row underflowed
        # at a small bandwidth): the norm's own backward is 0/0 there, NaN even behind a clamp.
        # Such rows go through the norm as ones and take the floor; the other rows' values are
        # the norm's, to the bit.
        zero = (pred == 0).all(-1)
        safe = torch.where(zero[..., None], torch.ones((), dtype=pred.dtype, device=pred.device), pred)
        norm = torch.where(zero, torch.full((), eps, dtype=pred.dtype, device=pred.device), safe.norm(dim=-1)).clamp_min(eps)
        return (1.0 - (pred * V.to(pred.dtype)).sum(-1) / norm).mean()
    raise ValueError(f"expected loss 'mse' or 'cosine', got {loss!r}")
