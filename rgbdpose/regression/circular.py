"""Pose angles on the unit circle: the regression targets and their decoding.

The pose is regressed as the point v = (cos θ, sin θ) on the unit circle and decoded by
θ̂ = atan2(v̂₂, v̂₁) (docs/method.md §1, [recon]). A regressed v̂ need not have unit norm;
atan2 only uses its direction.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

__all__ = ["angles_to_targets", "targets_to_angles"]


def _as_float_tensor(x: Any, name: str) -> Tensor:
    """A floating tensor: tensors keep a floating dtype (ints become float64); anything else float64."""
    if isinstance(x, Tensor):
        t = x
    else:
        try:
            t = torch.as_tensor(x, dtype=torch.float64)
        except (TypeError, ValueError, RuntimeError) as err:
            raise TypeError(
                f"expected {name} as a tensor, array or sequence of numbers, got {type(x).__name__}"
            ) from err
    if t.dtype == torch.bool or t.is_complex():
        raise TypeError(f"expected {name} of a real dtype, got {t.dtype}")
    if not t.is_floating_point():
        t = t.to(torch.float64)
    return t


def angles_to_targets(deg: Any) -> Tensor:
    """Maps pose angles in degrees to unit-circle regression targets.

    Args:
        deg: angles in degrees, shape `(n,)` (a tensor, array or sequence; any real range).
            Arrays and sequences become float64.

    Returns:
        Targets `V = (cos θ, sin θ)` of shape `(n, 2)`, in a floating input tensor's dtype
        (float64 otherwise) and on its device.

    Example:
        >>> angles_to_targets([0.0, 90.0, 180.0]).round(decimals=6)
        tensor([[ 1.,  0.],
                [ 0.,  1.],
                [-1.,  0.]], dtype=torch.float64)
    """
    t = _as_float_tensor(deg, "deg")
    if t.ndim != 1:
        raise ValueError(f"expected deg of shape (n,), got {tuple(t.shape)}")
    if not torch.isfinite(t).all():
        raise ValueError("expected finite angles in deg, got NaN or inf")
    rad = torch.deg2rad(t)
    return torch.stack([torch.cos(rad), torch.sin(rad)], dim=-1)


def targets_to_angles(V: Tensor) -> Tensor:
    """Decodes unit-circle vectors (or any 2-vectors) into angles in degrees.

    Args:
        V: predicted targets of shape `(n, 2)`, columns (cos, sin).

    Returns:
        Angles θ̂ = atan2(V[:, 1], V[:, 0]) in degrees, in [0, 360), shape `(n,)`.

    Example:
        >>> targets_to_angles(torch.tensor([[0.0, -2.0]]))
        tensor([270.])
    """
    t = _as_float_tensor(V, "V")
    if t.ndim != 2 or t.shape[-1] != 2:
        raise ValueError(f"expected V of shape (n, 2), got {tuple(t.shape)}")
    deg = torch.rad2deg(torch.atan2(t[:, 1], t[:, 0]))
    deg = torch.remainder(deg, 360.0)
    # remainder of a tiny negative angle rounds to exactly 360.0; fold it back to 0.
    return torch.where(deg >= 360.0, deg - 360.0, deg)

