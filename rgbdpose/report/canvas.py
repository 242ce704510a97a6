"""What every figure of the package shares: a bare figure, the PNG write, colours, angle checks.

A figure is a :class:`matplotlib.figure.Figure` on the Agg canvas (no pyplot: no global state,
no display). :func:`save_figure` writes it as one PNG atomically, so a reader (TensorBoard, a
browser) never sees half a file.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import torch
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from rgbdpose.atomic import atomic_write
from rgbdpose.regression.registry import COLORS

__all__ = ["SPARE_COLORS", "method_color", "new_figure", "save_figure", "as_angles", "as_vector"]

#: Colours for methods the registry (:mod:`rgbdpose.regression.registry`) gives none, used in turn.
SPARE_COLORS = ["#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#e6ab02"]


def method_color(name: str, index: int) -> str:
    """The method's registry colour, or the ``index``-th spare one."""
    return COLORS.get(name, SPARE_COLORS[index % len(SPARE_COLORS)])


def new_figure(width: float, height: float) -> Figure:
    """An empty ``width`` × ``height`` inch figure on the Agg canvas."""
    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, path: str | os.PathLike, *, dpi: int = 110) -> Path:
    """Write ``fig`` to ``path`` as PNG atomically and return the path.

    The PNG goes to a temporary file in the same folder first and is then renamed over
    ``path`` (:func:`os.replace` is atomic on one filesystem). Parent folders are created.

    Args:
        fig: a matplotlib figure.
        path: where the PNG goes; must end in ``.png``.
        dpi: resolution.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"expected a path ending in .png, got {str(path)!r}")

    def write(tmp: str) -> None:
        fig.savefig(tmp, format="png", dpi=dpi)
        # mkstemp makes the file owner-only (0600); a figure should read like any other file.
        os.chmod(tmp, 0o644)

    return atomic_write(path, write)


def as_angles(x: Any, name: str, n: int | None = None) -> np.ndarray:
    """Degrees as a float64 vector wrapped to [0, 360); ``n`` is the length asked for, if any."""
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().double().numpy()
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise TypeError(f"expected {name} as a sequence of angles in degrees, got {type(x).__name__}") from err
    if arr.ndim != 1:
        raise ValueError(f"expected {name} of shape (N,), got {tuple(arr.shape)}")
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"expected {name} of length {n}, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"expected finite angles in {name}, got NaN or inf")
    return np.mod(arr, 360.0)


def as_vector(x: Any, name: str) -> np.ndarray:
    """A non-empty float64 vector (a tensor, an array or a sequence)."""
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().double().numpy()
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 1 or arr.shape[0] == 0:
        raise ValueError(f"expected {name} of shape (G,) with G >= 1, got {tuple(arr.shape)}")
    return arr
