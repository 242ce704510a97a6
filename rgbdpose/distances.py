"""Squared Euclidean distances between rows, shared by the embeddings, the kernels and the regressors.

A root helper (it knows only torch), so that every layer reads the same function and none has to
import it from a layer above its own.
"""

from __future__ import annotations

from torch import Tensor

__all__ = ["scaled_sq_dist"]


def scaled_sq_dist(za: Tensor, zb: Tensor) -> Tensor:
    """``(A, B)`` squared distances of the rows, by the expansion ``|a|^2 + |b|^2 - 2 a.b``.

    The rows are taken as given (already divided by their bandwidths where a kernel needs it).
    Clamped at 0 (rounding can make the expansion slightly negative; the true value is >= 0, so
    a zero gradient below 0 is the gradient of the exact function there). Never ``(A, B, d)``.

    Example:
        >>> import torch
        >>> scaled_sq_dist(torch.tensor([[0.0, 0.0]]), torch.tensor([[3.0, 4.0]]))
        tensor([[25.]])
    """
    d2 = za.square().sum(-1)[:, None] + zb.square().sum(-1)[None, :] - 2.0 * za @ zb.T
    return d2.clamp_min(0.0)
