"""The RBF kernel with one bandwidth per dimension (ARD), for the depth branch of learned kernels.

``G_ab = exp(-1/2 sum_c (z_ac - z_bc)^2 / sigma_c^2)``: automatic relevance determination
(Neal 1996, "Bayesian Learning for Neural Networks"; Rasmussen & Williams 2006, "Gaussian
Processes for Machine Learning", eq. 5.2). A large ``sigma_c`` makes dimension ``c`` irrelevant;
with all ``sigma_c = s`` it is :func:`rgbdpose.kernels.rbf_kernel` at ``s``. The visual
counterpart (a set kernel) is :func:`rgbdpose.kernels.exact_set_kernel_ard`.

Plain autograd is enough here: one ``(A, B)`` distance matrix per call, no pair blocks.
"""

from __future__ import annotations

import torch
from torch import Tensor

from rgbdpose.distances import scaled_sq_dist

__all__ = ["ard_rbf_kernel", "scaled_sq_dist"]


def ard_rbf_kernel(za: Tensor, zb: Tensor, sigmas) -> Tensor:
    """RBF kernel with a bandwidth per dimension, differentiable in ``za``, ``zb`` and ``sigmas``.

    Args:
        za: ``(A, d)`` floating.
        zb: ``(B, d)``, the same dtype and device; may be ``za`` itself.
        sigmas: ``(d,)`` positive bandwidths (a tensor, learnable if it requires grad, or floats).

    Returns:
        ``(A, B)`` in ``za``'s dtype.

    Example:
        >>> z = torch.randn(4, 3, dtype=torch.float64)
        >>> ard_rbf_kernel(z, z, torch.ones(3, dtype=torch.float64)).diagonal()
        tensor([1., 1., 1., 1.], dtype=torch.float64)
    """
    for name, z in (("za", za), ("zb", zb)):
        if not isinstance(z, Tensor) or z.dim() != 2 or not z.dtype.is_floating_point:
            got = f"{z.dtype} {tuple(z.shape)}" if isinstance(z, Tensor) else type(z).__name__
            raise ValueError(f"expected {name} as a floating tensor of shape (N, d), got {got}")
    if za.shape[1] != zb.shape[1] or za.dtype != zb.dtype:
        raise ValueError(f"expected za and zb of one dtype and d, got {za.dtype} {za.shape[1]} and {zb.dtype} {zb.shape[1]}")
    s = sigmas if isinstance(sigmas, Tensor) else torch.as_tensor(sigmas, dtype=za.dtype)
    if s.dim() != 1 or s.shape[0] != za.shape[1]:
        raise ValueError(f"expected sigmas of shape ({za.shape[1]},), got {tuple(s.shape)}")
    if not bool(torch.isfinite(s).all()) or not bool((s > 0).all()):
        raise ValueError(f"expected positive finite sigmas, got {s.tolist()}")
    s = s.to(dtype=za.dtype, device=za.device)
    a = za / s
    b = a if zb is za else zb / s
    return torch.exp(-0.5 * scaled_sq_dist(a, b))
