"""Tests of rgbdpose.kernels.image against sklearn / NumPy references."""

import numpy as np
import pytest
import torch
from scipy.spatial.distance import pdist
from sklearn.metrics.pairwise import rbf_kernel as sk_rbf

from rgbdpose.kernels.image import (
    median_heuristic,
    normalize_kernel,
    rbf_kernel,
    set_kernel,
    set_kernel_diag,
)
from tests.reference import ref_set_kernel


def sets(a=5, k=6, d=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    y = torch.randn(a, k, d, generator=g, dtype=torch.float64)
    v = torch.rand(a, k, generator=g) > 0.3
    v[:, 0] = True
    return y, v


def test_rbf_matches_sklearn():
    g = torch.Generator().manual_seed(1)
    a = torch.randn(7, 4, generator=g, dtype=torch.float64)
    b = torch.randn(5, 4, generator=g, dtype=torch.float64)
    sigma = 1.3
    np.testing.assert_allclose(rbf_kernel(a, b, sigma).numpy(), sk_rbf(a.numpy(), b.numpy(), gamma=1 / (2 * sigma**2)), atol=1e-12)


def test_set_kernel_matches_loop_reference_and_chunking():
    ya, va = sets(seed=2)
    yb, vb = sets(a=4, k=8, seed=3)
    ref = ref_set_kernel(ya, va, yb, vb, 0.9)
    for chunk in (None, 1, 3):
        np.testing.assert_allclose(set_kernel(ya, va, yb, vb, 0.9, chunk_size=chunk).numpy(), ref, atol=1e-12)


def test_set_kernel_symmetric_psd_and_diag():
    y, v = sets(a=12, seed=4)
    k = set_kernel(y, v, y, v, 1.1)
    torch.testing.assert_close(k, k.T)
    assert torch.linalg.eigvalsh(k).min() > -1e-10
    torch.testing.assert_close(set_kernel_diag(y, v, 1.1), torch.diagonal(k))
    kn = normalize_kernel(k, torch.diagonal(k), torch.diagonal(k))
    torch.testing.assert_close(torch.diagonal(kn), torch.ones(12, dtype=torch.float64))
    assert torch.linalg.eigvalsh(kn).min() > -1e-10
    z = torch.randn(10, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(5))
    assert torch.linalg.eigvalsh(rbf_kernel(z, z, 0.7)).min() > -1e-10


def test_set_kernel_order_and_padding_invariance():
    y, v = sets(a=4, k=6, seed=6)
    k = set_kernel(y, v, y, v, 0.8)
    perm = torch.randperm(6, generator=torch.Generator().manual_seed(0))
    kp = set_kernel(y[:, perm], v[:, perm], y, v, 0.8)
    torch.testing.assert_close(kp, k)
    ypad = torch.cat([y, torch.full((4, 3, 3), float("nan"), dtype=torch.float64)], 1)
    y_garb = y.clone()
    y_garb[~v] = float("inf")
    vpad = torch.cat([v, torch.zeros(4, 3, dtype=torch.bool)], 1)
    torch.testing.assert_close(set_kernel(ypad, vpad, y_garb, v, 0.8), k)
    torch.testing.assert_close(set_kernel_diag(ypad, vpad, 0.8), torch.diagonal(k))


def test_empty_image_gives_zero_not_nan():
    y, v = sets(a=3, seed=7)
    v[1] = False
    k = set_kernel(y, v, y, v, 1.0)
    d = set_kernel_diag(y, v, 1.0)
    assert torch.isfinite(k).all() and (k[1] == 0).all() and (k[:, 1] == 0).all() and d[1] == 0
    kn = normalize_kernel(k, d, d)
    assert torch.isfinite(kn).all() and (kn[1] == 0).all()


def test_median_heuristic_matches_numpy_and_subsample_is_deterministic():
    y, v = sets(a=10, k=6, seed=8)
    ref = np.median(pdist(y[v].numpy()))
    assert median_heuristic(y, v).item() == pytest.approx(ref, rel=1e-12)
    z = torch.randn(300, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(9))
    assert median_heuristic(z).item() == pytest.approx(np.median(pdist(z.numpy())), rel=1e-12)
    m1, m2 = median_heuristic(z, max_samples=100), median_heuristic(z, max_samples=100)
    assert m1.item() == m2.item()
    assert m1.item() == pytest.approx(np.median(pdist(z.numpy())), rel=0.1)


def test_gradcheck_inputs_and_sigma():
    y, v = sets(a=2, k=4, d=2, seed=11)
    yb, vb = sets(a=3, k=3, d=2, seed=12)
    s = torch.tensor(0.9, dtype=torch.float64, requires_grad=True)
    ya = y.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda a, sg: set_kernel(a, v, yb, vb, sg), (ya, s))
    za = torch.randn(3, 2, dtype=torch.float64, requires_grad=True)
    zb = torch.randn(2, 2, dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda a, sg: rbf_kernel(a, zb, sg), (za, s))
    # Coincident points: gradient finite (no sqrt in the distance).
    zz = torch.zeros(2, 2, dtype=torch.float64, requires_grad=True)
    rbf_kernel(zz, zz, 1.0).sum().backward()
    assert torch.isfinite(zz.grad).all()


def test_bad_input_raises():
    y, v = sets()
    with pytest.raises(ValueError, match="sigma"):
        set_kernel(y, v, y, v, -1.0)
    with pytest.raises(ValueError, match=r"\(A, K, d\)"):
        set_kernel(y[0], v, y, v, 1.0)
    with pytest.raises(ValueError, match="validity mask"):
        set_kernel(y, v.float(), y, v, 1.0)
    with pytest.raises(ValueError, match="same d"):
        rbf_kernel(torch.zeros(2, 3), torch.zeros(2, 4), 1.0)
    with pytest.raises(ValueError, match="at least 2"):
        median_heuristic(torch.zeros(1, 3))
    with pytest.raises(ValueError, match="diag_a"):
        normalize_kernel(torch.ones(2, 3), torch.ones(3), torch.ones(3))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu():
    y, v = sets(a=4, seed=13)
    k_cpu = set_kernel(y, v, y, v, 1.0)
    k_gpu = set_kernel(y.cuda(), v.cuda(), y.cuda(), v.cuda(), torch.tensor(1.0, device="cuda"))
    torch.testing.assert_close(k_gpu.cpu(), k_cpu)


@pytest.mark.parametrize("n", [2, 3, 10, 11, 1000, 1001])
def test_median_is_torch_quantile_to_the_bit_and_numpy_median(n):
    from rgbdpose.kernels.image import even_median

    g = torch.Generator().manual_seed(n)
    for dt in (torch.float32, torch.float64):
        x = torch.rand(n, generator=g, dtype=dt)
        assert float(even_median(x)) == float(torch.quantile(x, 0.5))
        assert float(even_median(x)) == pytest.approx(float(np.median(x.numpy())), rel=1e-6)
        for top in (2, 3, 7):  # ties at and around the middle: the two middle values equal or not
            t = torch.randint(0, top, (n,), generator=g).to(dt) / 4
            assert float(even_median(t)) == float(torch.quantile(t, 0.5)) == float(np.median(t.numpy()))
