"""Tests for rgbdpose.features.hog: skimage parity, dHOG masking, gradients."""

import numpy as np
import pytest
import torch
from skimage.feature import hog as sk_hog

from rgbdpose.features import HOG, dhog, hog

NORMS = ["L1", "L1-sqrt", "L2", "L2-Hys"]
DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


@pytest.mark.parametrize("norm", NORMS)
@pytest.mark.parametrize("shape,ppc,cpb,n", [((37, 45), (8, 8), (3, 3), 9),
                                             ((50, 33), (6, 5), (2, 2), 8),
                                             ((32, 32), (4, 4), (1, 1), 7)])
def test_hard_binning_matches_skimage_grey(norm, shape, ppc, cpb, n):
    rng = np.random.default_rng(0)
    imgs = rng.random((2,) + shape)
    out = hog(torch.from_numpy(imgs)[:, None], n, ppc, cpb, norm, binning="hard")
    for i in range(2):
        ref = sk_hog(imgs[i], n, ppc, cpb, norm, feature_vector=True)
        assert out.shape == (2, ref.size)
        np.testing.assert_allclose(out[i].numpy(), ref, atol=1e-6, rtol=0)


@pytest.mark.parametrize("norm", NORMS)
def test_hard_binning_matches_skimage_multichannel(norm):
    rng = np.random.default_rng(1)
    img = rng.random((40, 52, 3))
    ref = sk_hog(img, 9, (6, 7), (2, 2), norm, feature_vector=True, channel_axis=-1)
    out = hog(torch.from_numpy(img).permute(2, 0, 1)[None], 9, (6, 7), (2, 2), norm,
              binning="hard")
    np.testing.assert_allclose(out[0].numpy(), ref, atol=1e-6, rtol=0)


@pytest.mark.parametrize("binning", ["hard", "linear"])
def test_vertical_edge_fills_one_bin(binning):
    img = torch.zeros(1, 1, 16, 16, dtype=torch.float64)
    img[..., 8:] = 1.0  # gradient along +x: orientation 0 deg
    h = hog(img, orientations=4, pixels_per_cell=(16, 16), cells_per_block=(1, 1),
            block_norm=None, binning=binning)
    # [-1, 0, 1] differences: columns x = 7 and 8 have |g| = 1 on all 16 rows, so the
    # cell mean is 32 / 256, all of it at orientation 0.
    if binning == "hard":
        expected = torch.tensor([[32 / 256, 0, 0, 0]], dtype=torch.float64)
    else:  # 0 deg sits between bin centres 157.5 and 22.5 deg (cyclic): half each
        expected = torch.tensor([[16 / 256, 0, 0, 16 / 256]], dtype=torch.float64)
    torch.testing.assert_close(h, expected)
    h9 = hog(img, 9, (16, 16), (1, 1), None, "hard")
    assert h9.argmax().item() == 0 and torch.count_nonzero(h9) == 1


def test_grid_mode_cells_and_remainder():
    # cells=(9, 9) covers the whole image: total mass equals the full-image sum.
    torch.manual_seed(0)
    img = torch.rand(2, 1, 50, 41, dtype=torch.float64)
    h = hog(img, 9, cells=(9, 9), cells_per_block=(1, 1), block_norm=None, binning="hard")
    assert h.shape == (2, 729)
    # cell means times areas sum to the total gradient magnitude
    edges_r = [(2 * i * 50 + 9) // 18 for i in range(10)]
    edges_c = [(2 * i * 41 + 9) // 18 for i in range(10)]
    area = torch.tensor([[(edges_r[i + 1] - edges_r[i]) * (edges_c[j + 1] - edges_c[j])
                          for j in range(9)] for i in range(9)], dtype=torch.float64)
    mass = (h.view(2, 9, 9, 9) * area[None, :, :, None]).sum((1, 2, 3))
    gy = torch.zeros_like(img)
    gx = torch.zeros_like(img)
    gy[..., 1:-1, :] = img[..., 2:, :] - img[..., :-2, :]
    gx[..., 1:-1] = img[..., 2:] - img[..., :-2]
    torch.testing.assert_close(mass, torch.hypot(gx, gy).sum((1, 2, 3)))
    # When the size is a multiple of 9, grid mode == pixels_per_cell mode.
    img = torch.rand(1, 1, 45, 36, dtype=torch.float64)
    torch.testing.assert_close(hog(img, cells=(9, 9), cells_per_block=(2, 2)),
                               hog(img, pixels_per_cell=(5, 4), cells_per_block=(2, 2)))


def test_batch_equals_loop_and_module():
    torch.manual_seed(0)
    img = torch.rand(3, 3, 33, 40, dtype=torch.float64)
    mask = torch.rand(3, 1, 33, 40) > 0.2
    out = hog(img, 9, (8, 8), (2, 2), mask=mask)
    loop = torch.cat([hog(img[i:i + 1], 9, (8, 8), (2, 2), mask=mask[i:i + 1])
                      for i in range(3)])
    torch.testing.assert_close(out, loop)
    m = HOG(9, (8, 8), (2, 2))
    torch.testing.assert_close(m(img, mask), out)


@pytest.mark.parametrize("norm", ["L2", "L2-Hys", "L1"])
def test_gradcheck_linear(norm):
    torch.manual_seed(0)
    img = torch.rand(1, 1, 9, 10, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(
        lambda x: hog(x, 4, (4, 4), (2, 1), norm, "linear"), (img,))


def test_linear_binning_is_continuous_in_angle():
    # Rotating a gradient slowly moves mass smoothly between bins (no jumps).
    xs = torch.arange(8, dtype=torch.float64)
    yy, xx = torch.meshgrid(xs, xs, indexing="ij")
    prev = None
    for a in torch.linspace(0, 3.1, 60, dtype=torch.float64):
        img = (torch.cos(a) * xx + torch.sin(a) * yy)[None, None]
        h = hog(img, 9, (8, 8), (1, 1), None, "linear")
        if prev is not None:
            assert (h - prev).abs().max() < 0.2
        prev = h


def test_bad_inputs():
    with pytest.raises(ValueError, match=r"\(B, C, H, W\)"):
        hog(torch.rand(16, 16))
    with pytest.raises(TypeError, match="floating"):
        hog(torch.zeros(1, 1, 16, 16, dtype=torch.int64))
    with pytest.raises(ValueError, match="block_norm"):
        hog(torch.rand(1, 1, 32, 32), block_norm="L3")
    with pytest.raises(ValueError, match="too small"):
        hog(torch.rand(1, 1, 10, 10), pixels_per_cell=(8, 8), cells_per_block=(3, 3))
    with pytest.raises(ValueError, match="mask of shape"):
        hog(torch.rand(1, 1, 16, 16), mask=torch.ones(1, 16, 16, dtype=torch.bool))
    with pytest.raises(ValueError, match=r"depth of shape \(B, 1, H, W\)"):
        dhog(torch.rand(1, 3, 32, 32))
    with pytest.raises(ValueError, match="at least 9x9"):
        dhog(torch.rand(1, 1, 8, 32))


def test_dhog_shape_offset_unit_invariance():
    torch.manual_seed(0)
    depth = 0.8 + 0.05 * torch.rand(2, 1, 96, 90, dtype=torch.float64)
    depth[:, :, :10] = 0.0  # a missing band
    out = dhog(depth)
    assert out.shape == (2, 729)
    valid = depth > 0
    shifted = torch.where(valid, depth + 0.4, 0.0)
    torch.testing.assert_close(dhog(shifted), out)
    # millimetre input with depth_scale=1 gives the same result
    torch.testing.assert_close(dhog(depth * 1000, depth_scale=1.0), out)


def test_dhog_mask_removes_hole_borders():
    # A flat wall with a rectangular hole: without the mask the hole border is a huge edge.
    depth = torch.full((1, 1, 45, 45), 1.2, dtype=torch.float64)
    depth[..., 15:30, 15:30] = 0.0
    masked = dhog(depth, block_norm=None)
    assert masked.abs().max() == 0
    unmasked = hog(depth * 1000, cells=(9, 9), cells_per_block=(1, 1), block_norm=None)
    assert unmasked.abs().max() > 100
    # a tilted plane with a hole: masked result equals the plane without the hole in the
    # cells that the hole's 1-pixel dilated rim does not touch
    yy = torch.arange(45, dtype=torch.float64)[:, None].expand(45, 45)
    plane = (1.0 + 0.002 * yy)[None, None].clone()
    holed = plane.clone()
    holed[..., 20:25, 20:25] = 0.0
    a = dhog(plane, block_norm=None).view(9, 9, 9)
    b = dhog(holed, block_norm=None).view(9, 9, 9)
    torch.testing.assert_close(a[:3], b[:3])
    # the hole only removes votes; it never adds any
    assert (b <= a + 1e-12).all()


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_no_nan_on_degenerate_inputs(device, dtype):
    cases = {
        "constant": torch.full((2, 1, 27, 27), 0.7, dtype=dtype),
        "all_missing": torch.zeros(2, 1, 27, 27, dtype=dtype),
    }
    one = torch.zeros(2, 1, 27, 27, dtype=dtype)
    one[..., 13, 13] = 0.9
    cases["one_pixel"] = one
    for name, depth in cases.items():
        for norm in NORMS:
            d = depth.to(device).requires_grad_(True)
            out = dhog(d, block_norm=norm)
            assert torch.isfinite(out).all(), (name, norm)
            assert out.abs().max() == 0, (name, norm)  # nothing valid to vote
            out.sum().backward()
            assert torch.isfinite(d.grad).all(), (name, norm)
            h = hog(depth.to(device), 9, (9, 9), (2, 2), norm, "hard")
            assert torch.isfinite(h).all()
    # one pixel object in a plain (unmasked) HOG: finite, non-zero
    h = hog(one.to(device), 9, (9, 9), (1, 1), "L1-sqrt", "linear")
    assert torch.isfinite(h).all() and h.abs().sum() > 0


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu():
    torch.manual_seed(0)
    depth = torch.rand(4, 1, 64, 64) + 0.5
    torch.testing.assert_close(dhog(depth.cuda()).cpu(), dhog(depth), atol=1e-4, rtol=1e-4)


def test_large_batches_are_chunked_without_changing_the_result(monkeypatch):
    import rgbdpose.features.gradient_histograms as hist_module  # where the chunked path reads HOG_CHUNK
    from rgbdpose.features import dhog

    g = torch.Generator().manual_seed(5)
    depth = torch.rand(70, 1, 36, 45, generator=g, dtype=torch.float64)
    mask = depth > 0.1
    chunked = dhog(depth, mask=mask)  # 70 > HOG_CHUNK = 32: three chunks
    monkeypatch.setattr(hist_module, "HOG_CHUNK", 1000)
    whole = dhog(depth, mask=mask)
    assert torch.equal(chunked, whole)
    with pytest.raises(ValueError):
        dhog(depth, mask=mask[:65])  # a mask of the wrong batch size still fails


def test_in_place_fast_path_equals_the_autograd_path():
    from rgbdpose.features import hog

    g = torch.Generator().manual_seed(11)
    img = torch.rand(3, 2, 33, 41, generator=g, dtype=torch.float64)
    mask = torch.rand(3, 1, 33, 41, generator=g) > 0.2
    for binning in ("linear", "hard"):
        with torch.no_grad():
            fast = hog(img, binning=binning, mask=mask, cells=(4, 5), cells_per_block=(2, 2))
        slow = hog(img.clone().requires_grad_(True), binning=binning, mask=mask, cells=(4, 5), cells_per_block=(2, 2))
        torch.testing.assert_close(fast, slow.detach(), rtol=0, atol=1e-12)


def test_buffered_single_channel_path_equals_the_autograd_path():
    """One channel without autograd takes the buffered path; it must match the general one."""
    from rgbdpose.features import dhog, hog

    g = torch.Generator().manual_seed(12)
    depth = 0.5 + torch.rand(40, 1, 29, 37, generator=g, dtype=torch.float64)
    depth[:, :, 3:9, 5:14] = 0.0  # a hole: its border must not vote
    mask = torch.rand(40, 1, 29, 37, generator=g) > 0.1
    for m in (None, mask):
        with torch.no_grad():
            fast = dhog(depth, mask=m, cells=(5, 6))
        slow = dhog(depth.clone().requires_grad_(True), mask=m, cells=(5, 6)).detach()
        torch.testing.assert_close(fast, slow, rtol=0, atol=1e-12)
    # dhog is HOG of depth in millimetres with the depth > 0 mask, whatever the path.
    with torch.no_grad():
        ref = hog(depth * 1000.0, cells=(5, 6), cells_per_block=(1, 1), mask=depth > 0)
        torch.testing.assert_close(dhog(depth, cells=(5, 6)), ref, rtol=0, atol=1e-12)


def test_dhog_rejects_a_non_positive_depth_scale():
    from rgbdpose.features import dhog

    with pytest.raises(ValueError, match="depth_scale"):
        dhog(torch.rand(1, 1, 20, 20), depth_scale=0.0)
