"""The CNN's input: RGB-D crops turned into fixed-size planes (RGB, normalised depth, holes, mask)."""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = ["RGBD_CHANNELS", "DEPTH_PLANE", "HOLE_PLANE", "prepare_rgbd"]

#: Channel names of :func:`prepare_rgbd`'s output, in order (with the mask plane).
RGBD_CHANNELS: tuple[str, ...] = ("r", "g", "b", "depth", "hole", "mask")
#: Indices of the depth and the hole plane in :data:`RGBD_CHANNELS`.
DEPTH_PLANE, HOLE_PLANE = 3, 4


def _check_image(name: str, t, channels: int) -> None:
    if not isinstance(t, torch.Tensor):
        raise TypeError(f"expected {name} to be a torch.Tensor, got {type(t).__name__}")
    if t.ndim != 4 or t.shape[1] != channels:
        raise ValueError(f"expected {name} of shape (B, {channels}, H, W), got {tuple(t.shape)}")


def _pad_to_square(t: torch.Tensor, value: float) -> torch.Tensor:
    h, w = t.shape[-2:]
    s = max(h, w)
    top, left = (s - h) // 2, (s - w) // 2
    return F.pad(t, (left, s - w - left, top, s - h - top), value=value)


def _resize(t: torch.Tensor, size: int) -> torch.Tensor:
    """``t`` resized to (size, size) with antialiased bilinear filtering (as it is if already that size)."""
    if t.shape[-2:] == (size, size):
        return t
    return F.interpolate(t, size=(size, size), mode="bilinear", align_corners=False, antialias=True)


def _checked_mask(rgb, depth, mask, size, depth_scale) -> torch.Tensor:
    """The checks of :func:`prepare_rgbd`'s inputs; returns the mask (all ones for None)."""
    _check_image("rgb", rgb, 3)
    _check_image("depth", depth, 1)
    b, _, h, w = rgb.shape
    if depth.shape[0] != b or depth.shape[-2:] != rgb.shape[-2:]:
        raise ValueError(f"expected depth of shape ({b}, 1, {h}, {w}), got {tuple(depth.shape)}")
    if mask is None:
        mask = torch.ones_like(depth, dtype=torch.bool)
    _check_image("mask", mask, 1)
    if mask.shape != depth.shape:
        raise ValueError(f"expected mask of shape {tuple(depth.shape)}, got {tuple(mask.shape)}")
    if mask.dtype != torch.bool:
        raise TypeError(f"expected a bool mask, got dtype {mask.dtype}")
    if not isinstance(size, int) or size < 8:
        raise ValueError(f"expected size to be an int >= 8, got {size!r}")
    if not depth_scale > 0:
        raise ValueError(f"expected depth_scale > 0, got {depth_scale}")
    return mask


def _centred_depth(d: torch.Tensor, valid: torch.Tensor, mask: torch.Tensor, depth_scale: float) -> torch.Tensor:
    """(B, 1, H, W) depth minus each image's median object depth, over ``depth_scale``; 0 at holes."""
    b = d.shape[0]
    # Per-image median of the object's valid depth; fall back to all valid pixels.
    flat_d = d.reshape(b, -1)
    obj = (valid & mask).reshape(b, -1)
    anyv = valid.reshape(b, -1)
    use = torch.where(obj.any(dim=1, keepdim=True), obj, anyv)
    med = torch.zeros(b, dtype=d.dtype, device=d.device)
    for i in range(b):  # a masked median has no batched torch op; B is small
        if use[i].any():
            med[i] = flat_d[i][use[i]].median()
    return torch.where(valid, (d - med.view(b, 1, 1, 1)) / depth_scale, torch.zeros_like(d))


def prepare_rgbd(
    rgb: torch.Tensor,
    depth: torch.Tensor,
    mask: torch.Tensor | None,
    size: int = 64,
    *,
    depth_scale: float = 0.1,
    depth_clip: float = 5.0,
    with_mask: bool = True,
    keep_aspect: bool = True,
) -> torch.Tensor:
    """Turn RGB-D crops into the CNN's fixed-size "4-channel RGB-D plus hole/mask planes".

    Depth is normalised per image: the median valid depth of the object (``mask & valid``;
    the whole valid region if the mask has no valid depth) is subtracted and the result is
    divided by ``depth_scale`` metres, so the network sees shape, not distance to the camera.
    The result is clipped to ±``depth_clip`` (far background would otherwise dominate) and
    holes are 0, with the hole plane saying where they are. An image with no valid depth at
    all gives a zero depth plane and an all-one hole plane, never NaN.

    Resizing: crops are first padded to a square (``keep_aspect``; padding counts as
    missing depth and background), then resized with antialiased bilinear filtering. Depth
    is resized as ``resize(d · valid) / resize(valid)`` so holes never blend into depth;
    a resized pixel is a hole where less than half of its footprint had depth.

    Args:
        rgb: (B, 3, H, W) float in [0, 1].
        depth: (B, 1, H, W) metres, 0 = missing.
        mask: (B, 1, H, W) bool object mask, or None (then the whole valid region is used
            for the median and the mask plane is all ones).
        size: output side in pixels.
        depth_scale: metres per unit of the normalised depth plane.
        depth_clip: clip of the normalised depth, in units of ``depth_scale``.
        with_mask: append the mask plane (6 channels); False gives 5 channels.
        keep_aspect: pad to a square before resizing instead of stretching.

    Returns:
        (B, 6, size, size) float32 (or (B, 5, size, size) without the mask plane), on the
        input's device, channels as in ``RGBD_CHANNELS``.

    Example:
        >>> rgb = torch.rand(2, 3, 40, 30); depth = torch.full((2, 1, 40, 30), 0.8)
        >>> prepare_rgbd(rgb, depth, depth > 0, size=32).shape
        torch.Size([2, 6, 32, 32])
    """
    mask = _checked_mask(rgb, depth, mask, size, depth_scale)
    h, w = rgb.shape[-2:]
    rgb = rgb.float()
    d = torch.nan_to_num(depth.float(), nan=0.0, posinf=0.0, neginf=0.0)
    valid = d > 0
    d = torch.where(valid, d, torch.zeros_like(d))
    dn = _centred_depth(d, valid, mask, depth_scale)
    vf = valid.float()
    mf = mask.float()

    if keep_aspect and h != w:
        rgb, dn, vf, mf = (_pad_to_square(t, 0.0) for t in (rgb, dn, vf, mf))

    rgb_r = _resize(rgb, size).clamp(0.0, 1.0)
    num, den = _resize(dn * vf, size), _resize(vf, size)
    has_depth = den >= 0.5
    # den >= 0.5 wherever has_depth, so the division is safe there.
    d_r = torch.where(has_depth, num / den.clamp_min(0.5), torch.zeros_like(num)).clamp(-depth_clip, depth_clip)
    planes = [rgb_r, d_r, (~has_depth).float()]
    if with_mask:
        planes.append((_resize(mf, size) >= 0.5).float())
    return torch.cat(planes, dim=1).contiguous()
