"""Random Fourier features against the exact RBF and mean-map set kernels."""

import math

import pytest
import torch

from rgbdpose.kernels.image import rbf_kernel, set_kernel, set_kernel_diag
from rgbdpose.kernels.random_features import orthogonal_frequencies, rff_map, rff_mean_map


def test_orthogonal_frequencies_are_orthogonal_in_blocks_and_scaled_by_sigma():
    w = orthogonal_frequencies(8, 20, sigma=2.0, seed=1)
    assert w.shape == (20, 8)
    block = w[:8] * 2.0
    gram = block @ block.T
    off = gram - torch.diag(torch.diagonal(gram))
    assert off.abs().max() < 1e-10  # rows of a block are orthogonal
    # Each row ~ N(0, I / sigma^2): E ||w||^2 = d / sigma^2 = 2; checked over many rows.
    many = orthogonal_frequencies(8, 8 * 4000, sigma=2.0, seed=2)
    assert many.square().sum(1).mean().item() == pytest.approx(2.0, rel=0.03)
    assert torch.equal(orthogonal_frequencies(8, 20, 2.0, seed=1), w)  # deterministic
    with pytest.raises(ValueError, match="sigma"):
        orthogonal_frequencies(8, 20, sigma=0.0)


def test_rff_approximates_the_rbf_kernel():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(60, 5, generator=g, dtype=torch.float64)
    y = torch.randn(50, 5, generator=g, dtype=torch.float64)
    exact = rbf_kernel(x, y, 1.5)
    errs = []
    for n in (64, 4096):
        w = orthogonal_frequencies(5, n, 1.5, seed=3)
        approx = rff_map(x, w) @ rff_map(y, w).T
        errs.append((approx - exact).abs().mean().item())
    assert errs[1] < 0.01  # about 1 / sqrt(D') at D' = 4096
    assert errs[1] < errs[0] / 4  # and it falls with D' (64x the features: ~8x smaller)
    # phi(x) . phi(x) = 1 exactly (cos^2 + sin^2), as the RBF's diagonal.
    w = orthogonal_frequencies(5, 100, 1.5)
    torch.testing.assert_close(rff_map(x, w).square().sum(1), torch.ones(60, dtype=torch.float64))


def test_rff_mean_map_approximates_the_set_kernel_and_ignores_padding():
    g = torch.Generator().manual_seed(1)
    ya = torch.randn(12, 9, 6, generator=g, dtype=torch.float64)
    va = torch.rand(12, 9, generator=g) > 0.2
    va[3] = False  # an image without valid features
    ya_garbage = ya.clone()
    ya_garbage[~va] = float("nan")
    w = orthogonal_frequencies(6, 8192, sigma=2.0, seed=5)
    mu = rff_mean_map(ya_garbage, va, w)
    assert torch.isfinite(mu).all() and torch.equal(mu[3], torch.zeros_like(mu[3]))
    exact = set_kernel(ya, va, ya, va, 2.0)
    approx = mu @ mu.T
    assert (approx - exact).abs().max() < 0.03
    assert (approx - exact).abs().mean() < 0.005
    torch.testing.assert_close(mu.square().sum(1), set_kernel_diag(ya, va, 2.0), atol=0.03, rtol=0)
    with pytest.raises(ValueError, match="frequencies"):
        rff_mean_map(ya, va, w[:, :5])


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_rff_mean_map_matches_cpu():
    g = torch.Generator().manual_seed(2)
    y = torch.randn(10, 7, 4, generator=g, dtype=torch.float64)
    v = torch.rand(10, 7, generator=g) > 0.3
    w = orthogonal_frequencies(4, 256, sigma=1.0, seed=0)
    torch.testing.assert_close(rff_mean_map(y.cuda(), v.cuda(), w.cuda()).cpu(), rff_mean_map(y, v, w))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_rff_map_without_autograd_is_the_concatenation_to_the_bit(dtype):
    """The in-place path (no autograd) gives the bits of [cos(Wx), sin(Wx)] / sqrt(D'), the form
    autograd takes, and that form still has its gradient."""
    g = torch.Generator().manual_seed(4)
    x = torch.randn(3, 7, 12, generator=g, dtype=dtype)
    w = orthogonal_frequencies(12, 40, 1.3, seed=2, dtype=dtype)
    proj = x @ w.T
    ref = torch.cat([torch.cos(proj), torch.sin(proj)], dim=-1) * (1.0 / math.sqrt(40))
    with torch.no_grad():
        assert torch.equal(rff_map(x, w), ref)
    assert torch.equal(rff_map(x, w), ref)  # grad mode on, no input needs it
    xg = x.clone().requires_grad_(True)
    out = rff_map(xg, w)
    assert out.requires_grad and torch.equal(out.detach(), ref)
    (grad,) = torch.autograd.grad(out[..., 5].sum() + out[..., 45].sum(), xg)
    # d/dx [cos(w5 x) + sin(w5 x)] / sqrt(D') for frequency row 5 (columns 5 and 45)
    p5 = proj[..., 5:6]
    torch.testing.assert_close(grad, (torch.cos(p5) - torch.sin(p5)) * w[5] / math.sqrt(40))
