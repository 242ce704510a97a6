"""Tests of rgbdpose.kernels.exact: values against set_kernel and a loop reference, gradients
against gradcheck, finite differences and plain autograd through set_kernel, saved memory."""

import math

import numpy as np
import pytest
import torch

from rgbdpose.kernels import exact_set_kernel, exact_set_kernel_ard, exact_set_kernel_diag, set_kernel, set_kernel_diag
from tests.reference import ref_set_kernel


def sets(a=5, k=6, d=3, seed=0, dtype=torch.float64, empty=()):
    """Random sets with about 30 % invalid features; images in ``empty`` have none valid."""
    g = torch.Generator().manual_seed(seed)
    y = torch.randn(a, k, d, generator=g, dtype=dtype)
    v = torch.rand(a, k, generator=g) > 0.3
    v[:, 0] = True
    for i in empty:
        v[i] = False
    return y, v


def poisoned(y, v):
    """``y`` with NaN/Inf in every invalid feature (padding that must never leak)."""
    y = y.clone()
    y[~v] = float("nan")
    if (~v).any():
        y[(~v).nonzero()[0, 0], (~v).nonzero()[0, 1], 0] = float("inf")
    return y


def leaf(x):
    return x.detach().clone().requires_grad_(True)


# ---------------------------------------------------------------------------- values
def test_forward_equals_set_kernel_and_loop_reference():
    ya, va = sets(a=5, k=6, seed=1, empty=(3,))
    yb, vb = sets(a=4, k=8, seed=2, empty=(0,))
    ref = ref_set_kernel(ya, va, yb, vb, 0.9)
    for chunk in (None, 1, 2, 7):
        out = exact_set_kernel(poisoned(ya, va), va, poisoned(yb, vb), vb, 0.9, chunk_size=chunk)
        assert out.shape == (5, 4) and out.dtype == torch.float64
        assert torch.isfinite(out).all()
        torch.testing.assert_close(out, set_kernel(ya, va, yb, vb, 0.9), rtol=0, atol=1e-12)
        np.testing.assert_allclose(out.numpy(), ref, rtol=0, atol=1e-12)
    assert (out[3] == 0).all() and (out[:, 0] == 0).all()


def test_forward_with_grad_equals_no_grad_and_keeps_float32():
    ya, va = sets(seed=3, dtype=torch.float32)
    s = torch.tensor(1.2, requires_grad=True)
    with_grad = exact_set_kernel(leaf(ya), va, ya, va, s)
    assert with_grad.dtype == torch.float32 and with_grad.requires_grad
    with torch.no_grad():
        # ``leaf(ya)`` is another tensor than ``ya``: the full (not the symmetric) pass, as above
        plain = exact_set_kernel(ya.clone(), va, ya, va, 1.2)
        plain_learnable = exact_set_kernel(ya.clone(), va, ya, va, s)
    assert not plain_learnable.requires_grad
    torch.testing.assert_close(with_grad.detach(), plain, rtol=0, atol=0)
    torch.testing.assert_close(plain_learnable, plain, rtol=0, atol=0)
    torch.testing.assert_close(plain, set_kernel(ya, va, ya, va, 1.2), rtol=1e-6, atol=1e-7)


def test_sigma_forms_give_one_value_and_grads_in_sigma_own_dtype_and_shape():
    ya, va = sets(a=3, seed=4)
    ref = exact_set_kernel(ya, va, ya, va, 0.75)
    for s in (torch.tensor(0.75, dtype=torch.float64), torch.tensor([0.75], dtype=torch.float64)):
        s = s.requires_grad_(True)
        out = exact_set_kernel(ya, va, ya, va, s)
        torch.testing.assert_close(out, ref, rtol=0, atol=0)
        out.sum().backward()
        assert s.grad.shape == s.shape and s.grad.dtype == s.dtype
    s32 = torch.tensor(0.75, requires_grad=True)  # float32 sigma, float64 features
    exact_set_kernel(ya, va, ya, va, s32).sum().backward()
    assert s32.grad.dtype == torch.float32 and torch.isfinite(s32.grad)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda y, v: exact_set_kernel(y, v, y, v, torch.tensor([1.0, 2.0])), "scalar"),
        (lambda y, v: exact_set_kernel(y, v, y, v, -1.0), "positive"),
        (lambda y, v: exact_set_kernel(y, v, y.float(), v, 1.0), "one dtype"),
        (lambda y, v: exact_set_kernel(y, v, y[..., :2], v, 1.0), "same d"),
        (lambda y, v: exact_set_kernel(y, v, y, v, 1.0, chunk_size=0), "chunk_size"),
        (lambda y, v: exact_set_kernel(y[0], v, y, v, 1.0), r"\(A, K, d\)"),
        (lambda y, v: exact_set_kernel_diag(y, v, torch.tensor([1.0, 2.0])), "scalar"),
    ],
)
def test_bad_input_raises(call, match):
    y, v = sets(a=3, seed=5)
    with pytest.raises(ValueError, match=match):
        call(y, v)


# ---------------------------------------------------------------------------- gradients
def test_gradcheck_sigma_ya_yb_with_invalid_features_and_empty_images():
    ya, va = sets(a=3, k=5, d=3, seed=6, empty=(1,))
    yb, vb = sets(a=4, k=5, d=3, seed=7, empty=(2,))
    s = torch.tensor(0.9, dtype=torch.float64, requires_grad=True)
    for chunk in (None, 2):
        assert torch.autograd.gradcheck(
            lambda a, b, s: exact_set_kernel(a, va, b, vb, s, chunk_size=chunk), (leaf(ya), leaf(yb), s)
        )
    # one input at a time too (the others need no grad)
    assert torch.autograd.gradcheck(lambda s: exact_set_kernel(ya, va, yb, vb, s), (s,))
    assert torch.autograd.gradcheck(lambda a: exact_set_kernel(a, va, yb, vb, 0.9), (leaf(ya),))
    assert torch.autograd.gradcheck(lambda b: exact_set_kernel(ya, va, b, vb, 0.9), (leaf(yb),))


def test_gradcheck_when_ya_is_yb():
    y, v = sets(a=4, k=5, d=3, seed=8, empty=(3,))
    s = torch.tensor(1.1, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda y, s: exact_set_kernel(y, v, y, v, s), (leaf(y), s))


def test_grads_equal_plain_autograd_through_set_kernel():
    """An independent reference: autograd of set_kernel (keeps all pair blocks; fine when small)."""
    y, v = sets(a=6, k=7, d=4, seed=9, empty=(2,))
    yb, vb = sets(a=5, k=4, d=4, seed=10)
    w = torch.randn(6, 6, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    wb = torch.randn(6, 5, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    grads = []
    for fn in (exact_set_kernel, set_kernel):
        y_, yb_ = leaf(y), leaf(yb)
        s = torch.tensor(0.8, dtype=torch.float64, requires_grad=True)
        loss = (w * fn(y_, v, y_, v, s)).sum() + (wb * fn(y_, v, yb_, vb, s)).sum()
        grads.append(torch.autograd.grad(loss, (y_, yb_, s)))
    for a, b in zip(*grads):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)


def test_nan_padding_gets_zero_grad_and_never_leaks():
    ya, va = sets(a=4, k=6, seed=11, empty=(1,))
    yb, vb = sets(a=3, k=5, seed=12)
    clean, dirty = (leaf(ya), leaf(yb)), (leaf(poisoned(ya, va)), leaf(poisoned(yb, vb)))
    out = []
    for a, b in (clean, dirty):
        s = torch.tensor(0.7, dtype=torch.float64, requires_grad=True)
        exact_set_kernel(a, va, b, vb, s).sum().backward()
        out.append((a.grad, b.grad, s.grad))
    for g_clean, g_dirty in zip(*out):
        assert torch.isfinite(g_dirty).all()
        torch.testing.assert_close(g_dirty, g_clean, rtol=0, atol=0)
    ga, gb, _ = out[1]
    assert (ga[~va] == 0).all() and (gb[~vb] == 0).all()
    assert (ga[1] == 0).all()  # the image without valid features
    assert ga[va].abs().sum() > 0 and gb[vb].abs().sum() > 0


def test_chunk_size_one_gives_the_default_chunk_gradients():
    ya, va = sets(a=7, k=5, d=4, seed=13, empty=(4,))
    yb, vb = sets(a=6, k=6, d=4, seed=14)
    w = torch.randn(7, 6, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
    grads = []
    for chunk in (None, 1):
        a, b = leaf(ya), leaf(yb)
        s = torch.tensor(1.3, dtype=torch.float64, requires_grad=True)
        grads.append(torch.autograd.grad((w * exact_set_kernel(a, va, b, vb, s, chunk_size=chunk)).sum(), (a, b, s)))
    for g_default, g_one in zip(*grads):
        torch.testing.assert_close(g_one, g_default, rtol=1e-13, atol=1e-14)


def _log_linear(nodes, stack, t):
    """The kernel stage's former bandwidth model: linear in log-scale between precomputed nodes."""
    ln, x = torch.log(nodes), torch.log(t)
    i = int(torch.searchsorted(ln, x.detach().reshape(1), right=True).clamp(1, ln.numel() - 1))
    w = (x - ln[i - 1]) / (ln[i] - ln[i - 1])
    return (1 - w) * stack[i - 1] + w * stack[i]


def _log_scale_grad(y, v, sigma0, scale, nodes=None, stack=None):
    """dL/dlog(scale) of L = sum K at sigma = sigma0 * scale: exact, or log-linear between nodes."""
    t = torch.tensor(scale, dtype=torch.float64, requires_grad=True)
    if nodes is None:
        k = exact_set_kernel(y, v, y, v, sigma0 * t)
    else:
        k = _log_linear(nodes, stack, t)
    (g,) = torch.autograd.grad(k.sum(), t)
    return float(g) * scale


def test_sigma_grad_is_the_finite_difference_not_the_interpolation_secant():
    y, v = sets(a=8, k=6, d=3, seed=0)
    sigma0, h = 1.0, 1e-5
    nodes = torch.tensor([0.5, 0.75, 1.0, 1.5, 2.0], dtype=torch.float64)
    stack = set_kernel(y, v, y, v, sigma0 * nodes)

    def fd(scale):  # central difference in log scale of the plain kernel
        hi, lo = (set_kernel(y, v, y, v, sigma0 * scale * math.exp(e)).sum() for e in (h, -h))
        return float(hi - lo) / (2 * h)

    for scale in (0.6, 0.8, 0.9, 1.0, 1.2):
        exact, interp, ref = _log_scale_grad(y, v, sigma0, scale), _log_scale_grad(y, v, sigma0, scale, nodes, stack), fd(scale)
        assert exact == pytest.approx(ref, rel=1e-8)
        if scale in (0.6, 0.9, 1.0):  # the secant is off by 4-17 % here
            assert abs(interp - ref) > 0.03 * abs(ref)
    # Between two nodes the interpolation's slope is one constant; the true slope is not.
    assert _log_scale_grad(y, v, sigma0, 0.8, nodes, stack) == pytest.approx(_log_scale_grad(y, v, sigma0, 0.9, nodes, stack))
    assert abs(_log_scale_grad(y, v, sigma0, 0.8) - _log_scale_grad(y, v, sigma0, 0.9)) > 0.05 * abs(fd(0.9))


# ---------------------------------------------------------------------------- memory
def _saved_numels(fn):
    """Numel of every tensor autograd saves while ``fn()`` builds its graph, and the graph's output."""
    sizes = []

    def pack(t):
        sizes.append(t.numel())
        return t

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        out = fn()
    return sizes, out


def test_saves_only_inputs_and_an_a_by_b_tensor():
    a, k, b, k2, d = 6, 7, 5, 8, 4
    ya, va = sets(a=a, k=k, d=d, seed=15)
    yb, vb = sets(a=b, k=k2, d=d, seed=16)
    ya, yb = leaf(ya), leaf(yb)
    s = torch.tensor(0.9, dtype=torch.float64, requires_grad=True)
    block = a * k * b * k2
    inputs = ya.numel() + va.numel() + yb.numel() + vb.numel() + 1
    sizes, out = _saved_numels(lambda: exact_set_kernel(ya, va, yb, vb, s, chunk_size=2))
    assert a * b in sizes and ya.numel() in sizes  # the hooks see what ctx saves: S and the inputs
    assert max(sizes) < block
    assert sum(sizes) <= inputs + a * b + 8  # S, plus a few scalars of the sigma cast
    out.sum().backward()  # the saved tensors suffice for every gradient
    assert ya.grad is not None and yb.grad is not None and s.grad is not None
    # The check can see pair blocks: plain autograd through set_kernel saves them.
    sizes_plain, _ = _saved_numels(lambda: set_kernel(ya, va, yb, vb, s, chunk_size=2))
    assert max(sizes_plain) >= 2 * k * b * k2 and sum(sizes_plain) > 2 * block


# ---------------------------------------------------------------------------- diagonal
def test_diag_equals_kernel_diagonal_and_gradchecks():
    y, v = sets(a=4, k=5, d=3, seed=17, empty=(2,))
    s = torch.tensor([0.9], dtype=torch.float64, requires_grad=True)  # one element, not a grid
    diag = exact_set_kernel_diag(poisoned(y, v), v, s)
    assert diag.shape == (4,) and torch.isfinite(diag).all() and diag[2] == 0
    torch.testing.assert_close(diag, torch.diagonal(exact_set_kernel(y, v, y, v, s)), rtol=0, atol=1e-13)
    torch.testing.assert_close(diag, set_kernel_diag(y, v, 0.9))
    assert torch.autograd.gradcheck(lambda y, s: exact_set_kernel_diag(y, v, s), (leaf(y), leaf(s)))
    y_dirty = leaf(poisoned(y, v))
    exact_set_kernel_diag(y_dirty, v, s).sum().backward()
    assert torch.isfinite(y_dirty.grad).all() and (y_dirty.grad[~v] == 0).all()
    # its gradients are those of the full kernel's diagonal
    grads = []
    for fn in (lambda y, s: exact_set_kernel_diag(y, v, s), lambda y, s: torch.diagonal(exact_set_kernel(y, v, y, v, s))):
        y_, s_ = leaf(y), leaf(s)
        grads.append(torch.autograd.grad(fn(y_, s_).sum(), (y_, s_)))
    for a, b in zip(*grads):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)


# ---------------------------------------------------------------------------- ARD
def ref_set_kernel_ard(ya, va, yb, vb, sigmas):
    """A loop over image pairs and feature pairs, per-dimension bandwidths, in numpy."""
    s = np.asarray(sigmas, dtype=np.float64)
    out = np.zeros((len(ya), len(yb)))
    for i in range(len(ya)):
        for j in range(len(yb)):
            a, b = ya[i][va[i]].numpy(), yb[j][vb[j]].numpy()
            if len(a) and len(b):
                terms = [np.exp(-0.5 * np.sum(((p - q) / s) ** 2)) for p in a for q in b]
                out[i, j] = np.mean(terms)
    return out


def test_ard_forward_equals_loop_reference():
    ya, va = sets(a=5, k=6, d=3, seed=21, empty=(3,))
    yb, vb = sets(a=4, k=7, d=3, seed=22, empty=(1,))
    sig = [0.5, 1.3, 2.2]
    ref = ref_set_kernel_ard(ya, va, yb, vb, sig)
    for chunk in (None, 1, 3):
        out = exact_set_kernel_ard(poisoned(ya, va), va, poisoned(yb, vb), vb,
                                   torch.tensor(sig, dtype=torch.float64), chunk_size=chunk)
        assert out.shape == (5, 4) and out.dtype == torch.float64
        np.testing.assert_allclose(out.numpy(), ref, rtol=0, atol=1e-12)
    # A sequence of floats is accepted too.
    np.testing.assert_allclose(exact_set_kernel_ard(ya, va, yb, vb, sig).numpy(), ref, rtol=0, atol=1e-12)


def test_ard_with_equal_sigmas_is_the_scalar_kernel():
    ya, va = sets(a=4, k=5, d=3, seed=23)
    yb, vb = sets(a=3, k=6, d=3, seed=24)
    s_ard = torch.full((3,), 0.8, dtype=torch.float64, requires_grad=True)
    s = torch.tensor(0.8, dtype=torch.float64, requires_grad=True)
    k_ard = exact_set_kernel_ard(ya, va, yb, vb, s_ard)
    k = exact_set_kernel(ya, va, yb, vb, s)
    torch.testing.assert_close(k_ard, k, rtol=0, atol=1e-13)
    w = torch.randn(4, 3, dtype=torch.float64)
    (w * k_ard).sum().backward()
    (w * k).sum().backward()
    # d/ds K(s, s, s) = sum_c dK/dsigma_c at equal bandwidths.
    torch.testing.assert_close(s_ard.grad.sum(), s.grad, rtol=1e-10, atol=1e-13)


def test_ard_gradcheck_sigmas_and_features():
    ya, va = sets(a=3, k=4, d=3, seed=25, empty=(2,))
    yb, vb = sets(a=3, k=5, d=3, seed=26)
    sig = torch.tensor([0.7, 1.1, 1.6], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda s: exact_set_kernel_ard(ya, va, yb, vb, s, chunk_size=2), (sig,))
    assert torch.autograd.gradcheck(
        lambda a, b, s: exact_set_kernel_ard(a, va, b, vb, s, chunk_size=2), (leaf(ya), leaf(yb), sig))
    # A training kernel (yb is ya): scaled once, both gradients added.
    assert torch.autograd.gradcheck(lambda a, s: exact_set_kernel_ard(a, va, a, va, s), (leaf(ya), sig))


def test_ard_nan_padding_never_reaches_the_sigma_gradient():
    ya, va = sets(a=4, k=6, d=3, seed=27)
    yb, vb = sets(a=3, k=5, d=3, seed=28)
    sig = torch.tensor([0.7, 1.1, 1.6], dtype=torch.float64, requires_grad=True)
    exact_set_kernel_ard(poisoned(ya, va), va, poisoned(yb, vb), vb, sig).sum().backward()
    g_poisoned = sig.grad.clone()
    sig.grad = None
    exact_set_kernel_ard(ya, va, yb, vb, sig).sum().backward()
    assert torch.isfinite(g_poisoned).all()
    torch.testing.assert_close(g_poisoned, sig.grad, rtol=0, atol=1e-13)


@pytest.mark.parametrize("sig,match", [
    ([1.0, 1.0], "shape \\(3,\\)"),
    ([1.0, 0.0, 1.0], "positive finite"),
    ([1.0, float("nan"), 1.0], "positive finite"),
    ([[1.0, 1.0, 1.0]], "shape \\(3,\\)"),
])
def test_ard_bad_sigmas_raise(sig, match):
    y, v = sets(a=2, k=3, d=3, seed=29)
    with pytest.raises(ValueError, match=match):
        exact_set_kernel_ard(y, v, y, v, torch.tensor(sig, dtype=torch.float64))


def test_ard_saves_no_pair_block():
    a, k, b, k2, d = 6, 7, 5, 8, 4
    ya, va = sets(a=a, k=k, d=d, seed=30)
    yb, vb = sets(a=b, k=k2, d=d, seed=31)
    ya, yb = leaf(ya), leaf(yb)
    sig = torch.tensor([0.7, 1.1, 1.6, 0.9], dtype=torch.float64, requires_grad=True)
    sizes, out = _saved_numels(lambda: exact_set_kernel_ard(ya, va, yb, vb, sig, chunk_size=2))
    inputs = ya.numel() + va.numel() + yb.numel() + vb.numel()
    assert max(sizes) < a * k * b * k2
    assert sum(sizes) <= 3 * inputs + 4 * d + 8  # masked and scaled features, masks, sigmas
    out.sum().backward()
    assert ya.grad is not None and yb.grad is not None and sig.grad is not None


@pytest.mark.parametrize("chunk", [None, 2, 3])
def test_a_set_against_itself_computes_the_upper_blocks_only(chunk):
    """Given the same tensors twice (a training kernel), both set kernels compute the blocks on
    and above the diagonal and mirror them: the result equals the full pass of a copy to float
    rounding, is exactly symmetric, and the bandwidth gradient is that of the full pass."""
    ya, va = sets(a=7, seed=5, dtype=torch.float32, empty=(4,))
    sig = torch.tensor([0.6, 1.3])
    half = set_kernel(ya, va, ya, va, sig, chunk_size=chunk)
    full = set_kernel(ya, va, ya.clone(), va.clone(), sig, chunk_size=chunk)
    torch.testing.assert_close(half, full, rtol=1e-6, atol=1e-7)
    assert torch.equal(half, half.transpose(-1, -2))
    s = torch.tensor(0.9, requires_grad=True)
    k_half = exact_set_kernel(ya, va, ya, va, s, chunk_size=chunk)
    k_full = exact_set_kernel(ya, va, ya.clone(), va.clone(), s, chunk_size=chunk)
    assert torch.equal(k_half, k_half.T)
    torch.testing.assert_close(k_half, k_full, rtol=1e-6, atol=1e-7)
    w = torch.rand(7, 7, generator=torch.Generator().manual_seed(1))
    (g_half,) = torch.autograd.grad((k_half * w).sum(), s)
    (g_full,) = torch.autograd.grad((k_full * w).sum(), s)
    torch.testing.assert_close(g_half, g_full, rtol=1e-5, atol=1e-7)


def test_kernel_from_its_slope_has_the_exact_kernels_value_and_bandwidth_gradient():
    from rgbdpose.kernels import kernel_at_bandwidth, set_kernel_with_slope

    g = torch.Generator().manual_seed(3)
    ya = torch.randn(6, 5, 3, generator=g, dtype=torch.float64)
    yb = torch.randn(4, 7, 3, generator=g, dtype=torch.float64)
    va, vb = torch.rand(6, 5, generator=g) > 0.2, torch.rand(4, 7, generator=g) > 0.2
    w = torch.randn(6, 4, generator=g, dtype=torch.float64)
    for a, av, b, bv, wt in ((ya, va, yb, vb, w), (ya, va, ya, va, torch.randn(6, 6, generator=g, dtype=torch.float64))):
        s1 = torch.tensor(0.9, dtype=torch.float64, requires_grad=True)
        K1 = exact_set_kernel(a, av, b, bv, s1)
        (g1,) = torch.autograd.grad((wt * K1).sum(), s1)
        K, S = set_kernel_with_slope(a, av, b, bv, 0.9)
        s2 = torch.tensor(0.9, dtype=torch.float64, requires_grad=True)
        K2 = kernel_at_bandwidth(K, S, s2)
        (g2,) = torch.autograd.grad((wt * K2).sum(), s2)
        torch.testing.assert_close(K2.detach(), K1.detach(), rtol=0, atol=0)
        torch.testing.assert_close(g2, g1, rtol=0, atol=0)
        # and it is the derivative: central differences of the exact kernel
        h = 1e-5
        fd = ((wt * exact_set_kernel(a, av, b, bv, 0.9 + h)).sum() - (wt * exact_set_kernel(a, av, b, bv, 0.9 - h)).sum()) / (2 * h)
        assert float(g2) == pytest.approx(float(fd), rel=1e-6)
    with pytest.raises(ValueError, match="one shape"):
        kernel_at_bandwidth(K, S[:2], s2)


def test_plain_and_exact_set_kernels_share_one_loop_to_the_bit():
    """set_kernel (no graph, any grid of bandwidths) and exact_set_kernel sum the same pairs in the
    same order, so a kernel stage gives the same values whichever computed a scale first."""
    g = torch.Generator().manual_seed(5)
    y = torch.randn(30, 9, 5, generator=g)
    v = torch.rand(30, 9, generator=g) > 0.2
    yb, vb = torch.randn(20, 7, 5, generator=g), torch.rand(20, 7, generator=g) > 0.2
    s = torch.tensor(1.3, requires_grad=True)
    for a, av, b, bv in ((y, v, y, v), (y, v, yb, vb)):
        grid = set_kernel(a, av, b, bv, torch.tensor([0.5, 1.3]))
        torch.testing.assert_close(grid[1], exact_set_kernel(a, av, b, bv, s).detach(), rtol=0, atol=0)
        torch.testing.assert_close(grid[1], set_kernel(a, av, b, bv, 1.3), rtol=0, atol=0)


def test_slopes_at_several_bandwidths_in_one_pass_equal_one_pass_each():
    from rgbdpose.kernels import set_kernel_with_slope, set_kernels_with_slopes

    ya, va = sets(a=7, k=5, d=4, seed=3, dtype=torch.float32, empty=(2,))
    yb, vb = sets(a=4, k=6, d=4, seed=4, dtype=torch.float32)
    sig = torch.tensor([0.3, 0.9, 2.5], dtype=torch.float32)
    K, S = set_kernels_with_slopes(ya, va, yb, vb, sig)
    assert K.shape == S.shape == (3, 7, 4)
    for j in range(3):
        k1, s1 = set_kernel_with_slope(ya, va, yb, vb, sig[j])
        torch.testing.assert_close(K[j], k1, rtol=0, atol=0)
        torch.testing.assert_close(S[j], s1, rtol=0, atol=0)
    # dK/dsigma = S / sigma^3, against central differences of the loop reference (float64)
    h = 1e-5
    fd = (np.asarray(ref_set_kernel(ya.double(), va, yb.double(), vb, 0.9 + h))
          - np.asarray(ref_set_kernel(ya.double(), va, yb.double(), vb, 0.9 - h))) / (2 * h)
    np.testing.assert_allclose(S[1].double().numpy() / 0.9**3, fd, rtol=1e-4, atol=1e-6)
    with pytest.raises(ValueError, match="1-D"):
        set_kernels_with_slopes(ya, va, yb, vb, torch.tensor(1.0))
