"""Random Fourier features of the RBF kernel, and the mean-map set kernel built on them.

The exact mean-map set kernel compares every local feature of one image with every local
feature of the other: O(n^2 K^2 d) for n images of K features. With an explicit feature map
``phi`` such that ``phi(x) . phi(y) ~ exp(-||x - y||^2 / 2 sigma^2)``, the kernel mean
embedding of an image is one vector, ``mu_a = mean_i phi(y_i^a)``, and the set kernel is
``K_ab ~ mu_a . mu_b``: O(n K d D) to embed plus O(n^2 D) for the Gram matrix (Muandet et
al., "Kernel mean embedding of distributions", 2017, section 3.4).

The map (Rahimi & Recht, "Random features for large-scale kernel machines", NIPS 2007; the
cos/sin pair form, which has lower variance than the random-phase form, as in Sutherland &
Schneider, UAI 2015):

    phi(x) = sqrt(1 / D') [cos(W x), sin(W x)],   W (D', d), D = 2 D'

with the rows of ``W`` drawn as orthogonal random features (Yu et al., "Orthogonal random
features", NIPS 2016): blocks of a uniformly random orthogonal matrix, each row scaled by the
norm of an independent standard Gaussian vector in R^d, then divided by sigma. Each row is
then marginally N(0, I / sigma^2) as the RBF's spectral density asks, and rows within a
block are orthogonal, which lowers the variance of the estimate.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from rgbdpose.profiling import stage

__all__ = ["orthogonal_frequencies", "rff_map", "rff_mean_map"]


def orthogonal_frequencies(
    dim: int, n_frequencies: int, sigma: float, seed: int = 0, dtype=torch.float64, device=None
) -> Tensor:
    """``(n_frequencies, dim)`` frequencies of the RBF kernel with bandwidth ``sigma``.

    Deterministic for a seed (drawn on the CPU, then moved), so a model can rebuild them.
    """
    if not (isinstance(dim, int) and dim >= 1 and isinstance(n_frequencies, int) and n_frequencies >= 1):
        raise ValueError(f"expected dim >= 1 and n_frequencies >= 1 as ints, got {dim!r} and {n_frequencies!r}")
    if not (float(sigma) > 0 and math.isfinite(float(sigma))):
        raise ValueError(f"expected sigma > 0, got {sigma!r}")
    g = torch.Generator().manual_seed(int(seed))
    blocks = []
    for _ in range(math.ceil(n_frequencies / dim)):
        q, r = torch.linalg.qr(torch.randn(dim, dim, generator=g, dtype=torch.float64))
        q = q * torch.sign(torch.diagonal(r))[None, :]  # Haar-distributed (sign-fixed QR)
        norms = torch.randn(dim, dim, generator=g, dtype=torch.float64).norm(dim=1)  # chi(dim)
        blocks.append(q.T * norms[:, None])
    w = torch.cat(blocks)[:n_frequencies] / float(sigma)
    return w.to(dtype=dtype, device=device)


def rff_map(z: Tensor, frequencies: Tensor) -> Tensor:
    """``(..., 2 D')`` features with ``rff_map(x) . rff_map(y) ~ exp(-||x - y||^2 / 2 sigma^2)``."""
    proj = z @ frequencies.T.to(z.dtype)
    scale = 1.0 / math.sqrt(frequencies.shape[0])
    if torch.is_grad_enabled() and proj.requires_grad:
        return torch.cat([torch.cos(proj), torch.sin(proj)], dim=-1) * scale
    # without autograd, cos and sin are written into their halves of the result and scaled in
    # place: the same values as the concatenation, without its copy (a fifth of the set kernel's time)
    out = proj.new_empty(*proj.shape[:-1], 2 * proj.shape[-1])
    d = proj.shape[-1]
    torch.cos(proj, out=out[..., :d])
    torch.sin(proj, out=out[..., d:])
    return out.mul_(scale)


@stage("set_kernel")
def rff_mean_map(y: Tensor, valid: Tensor, frequencies: Tensor, chunk: int = 64) -> Tensor:
    """Kernel mean embedding ``(A, 2 D')`` of each image's valid features ``y (A, K, d)``.

    An image without valid features maps to 0 (zero similarity to everything), as the exact
    set kernel gives. Images are processed ``chunk`` at a time to bound memory.
    """
    if y.dim() != 3 or valid.shape != y.shape[:2] or valid.dtype != torch.bool:
        raise ValueError(f"expected y (A, K, d) with a bool valid (A, K), got {tuple(y.shape)} and {tuple(valid.shape)}")
    if frequencies.dim() != 2 or frequencies.shape[1] != y.shape[2]:
        raise ValueError(f"expected frequencies (D', {y.shape[2]}), got {tuple(frequencies.shape)}")
    out = []
    for s in range(0, y.shape[0], chunk):
        yc, vc = y[s : s + chunk], valid[s : s + chunk]
        w = vc.to(y.dtype)
        feats = rff_map(torch.where(vc[..., None], yc, torch.zeros((), dtype=y.dtype, device=y.device)), frequencies)
        n = w.sum(1, keepdim=True)
        out.append(torch.bmm(w[:, None, :], feats).squeeze(1) / n.clamp(min=1.0))
    if not out:
        return y.new_zeros(0, 2 * frequencies.shape[0])
    return torch.cat(out)
