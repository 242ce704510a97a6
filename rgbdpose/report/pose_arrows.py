"""The paper's Fig. 1: sample images with the true and predicted pose drawn as arrows.

Angle convention: the yaw θ is drawn counter-clockwise from the +x image axis (pointing right)
as seen on screen, so 0° points right and 90° points up, even though image rows grow
downwards. The paper's footnote only says the zero is an arbitrary per-object reference and
the marker does not reflect the object's real 3-D orientation; the arrow is a dial, not a 3-D
axis.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from matplotlib import patheffects
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from .canvas import as_angles, new_figure, save_figure

__all__ = ["POSE_COLORS", "pose_arrow_grid"]

#: Fig. 1 of the paper: ground truth red, RGB+D green, RGB-only blue (pure colours on purpose,
#: so they read on any image and tests can find them).
POSE_COLORS = {"true": "#ff0000", "rgbd": "#00c000", "rgb": "#0050ff"}


def _as_images(images: Any) -> np.ndarray:
    """(N, C, H, W) with C in {1, 3} -> (N, H, W, 3) float in [0, 1]."""
    if isinstance(images, torch.Tensor):
        images = images.detach().cpu()
        images = images.numpy() if images.dtype == torch.uint8 else images.double().numpy()
    if not isinstance(images, np.ndarray):
        raise TypeError(f"expected images as a torch.Tensor or np.ndarray, got {type(images).__name__}")
    if images.ndim != 4 or images.shape[1] not in (1, 3):
        raise ValueError(f"expected images of shape (N, 3, H, W) or (N, 1, H, W), got {tuple(images.shape)}")
    if images.shape[0] == 0:
        raise ValueError("expected at least one image, got N = 0")
    if images.dtype == np.uint8:
        arr = images.astype(np.float64) / 255.0
    else:
        arr = images.astype(np.float64)
    arr = np.clip(np.nan_to_num(arr, nan=0.0), 0.0, 1.0)
    if arr.shape[1] == 1:
        arr = np.repeat(arr, 3, axis=1)
    return arr.transpose(0, 2, 3, 1)


def _draw_dial(ax: Axes, cx: float, cy: float, radius: float) -> None:
    """The faint unit circle and the 0° tick."""
    t = np.linspace(0, 2 * np.pi, 181)
    ax.plot(cx + radius * np.cos(t), cy - radius * np.sin(t), color="white", lw=0.8, alpha=0.55)
    ax.plot([cx + 0.9 * radius, cx + 1.1 * radius], [cy, cy], color="white", lw=1.0, alpha=0.8)


def _draw_arrows(ax: Axes, cx: float, cy: float, radius: float, angles: dict[str, float | None]) -> None:
    """One arrow per key of :data:`POSE_COLORS` with an angle, thickest (ground truth) first."""
    # Thicker first, thinner on top, so coincident arrows stay visible.
    for key, lw in (("true", 4.0), ("rgbd", 2.6), ("rgb", 1.4)):
        if angles[key] is None:
            continue
        a = math.radians(angles[key])
        # Minus on y: on screen counter-clockwise means towards smaller row numbers.
        ax.plot([cx, cx + radius * math.cos(a)], [cy, cy - radius * math.sin(a)],
                color=POSE_COLORS[key], lw=lw, solid_capstyle="round",
                # A thin dark rim keeps a red arrow visible on a red object.
                path_effects=[patheffects.withStroke(linewidth=lw + 1.2, foreground="black")])


def _default_title(angles: dict[str, float | None]) -> str:
    """``true θ°, RGB+D θ°`` on the first line, the RGB-only angle on the second."""
    parts = [f"true {angles['true']:.0f}°"]
    if angles["rgbd"] is not None:
        parts.append(f"RGB+D {angles['rgbd']:.0f}°")
    if angles["rgb"] is not None:
        parts.append(f"RGB {angles['rgb']:.0f}°")
    return ", ".join(parts[:2]) + ("\n" + ", ".join(parts[2:]) if len(parts) > 2 else "")


def _arrow_legend(fig: Figure, rgbd: bool, rgb: bool) -> None:
    """The colour key in one row under the grid."""
    handles = [Line2D([], [], color=POSE_COLORS["true"], lw=3, label="ground truth")]
    if rgbd:
        handles.append(Line2D([], [], color=POSE_COLORS["rgbd"], lw=3, label="RGB+D"))
    if rgb:
        handles.append(Line2D([], [], color=POSE_COLORS["rgb"], lw=3, label="RGB only"))
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False)


def _draw_panel(ax: Axes, img: np.ndarray, angles: dict[str, float | None], title: str, radius: float,
                circle: bool) -> None:
    """One image of the grid, without ticks, with its dial, arrows and title."""
    h, w = img.shape[:2]
    ax.imshow(img, interpolation="nearest")
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_xticks([])
    ax.set_yticks([])
    # Pixel centres run 0..W-1, so the image centre is at (W-1)/2, (H-1)/2 in imshow coordinates.
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    if circle:
        _draw_dial(ax, cx, cy, radius)
    _draw_arrows(ax, cx, cy, radius, angles)
    if title:
        ax.set_title(title, fontsize=8)


def pose_arrow_grid(
    images: Any,
    true_deg: Any,
    pred_rgbd_deg: Any,
    pred_rgb_deg: Any,
    path: str | os.PathLike,
    titles: Sequence[str] | None = None,
    *,
    ncols: int | None = None,
    arrow_scale: float = 0.42,
    circle: bool = True,
    legend: bool = True,
    panel_size: float = 2.3,
    dpi: int = 110,
) -> Path:
    """Sample images with pose arrows from the image centre (the paper's Fig. 1).

    Ground truth is red, the RGB+D prediction green, the RGB-only prediction blue. The arrows are
    radii of a faint unit circle (radius ``arrow_scale`` × the shorter image side) centred on the
    image, so the yaw reads as a dial. θ is counter-clockwise from the +x image axis as seen on
    screen: 0° points right, 90° up (see the module docstring).

    Args:
        images: ``(N, 3, H, W)`` or ``(N, 1, H, W)`` tensor or array, float in [0, 1] or uint8.
        true_deg: ``(N,)`` ground-truth yaw in degrees.
        pred_rgbd_deg: ``(N,)`` RGB+D prediction in degrees, or ``None`` to leave it out.
        pred_rgb_deg: ``(N,)`` RGB-only prediction in degrees, or ``None`` to leave it out.
        path: output PNG.
        titles: ``N`` panel titles. Default: the three angles and the RGB+D error.
        ncols: panels per row. Default: up to 4.
        arrow_scale: arrow length as a fraction of the shorter image side.
        circle: draw the unit circle and a 0° tick.
        legend: draw the colour legend under the grid.
        panel_size: inches per panel.
        dpi: resolution.

    Returns:
        The PNG path.
    """
    imgs = _as_images(images)
    n, h, w = imgs.shape[:3]
    true = as_angles(true_deg, "true_deg", n)
    rgbd = None if pred_rgbd_deg is None else as_angles(pred_rgbd_deg, "pred_rgbd_deg", n)
    rgb = None if pred_rgb_deg is None else as_angles(pred_rgb_deg, "pred_rgb_deg", n)
    if titles is not None:
        titles = list(titles)
        if len(titles) != n:
            raise ValueError(f"expected {n} titles, got {len(titles)}")
    if not 0 < arrow_scale <= 0.5:
        raise ValueError(f"expected arrow_scale in (0, 0.5], got {arrow_scale}")
    ncols = min(n, 4) if ncols is None else int(ncols)
    if ncols < 1:
        raise ValueError(f"expected ncols >= 1, got {ncols}")
    nrows = math.ceil(n / ncols)

    legend_h = 0.3 if legend else 0.0
    # At least 3.8 in wide with a legend, so its three entries fit under a single panel.
    fig_w = max(panel_size * ncols, 3.8 if legend else 0.0)
    fig = new_figure(fig_w, panel_size * (h / w) * nrows + 0.42 * nrows + legend_h)
    radius = arrow_scale * min(h, w)
    for i in range(n):
        angles = {"true": true[i], "rgbd": None if rgbd is None else rgbd[i], "rgb": None if rgb is None else rgb[i]}
        title = titles[i] if titles is not None else _default_title(angles)
        _draw_panel(fig.add_subplot(nrows, ncols, i + 1), imgs[i], angles, title, radius, circle)
    if legend:
        _arrow_legend(fig, rgbd is not None, rgb is not None)
        fig.tight_layout(rect=(0, legend_h / fig.get_figheight(), 1, 1), h_pad=1.0, w_pad=0.4)
    else:
        fig.tight_layout()
    return save_figure(fig, path, dpi=dpi)
