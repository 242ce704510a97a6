"""Geometric Blur (Berg & Malik 2001; Berg, Berg & Malik 2005) as a batched torch op.

Parameters follow A. Berg's reference settings (docs/method.md §2, [ref]): 4 oriented
edge channels, rings r = (0, 4, 8, 16, 32, 50) px with (1, 8, 8, 10, 12, 12) points, blur
std sigma = alpha * r + beta with alpha = 0.5, beta = 1 px; 4 x 51 = 204 dimensions,
L2-normalised over the whole vector.

Each ring's blur is exact separable Gaussian filtering with zero padding, written as two
matrix products ``G_y @ E @ G_x^T`` (the Toeplitz blur matrices hold the whole, untruncated
Gaussian), so its cost does not grow with sigma. With ``samples_per_sigma`` set, a ring's
blurred image is evaluated on a coarser grid (spacing about sigma / samples_per_sigma, a
Gaussian pyramid level) before bilinear sampling, which makes the large rings cheap.
"""

from __future__ import annotations

import math
from typing import Optional, Sequence, Union

import torch
import torch.nn.functional as F
from torch import nn

from .edges import check_image, oriented_edges

DEFAULT_RADII = (0.0, 4.0, 8.0, 16.0, 32.0, 50.0)
DEFAULT_POINTS = (1, 8, 8, 10, 12, 12)
# Crop side (px) at which the reference radii apply. With 160, the outer ring is 40 px on
# the pipeline's 128 px crops (30 px on 96 px crops): from a point near the object
# centre the 80 px wide outer ring spans most of the object, but not the whole crop, so
# the descriptor stays local. Berg's settings were made for objects of roughly this size.
REFERENCE_SIZE = 160


def scale_radii(
    radii: Sequence[float] = DEFAULT_RADII,
    size: Union[int, Sequence[int]] = REFERENCE_SIZE,
    reference: int = REFERENCE_SIZE,
) -> tuple[float, ...]:
    """Scale ring radii linearly with the crop size: r' = r * size / reference.

    The blur follows through sigma = alpha * r' + beta; beta (the 1 px base blur) is a
    pixel-level constant and is not scaled.

    Args:
        radii: radii in pixels at the reference crop size.
        size: crop side in pixels, or (H, W) (the longer side is used, as letterboxing
            fits the longer side of the object box to the crop).
        reference: crop side at which ``radii`` apply (default 160 px).

    Returns:
        Tuple of scaled radii.

    Example:
        >>> scale_radii((0, 4, 8, 16, 32, 50), 128)
        (0.0, 3.2, 6.4, 12.8, 25.6, 40.0)
    """
    if isinstance(size, (tuple, list)):
        if len(size) != 2:
            raise ValueError(f"expected size as an int or (H, W), got {size!r}")
        size = max(size)
    if not (isinstance(size, (int, float)) and size > 0):
        raise ValueError(f"expected a positive size, got {size!r}")
    if not (isinstance(reference, (int, float)) and reference > 0):
        raise ValueError(f"expected a positive reference size, got {reference!r}")
    return tuple(round(float(r) * size / reference, 10) for r in radii)


def ring_offsets(radii: Sequence[float], points: Sequence[int],
                 dtype=torch.float32, device=None) -> torch.Tensor:
    """(sum(points), 2) sample offsets (dx, dy), ring by ring, angles 2*pi*k/n from +x.

    Angles turn from +x towards +y (image rows go down).
    """
    out = []
    for r, n in zip(radii, points):
        a = torch.arange(n, dtype=torch.float64) * (2.0 * math.pi / n)
        out.append(torch.stack([r * torch.cos(a), r * torch.sin(a)], dim=-1))
    return torch.cat(out).to(dtype=dtype, device=device)


def _blur_matrix(size: int, sigma: float, n_out: int, dtype, device) -> torch.Tensor:
    """(n_out, size) matrix: Gaussian blur with zero padding, sampled at n_out points.

    Output points span [0, size - 1] evenly (n_out == size: every pixel). Rows are
    normalised by the discrete kernel's full sum, so the image border loses mass (zeros
    outside) rather than being renormalised.
    """
    pos = torch.linspace(0.0, size - 1.0, n_out, dtype=torch.float64)
    d = pos[:, None] - torch.arange(size, dtype=torch.float64)[None, :]
    g = torch.exp(-0.5 * (d / sigma) ** 2)
    span = torch.arange(-(size + int(4 * sigma) + 2), size + int(4 * sigma) + 3,
                        dtype=torch.float64)
    z = torch.exp(-0.5 * (span / sigma) ** 2).sum()
    g = g / z
    # Far tails underflow to denormal floats, which make the blur products ~10x slower on
    # x86 CPUs; weights below 1e-12 of the peak change no descriptor beyond 1e-10.
    g = torch.where(g < 1e-12 * g.max(), torch.zeros((), dtype=g.dtype), g)
    return g.to(dtype=dtype, device=device)


def _bilinear_blur_rows(coord: torch.Tensor, size: int, sigma: float, dtype, device):
    """(B, P, size) weights: bilinear interpolation (at ``coord``) of the blur matrix rows.

    Row p, applied to a signal, equals linearly interpolating the full-resolution blurred
    signal at coord[p] between pixels x0 = floor(coord) and x0 + 1, as grid_sample does.
    """
    full = _blur_matrix(size, sigma, size, dtype, device)  # (size, size)
    c = coord.clamp(0, size - 1)
    x0 = c.floor().clamp(max=size - 2).long()
    f = (c - x0.to(dtype))[..., None]
    return full[x0] * (1.0 - f) + full[x0 + 1] * f


def _check_rings(radii, points, alpha, beta):
    if len(radii) != len(points) or len(radii) == 0:
        raise ValueError(f"expected radii and points of the same non-zero length, got "
                         f"{len(radii)} radii and {len(points)} point counts")
    if any(not isinstance(n, int) or isinstance(n, bool) or n < 1 for n in points):
        raise ValueError(f"expected positive int point counts, got {tuple(points)}")
    if any(float(r) < 0 for r in radii):
        raise ValueError(f"expected non-negative radii, got {tuple(radii)}")
    if any(alpha * float(r) + beta <= 0 for r in radii):
        raise ValueError(f"expected sigma = alpha * r + beta > 0 for every ring, got "
                         f"alpha={alpha}, beta={beta}, radii={tuple(radii)}")


def check_keypoints(keypoints, valid, image):
    b, _, h, w = image.shape
    if not isinstance(keypoints, torch.Tensor):
        raise TypeError(f"expected keypoints to be a torch.Tensor, got "
                        f"{type(keypoints).__name__}")
    if keypoints.ndim != 3 or keypoints.shape[0] != b or keypoints.shape[2] != 2:
        raise ValueError(f"expected keypoints of shape ({b}, K, 2), got "
                         f"{tuple(keypoints.shape)}")
    if not keypoints.is_floating_point():
        raise TypeError(f"expected floating-point keypoints, got dtype {keypoints.dtype}")
    if valid is None:
        valid = torch.ones(keypoints.shape[:2], dtype=torch.bool, device=keypoints.device)
    else:
        if not isinstance(valid, torch.Tensor) or valid.dtype != torch.bool:
            raise TypeError(f"expected a bool valid mask, got "
                            f"{getattr(valid, 'dtype', type(valid).__name__)}")
        if tuple(valid.shape) != tuple(keypoints.shape[:2]):
            raise ValueError(f"expected valid of shape {tuple(keypoints.shape[:2])}, got "
                             f"{tuple(valid.shape)}")
    kp = keypoints.detach()
    x, y = kp[..., 0], kp[..., 1]
    inside = torch.isfinite(kp).all(-1) & (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
    bad = valid.to(kp.device) & ~inside
    if bool(bad.any()):
        i = bad.nonzero()[0].tolist()
        raise ValueError(f"expected valid keypoints inside the image, x in [0, {w - 1}] and "
                         f"y in [0, {h - 1}]; got (x, y) = {tuple(kp[i[0], i[1]].tolist())} "
                         f"at (batch, point) = {tuple(i)}")
    return valid


def _grid_size(size: int, sigma: float, samples_per_sigma: Optional[float]) -> int:
    """Points of a ring's blur grid along one side: every pixel, or about samples_per_sigma per sigma."""
    if samples_per_sigma is None:
        return size
    return min(size, int(math.ceil((size - 1) * samples_per_sigma / sigma)) + 1)


def _grid_blurs(edges: torch.Tensor, grid_rings: list[int], sigmas: Sequence[float],
                samples_per_sigma: Optional[float], dtype, device) -> tuple[dict, dict]:
    """The y blur matrices of the grid-sampled rings and the edges blurred along x for each.

    Returns ``(gy, along_x)``, dicts by ring index: ``gy[j]`` is (Ny_j, H), ``along_x[j]`` is
    (B, C, H, Nx_j), so ``gy[j] @ along_x[j]`` is ring j's blurred image on its grid.
    """
    h, w = edges.shape[-2:]
    gx = {j: _blur_matrix(w, sigmas[j], _grid_size(w, sigmas[j], samples_per_sigma), dtype, device)
          for j in grid_rings}
    gy = {j: _blur_matrix(h, sigmas[j], _grid_size(h, sigmas[j], samples_per_sigma), dtype, device)
          for j in grid_rings}
    along_x = {}
    if grid_rings:
        # One product blurs along x for every pyramid ring at once: (B, C, H, sum Nx_j).
        cat = torch.matmul(edges, torch.cat([gx[j] for j in grid_rings], dim=0).t())
        along_x = dict(zip(grid_rings, cat.split([gx[j].shape[0] for j in grid_rings], -1)))
    return gy, along_x


def _sample_direct(edges: torch.Tensor, pos: torch.Tensor, sigma: float, dtype, device) -> torch.Tensor:
    """(B, C, K, n) blurred edges at the (B, K, n, 2) points ``pos``, each one separable weighted sum."""
    b, _, h, w = edges.shape
    k, n = pos.shape[1:3]
    wx = _bilinear_blur_rows(pos[..., 0].reshape(b, -1), w, sigma, dtype, device)
    wy = _bilinear_blur_rows(pos[..., 1].reshape(b, -1), h, sigma, dtype, device)
    t = torch.matmul(edges, wx.transpose(1, 2)[:, None])  # (B, C, H, P)
    return (t * wy.transpose(1, 2)[:, None]).sum(2).view(b, -1, k, n)


def _sample_rings(edges: torch.Tensor, kp: torch.Tensor, radii: Sequence[float], points: Sequence[int],
                  sigmas: Sequence[float], samples_per_sigma: Optional[float]) -> torch.Tensor:
    """(B, C, K, sum(points)) samples of each ring's blurred edges around the (B, K, 2) keypoints ``kp``."""
    b, _, h, w = edges.shape
    k = kp.shape[1]
    dtype, device = kp.dtype, kp.device
    offsets = ring_offsets(radii, points, dtype, device)
    starts = [sum(points[:j]) for j in range(len(points))]
    scale = torch.tensor([2.0 / (w - 1), 2.0 / (h - 1)], dtype=dtype, device=device)
    limit = torch.tensor([w - 1.0, h - 1.0], dtype=dtype, device=device)

    # Two exact-equivalent ways per ring (same values as bilinear sampling of the
    # full-resolution blur): with few samples (K * n < image side) each sample is one
    # separable weighted sum over the image ("direct"); otherwise blur the whole image
    # (on a pyramid grid if samples_per_sigma is set) and grid_sample it.
    direct = [k * n < min(h, w) for n in points]
    grid_rings = [j for j in range(len(points)) if not direct[j]]
    gy, along_x = _grid_blurs(edges, grid_rings, sigmas, samples_per_sigma, dtype, device)

    samples = []
    for j, n in enumerate(points):
        pos = kp[:, :, None, :] + offsets[starts[j]:starts[j] + n]  # (B, K, n, 2)
        # Samples outside the image are exactly 0 (not half-interpolated with the zero
        # padding), so full-resolution and pyramid grids agree there.
        inside = ((pos >= 0) & (pos <= limit)).all(-1)[:, None].to(dtype)  # (B, 1, K, n)
        if direct[j]:
            value = _sample_direct(edges, pos, sigmas[j], dtype, device)
        else:
            blurred = torch.matmul(gy[j], along_x[j])  # (B, C, Ny_j, Nx_j)
            # align_corners=True: -1 and 1 are the first and last pixel centres, and the
            # pyramid grids span the same [0, size - 1] range, so coordinates are shared.
            value = F.grid_sample(blurred, pos * scale - 1.0, mode="bilinear",
                                  padding_mode="zeros", align_corners=True)
        samples.append(value * inside)
    return torch.cat(samples, dim=-1)


def geometric_blur(
    image: torch.Tensor,
    keypoints: torch.Tensor,
    valid: Optional[torch.Tensor] = None,
    alpha: float = 0.5,
    beta: float = 1.0,
    radii: Sequence[float] = DEFAULT_RADII,
    points: Sequence[int] = DEFAULT_POINTS,
    channels: int = 4,
    samples_per_sigma: Optional[float] = 3.0,
    eps: float = 1e-6,
) -> torch.Tensor:
    """Geometric Blur descriptors at given keypoints.

    The image becomes ``channels`` oriented edge channels (:func:`oriented_edges`; RGB
    is reduced to BT.601 grey first). Ring j is blurred with one Gaussian of std
    sigma_j = alpha * r_j + beta (zero padding) and sampled with bilinear ``grid_sample``
    at r_j * (cos, sin)(2 pi k / n_j) around each keypoint. Sample points outside
    [0, W - 1] x [0, H - 1] read exactly 0.

    Args:
        image: (B, C, H, W), C in {1, 3}.
        keypoints: (B, K, 2) float (x, y) pixel coordinates (pixel centres at integers).
        valid: optional bool (B, K); invalid rows may hold anything and give zero rows.
        alpha, beta: blur growth and base blur (px).
        radii, points: ring radii (px) and points per ring; see :func:`scale_radii`.
        channels: orientation channels.
        samples_per_sigma: grid points per sigma for the blurred images (a pyramid);
            None blurs every ring at full resolution (exact, translation equivariant).
            With 3 the bilinear error is below about 1% of the descriptor.
        eps: added inside the norm, so an all-zero descriptor stays 0 (no NaN) and the
            norm stays differentiable.

    Returns:
        (B, K, channels * sum(points)) descriptors, channel-major (channel, then ring,
        then point), unit L2 norm (or 0).

    Example:
        >>> img = torch.rand(2, 3, 64, 64)
        >>> kp = torch.full((2, 5, 2), 32.0)
        >>> geometric_blur(img, kp, radii=scale_radii(size=64)).shape
        torch.Size([2, 5, 204])
    """
    check_image(image)
    _check_rings(radii, points, alpha, beta)
    if samples_per_sigma is not None and not samples_per_sigma > 0:
        raise ValueError(f"expected samples_per_sigma > 0 or None, got {samples_per_sigma!r}")
    valid = check_keypoints(keypoints, valid, image)
    b, k = keypoints.shape[:2]
    dtype, device = image.dtype, image.device

    edges = oriented_edges(image, channels)  # (B, C, H, W)
    sigmas = [alpha * float(r) + beta for r in radii]
    kp = keypoints.to(dtype=dtype, device=device)
    kp = torch.where(valid.to(device)[..., None], kp, 0.0)  # invalid rows: harmless
    desc = _sample_rings(edges, kp, radii, points, sigmas, samples_per_sigma)  # (B, C, K, sum n)
    desc = desc.permute(0, 2, 1, 3).reshape(b, k, -1)
    desc = desc / torch.sqrt((desc * desc).sum(-1, keepdim=True) + eps * eps)
    return desc * valid.to(device=device, dtype=dtype)[..., None]


class GeometricBlur(nn.Module):
    """Module form of :func:`geometric_blur`; stores the settings and ring offsets.

    Example:
        >>> gb = GeometricBlur(radii=scale_radii(size=64))
        >>> gb(torch.rand(1, 1, 64, 64), torch.full((1, 3, 2), 30.0)).shape
        torch.Size([1, 3, 204])
    """

    def __init__(self, alpha: float = 0.5, beta: float = 1.0,
                 radii: Sequence[float] = DEFAULT_RADII,
                 points: Sequence[int] = DEFAULT_POINTS, channels: int = 4,
                 samples_per_sigma: Optional[float] = 3.0, eps: float = 1e-6) -> None:
        super().__init__()
        _check_rings(radii, points, alpha, beta)
        self.alpha, self.beta = float(alpha), float(beta)
        self.radii = tuple(float(r) for r in radii)
        self.points = tuple(int(n) for n in points)
        self.channels = int(channels)
        self.samples_per_sigma = samples_per_sigma
        self.eps = eps
        self.register_buffer("offsets", ring_offsets(self.radii, self.points),
                             persistent=False)

    @property
    def dim(self) -> int:
        """Descriptor length: channels * sum(points)."""
        return self.channels * sum(self.points)

    def forward(self, image: torch.Tensor, keypoints: torch.Tensor,
                valid: Optional[torch.Tensor] = None) -> torch.Tensor:
        return geometric_blur(image, keypoints, valid, self.alpha, self.beta, self.radii,
                              self.points, self.channels, self.samples_per_sigma, self.eps)

    def extra_repr(self) -> str:
        return (f"alpha={self.alpha}, beta={self.beta}, radii={self.radii}, "
                f"points={self.points}, channels={self.channels}, "
                f"samples_per_sigma={self.samples_per_sigma}")
