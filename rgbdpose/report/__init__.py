"""Reports: the Table 1 layout, figures (PNG) and TensorBoard logging for a run.

The lowest layers know nothing of files or TensorBoard; this package is where results become
things people look at. See docs/reports.md.
"""

from .canvas import save_figure
from .charts import learning_curve_plot, per_category_bar_chart, polar_prediction_plot
from .pose_arrows import POSE_COLORS, pose_arrow_grid
from .table import (
    PAPER_TABLE1,
    format_collapse,
    format_markdown_table,
    format_selection,
    format_table,
    load_metrics,
    method_label,
    ordered_methods,
)
from .tensorboard import TensorBoardLogger, flatten_metrics
from .weight_sweep import sweep_marker_positions, weight_sweep_plot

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
