"""The weighted sum of kernels, ``K = Σ_m η_m K_m`` (paper eq. 4), written once for every method.

Every place that fuses kernels calls one of these: the estimators' fit and predict
(:mod:`rgbdpose.regression.ridge.solve.fits`), the held-out paths of the weightings and searches
(:mod:`rgbdpose.regression.weighting.weightings`), learned MKL's objective, the ARD and depth-branch
objectives and their refits. As in gpytorch's additive kernel, the sum is one function (and one
small module, :class:`WeightedKernelSum`, for η on the simplex as a parameter).

* :func:`weighted_sum`: the sum, differentiable in both, without argument checks (inner loops).
* :func:`combine_kernels`: the same with the checks, for callers outside the stage.
* :func:`fold_sums`: the sum on each held-out fold's training and held-out blocks.
* :func:`combined_mean_diag`: the mean diagonal of the sum from the kernels' diagonals.
* :func:`simplex_logits` and :class:`WeightedKernelSum`: η = softmax(logits) on the simplex.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import Tensor, nn

from rgbdpose.regression.validation import check_kernels

__all__ = ["weighted_sum", "combine_kernels", "fold_sums", "combined_mean_diag", "simplex_logits",
           "WeightedKernelSum"]


def weighted_sum(kernels: Sequence[Tensor], weights: Tensor) -> Tensor:
    """``Σ_m η_m K_m`` without :func:`combine_kernels`' argument checks, for the inner loops of a
    search (thousands of candidates on kernels the stage has checked once; the finiteness
    checks alone were a fifth of MKL-M's grid search at 600 images). Differentiable in both."""
    w = weights.to(dtype=kernels[0].dtype, device=kernels[0].device)
    out = w[0] * kernels[0]
    for m in range(1, len(kernels)):
        out = out + w[m] * kernels[m]
    return out


def fold_sums(pairs, weights: Tensor) -> list:
    """Per fold ``(tr, ho, Σ η K_tr, Σ η K_ho)`` of per-fold ``(tr, ho, [K_tr, ...], [K_ho, ...])``."""
    w = weights.to(torch.float64)
    return [(tr, ho, weighted_sum(ktr, w.to(ktr[0])), weighted_sum(kho, w.to(kho[0]))) for tr, ho, ktr, kho in pairs]


def combined_mean_diag(K: Tensor, G: Tensor, w: Tensor) -> float:
    """``mean(diag(w[0] K + w[1] G))`` from the two diagonals alone (the same values: the sum is
    elementwise), floored at 1e-12 (the scale a relative λ multiplies)."""
    return float(weighted_sum([torch.diagonal(K), torch.diagonal(G)], w.to(K.dtype)).mean().clamp_min(1e-12))


def combine_kernels(kernels: Sequence[Tensor] | Tensor, weights: Tensor) -> Tensor:
    """Weighted kernel sum ``K = Σ_m η_m K_m`` (paper eq. 4). Differentiable in both.

    Works for training `(n, n)` and test-train `(m, n)` kernels alike.

    Args:
        kernels: P kernels of one shape `(m, n)`, or a `(P, m, n)` tensor.
        weights: `(P,)` weights.

    Returns:
        `(m, n)` combined kernel, in the kernels' dtype and device.
    """
    ks = check_kernels(kernels, square=False)
    if not isinstance(weights, Tensor):
        raise TypeError(f"expected weights to be a torch.Tensor, got {type(weights).__name__}")
    if weights.ndim != 1 or weights.shape[0] != len(ks):
        raise ValueError(f"expected weights of shape ({len(ks)},), got {tuple(weights.shape)}")
    if not torch.isfinite(weights).all():
        raise ValueError("expected finite weights, got NaN or inf")
    return weighted_sum(ks, weights)


def simplex_logits(weights: Tensor, n_kernels: int) -> Tensor:
    """Logits whose softmax is ``weights / Σ weights``, for ``n_kernels`` non-negative weights.

    softmax(log w) = w / Σw; the floor of 1e-6 keeps a zero weight finite, and so trainable.

    Example:
        >>> torch.softmax(simplex_logits(torch.tensor([1.0, 3.0]), 2), 0)
        tensor([0.2500, 0.7500])
    """
    if weights.shape != (n_kernels,) or not bool(torch.isfinite(weights).all()) or bool((weights < 0).any()):
        raise ValueError(f"expected init_weights as {n_kernels} finite non-negative values, got {weights.tolist()}")
    return torch.log(weights.clamp_min(1e-6))


class WeightedKernelSum(nn.Module):
    """``K = Σ_m η_m K_m`` with η = softmax(``raw_weights``) on the simplex.

    The raw parameter is unconstrained (gpytorch style). η is kept on the simplex because a
    common scale of η would trade against the ridge λ (docs/regression.md "Learned weights").

    Args:
        n_kernels: P.
        init_weights: optional `(P,)` positive initial weights (uniform when ``None``).

    Example:
        >>> m = WeightedKernelSum(2)
        >>> m.weights
        tensor([0.5000, 0.5000], grad_fn=<SoftmaxBackward0>)
        >>> m([torch.eye(2), torch.ones(2, 2)]).detach()
        tensor([[1.0000, 0.5000],
                [0.5000, 1.0000]])
    """

    def __init__(self, n_kernels: int, init_weights: Tensor | None = None) -> None:
        super().__init__()
        if not isinstance(n_kernels, int) or isinstance(n_kernels, bool) or n_kernels < 1:
            raise ValueError(f"expected n_kernels as a positive int, got {n_kernels!r}")
        if init_weights is None:
            raw = torch.zeros(n_kernels)
        else:
            raw = simplex_logits(torch.as_tensor(init_weights, dtype=torch.get_default_dtype()), n_kernels)
        self.raw_weights = nn.Parameter(raw)

    @property
    def weights(self) -> Tensor:
        """η on the simplex, shape `(P,)`."""
        return torch.softmax(self.raw_weights, dim=0)

    def forward(self, kernels: Sequence[Tensor] | Tensor) -> Tensor:
        """Combines P kernels of one shape `(m, n)` into one `(m, n)` kernel."""
        return combine_kernels(kernels, self.weights)
