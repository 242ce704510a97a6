"""Charts of a run's results: per-category accuracy bars, predicted against true angle, and
the learned-MKL learning curve.

Each function draws one figure (:mod:`.canvas`) and writes it as one PNG; method colours and
labels come from the method registry through :func:`.canvas.method_color` and
:func:`.table.method_label`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from rgbdpose.evaluation.metrics import angular_error

from .canvas import SPARE_COLORS, as_angles, method_color, new_figure, save_figure
from .histories import history_arrays, weight_names
from .table import load_metrics, method_label, ordered_methods

__all__ = ["per_category_bar_chart", "polar_prediction_plot", "learning_curve_plot",
           "history_arrays", "weight_names"]


# --------------------------------------------------------------------------------------------
# Fig. 3: per-category accuracy bars
# --------------------------------------------------------------------------------------------
def _bar_selection(all_methods: Mapping[str, Any], methods: Sequence[str] | None,
                   categories: Sequence[str] | None) -> tuple[list[str], list[str]]:
    """The methods and categories to draw, in order (defaults: all with per-category results)."""
    if methods is None:
        methods = [m for m in ordered_methods(all_methods) if all_methods[m].get("per_category")]
    else:
        unknown = [m for m in methods if m not in all_methods]
        if unknown:
            raise ValueError(f"expected methods among {list(all_methods)}, got unknown {unknown}")
        methods = list(methods)
    if not methods:
        raise ValueError("expected at least one method with 'per_category' results, got none")
    if categories is None:
        cats: set[str] = set()
        for m in methods:
            cats.update((all_methods[m].get("per_category") or {}).keys())
        categories = sorted(cats)
    categories = list(categories)
    if not categories:
        raise ValueError("expected at least one category in 'per_category', got none")
    return methods, categories


def _bar_row(ax: Axes, chunk: list[str], methods: list[str], all_methods: Mapping[str, Any], stat: str,
             chance: bool, cols: int) -> list:
    """One row of grouped bars; returns the legend handles (the bars, then the chance line)."""
    x = np.arange(len(chunk), dtype=float)
    bar_w = 0.8 / len(methods)
    handles = []
    for j, m in enumerate(methods):
        per = all_methods[m].get("per_category") or {}
        vals = [float(per[c][stat]) if c in per and per[c].get(stat) is not None else np.nan for c in chunk]
        handles.append(ax.bar(x - 0.4 + bar_w * (j + 0.5), vals, width=bar_w,
                              label=method_label(m), color=method_color(m, j), edgecolor="none"))
    if chance:
        handles.append(ax.axhline(50.0, color="0.35", lw=1.0, ls="--", label="chance (50 %)"))
    rotate = cols > 6
    ax.set_xticks(x)
    ax.set_xticklabels([c.replace("_", " ") for c in chunk],
                       rotation=60 if rotate else 0, ha="right" if rotate else "center",
                       rotation_mode="anchor", fontsize=8 if cols > 20 else 9)
    ax.set_xlim(-0.6, cols - 0.4)
    ax.set_ylim(0, 105)
    ax.set_ylabel(f"{stat} accuracy (%)")
    ax.grid(axis="y", color="0.9")
    ax.set_axisbelow(True)
    return handles


def _title_and_legend(fig: Figure, handles: list, title: str, width_in: float) -> float:
    """The title, then the legend in one row where it fits; returns the top of the axes' area."""
    fig_h = fig.get_figheight()
    sup = fig.suptitle(title, y=1.0 - 0.08 / fig_h, va="top")
    sup.set_in_layout(False)  # its band is reserved by hand below, with the legend's
    ncol = min(len(handles), max(1, int(width_in / 1.6)))
    legend_rows = math.ceil(len(handles) / ncol)
    top = 1.0 - (0.40 + 0.22 * legend_rows) / fig_h
    fig.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, top), ncol=ncol,
               fontsize=8, frameon=False)
    return top


def per_category_bar_chart(
    metrics: Mapping[str, Any] | str | os.PathLike,
    path: str | os.PathLike,
    methods: Sequence[str] | None = None,
    *,
    stat: str = "mean",
    categories: Sequence[str] | None = None,
    title: str | None = None,
    chance: bool = True,
    per_row: int = 26,
    dpi: int = 110,
) -> Path:
    """Grouped bars of per-category accuracy, one colour per method (the paper's Fig. 3).

    Args:
        metrics: the ``metrics.json`` dict (or its path); reads ``per_category`` of each method.
        path: output PNG.
        methods: method keys to draw, in this order. Default: all that have ``per_category``.
        stat: ``"mean"`` or ``"median"`` per-category accuracy (the paper's Fig. 3 shows median).
        categories: which categories, in this order. Default: all, sorted by name.
        title: figure title. Default says which statistic is shown.
        chance: draw the 50 % line (the expected accuracy of a uniformly random guess).
        per_row: most category groups per row; more categories wrap onto stacked rows.
        dpi: resolution.

    Returns:
        The PNG path.
    """
    metrics = load_metrics(metrics)
    if stat not in ("mean", "median"):
        raise ValueError(f"expected stat 'mean' or 'median', got {stat!r}")
    all_methods = metrics["methods"]
    methods, categories = _bar_selection(all_methods, methods, categories)
    if per_row < 1:
        raise ValueError(f"expected per_row >= 1, got {per_row}")
    # Many categories (51 on RGB-D Object) wrap onto stacked rows of at most per_row groups.
    n_rows = math.ceil(len(categories) / per_row)
    cols = math.ceil(len(categories) / n_rows)
    width_in = min(max(7.0, 0.13 * cols * max(len(methods), 2) + 2.0), 24.0)
    fig = new_figure(width_in, 3.6 * n_rows + 0.9)
    handles = []
    for r in range(n_rows):
        ax = fig.add_subplot(n_rows, 1, r + 1)
        row_handles = _bar_row(ax, categories[r * cols:(r + 1) * cols], methods, all_methods, stat, chance, cols)
        handles = handles or row_handles  # the first row's: bars in row order, chance last
    top = _title_and_legend(fig, handles, title or f"Per-category {stat} pose accuracy (accuracy = 1 − Δ/180)",
                            width_in)
    fig.tight_layout(rect=(0, 0, 1, top))
    return save_figure(fig, path, dpi=dpi)


# --------------------------------------------------------------------------------------------
# Predicted against true angle
# --------------------------------------------------------------------------------------------
def polar_prediction_plot(
    true_deg: Any,
    pred_deg_by_method: Mapping[str, Any],
    path: str | os.PathLike,
    *,
    title: str | None = None,
    marker_size: float = 10.0,
    dpi: int = 110,
) -> Path:
    """Predicted against true angle, one colour per method, in two panels.

    Left, a polar panel: angle = true θ (counter-clockwise from 0° at the right), radius = the
    angular error Δ in degrees, 0 at the centre (perfect) to 180 at the rim (a flip). Points
    crowding the centre are good; a method's failures show where on the turntable they happen,
    and a symmetric object's 180° flips sit on the rim. Right, the plain scatter of predicted
    against true angle with the diagonal; wrap-around errors land in the corners.

    We chose error as the polar radius (rather than a ring per method) because it keeps every
    method's points comparable on one axis and makes the good region (the centre) obvious.

    Args:
        true_deg: ``(N,)`` true yaw in degrees.
        pred_deg_by_method: method -> ``(N,)`` predicted yaw in degrees.
        path: output PNG.
        title: figure title.
        marker_size: scatter marker area.
        dpi: resolution.

    Returns:
        The PNG path.
    """
    true = as_angles(true_deg, "true_deg")
    if not isinstance(pred_deg_by_method, Mapping) or not pred_deg_by_method:
        raise TypeError(
            "expected pred_deg_by_method as a non-empty dict method -> (N,) angles, "
            f"got {type(pred_deg_by_method).__name__}"
        )
    preds = {m: as_angles(p, f"pred_deg_by_method[{m!r}]", true.shape[0])
             for m, p in pred_deg_by_method.items()}
    names = ordered_methods(preds)

    fig = new_figure(10.5, 5.0)
    axp = fig.add_subplot(1, 2, 1, projection="polar")
    axs = fig.add_subplot(1, 2, 2)
    t_rad = np.radians(true)
    for j, m in enumerate(names):
        c = method_color(m, j)
        err = angular_error(preds[m], true)
        lab = f"{method_label(m)}  (median Δ {np.median(err):.1f}°)"
        axp.scatter(t_rad, err, s=marker_size, color=c, alpha=0.7, edgecolors="none", label=lab)
        axs.scatter(true, preds[m], s=marker_size, color=c, alpha=0.7, edgecolors="none")
    axp.set_ylim(0, 180)
    axp.set_yticks([45, 90, 135, 180])
    axp.set_yticklabels(["45°", "90°", "135°", "180°"], fontsize=7, color="0.35")
    axp.set_rlabel_position(22.5)
    axp.set_title("angle = true θ, radius = error Δ", fontsize=9, pad=14)
    axs.plot([0, 360], [0, 360], color="0.4", lw=1.0, ls="--")
    axs.set_xlim(0, 360)
    axs.set_ylim(0, 360)
    axs.set_xticks(range(0, 361, 90))
    axs.set_yticks(range(0, 361, 90))
    axs.set_aspect("equal")
    axs.set_xlabel("true θ (°)")
    axs.set_ylabel("predicted θ̂ (°)")
    axs.grid(color="0.9")
    axs.set_title("predicted vs true (diagonal = perfect)", fontsize=9)
    fig.legend(*axp.get_legend_handles_labels(), loc="lower center",
               ncol=min(len(names), 3), fontsize=8, frameon=False, markerscale=2.0)
    if title:
        fig.suptitle(title)
    n_rows_legend = math.ceil(len(names) / 3)
    fig.tight_layout(rect=(0, 0.06 * n_rows_legend + 0.02, 1, 1))
    return save_figure(fig, path, dpi=dpi)


# --------------------------------------------------------------------------------------------
# Learned MKL: loss and weights per step
# --------------------------------------------------------------------------------------------
def learning_curve_plot(
    history: Mapping[str, Any],
    path: str | os.PathLike,
    *,
    kernel_names: Sequence[str] = ("rgb", "depth"),
    title: str | None = None,
    log_loss: bool | None = None,
    dpi: int = 110,
) -> Path:
    """Loss and kernel weights η per optimisation step of learned MKL, in two panels.

    Args:
        history: ``{"loss": [L], "weights": [[K], ...]}`` (either may be missing, not both).
        path: output PNG.
        kernel_names: names of the K weights (default rgb, depth; ``eta_k`` when K differs).
        title: figure title.
        log_loss: log-scale the loss axis. Default: when the loss is positive and spans > 10×.
        dpi: resolution.

    Returns:
        The PNG path.
    """
    loss, weights = history_arrays(history)
    # Adam's history has one entry a step; L-BFGS's one a loss evaluation, its line-search
    # trials included (so a curve may spike where a trial overshot and was not taken)
    x_label = "loss evaluation (L-BFGS, line-search trials included)" if history.get("optimizer") == "lbfgs" else "step"
    panels = int(loss is not None) + int(weights is not None)
    fig = new_figure(5.0 * panels, 3.8)
    k = 1
    if loss is not None:
        ax = fig.add_subplot(1, panels, k)
        k += 1
        ax.plot(np.arange(loss.shape[0]), loss, color="black", lw=1.4)
        if log_loss is None:
            log_loss = bool(np.all(loss > 0) and loss.max() > 10 * loss.min())
        if log_loss:
            ax.set_yscale("log")
        _mark_scale_evaluations(ax, history)
        ax.set_xlabel(x_label, fontsize=9)
        ax.set_ylabel("loss")
        ax.set_title("learned MKL: objective", fontsize=10)
        ax.grid(color="0.9")
    if weights is not None:
        ax = fig.add_subplot(1, panels, k)
        colors = {"rgb": "tab:blue", "depth": "tab:brown"}
        for j, nm in enumerate(weight_names(weights.shape[1], kernel_names)):
            ax.plot(np.arange(weights.shape[0]), weights[:, j], lw=1.6, label=f"η_{nm}",
                    color=colors.get(nm, SPARE_COLORS[j % len(SPARE_COLORS)]))
        ax.set_ylim(-0.02, 1.02)
        _mark_scale_evaluations(ax, history)
        ax.set_xlabel(x_label, fontsize=9)
        ax.set_ylabel("kernel weight η")
        ax.set_title("learned MKL: kernel weights", fontsize=10)
        ax.legend(fontsize=8)
        ax.grid(color="0.9")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path, dpi=dpi)


def _mark_scale_evaluations(ax, history: Mapping[str, Any]) -> None:
    """A dotted line where each evaluation of the visual-scale search starts its Adam run, labelled
    with that scale (learned MKL's ``history["rgb_search"]``; nothing when absent)."""
    search = history.get("rgb_search") or []
    for e in search:
        if "start" not in e:
            return
        ax.axvline(e["start"], color="0.6", lw=0.8, ls=":")
        ax.text(e["start"], 1.0, f" s={e['rgb_scale']:.2g}", transform=ax.get_xaxis_transform(), fontsize=7,
                va="top", ha="left", color="0.35")
