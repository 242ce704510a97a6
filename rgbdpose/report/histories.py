"""A learned-MKL history as arrays, and the names of its weights: what the charts and TensorBoard
both read (kept apart from ``charts`` so that TensorBoard logging does not import matplotlib)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

__all__ = ["history_arrays", "weight_names"]


def weight_names(k: int, kernel_names: Sequence[str]) -> list[str]:
    """``kernel_names`` when there are ``k`` of them, else ``"0"`` … ``"k-1"``."""
    names = list(kernel_names)
    return names if len(names) == k else [str(j) for j in range(k)]


def history_arrays(history: Mapping[str, Any]) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Validate a learned-MKL history; return loss (S,) and weights (S, K), either may be None."""
    if not isinstance(history, Mapping):
        raise TypeError(f"expected history as a dict with 'loss' and/or 'weights', got {type(history).__name__}")
    loss = history.get("loss")
    weights = history.get("weights")
    if loss is None and weights is None:
        raise ValueError(f"expected history with 'loss' and/or 'weights', got keys {list(history)}")
    if loss is not None:
        if isinstance(loss, torch.Tensor):
            loss = loss.detach().cpu().double().numpy()
        loss = np.asarray(loss, dtype=np.float64).reshape(-1)
        if loss.size == 0:
            raise ValueError("expected a non-empty history['loss'], got an empty one")
    if weights is not None:
        if isinstance(weights, torch.Tensor):
            weights = weights.detach().cpu().double().numpy()
        weights = np.asarray(weights, dtype=np.float64)
        if weights.ndim == 1:
            weights = weights[:, None]
        if weights.ndim != 2 or weights.shape[0] == 0:
            raise ValueError(
                f"expected history['weights'] of shape (steps, K), got {tuple(weights.shape)}"
            )
    return loss, weights
