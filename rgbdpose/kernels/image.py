"""Image kernels on embedded features (docs/method.md §3, docs/embedding.md "Image kernels").

* Depth: ``G(a, b) = exp(-||z_a - z_b||^2 / 2 sigma^2)`` on the embedded dHOG [paper].
* Visual: the mean-map set kernel over the embedded local features of two images [recon],
  ``K(X_a, X_b) = 1/(N_a N_b) sum_i sum_j exp(-||y_i^a - y_j^b||^2 / 2 sigma^2)``, over valid
  features only, so it does not depend on the number of features, their order, or padding.
  It is PSD (the inner product of kernel mean embeddings, Gretton et al. 2012).
* ``normalize_kernel``: cosine normalisation ``K_ij / sqrt(K_ii K_jj)``. Mean-map values are much
  smaller than RBF values (docs/method.md §6), and the ridge-based kernel weights depend on
  each kernel's scale, so both kernels are normalised before they are combined.

All functions are differentiable w.r.t. the inputs and ``sigma`` (a float or a tensor). The
squared distance is expanded as ``|a|^2 + |b|^2 - 2 a.b`` and clamped at 0 (no sqrt, so the
gradient is finite at coincident points).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from rgbdpose.profiling import stage

__all__ = [
    "CHUNK_ELEMENTS",
    "default_chunk_size",
    "rbf_kernel",
    "set_kernel",
    "set_kernel_diag",
    "median_heuristic",
    "normalize_kernel",
]


#: Elements of one chunk's ``(chunk, K, B, K2)`` block of pair terms in the set kernels (and of
#: one distance block in the neighbour searches). 2^22 float32 values (16 MB) stay below glibc's
#: mmap threshold and near the cache: at 2^24 every block was a fresh mmap, page-faulted on first
#: touch, and the 300-image training kernel took 1.34 s against 0.70 s (``benchmarks/set_kernel_chunks.py``).
CHUNK_ELEMENTS = 1 << 22


def default_chunk_size(k: int, b: int, k2: int) -> int:
    """Images of ``ya`` per chunk so that one ``(chunk, K, B, K2)`` block has about :data:`CHUNK_ELEMENTS` elements."""
    return max(1, CHUNK_ELEMENTS // max(1, k * b * k2))


def check_sigma(sigma) -> None:
    if isinstance(sigma, Tensor):
        if sigma.numel() != 1:
            raise ValueError(f"expected sigma as a scalar, got a tensor of shape {tuple(sigma.shape)}")
        if not bool((sigma > 0).all()):
            raise ValueError(f"expected sigma > 0, got {sigma.item():.3g}")
    else:
        if isinstance(sigma, bool) or not isinstance(sigma, (int, float)) or not (sigma > 0 and math.isfinite(sigma)):
            raise ValueError(f"expected sigma as a positive finite number or scalar tensor, got {sigma!r}")


def _sq_dist(a: Tensor, b: Tensor) -> Tensor:
    """``(..., A, B)`` squared Euclidean distances, clamped at 0."""
    d2 = a.square().sum(-1)[..., :, None] + b.square().sum(-1)[..., None, :] - 2.0 * (a @ b.transpose(-1, -2))
    return d2.clamp(min=0.0)


def _gamma(sigma, ref: Tensor):
    if isinstance(sigma, Tensor):
        sigma = sigma.to(dtype=ref.dtype, device=ref.device).reshape(())
    return 1.0 / (2.0 * sigma * sigma)


@stage("rbf_kernel")
def rbf_kernel(za: Tensor, zb: Tensor, sigma) -> Tensor:
    """RBF kernel ``exp(-||a - b||^2 / 2 sigma^2)`` between two sets of vectors.

    Args:
        za: ``(A, d)``.
        zb: ``(B, d)``.
        sigma: bandwidth, a positive float or scalar tensor.

    Returns:
        ``(A, B)``.

    Example:
        >>> rbf_kernel(torch.zeros(2, 3), torch.ones(4, 3), 1.0).shape
        torch.Size([2, 4])
    """
    for name, z in (("za", za), ("zb", zb)):
        if not isinstance(z, Tensor) or z.dim() != 2:
            got = tuple(z.shape) if isinstance(z, Tensor) else type(z).__name__
            raise ValueError(f"expected {name} of shape (N, d), got {got}")
    if za.shape[1] != zb.shape[1]:
        raise ValueError(f"expected za and zb with the same d, got {za.shape[1]} and {zb.shape[1]}")
    check_sigma(sigma)
    return torch.exp(-_sq_dist(za, zb) * _gamma(sigma, za))


def check_sets(y: Tensor, v: Tensor, name: str) -> None:
    if not isinstance(y, Tensor) or y.dim() != 3:
        got = tuple(y.shape) if isinstance(y, Tensor) else type(y).__name__
        raise ValueError(f"expected {name} of shape (A, K, d), got {got}")
    if not isinstance(v, Tensor) or v.dtype != torch.bool or v.shape != y.shape[:2]:
        got = f"{v.dtype} {tuple(v.shape)}" if isinstance(v, Tensor) else type(v).__name__
        raise ValueError(f"expected the validity mask of {name} as bool of shape {tuple(y.shape[:2])}, got {got}")


def zero_invalid(y: Tensor, v: Tensor) -> Tensor:
    # torch.where (not multiplication) so that NaN/Inf padding never leaks into the result.
    return torch.where(v[..., None], y, torch.zeros((), dtype=y.dtype, device=y.device))


def _check_sigmas(sigma) -> Tensor | float:
    """A scalar bandwidth as given, or a 1-D tensor of bandwidths (a grid) checked > 0."""
    if isinstance(sigma, Tensor) and sigma.dim() == 1:
        if sigma.numel() == 0 or not bool((sigma > 0).all()) or not bool(torch.isfinite(sigma).all()):
            raise ValueError(f"expected a non-empty grid of positive finite bandwidths, got {sigma.tolist()}")
        return sigma
    check_sigma(sigma)
    return sigma


def _gammas(sigma, ref: Tensor) -> Tensor:
    """``(S,)`` values 1 / 2σ² for a scalar or a 1-D grid of bandwidths."""
    # A float goes straight to ref's dtype: a float32 detour would round sigma (2e-8 relative).
    s = sigma if isinstance(sigma, Tensor) else torch.tensor(float(sigma), dtype=ref.dtype)
    s = s.to(dtype=ref.dtype, device=ref.device).reshape(-1)
    return 1.0 / (2.0 * s * s)


def symmetric_pair(ya: Tensor, va: Tensor, yb: Tensor, vb: Tensor) -> bool:
    """Whether a set-kernel call compares a feature set with itself (the same tensors): its
    kernel is then symmetric and only the blocks on and above the diagonal are computed."""
    return ya is yb and va is vb


def mirror_upper(k: Tensor) -> Tensor:
    """``(..., A, A)`` with the strict lower triangle replaced by the transposed upper one."""
    return torch.triu(k) + torch.triu(k, 1).transpose(-1, -2)


def pair_sq_dist(a: Tensor, b: Tensor, b_sq: Tensor) -> Tensor:
    """``(M, N)`` squared distances of rows ``a`` ``(M, d)`` and ``b`` ``(N, d)`` (``b_sq`` their
    squared norms), clamped at 0: ``_sq_dist``'s expansion, built in place in one block."""
    d2 = torch.addmm(b_sq[None, :], a, b.T, beta=1.0, alpha=-2.0)
    return d2.add_(a.square().sum(-1)[:, None]).clamp_(min=0.0)


def inverse_counts(va: Tensor, vb: Tensor, dtype: torch.dtype) -> Tensor:
    """``(A, B)`` values ``1 / (n_a n_b)``, 0 where an image has no valid feature."""
    denom = va.sum(-1).to(dtype)[:, None] * vb.sum(-1).to(dtype)[None, :]
    return torch.where(denom > 0, 1.0 / denom.clamp(min=1.0), torch.zeros((), dtype=dtype, device=denom.device))


def pair_sums(ya: Tensor, va: Tensor, yb: Tensor, vb: Tensor, gammas: Tensor, chunk_size: int,
               want_s: bool) -> tuple[Tensor, Tensor | None]:
    """The set kernel at every ``gamma = 1 / 2 sigma^2`` of ``gammas`` ``(S,)`` in one pass over the
    pairs, ``(S, A, B)``, and with ``want_s`` its ``S_ab = 1/(n_a n_b) sum_ij d_ij^2 exp(-gamma d_ij^2)``
    (:mod:`rgbdpose.kernels.exact`), chunk by chunk, with no graph. The one loop behind
    :func:`set_kernel` and :func:`rgbdpose.kernels.exact_set_kernel`, so both give the same values
    to the bit."""
    a, k = ya.shape[:2]
    b, k2 = yb.shape[:2]
    ya_, ybf = zero_invalid(ya, va), zero_invalid(yb, vb).reshape(b * k2, -1)
    yb_sq = ybf.square().sum(-1)
    wb = vb.to(ya.dtype)
    ksum = ya.new_zeros(len(gammas), a, b)
    ssum = ya.new_zeros(len(gammas), a, b) if want_s else None
    sym = symmetric_pair(ya, va, yb, vb)
    with torch.no_grad():
        for s in range(0, a, chunk_size):
            yc = ya_[s : s + chunk_size]
            c = yc.shape[0]
            j = s if sym else 0  # a training kernel: the columns from the chunk's diagonal on
            wa = va[s : s + chunk_size].to(ya.dtype)
            # |a|^2 + |b|^2 - 2 a.b in place: one (c K, B K2) block per chunk
            d2 = pair_sq_dist(yc.reshape(c * k, -1), ybf[j * k2 :], yb_sq[j * k2 :]).reshape(c, k, b - j, k2)
            for gi in range(len(gammas)):
                # masked sums: invalid features of either side weigh 0 (their values are zeros, not NaN)
                e = torch.mul(d2, -gammas[gi]).exp_().mul_(wb[j:])
                ksum[gi, s : s + c, j:] = torch.einsum("ikj,ik->ij", e.sum(-1), wa)
                if want_s:
                    ssum[gi, s : s + c, j:] = torch.einsum("ikj,ik->ij", e.mul_(d2).sum(-1), wa)
                del e
            del d2
        if sym:
            ksum = mirror_upper(ksum)
            ssum = mirror_upper(ssum) if want_s else None
        inv = inverse_counts(va, vb, ya.dtype)
        return ksum * inv, (ssum * inv if want_s else None)


@stage("set_kernel")
def set_kernel(ya: Tensor, va: Tensor, yb: Tensor, vb: Tensor, sigma, chunk_size: int | None = None) -> Tensor:
    """Mean-map set kernel between images, over valid features only.

    ``K_ab = 1/(n_a n_b) sum_{i valid in a} sum_{j valid in b} exp(-||y_i^a - y_j^b||^2 / 2 sigma^2)``;
    an image with no valid feature gets 0 similarity (never NaN).

    The pair distances dominate the cost (O(A B K K2 d)), so a 1-D tensor of S bandwidths is
    evaluated in the same pass and gives S kernels: bandwidth selection then costs S
    exponentials per feature pair, not S distance passes.

    Args:
        ya: ``(A, K, d)`` embedded features of the first images.
        va: ``(A, K)`` bool validity.
        yb: ``(B, K2, d)``.
        vb: ``(B, K2)`` bool.
        sigma: bandwidth, a positive float or scalar tensor, or a 1-D tensor of S bandwidths.
        chunk_size: images of ``ya`` per chunk; default bounds one chunk's
            ``(chunk, K, B, K2)`` block to about :data:`CHUNK_ELEMENTS` elements.

    Returns:
        ``(A, B)``, or ``(S, A, B)`` for a 1-D ``sigma``. Given the same tensors twice (``yb is
        ya`` and ``vb is va``, a training kernel) only the blocks on and above the diagonal are
        computed, about half the pairs, and the result is exactly symmetric.

    Example:
        >>> y = torch.zeros(2, 3, 4); v = torch.ones(2, 3, dtype=torch.bool)
        >>> set_kernel(y, v, y, v, torch.tensor([1.0, 2.0])).shape
        torch.Size([2, 2, 2])
    """
    check_sets(ya, va, "ya")
    check_sets(yb, vb, "yb")
    if ya.shape[-1] != yb.shape[-1]:
        raise ValueError(f"expected ya and yb with the same d, got {ya.shape[-1]} and {yb.shape[-1]}")
    grid = isinstance(_check_sigmas(sigma), Tensor) and sigma.dim() == 1
    a, k = ya.shape[:2]
    b, k2 = yb.shape[:2]
    if chunk_size is None:
        chunk_size = default_chunk_size(k, b, k2)
    if chunk_size < 1:
        raise ValueError(f"expected chunk_size >= 1, got {chunk_size}")
    gammas = _gammas(sigma, ya)
    if not (torch.is_grad_enabled() and any(isinstance(t, Tensor) and t.requires_grad for t in (ya, yb, sigma))):
        K, _ = pair_sums(ya, va, yb, vb, gammas, chunk_size, False)
        return K if grid else K[0]
    # a graph is wanted (plain autograd, the reference of rgbdpose.kernels.exact's gradient): the
    # same sums with out-of-place exponentials, whose blocks autograd keeps until backward
    ya_, yb_ = zero_invalid(ya, va), zero_invalid(yb, vb)
    ybf = yb_.reshape(b * k2, -1)
    nb2 = ybf.square().sum(-1)
    wa = va.to(ya.dtype)
    wb = vb.to(ya.dtype)[:, :, None]  # (B, K2, 1)
    na = va.sum(-1).to(ya.dtype)
    nb = vb.sum(-1).to(ya.dtype)
    ksum = ya.new_zeros(len(gammas), a, b)
    sym = symmetric_pair(ya, va, yb, vb)
    for s in range(0, a, chunk_size):
        ycf = ya_[s : s + chunk_size].reshape(-1, ya.shape[-1])
        c = ycf.shape[0] // k
        j = s if sym else 0  # a training kernel: the columns from the chunk's diagonal on
        bj = b - j
        d2 = torch.addmm(nb2[None, j * k2 :], ycf, ybf[j * k2 :].T, alpha=-2.0)
        d2.add_(ycf.square().sum(-1)[:, None]).clamp_(min=0.0)
        for gi, g in enumerate(gammas):
            e = torch.exp(d2 * (-g)).view(c * k, bj, k2).transpose(0, 1)  # (B - j, c K, K2)
            # masked sums as two batched products: over the features of b, then of a
            r = torch.bmm(e, wb[j:]).view(bj, c, k).transpose(0, 1)  # (c, B - j, K)
            ksum[gi, s : s + c, j:] = torch.bmm(r, wa[s : s + c, :, None]).squeeze(-1)
    if sym:
        ksum = mirror_upper(ksum)
    denom = na[:, None] * nb[None, :]
    out = torch.where(denom > 0, ksum / denom.clamp(min=1.0), torch.zeros((), dtype=ya.dtype, device=ya.device))
    return out if grid else out[0]


@stage("set_kernel")
def set_kernel_diag(y: Tensor, v: Tensor, sigma) -> Tensor:
    """Self-similarities ``K(X_a, X_a)`` of the mean-map set kernel.

    Args:
        y: ``(A, K, d)``.
        v: ``(A, K)`` bool.
        sigma: bandwidth, or a 1-D tensor of S bandwidths.

    Returns:
        ``(A,)`` (or ``(S, A)``); 0 for an image without valid features.
    """
    check_sets(y, v, "y")
    grid = isinstance(_check_sigmas(sigma), Tensor) and sigma.dim() == 1
    y_ = zero_invalid(y, v)
    w = v.to(y.dtype)
    d2 = _sq_dist(y_, y_)  # (A, K, K)
    ssum = torch.stack([torch.einsum("aij,ai,aj->a", torch.exp(-d2 * g), w, w) for g in _gammas(sigma, y)])
    n = w.sum(-1)
    out = torch.where(n > 0, ssum / (n * n).clamp(min=1.0), torch.zeros((), dtype=y.dtype, device=y.device))
    return out if grid else out[0]


def median_heuristic(z: Tensor, valid: Tensor | None = None, max_samples: int = 2000, seed: int = 0) -> Tensor:
    """Median pairwise Euclidean distance, a default RBF bandwidth.

    Args:
        z: ``(N, d)`` vectors, or ``(A, K, d)`` sets with ``valid`` ``(A, K)``.
        valid: optional bool mask selecting the rows that count.
        max_samples: above this many rows, a fixed random subset (seeded by ``seed``) is used,
            so the cost stays O(max_samples^2) and the result repeats exactly. At most 5792
            (torch.quantile's 2^24-element limit on the pairs).
        seed: seed of the subsample.

    Returns:
        A scalar tensor (detached: a heuristic, not a learnable quantity), the median over
        the distinct pairs ``i < j``.
    """
    if not isinstance(z, Tensor) or z.dim() not in (2, 3):
        got = tuple(z.shape) if isinstance(z, Tensor) else type(z).__name__
        raise ValueError(f"expected z of shape (N, d) or (A, K, d), got {got}")
    z = z.detach()
    if valid is not None:
        if valid.dtype != torch.bool or valid.shape != z.shape[:-1]:
            raise ValueError(f"expected valid as bool of shape {tuple(z.shape[:-1])}, got {valid.dtype} {tuple(valid.shape)}")
        z = z[valid]
    else:
        z = z.reshape(-1, z.shape[-1])
    if not 2 <= max_samples <= 5792:
        raise ValueError(f"expected 2 <= max_samples <= 5792, got {max_samples}")
    n = z.shape[0]
    if n < 2:
        raise ValueError(f"expected at least 2 (valid) rows for the median heuristic, got {n}")
    if n > max_samples:
        g = torch.Generator(device="cpu").manual_seed(seed)
        idx = torch.randperm(n, generator=g)[:max_samples].to(z.device)
        z = z[idx]
        n = max_samples
    d = _sq_dist(z, z)
    iu = torch.triu_indices(n, n, offset=1, device=z.device)
    return even_median(d[iu[0], iu[1]].sqrt())


def even_median(x: Tensor) -> Tensor:
    """The usual median (numpy.median's convention: the mean of the two middle values of an even
    count), not torch.median's lower middle value. ``torch.quantile(x, 0.5)``'s value, to the bit
    (its linear interpolation is ``lerp(lower, upper, 0.5)``), by one selection instead of a sort:
    the upper middle value by ``kthvalue``, the lower from it in one pass (below the ``(m+1)``-th
    smallest lie at most ``m`` values; with exactly ``m`` the ``m``-th is their largest, with fewer
    it equals the ``(m+1)``-th). 2M pair distances: 0.07 s with two selections against 0.32 s
    sorted, and half of that again with one (the median heuristic runs 66 times a default run)."""
    n = x.numel()
    m = n // 2
    x = x.reshape(-1)
    upper = torch.kthvalue(x, m + 1).values
    if n % 2:
        return upper
    below = x < upper
    lower = torch.where(below, x, torch.full((), -math.inf, dtype=x.dtype, device=x.device)).amax()
    lower = torch.where(below.sum() == m, lower, upper)
    return torch.lerp(lower, upper, 0.5)


def normalize_kernel(k: Tensor, diag_a: Tensor, diag_b: Tensor, eps: float | None = None) -> Tensor:
    """Cosine normalisation ``K_ij / sqrt(diag_a_i diag_b_j)``.

    Args:
        k: ``(A, B)``.
        diag_a: ``(A,)`` self-similarities of the rows.
        diag_b: ``(B,)`` self-similarities of the columns.
        eps: entries with ``diag_a_i diag_b_j <= eps`` give 0 (an empty image); default the
            dtype's tiny.

    Returns:
        ``(A, B)``.
    """
    if k.dim() != 2 or diag_a.shape != (k.shape[0],) or diag_b.shape != (k.shape[1],):
        raise ValueError(
            f"expected k (A, B) with diag_a (A,) and diag_b (B,), got {tuple(k.shape)}, "
            f"{tuple(diag_a.shape)} and {tuple(diag_b.shape)}"
        )
    if eps is None:
        eps = torch.finfo(k.dtype).tiny
    p = diag_a[:, None] * diag_b[None, :]
    ok = p > eps
    return torch.where(ok, k / torch.where(ok, p, torch.ones_like(p)).sqrt(), torch.zeros_like(k))
