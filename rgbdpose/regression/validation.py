"""Argument checks shared by the ridge solvers, the estimators and the kernel weightings.

Every check raises with the argument's name in the message (``expected K_test_train of shape
(m, 6), got (2, 5)``), so a caller several layers up can tell which input was wrong. The
working dtype is decided here too, so the solvers and the weightings agree on it.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import Tensor

__all__ = [
    "check_matrix",
    "check_targets",
    "check_kernels",
    "check_kernels_and_targets",
    "check_alpha",
    "check_groups",
    "as_columns",
    "working_dtype",
]


def _finite_floating(x: Tensor, name: str) -> Tensor:
    if not x.is_floating_point():
        raise TypeError(f"expected {name} of a floating dtype, got {x.dtype}")
    if not torch.isfinite(x).all():
        raise ValueError(f"expected finite values in {name}, got NaN or inf")
    return x


def check_matrix(K: Any, name: str, square: bool = True) -> Tensor:
    """``K`` itself after checking it is a finite floating 2-D tensor (square if asked)."""
    if not isinstance(K, Tensor):
        raise TypeError(f"expected {name} to be a torch.Tensor, got {type(K).__name__}")
    if K.ndim != 2:
        raise ValueError(f"expected {name} of shape {'(n, n)' if square else '(m, n)'}, got {tuple(K.shape)}")
    if square and K.shape[0] != K.shape[1]:
        raise ValueError(f"expected {name} to be square (n, n), got {tuple(K.shape)}")
    return _finite_floating(K, name)


def check_targets(V: Any, n: int, name: str = "V", columns: str = "t") -> Tensor:
    """``V`` itself after checking it is a finite floating ``(n, columns)`` tensor.

    ``columns`` only words the message: ``"2"`` where unit-circle targets are meant.
    """
    if not isinstance(V, Tensor):
        raise TypeError(f"expected {name} to be a torch.Tensor, got {type(V).__name__}")
    if V.ndim != 2 or V.shape[0] != n:
        raise ValueError(f"expected {name} of shape ({n}, {columns}), got {tuple(V.shape)}")
    return _finite_floating(V, name)


def check_kernels(kernels: Any, name: str = "kernels", square: bool = True) -> list[Tensor]:
    """P kernels of one shape, given as a list or a ``(P, m, n)`` tensor, as a list."""
    if isinstance(kernels, Tensor):
        if kernels.ndim != 3:
            raise ValueError(
                f"expected {name} as a list of (n, n) tensors or a (P, n, n) tensor, got shape {tuple(kernels.shape)}"
            )
        kernels = list(kernels.unbind(0))
    if not isinstance(kernels, (list, tuple)) or len(kernels) == 0:
        raise TypeError(f"expected {name} as a non-empty list of kernel tensors, got {type(kernels).__name__}")
    out = [check_matrix(k, f"{name}[{i}]", square=square) for i, k in enumerate(kernels)]
    for i, k in enumerate(out):
        if k.shape != out[0].shape:
            raise ValueError(
                f"expected all {name} to share the shape of {name}[0] {tuple(out[0].shape)}, "
                f"got {tuple(k.shape)} for {name}[{i}]"
            )
    return out


def check_kernels_and_targets(kernels: Any, targets: Any) -> tuple[list[Tensor], Tensor]:
    """P square kernels of one shape and their ``(n, 2)`` targets, as the weightings take them.

    1-D targets are taken as one column.
    """
    ks = check_kernels(kernels)
    V = check_targets(as_columns(targets)[0], ks[0].shape[0], name="targets", columns="2")
    return ks, V


def check_alpha(alpha: Any, ref: Tensor, positive: bool = False) -> Tensor:
    """λ as a 0-d tensor in ``ref``'s dtype and device; a tensor λ keeps its graph.

    ``positive`` asks for λ > 0 (the leave-one-out formula divides by it), else λ >= 0.
    """
    if isinstance(alpha, Tensor):
        if alpha.numel() != 1:
            raise ValueError(f"expected alpha to be a scalar, got shape {tuple(alpha.shape)}")
        a = alpha.reshape(()).to(dtype=ref.dtype, device=ref.device)
        value = float(a.detach())
    elif isinstance(alpha, (int, float)) and not isinstance(alpha, bool):
        value = float(alpha)
        a = torch.tensor(value, dtype=ref.dtype, device=ref.device)
    else:
        raise TypeError(f"expected alpha to be a float or a scalar tensor, got {type(alpha).__name__}")
    if not math.isfinite(value):
        raise ValueError(f"expected a finite alpha, got {value}")
    if positive and value <= 0:
        raise ValueError(f"expected alpha > 0 (the leave-one-out formula divides by λ), got {value}")
    if value < 0:
        raise ValueError(f"expected alpha >= 0, got {value}")
    return a


def check_groups(groups: Any, n: int) -> Tensor:
    """``(n,)`` integer group labels (a list, or a tensor of integral values) as a tensor."""
    if isinstance(groups, Tensor):
        g = groups.detach().cpu()
    else:
        try:
            g = torch.as_tensor(groups)
        except (TypeError, ValueError, RuntimeError) as err:
            raise TypeError(
                f"expected groups as a sequence of n={n} integer labels, got {type(groups).__name__}"
            ) from err
    if g.ndim != 1 or g.shape[0] != n:
        raise ValueError(f"expected groups of shape ({n},), got {tuple(g.shape)}")
    if g.is_floating_point() or g.is_complex():
        if not torch.equal(g, g.round()):
            raise TypeError(f"expected integer group labels, got dtype {g.dtype}")
        g = g.long()
    return g


def as_columns(V: Any) -> tuple[Any, bool]:
    """``(n,)`` targets as ``(n, 1)``, and whether they were 1-D; anything else unchanged."""
    if isinstance(V, Tensor) and V.ndim == 1:
        return V.unsqueeze(-1), True
    return V, False


def working_dtype(ref: Tensor, dtype: torch.dtype | None = None) -> torch.dtype:
    """The dtype of the linear algebra: ``dtype`` when given, else float64 on the CPU.

    On the CPU float64 costs little and keeps the solves of near-singular kernels accurate;
    on an accelerator float64 is slow, so the input's float32 or float64 is kept (anything
    narrower is raised to float32).
    """
    if dtype is not None:
        return dtype
    if ref.device.type == "cpu":
        return torch.float64
    return ref.dtype if ref.dtype in (torch.float32, torch.float64) else torch.float32
