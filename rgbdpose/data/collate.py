"""Batching of variable-size RGB-D crops.

Resize policy ("letterbox"): each crop keeps its aspect ratio; it is scaled so
that it fits the target (h, w), i.e. by s = min(h / H, w / W), so the longer
side (relative to the target) fills it; the result is centred and padded.
RGB is resized bilinearly with antialiasing (PIL-like when shrinking); depth and
mask are resized nearest-neighbour ("nearest-exact", pixel-centre aligned), so
missing depth stays exactly 0, valid depths are never averaged with holes or
across object edges, and masks stay binary. Padding is rgb 0, depth 0 (missing),
mask False. The per-sample scale and offset are returned so that a pixel
(u, v) of the batch maps back to crop pixel ((u − ox) / s, (v − oy) / s).
"""

from __future__ import annotations

from typing import Sequence

import torch
import torch.nn.functional as F

__all__ = ["collate", "letterbox"]


def _check_size(size) -> tuple[int, int] | None:
    if size is None:
        return None
    if isinstance(size, int) and not isinstance(size, bool):
        size = (size, size)
    try:
        h, w = (int(s) for s in size)
    except (TypeError, ValueError):
        raise TypeError(f"size must be None, an int or an (h, w) pair of ints, got {size!r}") from None
    if h < 1 or w < 1:
        raise ValueError(f"size must be positive, got {(h, w)}")
    return h, w


def letterbox(rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor, size: tuple[int, int]):
    """Letterbox one crop to ``size``.

    Args:
        rgb: (3, H, W) float.
        depth: (1, H, W) float, 0 = missing.
        mask: (1, H, W) bool.
        size: target (h, w).

    Returns:
        (rgb (3, h, w), depth (1, h, w), mask (1, h, w) bool, scale float, offset (ox, oy) ints).
    """
    if rgb.ndim != 3 or rgb.shape[0] != 3:
        raise ValueError(f"expected rgb of shape (3, H, W), got {tuple(rgb.shape)}")
    H, W = rgb.shape[1:]
    if depth.shape != (1, H, W) or mask.shape != (1, H, W):
        raise ValueError(f"expected depth and mask of shape (1, {H}, {W}), got {tuple(depth.shape)} and "
                         f"{tuple(mask.shape)}")
    th, tw = size
    s = min(th / H, tw / W)
    nh, nw = max(1, min(th, round(H * s))), max(1, min(tw, round(W * s)))
    if (nh, nw) == (H, W):
        r, d, m = rgb, depth, mask
    else:
        r = F.interpolate(rgb[None].float(), size=(nh, nw), mode="bilinear", align_corners=False,
                          antialias=True)[0].clamp_(0, 1).to(rgb.dtype)
        d = F.interpolate(depth[None].float(), size=(nh, nw), mode="nearest-exact")[0].to(depth.dtype)
        m = F.interpolate(mask[None].to(torch.uint8), size=(nh, nw), mode="nearest-exact")[0].bool()
    oy, ox = (th - nh) // 2, (tw - nw) // 2
    ro = rgb.new_zeros((3, th, tw))
    do = depth.new_zeros((1, th, tw))
    mo = torch.zeros((1, th, tw), dtype=torch.bool, device=mask.device)
    ro[:, oy:oy + nh, ox:ox + nw] = r
    do[:, oy:oy + nh, ox:ox + nw] = d
    mo[:, oy:oy + nh, ox:ox + nw] = m
    return ro, do, mo, s, (ox, oy)


def collate(samples: Sequence[dict], size: int | tuple[int, int] | None = (128, 128)) -> dict:
    """Stack dataset samples into a batch, letterboxing crops to one size.

    Args:
        samples: dicts as returned by ``RGBDObjectDataset.__getitem__``.
        size: target (h, w) (or an int for a square); ``None`` stacks as is and
            requires every crop to have the same size.

    Returns:
        dict with ``rgb`` (B, 3, h, w) float, ``depth`` (B, 1, h, w) float
        metres (0 = missing), ``mask`` (B, 1, h, w) bool, ``pose`` (B,) float64
        degrees, ``video`` and ``frame`` (B,) int64, ``loc`` (B, 2) int64,
        ``scale`` (B,) float64 and ``offset`` (B, 2) int64 (letterbox transform;
        1 and 0 for ``size=None``), and lists ``category``, ``instance``, ``path``.

    Example:
        >>> import torch
        >>> s = {"rgb": torch.rand(3, 40, 20), "depth": torch.ones(1, 40, 20), "mask": torch.ones(1, 40, 20, dtype=torch.bool),
        ...      "pose": 10.0, "category": "c", "instance": "c_1", "video": 1, "frame": 1, "loc": (1, 1), "path": "p"}
        >>> collate([s], size=(64, 64))["rgb"].shape
        torch.Size([1, 3, 64, 64])
    """
    if isinstance(samples, dict) or not isinstance(samples, Sequence) or len(samples) == 0:
        raise ValueError(f"expected a non-empty sequence of sample dicts, got {type(samples).__name__}")
    size = _check_size(size)
    need = ("rgb", "depth", "mask", "pose", "category", "instance", "video", "frame", "path")
    for i, s in enumerate(samples):
        if not isinstance(s, dict):
            raise TypeError(f"sample {i}: expected a dict, got {type(s).__name__}")
        missing = [k for k in need if k not in s]
        if missing:
            raise ValueError(f"sample {i} ({s.get('path', '?')}): missing keys {missing}")
    rgbs, depths, masks, scales, offsets = [], [], [], [], []
    if size is None:
        shapes = {tuple(s["rgb"].shape[-2:]) for s in samples}
        if len(shapes) > 1:
            raise ValueError(f"size=None needs equal crop sizes, got {sorted(shapes)}; pass size=(h, w) to letterbox")
        for s in samples:
            rgbs.append(s["rgb"]); depths.append(s["depth"]); masks.append(s["mask"])
            scales.append(1.0); offsets.append((0, 0))
    else:
        for i, s in enumerate(samples):
            try:
                r, d, m, sc, off = letterbox(s["rgb"], s["depth"], s["mask"], size)
            except ValueError as e:
                raise ValueError(f"sample {i} ({s['path']}): {e}") from None
            rgbs.append(r); depths.append(d); masks.append(m); scales.append(sc); offsets.append(off)
    return {
        "rgb": torch.stack(rgbs),
        "depth": torch.stack(depths),
        "mask": torch.stack(masks).bool(),
        "pose": torch.tensor([float(s["pose"]) for s in samples], dtype=torch.float64),
        "video": torch.tensor([int(s["video"]) for s in samples], dtype=torch.int64),
        "frame": torch.tensor([int(s["frame"]) for s in samples], dtype=torch.int64),
        "loc": torch.tensor([tuple(s.get("loc", (0, 0))) for s in samples], dtype=torch.int64),
        "scale": torch.tensor(scales, dtype=torch.float64),
        "offset": torch.tensor(offsets, dtype=torch.int64),
        "category": [s["category"] for s in samples],
        "instance": [s["instance"] for s in samples],
        "path": [s["path"] for s in samples],
    }
