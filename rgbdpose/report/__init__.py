"""Reports: the Table 1 layout, figures (PNG) and TensorBoard logging for a run.

The lowest layers know nothing of files or TensorBoard; this package is where results become
things people look at. See docs/reports.md.
"""

import importlib

# Each name is imported from its module on first use (PEP 562): the figure modules pull in
# matplotlib (about a second a process), which a run without figures never needs.
_WHERE = {
    "save_figure": "canvas",
    "learning_curve_plot": "charts", "per_category_bar_chart": "charts", "polar_prediction_plot": "charts",
    "POSE_COLORS": "pose_arrows", "pose_arrow_grid": "pose_arrows",
    "PAPER_TABLE1": "table", "format_collapse": "table", "format_markdown_table": "table",
    "format_selection": "table", "format_table": "table", "load_metrics": "table", "method_label": "table",
    "ordered_methods": "table",
    "TensorBoardLogger": "tensorboard", "flatten_metrics": "tensorboard",
    "sweep_marker_positions": "weight_sweep", "weight_sweep_plot": "weight_sweep",
}


def __getattr__(name: str):
    if name in _WHERE:
        value = getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_WHERE))


__all__ = [
    "POSE_COLORS",
    "PAPER_TABLE1",
    "TensorBoardLogger",
    "flatten_metrics",
    "format_collapse",
    "format_markdown_table",
    "format_selection",
    "format_table",
    "learning_curve_plot",
    "load_metrics",
    "method_label",
    "ordered_methods",
    "per_category_bar_chart",
    "polar_prediction_plot",
    "pose_arrow_grid",
    "save_figure",
    "sweep_marker_positions",
    "weight_sweep_plot",
]
