"""The kernel-weighting figure: accuracy against η_rgb, with the chosen weights marked on it.

η_depth = 1 − η_rgb, so η_rgb = 0 is depth only and 1 is RGB only. The curve is the fixed-weight
sweep of a run's ``metrics.json``; each marker is one weighting method's η_rgb.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .canvas import as_vector, method_color, new_figure, save_figure

__all__ = ["sweep_marker_positions", "weight_sweep_plot"]

_MARKER_SHAPES = ["o", "s", "D", "^", "v", "P", "X"]


def sweep_marker_positions(
    eta_grid: Any,
    accuracy: Any,
    markers: Mapping[str, Any],
    *,
    snap: bool = True,
) -> dict[str, tuple[float, float]]:
    """Where :func:`weight_sweep_plot` puts each marker: ``name -> (eta_rgb, accuracy)``.

    A marker is either an ``eta_rgb`` number or an ``(eta_rgb, accuracy)`` pair. With
    ``snap=True`` (the default) the marker sits on the curve, at the curve's linear
    interpolation at ``eta_rgb``; the measured accuracy, if given, is shown in the legend.
    With ``snap=False`` a given accuracy is used as the height.
    """
    eta = as_vector(eta_grid, "eta_grid")
    acc = as_vector(accuracy, "accuracy")
    if acc.shape != eta.shape:
        raise ValueError(f"expected accuracy of shape {eta.shape}, got {acc.shape}")
    order = np.argsort(eta)
    out: dict[str, tuple[float, float]] = {}
    for name, val in markers.items():
        if isinstance(val, (int, float)) and not isinstance(val, bool):
            e, a = float(val), None
        elif isinstance(val, Sequence) and len(val) == 2:
            e, a = float(val[0]), None if val[1] is None else float(val[1])
        else:
            raise TypeError(
                f"expected marker {name!r} as eta_rgb or (eta_rgb, accuracy), got {val!r}"
            )
        if not 0.0 <= e <= 1.0:
            raise ValueError(f"expected marker {name!r} eta_rgb in [0, 1], got {e}")
        y = float(np.interp(e, eta[order], acc[order])) if (snap or a is None) else a
        out[name] = (e, y)
    return out


def _marker_size(j: int) -> float:
    """Points: 12 for the first marker, 1.8 less for each later one, at least 6.5."""
    return max(6.5, 12.0 - 1.8 * j)


def weight_sweep_plot(
    eta_grid: Any,
    accuracy: Any,
    markers: Mapping[str, Any],
    path: str | os.PathLike,
    *,
    snap: bool = True,
    ylabel: str = "median pose accuracy (%)",
    title: str | None = None,
    curve_color: str = "black",
    legend: bool = True,
    dpi: int = 110,
) -> Path:
    """Accuracy as a function of η_rgb over [0, 1], with the chosen weights marked on the curve.

    Args:
        eta_grid: ``(G,)`` η_rgb values in [0, 1].
        accuracy: ``(G,)`` accuracy (%) at each η_rgb.
        markers: name -> ``eta_rgb`` or ``(eta_rgb, measured accuracy)``, e.g.
            ``{"MKL-F": 0.62, "MKL-M": (0.55, 84.9), "MKL-learned": 0.7}``.
        path: output PNG.
        snap: put markers on the interpolated curve (see :func:`sweep_marker_positions`).
        ylabel: y-axis label.
        title: figure title.
        curve_color: colour of the sweep curve.
        legend: draw the legend.
        dpi: resolution.

    Returns:
        The PNG path.
    """
    eta = as_vector(eta_grid, "eta_grid")
    acc = as_vector(accuracy, "accuracy")
    if acc.shape != eta.shape:
        raise ValueError(f"expected accuracy of shape {eta.shape}, got {acc.shape}")
    if np.any(eta < 0) or np.any(eta > 1):
        raise ValueError(f"expected eta_grid in [0, 1], got range [{eta.min()}, {eta.max()}]")
    if not isinstance(markers, Mapping):
        raise TypeError(f"expected markers as a dict, got {type(markers).__name__}")
    pos = sweep_marker_positions(eta, acc, markers, snap=snap)
    order = np.argsort(eta)

    fig = new_figure(6.4, 4.4)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(eta[order], acc[order], color=curve_color, lw=1.6, label="fixed η_rgb sweep", zorder=2)
    for j, (name, (e, y)) in enumerate(pos.items()):
        given = markers[name]
        measured = given[1] if isinstance(given, Sequence) and given[1] is not None else None
        lab = f"{name}: η_rgb = {e:.2f}"
        lab += f", {measured:.1f} %" if measured is not None else f", {y:.1f} %"
        # each marker smaller than the one before it and drawn over it: methods that chose nearly
        # the same η_rgb (MKL-F and MKL-learned, 0.70 and 0.69, on the default set) stay visible
        # as a ring around a smaller shape instead of hiding each other
        ax.plot([e], [y], ls="none", marker=_MARKER_SHAPES[j % len(_MARKER_SHAPES)], ms=_marker_size(j),
                color=method_color(name, j), markeredgecolor="white", markeredgewidth=0.8,
                label=lab, zorder=3 + j)
    ax.set_xlim(-0.02, 1.02)
    lo, hi = float(np.min(acc)), float(np.max(acc))
    pad = max(2.0, 0.1 * (hi - lo))
    ax.set_ylim(max(0.0, lo - pad), min(100.0, hi + pad) if hi + pad > lo else hi + 1)
    ax.set_xlabel("η_rgb   (η_depth = 1 − η_rgb;  0 = depth only, 1 = RGB only)")
    ax.set_ylabel(ylabel)
    ax.grid(color="0.9")
    ax.set_axisbelow(True)
    ax.set_title(title or "Kernel weighting: accuracy against η_rgb")
    if legend:
        ax.legend(fontsize=8, loc="best", framealpha=0.9)
    fig.tight_layout()
    return save_figure(fig, path, dpi=dpi)
