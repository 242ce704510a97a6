"""Interest points for Geometric Blur: greedy non-max suppression on the edge map.

docs/method.md §2 [recon]: points on the max-over-channels edge map, inside the object
mask, strongest first, with a repulsion radius of about 5 px.
"""

from __future__ import annotations

import math
from typing import Optional

import torch

from .edges import check_image, oriented_edges


def _disk_offsets(radius: float, width: int, device) -> torch.Tensor:
    """Flat-index offsets of the pixels at distance < radius from a point (incl. itself)."""
    r = max(int(math.ceil(radius)) - 1, 0)
    d = torch.arange(-r, r + 1, device=device)
    dy, dx = torch.meshgrid(d, d, indexing="ij")
    keep = (dx * dx + dy * dy) < radius * radius
    keep |= (dx == 0) & (dy == 0)
    return dy[keep], dx[keep]


def _check_settings(image: torch.Tensor, mask: Optional[torch.Tensor], k, min_distance, border, reduce) -> None:
    """The checks of :func:`select_keypoints`' arguments other than the image."""
    if not isinstance(k, int) or isinstance(k, bool) or k < 1:
        raise ValueError(f"expected k to be a positive int, got {k!r}")
    if not (isinstance(min_distance, (int, float)) and min_distance > 0):
        raise ValueError(f"expected min_distance > 0, got {min_distance!r}")
    if not isinstance(border, int) or border < 0:
        raise ValueError(f"expected border to be a non-negative int, got {border!r}")
    if reduce not in ("max", "sum"):
        raise ValueError(f"expected reduce 'max' or 'sum', got {reduce!r}")
    b, _, h, w = image.shape
    if mask is not None:
        if not isinstance(mask, torch.Tensor) or mask.dtype != torch.bool:
            raise TypeError(f"expected a bool mask tensor, got "
                            f"{getattr(mask, 'dtype', type(mask).__name__)}")
        if tuple(mask.shape) != (b, 1, h, w):
            raise ValueError(f"expected mask of shape {(b, 1, h, w)}, got {tuple(mask.shape)}")


def _allowed_score(image: torch.Tensor, mask: Optional[torch.Tensor], border: int, threshold: float,
                   channels: int, reduce: str) -> torch.Tensor:
    """(B, H, W) contiguous edge score, the dtype's minimum where no point may go."""
    _, _, h, w = image.shape
    edges = oriented_edges(image, channels)
    score = edges.amax(dim=1) if reduce == "max" else edges.sum(dim=1)  # (B, H, W)
    allowed = torch.ones_like(score, dtype=torch.bool)
    if mask is not None:
        allowed &= mask[:, 0].to(score.device)
    if border > 0:
        allowed[:, :border] = False
        allowed[:, h - border:] = False
        allowed[:, :, :border] = False
        allowed[:, :, w - border:] = False
    allowed &= score > threshold
    neg = torch.finfo(score.dtype).min
    return torch.where(allowed, score, neg).contiguous()


def _greedy_nms(score: torch.Tensor, k: int, min_distance: float) -> tuple[torch.Tensor, torch.Tensor]:
    """k rounds of take-the-best-then-suppress-its-disk on ``score`` (modified in place).

    Returns the (B, k) flat pixel index of each pick and the (B, k) bool of the picks that
    were above the dtype's minimum.
    """
    b, h, w = score.shape
    neg = torch.finfo(score.dtype).min
    flat_score = score.view(-1)
    # argmax over a whole map is slow on CPU; keep each row's max and search in two
    # steps (first row holding the best value, then the first column in it), which also
    # gives ties to the first pixel in raster order. Only rows near a pick change.
    row_max = score.amax(dim=-1)  # (B, H)

    dy, dx = _disk_offsets(float(min_distance), w, score.device)
    span = torch.arange(int(dy.min()), int(dy.max()) + 1, device=score.device)
    rows = torch.arange(b, device=score.device)
    picks = torch.zeros(b, k, dtype=torch.long, device=score.device)
    valid = torch.zeros(b, k, dtype=torch.bool, device=score.device)
    for i in range(k):  # a loop over the k picks, batched over images
        py = row_max.argmax(dim=1)
        best = row_max[rows, py]
        px = score[rows, py].argmax(dim=1)
        ok = best > neg
        picks[:, i] = py * w + px
        valid[:, i] = ok
        ny, nx = py[:, None] + dy, px[:, None] + dx  # (B, disk)
        inside = (ny >= 0) & (ny < h) & (nx >= 0) & (nx < w)
        # Offsets outside the image are sent to the pick itself, suppressed anyway.
        flat = torch.where(inside, ny * w + nx, (py * w + px)[:, None]) + (rows * h * w)[:, None]
        flat_score.index_fill_(0, flat.view(-1), neg)
        touched = (py[:, None] + span).clamp(0, h - 1)  # (B, rows of the disk)
        row_max.scatter_(1, touched, score[rows[:, None], touched].amax(dim=-1))
    return picks, valid


@torch.no_grad()
def select_keypoints(
    image: torch.Tensor,
    mask: Optional[torch.Tensor] = None,
    k: int = 45,
    min_distance: float = 5,
    border: int = 0,
    threshold: float = 0.0,
    channels: int = 4,
    reduce: str = "max",
) -> tuple[torch.Tensor, torch.Tensor]:
    """Up to ``k`` strongest edge points per image, greedy NMS, batched.

    The score is the oriented edge energy of :func:`oriented_edges` (the channels
    Geometric Blur samples), reduced over channels by ``reduce`` ('max' as specified;
    'sum' gives the plain gradient magnitude, which does not favour edges aligned with a
    channel centre). Each of the k rounds takes every image's highest remaining score,
    then suppresses all pixels closer than ``min_distance`` to it, so any two returned
    points are at least ``min_distance`` apart. Ties go to the first pixel in raster
    order. A round whose best score is not above ``threshold`` (or which is outside the
    mask / border) yields an invalid row.

    Args:
        image: (B, C, H, W), C in {1, 3}.
        mask: optional bool (B, 1, H, W); points lie where it is True.
        k: points per image (>= 1).
        min_distance: repulsion radius in pixels (> 0).
        border: points keep at least this many pixels from the image edge.
        threshold: minimum edge score of a valid point (default: any edge, > 0).
        channels: orientation channels of the edge map.
        reduce: 'max' or 'sum' over channels.

    Returns:
        keypoints: (B, k, 2) float (x, y) pixel coordinates, zeros where invalid.
        valid: (B, k) bool.

    Example:
        >>> img = torch.zeros(1, 1, 32, 32); img[..., 16:] = 1.0
        >>> kp, ok = select_keypoints(img, k=3)
        >>> kp[0, ok[0]][:, 0]  # the points sit on the vertical edge
        tensor([15., 15., 15.])
    """
    check_image(image)
    _check_settings(image, mask, k, min_distance, border, reduce)
    score = _allowed_score(image, mask, border, threshold, channels, reduce)
    picks, valid = _greedy_nms(score, k, min_distance)
    w = image.shape[-1]
    xy = torch.stack([picks % w, picks // w], dim=-1).to(image.dtype)
    xy = torch.where(valid[..., None], xy, 0.0)
    return xy, valid
