"""Cell histograms of oriented gradients: the pooling stage of HOG, before block normalisation.

``binning="hard"`` reproduces ``skimage.feature.hog`` (scikit-image 0.2x, ``_hog.py`` and
``_hoghistogram.pyx``): [-1, 0, 1] gradients without the 1/2 and with zero borders,
unsigned orientation in degrees mod 180, hard bins [k*w, (k+1)*w) with w = 180/n
(bounds in float32, as the Cython code computes them), cell value = mean magnitude,
remainder pixels dropped. ``binning="linear"`` (the differentiable default) splits each
vote between the two nearest bin centres (k + 0.5) * w, cyclically.

Cell pooling is a ``scatter_add`` of (at most) two votes per pixel into a (bin, cell) table,
so the cost does not grow with the number of orientations. The blocks and their norms are
in :mod:`rgbdpose.features.hog`.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Optional

import torch
import torch.nn.functional as F
from torch import Tensor

from .edges import safe_magnitude_angle

__all__ = ["CellGrid", "cell_grid", "cell_histograms", "HOG_CHUNK"]


class CellGrid(NamedTuple):
    """Which cell each pixel pools into.

    ``cell_map`` ``(1, 1, H, W)`` indexes a ``(rows + 1) x (cols + 1)`` table whose last row
    and column collect the remainder pixels that skimage drops; ``row_size`` and ``col_size``
    are the pixels per cell along each axis.
    """

    cell_map: Tensor
    row_size: Tensor
    col_size: Tensor
    rows: int
    cols: int


def _axis_cells(size: int, per_cell: Optional[int], n_cells: Optional[int], device):
    """Cell index of every pixel along one axis (n = dropped remainder) and cell sizes."""
    pos = torch.arange(size, device=device)
    if n_cells is None:  # skimage: cells of `per_cell` pixels from 0, remainder dropped
        n = size // per_cell
        index = torch.where(pos < n * per_cell, pos // per_cell, n)
        sizes = torch.full((n,), per_cell, device=device)
        return index, sizes, n
    # Fixed grid: edges e_i = round(i * size / n) (half up), so every pixel is in a cell
    # and cell sizes differ by at most one pixel; nothing is dropped.
    n = n_cells
    edges = (2 * torch.arange(n + 1, device=device) * size + n) // (2 * n)
    index = torch.bucketize(pos, edges[1:-1], right=True)
    return index, edges[1:] - edges[:-1], n


def cell_grid(h: int, w: int, pixels_per_cell: Optional[tuple[int, int]], cells: Optional[tuple[int, int]],
              device) -> CellGrid:
    """The cells of an ``h x w`` image: ``pixels_per_cell`` from the top left (skimage), or,
    when ``cells`` is given, a fixed ``cells`` grid over the whole image."""
    pr, pc = pixels_per_cell if cells is None else (None, None)
    grid_r, grid_c = cells if cells is not None else (None, None)
    row_idx, row_size, nr = _axis_cells(h, pr, grid_r, device)
    col_idx, col_size, ncl = _axis_cells(w, pc, grid_c, device)
    cell_map = (row_idx[:, None] * (ncl + 1) + col_idx[None, :]).view(1, 1, h, w)
    return CellGrid(cell_map, row_size, col_size, nr, ncl)


def _gradients(image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """skimage's [-1, 0, 1] differences with zero borders, per channel."""
    if torch.is_grad_enabled() and image.requires_grad:
        gy = F.pad(image[:, :, 2:, :] - image[:, :, :-2, :], (0, 0, 1, 1))
        gx = F.pad(image[:, :, :, 2:] - image[:, :, :, :-2], (1, 1, 0, 0))
        return gx, gy
    # Without autograd: write the differences straight into buffers and zero only the border.
    gx, gy = torch.empty_like(image), torch.empty_like(image)
    torch.sub(image[:, :, 2:, :], image[:, :, :-2, :], out=gy[:, :, 1:-1, :])
    torch.sub(image[:, :, :, 2:], image[:, :, :, :-2], out=gx[:, :, :, 1:-1])
    gy[:, :, 0, :] = 0
    gy[:, :, -1, :] = 0
    gx[:, :, :, 0] = 0
    gx[:, :, :, -1] = 0
    return gx, gy


def _valid_gradient_float(valid: torch.Tensor, scale: float = 1.0, out: Optional[torch.Tensor] = None) -> torch.Tensor:
    """A pixel votes only if it and its 4 neighbours (the difference stencil) are valid.

    ``valid`` is a 0/1 floating mask; the result is ``scale`` times its product with its
    four shifted copies (written into ``out`` when given). Neighbours outside the image
    count as valid: the gradient there is zero anyway.
    """
    out = torch.mul(valid, scale, out=out)
    out[:, :, 1:, :] *= valid[:, :, :-1, :]
    out[:, :, :-1, :] *= valid[:, :, 1:, :]
    out[:, :, :, 1:] *= valid[:, :, :, :-1]
    out[:, :, :, :-1] *= valid[:, :, :, 1:]
    return out


def cell_histograms(image: Tensor, grid: CellGrid, orientations: int, binning: str,
                    mask: Optional[Tensor] = None, mask_positive: bool = False, scale: float = 1.0) -> Tensor:
    """``(B, rows, cols, orientations)``: the mean vote per bin over each cell's pixels.

    This is the histogram of ``image * scale``. ``mask`` (bool ``(B, 1, H, W)``, checked by
    the caller) marks the valid pixels; ``mask_positive=True`` (with ``mask=None``) means
    "valid where image > 0" (dHOG's default). Without autograd, linear binning of one channel
    takes the buffered path (:func:`_table_fast`); everything else the general one
    (:func:`_table_general`). Both give the same bits.
    """
    b, c = image.shape[:2]
    n, nr, ncl = orientations, grid.rows, grid.cols
    n_cells = (nr + 1) * (ncl + 1)  # +1 row / col collects dropped remainder pixels
    needs_grad = torch.is_grad_enabled() and image.requires_grad
    if binning == "linear" and c == 1 and not needs_grad:
        table = _table_fast(image, scale, mask, mask_positive, n, grid.cell_map, n_cells)
    else:
        table = _table_general(image, scale, mask, mask_positive, binning, n, grid.cell_map, n_cells)
    n_slots = table.shape[1] // n_cells
    table = table.view(b, n_slots, nr + 1, ncl + 1)[:, :, :nr, :ncl]
    if n_slots != n:  # linear binning: slot s holds bin (s - 1) mod n, s = 0 .. 2n + 1
        hist = table[:, 1 : n + 1] + table[:, n + 1 : 2 * n + 1]
        ends = torch.zeros_like(hist)
        ends[:, n - 1] = table[:, 0]
        ends[:, 0] += table[:, 2 * n + 1]
        table = hist + ends
    area = (grid.row_size[:, None] * grid.col_size[None, :]).to(image.dtype)
    return (table / area).permute(0, 2, 3, 1)


#: Images per internal chunk: large batches are cut into chunks that stay in the CPU cache
#: (2 cores, 96×96 depth: chunks of 32 ran twice as fast per image as chunks of 64).
HOG_CHUNK = 32


# Linear vote layout. With t = angle * n / pi + n + 0.5 in [0.5, 2n + 0.5] (angle in
# [-pi, pi]), slot floor(t) stands for bin (slot - 1) mod n and takes the lower vote
# mag * (1 - frac(t)); slot floor(t) + 1 takes the upper vote mag * frac(t). The 2n + 2 slots
# are folded onto the n bins after pooling. As t > 0, truncation to int is floor and
# frac(t) = t - floor(t), both exact, so the buffered and the autograd paths give the same bits.


def _table_general(image, scale, mask, mask_positive, binning, n, cell_map, n_cells) -> torch.Tensor:
    """(B, n_slots * n_cells) vote sums; any channel count, either binning, autograd-safe.

    ``scale`` (> 0) multiplies the magnitude: gradients are linear in the image and the
    angle does not change, so this is HOG of ``image * scale`` with one pass fewer.
    """
    b = image.shape[0]
    gx, gy = _gradients(image)
    if image.shape[1] > 1:  # skimage: per pixel, the channel with the largest gradient magnitude
        with torch.no_grad():
            best = torch.hypot(gx, gy).argmax(dim=1, keepdim=True)
        gx = gx.gather(1, best)
        gy = gy.gather(1, best)
    # Validity is a 0/1 float (float multiplies are several times faster than bool ops on
    # the CPU). It multiplies the magnitude once, before the magnitude is split into votes.
    valid = None
    if mask is not None:
        valid = _valid_gradient_float(mask.to(image.dtype), scale)
    elif mask_positive:
        valid = _valid_gradient_float((image.detach()[:, :1] > 0).to(image.dtype), scale)
    elif scale != 1.0:
        valid = torch.full_like(gx, scale)

    if binning == "hard":
        mag = torch.hypot(gx, gy)
        deg = torch.remainder(torch.rad2deg(torch.atan2(gy, gx)), 180.0)
        # skimage's Cython bin bounds are float32: w * (i + 1) with w = float32(180 / n).
        bounds = (torch.tensor(180.0 / n, dtype=torch.float32)
                  * torch.arange(1, n + 1, dtype=torch.float32)).to(image.dtype).to(image.device)
        slot = torch.zeros_like(deg, dtype=torch.long)
        for bound in bounds[:-1]:
            slot += deg >= bound
        mag = torch.where(deg < bounds[-1], mag, 0.0)  # float32 rounding can leave a gap
        if valid is not None:
            mag = mag * valid
        votes = [(slot * n_cells + cell_map, mag, 0)]
        n_slots = n
    else:  # see 'Linear vote layout' above
        mag, ang = safe_magnitude_angle(gx, gy)
        if valid is not None:
            mag = mag * valid
        t = ang * (n / math.pi) + (n + 0.5)
        low = t.detach().to(torch.int32)
        up = mag * (t - low.to(t.dtype))
        lower = mag - up
        index = torch.add(cell_map.to(torch.int32), low, alpha=n_cells).long()
        votes = [(index, lower, 0), (index, up, n_cells)]
        n_slots = 2 * n + 2

    table = image.new_zeros(b, n_slots * n_cells)
    for index, v, offset in votes:
        src, idx = v.reshape(b, -1), index.view(b, -1)
        if src.requires_grad:
            table = table.scatter_add(1, idx, src) if offset == 0 else torch.cat(
                [table[:, :offset], table[:, offset:].scatter_add(1, idx, src)], dim=1)
        else:
            table[:, offset:].scatter_add_(1, idx, src)
    return table


def _table_fast(image, scale, mask, mask_positive, n, cell_map, n_cells) -> torch.Tensor:
    """:func:`_table_general` for one channel, linear binning and no autograd, in place.

    On the CPU the batch goes through in chunks of ``HOG_CHUNK`` images, and every
    intermediate lives in buffers allocated once per call and reused by each chunk: fresh
    multi-megabyte tensors per step cost page faults that took a third of the time.
    Each op writes into its buffer (``out=`` or in place). The arithmetic is the same as
    the general path's, op for op, so both give the same bits.
    """
    b, _, h, w = image.shape
    step = HOG_CHUNK if image.device.type == "cpu" else b
    step = max(1, min(step, b))
    shape = (step, 1, h, w)
    new = lambda dtype=image.dtype: torch.empty(shape, dtype=dtype, device=image.device)  # noqa: E731
    mag, ang = new(), new()
    gx, gy = torch.zeros(shape, dtype=image.dtype, device=image.device), torch.zeros_like(mag)
    valid_src = new() if (mask is not None or mask_positive) else None
    valid = new() if valid_src is not None else None
    low, index = new(torch.int32), new(torch.long)
    cells32 = cell_map.to(torch.int32)
    n_slots = 2 * n + 2
    table = image.new_zeros(b, n_slots * n_cells)
    for c0 in range(0, b, step):
        k = min(step, b - c0)
        gxs, gys, ms, an = gx[:k], gy[:k], mag[:k], ang[:k]
        xs = image[c0 : c0 + k]
        # [-1, 0, 1] differences; the zero borders of gx / gy are never written.
        torch.sub(xs[:, :, 2:, :], xs[:, :, :-2, :], out=gys[:, :, 1:-1, :])
        torch.sub(xs[:, :, :, 2:], xs[:, :, :, :-2], out=gxs[:, :, :, 1:-1])
        torch.hypot(gxs, gys, out=ms)
        torch.atan2(gys, gxs, out=an)
        if valid_src is not None:
            vs, v = valid_src[:k], valid[:k]
            if mask is not None:
                vs.copy_(mask[c0 : c0 + k])
            else:
                torch.gt(xs, 0, out=vs)
            ms.mul_(_valid_gradient_float(vs, scale, out=v))  # scale multiplies the magnitude
        elif scale != 1.0:
            ms.mul_(scale)
        t = an.mul_(n / math.pi).add_(n + 0.5)  # see 'Linear vote layout'
        lo = low[:k]
        lo.copy_(t)  # float -> int32 truncates: floor, as t > 0
        up = t.frac_().mul_(ms)
        lower = ms.sub_(up)
        torch.add(cells32, lo, alpha=n_cells, out=lo)
        idx = index[:k]
        idx.copy_(lo)
        rows = table[c0 : c0 + k]
        rows.scatter_add_(1, idx.view(k, -1), lower.view(k, -1))
        rows[:, n_cells:].scatter_add_(1, idx.view(k, -1), up.view(k, -1))
    return table
