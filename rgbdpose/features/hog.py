"""Histogram of Oriented Gradients as a batched torch op, and the paper's depth HOG (dHOG).

The cell histograms come from :mod:`rgbdpose.features.gradient_histograms`; this module
groups cells into blocks and normalises them. With ``binning="hard"`` the result equals
``skimage.feature.hog``: blocks slide by one cell and the four block norms use eps = 1e-5,
as skimage's. dHOG (docs/method.md §2) is HOG of the whole depth crop on a fixed grid of cells.
"""

from __future__ import annotations

from typing import Optional, Sequence

import torch
from torch import nn

from .gradient_histograms import cell_grid, cell_histograms

__all__ = ["hog", "dhog", "HOG", "BLOCK_NORMS"]

BLOCK_NORMS = ("L1", "L1-sqrt", "L2", "L2-Hys")


def _pair(value, name: str) -> tuple[int, int]:
    if isinstance(value, int) and not isinstance(value, bool):
        value = (value, value)
    if (
        not isinstance(value, (tuple, list))
        or len(value) != 2
        or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in value)
    ):
        raise ValueError(f"expected {name} as a pair of positive ints, got {value!r}")
    return int(value[0]), int(value[1])


def _check_mask(mask: torch.Tensor, image: torch.Tensor, name: str = "mask") -> torch.Tensor:
    if not isinstance(mask, torch.Tensor):
        raise TypeError(f"expected {name} to be a torch.Tensor, got {type(mask).__name__}")
    b, _, h, w = image.shape
    if mask.ndim != 4 or tuple(mask.shape) != (b, 1, h, w):
        raise ValueError(f"expected {name} of shape {(b, 1, h, w)}, got {tuple(mask.shape)}")
    if mask.dtype != torch.bool:
        raise TypeError(f"expected a bool {name}, got dtype {mask.dtype}")
    return mask.to(image.device)


def _normalize_blocks(blocks: torch.Tensor, method: Optional[str], eps: float) -> torch.Tensor:
    """Normalise (B, nbr, nbc, br, bc, n) blocks over their last three dims (skimage)."""
    if method is None:
        return blocks
    dims = (-3, -2, -1)
    if method in ("L1", "L1-sqrt"):
        out = blocks / (blocks.abs().sum(dims, keepdim=True) + eps)
        if method == "L1-sqrt":
            # sqrt has an infinite slope at 0: use 0 there (the value is exact).
            pos = out > 0
            out = torch.where(pos, torch.sqrt(torch.where(pos, out, 1.0)), 0.0)
        return out
    out = blocks / torch.sqrt((blocks * blocks).sum(dims, keepdim=True) + eps**2)
    if method == "L2-Hys":
        out = out.clamp(max=0.2)
        out = out / torch.sqrt((out * out).sum(dims, keepdim=True) + eps**2)
    return out


def hog(
    image: torch.Tensor,
    orientations: int = 9,
    pixels_per_cell: Sequence[int] = (8, 8),
    cells_per_block: Sequence[int] = (3, 3),
    block_norm: Optional[str] = "L2-Hys",
    binning: str = "linear",
    mask: Optional[torch.Tensor] = None,
    cells: Optional[Sequence[int]] = None,
    eps: float = 1e-5,
) -> torch.Tensor:
    """Batched HOG, flattened in skimage's order.

    Gradients are [-1, 0, 1] differences with zero borders. For C > 1 each pixel uses
    the channel with the largest gradient magnitude (skimage's rule). Orientation is
    unsigned (mod 180 deg). Each cell holds the mean vote per bin over its pixels.

    Args:
        image: (B, C, H, W) floating tensor.
        orientations: number of bins over [0, 180) degrees.
        pixels_per_cell: (rows, cols) of a cell; ignored when ``cells`` is given.
            Remainder pixels at the bottom / right are dropped (as skimage does).
        cells_per_block: (rows, cols) of a block; blocks slide by one cell.
        block_norm: 'L1', 'L1-sqrt', 'L2', 'L2-Hys' (skimage's formulas, eps=1e-5),
            or None for raw cell means.
        binning: 'linear' (votes split between the two nearest bin centres;
            differentiable in the image) or 'hard' (skimage's bins).
        mask: optional bool (B, 1, H, W) of valid pixels. A pixel votes only when it
            and the four neighbours of its difference stencil are valid, so hole
            borders make no gradient. Cell means still divide by the full cell area.
        cells: optional (rows, cols) fixed grid of cells over the whole image, whatever
            its size. Cell edges are at round(i * H / rows) (half up), so no pixel is
            dropped and cell sizes differ by at most one pixel.
        eps: block-norm epsilon (skimage: 1e-5).

    Returns:
        (B, D) with D = n_blocks_row * n_blocks_col * br * bc * orientations, ordered
        (block row, block col, cell row, cell col, orientation).

    Example:
        >>> hog(torch.rand(2, 1, 64, 64)).shape
        torch.Size([2, 2916])
    """
    return _hog(image, orientations, pixels_per_cell, cells_per_block, block_norm, binning, mask,
                cells, eps)


def _check_settings(image, orientations, block_norm, binning) -> None:
    if not isinstance(image, torch.Tensor):
        raise TypeError(f"expected image to be a torch.Tensor, got {type(image).__name__}")
    if image.ndim != 4:
        raise ValueError(f"expected image of shape (B, C, H, W), got {tuple(image.shape)}")
    if not image.is_floating_point():
        raise TypeError(f"expected a floating-point image, got dtype {image.dtype}")
    if image.shape[1] < 1:
        raise ValueError(f"expected at least one channel, got shape {tuple(image.shape)}")
    if not isinstance(orientations, int) or isinstance(orientations, bool) or orientations < 1:
        raise ValueError(f"expected orientations to be a positive int, got {orientations!r}")
    if block_norm is not None and block_norm not in BLOCK_NORMS:
        raise ValueError(f"expected block_norm in {BLOCK_NORMS} or None, got {block_norm!r}")
    if binning not in ("linear", "hard"):
        raise ValueError(f"expected binning 'linear' or 'hard', got {binning!r}")


def _hog(image, orientations, pixels_per_cell, cells_per_block, block_norm, binning, mask, cells, eps,
         scale: float = 1.0, mask_positive: bool = False):
    """:func:`hog` of ``image * scale``.

    ``mask_positive=True`` (with ``mask=None``) means "valid where image > 0" (dHOG's default).
    """
    _check_settings(image, orientations, block_norm, binning)
    br, bc = _pair(cells_per_block, "cells_per_block")
    b, _, h, w = image.shape
    if cells is None:
        pr, pc = _pair(pixels_per_cell, "pixels_per_cell")
        fixed = None
    else:
        pr = pc = None
        fixed = _pair(cells, "cells")
        if h < fixed[0] or w < fixed[1]:
            raise ValueError(f"expected an image of at least {fixed[0]}x{fixed[1]} pixels for "
                             f"cells={tuple(cells)}, got {h}x{w}")
    if mask is not None:
        mask = _check_mask(mask, image)
    grid = cell_grid(h, w, (pr, pc), fixed, image.device)
    nbr, nbc = grid.rows - br + 1, grid.cols - bc + 1
    if nbr < 1 or nbc < 1:
        raise ValueError(
            f"image too small: {grid.rows}x{grid.cols} cells for cells_per_block={(br, bc)}; expected at "
            f"least {br * (pr or 1)}x{bc * (pc or 1)} pixels, got {h}x{w}"
        )
    hist = cell_histograms(image, grid, orientations, binning, mask, mask_positive, scale)  # (B, nr, nc, n)
    blocks = hist.unfold(1, br, 1).unfold(2, bc, 1)  # (B, nbr, nbc, n, br, bc)
    blocks = blocks.permute(0, 1, 2, 4, 5, 3)
    return _normalize_blocks(blocks, block_norm, eps).reshape(b, -1)


def dhog(
    depth: torch.Tensor,
    mask: Optional[torch.Tensor] = None,
    cells: Sequence[int] = (9, 9),
    orientations: int = 9,
    block_norm: Optional[str] = "L2-Hys",
    binning: str = "linear",
    depth_scale: float = 1000.0,
) -> torch.Tensor:
    """The paper's global depth HOG: a fixed grid of cells over the depth crop.

    Defaults (docs/method.md §2, [recon]): 9x9 cells over the whole crop, 9 unsigned
    bins, 1x1 blocks with L2-Hys per cell, so D = 729. Depth is multiplied by
    ``depth_scale`` (metres -> millimetres) so that per-pixel depth gradients (a few mm)
    are far above the norm's eps = 1e-5; the result is then independent of the depth
    unit. Gradients, and so dHOG, do not change with a constant depth offset.

    Args:
        depth: (B, 1, H, W) depth in metres, 0 = missing.
        mask: bool (B, 1, H, W) of valid depth; default ``depth > 0``. A pixel votes
            only when it and its four stencil neighbours are valid (no hole-border edges).
        cells: (rows, cols) of the grid.
        orientations: bins over [0, 180).
        block_norm: see :func:`hog` (per cell, since blocks are 1x1).
        binning: 'linear' (differentiable) or 'hard'.
        depth_scale: factor applied to depth before the gradient.

    Returns:
        (B, rows * cols * orientations).

    Example:
        >>> dhog(torch.rand(2, 1, 96, 96) + 1.0).shape
        torch.Size([2, 729])
    """
    if not isinstance(depth, torch.Tensor):
        raise TypeError(f"expected depth to be a torch.Tensor, got {type(depth).__name__}")
    if depth.ndim != 4 or depth.shape[1] != 1:
        raise ValueError(f"expected depth of shape (B, 1, H, W), got {tuple(depth.shape)}")
    # mask=None: valid where depth > 0, decided on the scaled depth (see cell_histograms).
    if not isinstance(depth_scale, (int, float)) or not depth_scale > 0:
        raise ValueError(f"expected depth_scale > 0, got {depth_scale!r}")
    return _hog(depth, orientations, (8, 8), (1, 1), block_norm, binning, mask, cells, 1e-5,
                scale=float(depth_scale), mask_positive=mask is None)


class HOG(nn.Module):
    """Module form of :func:`hog`; stores the settings and calls the function.

    Example:
        >>> HOG(cells=(9, 9), cells_per_block=(1, 1))(torch.rand(2, 1, 96, 96)).shape
        torch.Size([2, 729])
    """

    def __init__(self, orientations: int = 9, pixels_per_cell=(8, 8), cells_per_block=(3, 3),
                 block_norm: Optional[str] = "L2-Hys", binning: str = "linear",
                 cells=None, eps: float = 1e-5) -> None:
        super().__init__()
        self.orientations = orientations
        self.pixels_per_cell = tuple(pixels_per_cell) if pixels_per_cell is not None else None
        self.cells_per_block = tuple(cells_per_block)
        self.block_norm = block_norm
        self.binning = binning
        self.cells = tuple(cells) if cells is not None else None
        self.eps = eps

    def forward(self, image: torch.Tensor, mask: Optional[torch.Tensor] = None) -> torch.Tensor:
        return hog(image, self.orientations, self.pixels_per_cell, self.cells_per_block,
                   self.block_norm, self.binning, mask, self.cells, self.eps)

    def extra_repr(self) -> str:
        return (f"orientations={self.orientations}, pixels_per_cell={self.pixels_per_cell}, "
                f"cells_per_block={self.cells_per_block}, block_norm={self.block_norm!r}, "
                f"binning={self.binning!r}, cells={self.cells}")
