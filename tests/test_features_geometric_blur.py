"""Tests for rgbdpose.features.geometric_blur."""

import math

import pytest
import torch
import torch.nn.functional as F

from rgbdpose.features import GeometricBlur, geometric_blur, oriented_edges, scale_radii
from rgbdpose.features.geometric_blur import ring_offsets

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
SMALL = dict(radii=(0, 2, 4), points=(1, 4, 6))  # 11 points x 4 channels = 44


def _reference_gb(image, keypoints, alpha, beta, radii, points, channels=4):
    """Independent slow reference: direct 2-D Gaussian conv (zero padding) per ring,
    then bilinear interpolation by hand; samples outside the image are 0."""
    e = oriented_edges(image, channels)[0]  # (C, H, W)
    c, h, w = e.shape
    offs = ring_offsets(radii, points, torch.float64)
    out = torch.zeros(keypoints.shape[0], c, offs.shape[0], dtype=torch.float64)
    start = 0
    for r, n in zip(radii, points):
        s = alpha * r + beta
        rad = h + w
        t = torch.arange(-rad, rad + 1, dtype=torch.float64)
        g = torch.exp(-0.5 * (t / s) ** 2)
        g = g / g.sum()
        k2 = (g[:, None] * g[None, :])[None, None].expand(c, 1, -1, -1)
        blurred = F.conv2d(e[:, None], k2, padding=rad)[:, 0]  # (C, H, W)
        for p in range(keypoints.shape[0]):
            for q in range(start, start + n):
                x, y = (keypoints[p] + offs[q]).tolist()
                if not (0 <= x <= w - 1 and 0 <= y <= h - 1):
                    continue
                x0, y0 = min(int(math.floor(x)), w - 2), min(int(math.floor(y)), h - 2)
                fx, fy = x - x0, y - y0
                out[p, :, q] = ((1 - fx) * (1 - fy) * blurred[:, y0, x0]
                                + fx * (1 - fy) * blurred[:, y0, x0 + 1]
                                + (1 - fx) * fy * blurred[:, y0 + 1, x0]
                                + fx * fy * blurred[:, y0 + 1, x0 + 1])
        start += n
    d = out.reshape(keypoints.shape[0], -1)
    return d / d.norm(dim=-1, keepdim=True).clamp_min(1e-300)


def test_default_shape_and_unit_norm():
    torch.manual_seed(0)
    img = torch.rand(2, 3, 64, 64)
    kp = torch.rand(2, 7, 2) * 63
    d = geometric_blur(img, kp)
    assert d.shape == (2, 7, 204) and d.dtype == torch.float32
    torch.testing.assert_close(d.norm(dim=-1), torch.ones(2, 7))
    assert GeometricBlur().dim == 204


def test_matches_direct_convolution_reference():
    torch.manual_seed(0)
    img = torch.rand(1, 1, 24, 20, dtype=torch.float64)
    kp = torch.tensor([[[10.0, 12.0], [3.3, 20.5], [18.7, 1.2]]], dtype=torch.float64)
    radii, points = (0, 3, 7.5), (1, 5, 8)
    out = geometric_blur(img, kp, alpha=0.5, beta=1.0, radii=radii, points=points,
                         samples_per_sigma=None)
    ref = _reference_gb(img, kp[0], 0.5, 1.0, radii, points)
    torch.testing.assert_close(out[0], ref, atol=1e-10, rtol=0)
    # the pyramid (samples_per_sigma=3) stays close to the exact blur
    fast = geometric_blur(img, kp, radii=radii, points=points, samples_per_sigma=3.0)
    assert (fast - out).norm(dim=-1).max() < 0.01


def test_channel_major_layout():
    # A vertical edge puts energy only in channel 0 (gradient along x).
    img = torch.zeros(1, 1, 40, 40, dtype=torch.float64)
    img[..., 20:] = 1.0
    d = geometric_blur(img, torch.tensor([[[19.5, 20.0]]], dtype=torch.float64),
                       radii=(0, 4, 8), points=(1, 8, 8))
    per_channel = d.view(4, 17).norm(dim=-1)
    assert per_channel[0] > 0.999 and per_channel[1:].max() < 1e-6


def test_blank_image_is_zero_without_nan():
    img = torch.zeros(2, 3, 32, 32, requires_grad=True)
    kp = torch.full((2, 4, 2), 16.0)
    d = geometric_blur(img, kp)
    assert torch.isfinite(d).all() and (d == 0).all()
    d.sum().backward()
    assert torch.isfinite(img.grad).all()


def test_invalid_rows_are_zero_and_may_hold_garbage():
    torch.manual_seed(0)
    img = torch.rand(2, 1, 30, 30)
    kp = torch.rand(2, 5, 2) * 29
    valid = torch.tensor([[True, False, True, True, False], [False] * 5])
    kp_bad = kp.clone()
    kp_bad[~valid] = float("nan")
    d = geometric_blur(img, kp_bad, valid)
    assert (d[~valid] == 0).all() and torch.isfinite(d).all()
    full = geometric_blur(img, kp)
    torch.testing.assert_close(d[valid], full[valid])


def test_batch_equals_loop_and_module():
    torch.manual_seed(0)
    img = torch.rand(3, 3, 36, 36, dtype=torch.float64)
    kp = torch.rand(3, 6, 2, dtype=torch.float64) * 35
    radii = scale_radii(size=36)
    d = geometric_blur(img, kp, radii=radii)
    loop = torch.cat([geometric_blur(img[i:i + 1], kp[i:i + 1], radii=radii)
                      for i in range(3)])
    torch.testing.assert_close(d, loop)
    torch.testing.assert_close(GeometricBlur(radii=radii)(img, kp), d)


def test_gradcheck_wrt_image():
    torch.manual_seed(0)
    img = torch.rand(1, 1, 8, 9, dtype=torch.float64, requires_grad=True)
    kp = torch.tensor([[[4.0, 3.5], [2.2, 5.0]]], dtype=torch.float64)
    for sps in (None, 2.0):
        assert torch.autograd.gradcheck(
            lambda x: geometric_blur(x, kp, samples_per_sigma=sps, **SMALL), (img,),
            fast_mode=True)


def test_translation_equivariance():
    torch.manual_seed(0)
    img = torch.zeros(1, 3, 64, 64, dtype=torch.float64)
    img[..., 8:56, 8:56] = torch.rand(1, 3, 48, 48, dtype=torch.float64)
    kp = torch.tensor([[[30.0, 31.0], [25.5, 36.25]]], dtype=torch.float64)
    radii, points = (0, 3, 6, 10), (1, 8, 8, 10)
    shift = (3, -2)  # (dx, dy)
    moved = torch.roll(img, shifts=(shift[1], shift[0]), dims=(2, 3))
    kp2 = kp + torch.tensor(shift, dtype=torch.float64)
    a = geometric_blur(img, kp, radii=radii, points=points, samples_per_sigma=None)
    b = geometric_blur(moved, kp2, radii=radii, points=points, samples_per_sigma=None)
    # Far from the border (the blur of the content decays to ~1e-13 at the edge)
    torch.testing.assert_close(a, b, atol=1e-9, rtol=0)
    # the pyramid grids move with the image only approximately
    a3 = geometric_blur(img, kp, radii=radii, points=points)
    b3 = geometric_blur(moved, kp2, radii=radii, points=points)
    assert (a3 - b3).norm(dim=-1).max() < 0.01


def test_scale_radii():
    assert scale_radii((0, 4, 8, 16, 32, 50), 128) == (0.0, 3.2, 6.4, 12.8, 25.6, 40.0)
    assert scale_radii((0, 50), (96, 80), reference=160) == (0.0, 30.0)
    assert scale_radii((1, 2), 160) == (1.0, 2.0)
    with pytest.raises(ValueError, match="positive size"):
        scale_radii((1,), 0)


def test_bad_inputs():
    img = torch.rand(1, 3, 20, 20)
    kp = torch.full((1, 2, 2), 5.0)
    with pytest.raises(ValueError, match=r"\(B, C, H, W\)"):
        geometric_blur(img[0], kp)
    with pytest.raises(ValueError, match="1 \\(grey\\) or 3"):
        geometric_blur(torch.rand(1, 4, 20, 20), kp)
    with pytest.raises(ValueError, match=r"keypoints of shape \(1, K, 2\)"):
        geometric_blur(img, kp[0])
    with pytest.raises(ValueError, match="inside the image"):
        geometric_blur(img, torch.tensor([[[5.0, 5.0], [20.0, 3.0]]]))
    with pytest.raises(ValueError, match="same non-zero length"):
        geometric_blur(img, kp, radii=(0, 4), points=(1,))
    with pytest.raises(TypeError, match="bool valid"):
        geometric_blur(img, kp, valid=torch.ones(1, 2))


@pytest.mark.parametrize("device", DEVICES)
def test_float32_and_float64_agree(device):
    torch.manual_seed(0)
    img = torch.rand(2, 3, 48, 48, dtype=torch.float64)
    kp = torch.rand(2, 5, 2, dtype=torch.float64) * 47
    r = scale_radii(size=48)
    d64 = geometric_blur(img.to(device), kp.to(device), radii=r)
    d32 = geometric_blur(img.float().to(device), kp.float().to(device), radii=r)
    assert d64.dtype == torch.float64 and d32.dtype == torch.float32
    assert d64.device.type == device
    torch.testing.assert_close(d32.double().cpu(), d64.cpu(), atol=1e-4, rtol=0)


def test_sobel_matches_kornia_spatial_gradient():
    """Our separable Sobel / 8 with replicate padding against kornia's reference filter."""
    import kornia

    from rgbdpose.features.edges import sobel_gradients

    g = torch.Generator().manual_seed(2)
    x = torch.rand(3, 1, 21, 26, generator=g, dtype=torch.float64)
    gx, gy = sobel_gradients(x)
    ref = kornia.filters.spatial_gradient(x, mode="sobel", order=1, normalized=True)  # (B, 1, 2, H, W)
    torch.testing.assert_close(gx, ref[:, :, 0], rtol=0, atol=1e-12)
    torch.testing.assert_close(gy, ref[:, :, 1], rtol=0, atol=1e-12)
