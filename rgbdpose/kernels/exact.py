"""The mean-map set kernel with an exact, memory-light gradient (for learning its bandwidth).

The kernel is the inner product of two empirical kernel mean embeddings (Gretton et al. 2012,
"A kernel two-sample test", JMLR 13; Muandet et al. 2017, "Kernel mean embedding of
distributions: a review and beyond", Found. Trends ML 10): with ``gamma = 1 / 2 sigma^2``,

    K_ab = 1/(n_a n_b) sum_{i valid in a} sum_{j valid in b} exp(-gamma d_ij^2),
    d_ij^2 = ||y_i^a - y_j^b||^2.

:func:`rgbdpose.kernels.image.set_kernel` gives the same values, but plain autograd through
it keeps every ``(chunk, K, B, K2)`` block of pair terms until ``backward``: for a category
(n = 300-600 images, K = 45 features) that is many gigabytes. :func:`exact_set_kernel` is a
``torch.autograd.Function`` that keeps only ``(A, B)`` tensors besides its inputs:

* bandwidth: ``dK_ab/dgamma = -S_ab`` with ``S_ab = 1/(n_a n_b) sum_ij d_ij^2 exp(-gamma d_ij^2)``,
  which the forward pass accumulates next to ``K``; with ``dgamma/dsigma = -1/sigma^3`` this
  gives ``dK_ab/dsigma = S_ab / sigma^3``, exactly, from the one saved ``(A, B)`` tensor;
* features: ``backward`` recomputes the pair terms chunk by chunk. With
  ``W_{i,bj} = g_ab / (n_a n_b) * exp(-gamma d_ij^2) * (-2 gamma)`` (``g`` the incoming
  gradient), ``dL/dy_i^a = sum_{b,j} W (y_i^a - y_j^b)`` and
  ``dL/dy_j^b = sum_{a,i} W (y_j^b - y_i^a)``.

:func:`exact_set_kernel_ard` gives every feature dimension its own bandwidth (automatic
relevance determination, Neal 1996 "Bayesian Learning for Neural Networks"; Rasmussen &
Williams 2006, "Gaussian Processes for Machine Learning", eq. 5.2): ``d_ij^2 =
sum_c (y_ic - y_jc)^2 / sigma_c^2``. That is the distance of the scaled features ``y / sigma``,
so it calls :func:`exact_set_kernel` at ``sigma = 1`` on them; the chain rule through the
division is exact, ``dL/dsigma_c = -sum_i (dL/dz_ic) y_ic / sigma_c^2`` with ``z = y / sigma``.

Invalid (padded) features weigh 0 in both passes and get a zero gradient; they are replaced by
zeros with ``torch.where`` first, so NaN/Inf padding never reaches a sum. An image with no valid
feature has similarity 0 and gets zero gradient.
"""

from __future__ import annotations

import torch
from torch import Tensor
from torch.autograd.function import once_differentiable

from rgbdpose.kernels.image import (check_sets, check_sigma, inverse_counts, zero_invalid, pair_sq_dist, pair_sums,
                                   default_chunk_size, set_kernel_diag)
from rgbdpose.profiling import stage

__all__ = ["exact_set_kernel", "exact_set_kernel_ard", "exact_set_kernel_diag", "kernel_at_bandwidth",
           "set_kernel_with_slope", "set_kernels_with_slopes"]

def _check_pair(ya: Tensor, va: Tensor, yb: Tensor, vb: Tensor) -> None:
    """Two feature sets with their masks, floating point of one dtype and device and one d."""
    check_sets(ya, va, "ya")
    check_sets(yb, vb, "yb")
    if not ya.dtype.is_floating_point or yb.dtype != ya.dtype or yb.device != ya.device:
        raise ValueError(f"expected ya and yb floating point of one dtype and device, got {ya.dtype} on {ya.device} "
                         f"and {yb.dtype} on {yb.device}")
    if ya.shape[-1] != yb.shape[-1]:
        raise ValueError(f"expected ya and yb with the same d, got {ya.shape[-1]} and {yb.shape[-1]}")


class _ExactSetKernel(torch.autograd.Function):
    """``K`` of the mean-map set kernel; saves the inputs and ``S`` only (see the module docstring)."""

    @staticmethod
    def forward(ctx, ya: Tensor, va: Tensor, yb: Tensor, vb: Tensor, sigma: Tensor, chunk_size: int) -> Tensor:
        want_s = ctx.needs_input_grad[4]
        K, S = pair_sums(ya, va, yb, vb, (1.0 / (2.0 * sigma * sigma)).reshape(1), chunk_size, want_s)
        ctx.chunk_size = chunk_size
        ctx.save_for_backward(ya, va, yb, vb, sigma, S[0] if want_s else None)
        return K[0]

    @staticmethod
    @once_differentiable
    def backward(ctx, grad: Tensor):
        ya, va, yb, vb, sigma, s_ab = ctx.saved_tensors
        need_ya, _, need_yb, _, need_sigma, _ = ctx.needs_input_grad
        grad_ya = grad_yb = grad_sigma = None
        if need_sigma:
            # dK/dgamma = -S and dgamma/dsigma = -1/sigma^3.
            grad_sigma = ((grad * s_ab).sum() / sigma**3).reshape(sigma.shape)
        if need_ya or need_yb:
            a, k = ya.shape[:2]
            b, k2 = yb.shape[:2]
            gamma = 1.0 / (2.0 * sigma * sigma)
            ya_, ybf = zero_invalid(ya, va), zero_invalid(yb, vb).reshape(b * k2, -1)
            yb_sq = ybf.square().sum(-1)
            wb = vb.to(ya.dtype)
            # g_ab / (n_a n_b) (-2 gamma): the pair weights' factor per image pair, 0 for empty images.
            coef = grad * inverse_counts(va, vb, ya.dtype) * (-2.0 * gamma)
            grad_ya = torch.zeros_like(ya) if need_ya else None
            grad_ybf = torch.zeros_like(ybf) if need_yb else None
            for s in range(0, a, ctx.chunk_size):
                yc = ya_[s : s + ctx.chunk_size]
                c = yc.shape[0]
                ycf = yc.reshape(c * k, -1)
                wa = va[s : s + c].to(ya.dtype)
                w = pair_sq_dist(ycf, ybf, yb_sq).reshape(c, k, b, k2)
                w.mul_(-gamma).exp_()  # the pair terms, in place: one block per chunk
                w.mul_((coef[s : s + c, None, :] * wa[:, :, None])[..., None]).mul_(wb)
                w = w.reshape(c * k, b * k2)
                if need_ya:
                    grad_ya[s : s + c] = (ycf * w.sum(1, keepdim=True) - w @ ybf).reshape(c, k, -1)
                if need_yb:
                    grad_ybf += ybf * w.sum(0)[:, None] - w.T @ ycf
                del w
            if need_yb:
                grad_yb = grad_ybf.reshape(yb.shape)
        return grad_ya, None, grad_yb, None, grad_sigma, None


@stage("set_kernel")
def exact_set_kernel(ya: Tensor, va: Tensor, yb: Tensor, vb: Tensor, sigma, chunk_size: int | None = None) -> Tensor:
    """Mean-map set kernel whose gradient (features and bandwidth) is exact and memory-light.

    Same values as :func:`rgbdpose.kernels.image.set_kernel` at one bandwidth. Memory is
    ``O(A B)`` saved for ``backward`` plus one chunk's block of pair terms while a pass runs;
    ``backward`` recomputes the pair terms for the feature gradients (about twice the forward's
    cost) and needs none for the bandwidth's. ``ya`` and ``yb`` may be the same tensor (a
    training kernel); autograd then adds both gradients. Not twice differentiable.

    Args:
        ya: ``(A, K, d)`` embedded features of the first images, float32 or float64.
        va: ``(A, K)`` bool validity.
        yb: ``(B, K2, d)``, the same dtype and device as ``ya``.
        vb: ``(B, K2)`` bool.
        sigma: bandwidth, a positive float or a one-element tensor (learnable if it requires
            grad; its gradient comes back in its own dtype and shape).
        chunk_size: images of ``ya`` per chunk; default bounds one ``(chunk, K, B, K2)``
            block to about ``rgbdpose.kernels.image.CHUNK_ELEMENTS`` elements
            (forward holds two such blocks at a time, backward one).

    Returns:
        ``(A, B)`` in ``ya``'s dtype, on its device.

    Example:
        >>> y = torch.randn(3, 4, 2, dtype=torch.float64); v = torch.ones(3, 4, dtype=torch.bool)
        >>> s = torch.tensor(1.0, dtype=torch.float64, requires_grad=True)
        >>> exact_set_kernel(y, v, y, v, s).sum().backward(); s.grad.shape
        torch.Size([])
    """
    _check_pair(ya, va, yb, vb)
    if va.device != ya.device or vb.device != ya.device:
        raise ValueError(f"expected the masks on {ya.device}, got {va.device} and {vb.device}")
    check_sigma(sigma)
    if chunk_size is None:
        chunk_size = default_chunk_size(ya.shape[1], yb.shape[0], yb.shape[1])
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise ValueError(f"expected chunk_size as an int >= 1, got {chunk_size!r}")
    if isinstance(sigma, Tensor):
        s = sigma.to(dtype=ya.dtype, device=ya.device).reshape(())  # differentiable: the cast's grad goes back
    else:
        s = torch.tensor(float(sigma), dtype=ya.dtype, device=ya.device)
    if not torch.is_grad_enabled():
        s = s.detach()  # no graph will be built: the forward need not accumulate S
    return _ExactSetKernel.apply(ya, va, yb, vb, s, chunk_size)


class _SlopedKernel(torch.autograd.Function):
    """A kernel given by its values and its ``S`` at a bandwidth: differentiable in that bandwidth only."""

    @staticmethod
    def forward(ctx, K: Tensor, S: Tensor, sigma: Tensor) -> Tensor:
        ctx.save_for_backward(S, sigma)
        return K.clone()

    @staticmethod
    @once_differentiable
    def backward(ctx, grad: Tensor):
        S, sigma = ctx.saved_tensors
        # the bandwidth gradient of _ExactSetKernel.backward, from the same S
        return None, None, ((grad * S).sum() / sigma**3).reshape(sigma.shape)


@stage("set_kernel")
def set_kernel_with_slope(ya: Tensor, va: Tensor, yb: Tensor, vb: Tensor, sigma: float,
                          chunk_size: int | None = None) -> tuple[Tensor, Tensor]:
    """The mean-map set kernel ``K`` and ``S_ab = 1/(n_a n_b) sum_ij d_ij^2 exp(-gamma d_ij^2)`` at one
    bandwidth, in one pass with no graph: what :func:`kernel_at_bandwidth` needs to make ``K``
    differentiable in the bandwidth later (``dK/dsigma = S / sigma^3``), so that a kernel stage can
    keep both and rebuild the differentiable kernel without another pass over the pairs.

    Args:
        ya, va, yb, vb: as in :func:`exact_set_kernel`.
        sigma: the bandwidth, a positive float or a scalar tensor (detached).
        chunk_size: as in :func:`exact_set_kernel`.

    Returns:
        ``(K, S)``, both ``(A, B)`` in ``ya``'s dtype; ``K`` equals :func:`exact_set_kernel`'s.
    """
    _check_pair(ya, va, yb, vb)
    check_sigma(sigma)
    if chunk_size is None:
        chunk_size = default_chunk_size(ya.shape[1], yb.shape[0], yb.shape[1])
    s = sigma.detach() if isinstance(sigma, Tensor) else torch.tensor(float(sigma), dtype=ya.dtype)
    s = s.to(dtype=ya.dtype, device=ya.device).reshape(())
    K, S = pair_sums(ya, va, yb, vb, (1.0 / (2.0 * s * s)).reshape(1), chunk_size, True)
    return K[0], S[0]


@stage("set_kernel")
def set_kernels_with_slopes(ya: Tensor, va: Tensor, yb: Tensor, vb: Tensor, sigmas: Tensor,
                            chunk_size: int | None = None) -> tuple[Tensor, Tensor]:
    """:func:`set_kernel_with_slope` at every bandwidth of the 1-D ``sigmas`` in one pass over the
    pairs: ``(K, S)``, both ``(len(sigmas), A, B)``, each slice the single-bandwidth call's to the
    bit (the bandwidths share the pair distances and nothing else)."""
    _check_pair(ya, va, yb, vb)
    if not isinstance(sigmas, Tensor) or sigmas.dim() != 1 or sigmas.numel() == 0:
        raise ValueError(f"expected sigmas as a non-empty 1-D tensor, got {sigmas!r}")
    for x in sigmas.tolist():
        check_sigma(x)
    if chunk_size is None:
        chunk_size = default_chunk_size(ya.shape[1], yb.shape[0], yb.shape[1])
    s = sigmas.detach().to(dtype=ya.dtype, device=ya.device)
    return pair_sums(ya, va, yb, vb, 1.0 / (2.0 * s * s), chunk_size, True)


def kernel_at_bandwidth(K: Tensor, S: Tensor, sigma: Tensor) -> Tensor:
    """``K`` made differentiable in the bandwidth ``sigma`` at which :func:`set_kernel_with_slope` gave
    ``(K, S)``: the values are ``K``'s, the gradient in ``sigma`` is :func:`exact_set_kernel`'s
    (``sum(grad * S) / sigma^3``, computed in ``K``'s dtype). There is no gradient in the features.

    Args:
        K, S: ``(A, B)`` from :func:`set_kernel_with_slope` at ``float(sigma)``.
        sigma: the bandwidth, a scalar tensor (learnable if it requires grad).
    """
    if K.shape != S.shape or K.dtype != S.dtype:
        raise ValueError(f"expected K and S of one shape and dtype, got {tuple(K.shape)} {K.dtype} and "
                         f"{tuple(S.shape)} {S.dtype}")
    check_sigma(sigma)
    s = sigma.to(dtype=K.dtype, device=K.device).reshape(())
    return _SlopedKernel.apply(K, S, s)


def _check_ard_sigmas(sigmas, d: int, ref: Tensor) -> Tensor:
    """``(d,)`` bandwidths in ``ref``'s dtype and device (differentiable cast), checked > 0."""
    if not isinstance(sigmas, Tensor):
        sigmas = torch.as_tensor(sigmas, dtype=ref.dtype)
    if sigmas.dim() != 1 or sigmas.shape[0] != d:
        raise ValueError(f"expected sigmas of shape ({d},), one bandwidth per feature dimension, "
                         f"got {tuple(sigmas.shape)}")
    if not bool(torch.isfinite(sigmas).all()) or not bool((sigmas > 0).all()):
        raise ValueError(f"expected positive finite sigmas, got {sigmas.tolist()}")
    return sigmas.to(dtype=ref.dtype, device=ref.device)


def exact_set_kernel_ard(ya: Tensor, va: Tensor, yb: Tensor, vb: Tensor, sigmas,
                         chunk_size: int | None = None) -> Tensor:
    """Mean-map set kernel with one bandwidth per feature dimension (ARD), exact gradients.

    ``K_ab = 1/(n_a n_b) sum_ij exp(-d_ij^2 / 2)``, ``d_ij^2 = sum_c (y_ic^a - y_jc^b)^2 /
    sigma_c^2`` (Rasmussen & Williams 2006, eq. 5.2). With all ``sigma_c`` equal to ``s`` it
    is :func:`exact_set_kernel` at ``s``. Computed as :func:`exact_set_kernel` at bandwidth 1 on
    ``y / sigma``: autograd's chain rule through the division is exact. What ``backward`` keeps is
    the masked and the scaled features, ``O(A K d + B K2 d)``, and ``sigmas``; no pair block and
    no ``(A, B)`` tensor besides the output. The gradient in ``sigmas`` goes through the
    feature gradient, so ``backward`` recomputes the pair terms (about twice the forward's cost),
    unlike the scalar bandwidth's. Not twice differentiable. A building block: no method uses it
    yet.

    Args:
        ya: ``(A, K, d)`` features, float32 or float64.
        va: ``(A, K)`` bool validity.
        yb: ``(B, K2, d)``, the same dtype and device; may be ``ya`` itself (with ``vb`` being
            ``va``), which is then scaled once.
        vb: ``(B, K2)`` bool.
        sigmas: ``(d,)`` positive bandwidths, a tensor (learnable if it requires grad; the
            gradient comes back in its own dtype) or a sequence of floats.
        chunk_size: as in :func:`exact_set_kernel`.

    Returns:
        ``(A, B)`` in ``ya``'s dtype, on its device.

    Example:
        >>> y = torch.randn(3, 4, 2, dtype=torch.float64); v = torch.ones(3, 4, dtype=torch.bool)
        >>> s = torch.tensor([1.0, 2.0], dtype=torch.float64, requires_grad=True)
        >>> exact_set_kernel_ard(y, v, y, v, s).sum().backward(); s.grad.shape
        torch.Size([2])
    """
    _check_pair(ya, va, yb, vb)
    s = _check_ard_sigmas(sigmas, ya.shape[-1], ya)
    # Mask before dividing: NaN padding times a zero gradient would still be NaN in dL/dsigma.
    za = zero_invalid(ya, va) / s
    zb = za if (yb is ya and vb is va) else zero_invalid(yb, vb) / s
    return exact_set_kernel(za, va, zb, vb, 1.0, chunk_size=chunk_size)


def exact_set_kernel_diag(y: Tensor, v: Tensor, sigma) -> Tensor:
    """Self-similarities ``K(X_a, X_a)`` at one bandwidth, differentiable in ``y`` and ``sigma``.

    Only ``(A, K, K)`` pair terms, so plain autograd through
    :func:`rgbdpose.kernels.image.set_kernel_diag` is small enough; this wrapper only insists
    on one bandwidth (a one-element tensor is made 0-d, so it is not read as a grid).

    Args:
        y: ``(A, K, d)``.
        v: ``(A, K)`` bool.
        sigma: bandwidth, a positive float or a one-element tensor.

    Returns:
        ``(A,)``; 0 for an image without valid features.
    """
    check_sigma(sigma)
    return set_kernel_diag(y, v, sigma.reshape(()) if isinstance(sigma, Tensor) else sigma)
