"""A thin TensorBoard logger for runs: metrics, learning curves, figures, hparams, projector.

Tags written (``<m>`` is a method key such as ``MKL-F``):

- ``headline/1_results``, ``headline/2_accuracy_per_category``, ``headline/3_weights_alpha_scales``
  (text, first in the Text tab): the results table, each method's mean accuracy per category,
  and per method and category the η, λ and bandwidth scales its fit used (with their log10).
  With ``scalars=True`` also the one-point
  scalars ``metrics/<m>/median``, ``metrics/<m>/mean``, ``metrics/<m>/std`` and, when present,
  ``metrics/<m>/symmetry_aware_median`` and ``.../symmetry_aware_mean``; with
  ``per_category=True`` also ``per_category/<m>/<cat>`` (the per-category mean).
- ``metrics/collapse`` (text), when the metrics have a ``collapse`` section: the number of
  collapsed fused methods (``n_flagged``) and the collapse-guard line of the printed table.
- ``<tag>/loss``, ``<tag>/eta_<kernel>`` (``eta_rgb`` alone of two weights on the simplex),
  ``<tag>/log10_alpha``, ``<tag>/log10_<kernel>_scale`` and ``<tag>/lr`` per step, and
  ``<tag>/rgb_search/{rgb_scale,loss,grad_u}`` per evaluation of the visual-scale search, from a
  learned-MKL history: each only where it changes (a constant is no curve).
- any image tag given to :meth:`TensorBoardLogger.log_figure`.
- the hparams plugin session (hyperparameters and ``hparam/...`` metrics), in this same run.
- the embedding projector: ``projector_config.pbtxt`` and, per embedding,
  ``<step:05d>/<tag>/{tensors.tsv, metadata.tsv, sprite.png}``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from PIL import Image
from tensorboard.compat.proto.summary_pb2 import Summary
from torch.utils.tensorboard import SummaryWriter

from .histories import history_arrays, weight_names
from .learning_curves import is_curve
from .hparams import flatten_metrics, hparams_summaries
from .run_tables import choices_table, per_category_table
from .table import format_collapse, format_markdown_table, load_metrics

if TYPE_CHECKING:  # matplotlib is imported when a figure is logged (about 0.5 s a process otherwise)
    from matplotlib.figure import Figure

__all__ = ["TensorBoardLogger", "flatten_metrics"]


def _log10(v) -> float:
    """log10 of a positive value; 0, negative and non-finite values stay visible as -inf, nan, inf."""
    v = float(v)
    if v > 0:
        return math.log10(v)
    return -math.inf if v == 0 else math.nan


class TensorBoardLogger:
    """Writes one run's TensorBoard events into ``log_dir``; use as a context manager.

    Args:
        log_dir: the events folder (created if missing), e.g. ``<run>/tb``.
        flush_secs: how often the writer flushes on its own.

    Example:
        >>> import tempfile
        >>> m = {"methods": {"MKR": {"median": 85.0, "mean": 74.5, "std_over_categories": 13.0}}}
        >>> with TensorBoardLogger(tempfile.mkdtemp()) as tb:
        ...     flat = tb.log_metrics(m)
        >>> flat["metrics/MKR/median"]
        85.0
    """

    def __init__(self, log_dir: str | os.PathLike, *, flush_secs: int = 30) -> None:
        if not isinstance(log_dir, (str, os.PathLike)):
            raise TypeError(f"expected log_dir as a str or path, got {type(log_dir).__name__}")
        self.log_dir = os.fspath(log_dir)
        os.makedirs(self.log_dir, exist_ok=True)
        self.writer = SummaryWriter(log_dir=self.log_dir, flush_secs=flush_secs)

    # -- context manager -----------------------------------------------------------------------
    def __enter__(self) -> TensorBoardLogger:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def flush(self) -> None:
        """Write pending events to disk."""
        self.writer.flush()

    def close(self) -> None:
        """Flush and close the writer; safe to call twice."""
        self.writer.close()

    # -- scalars -------------------------------------------------------------------------------
    def log_metrics(
        self,
        metrics: Mapping[str, Any] | str | os.PathLike,
        step: int = 0,
        *,
        per_category: bool = False,
        table: bool = True,
        scalars: bool = False,
    ) -> dict[str, float]:
        """Log the results table as text; with ``scalars=True`` each method's summary as scalars.

        A number logged once is a one-point card in the Scalars tab, so by default the summary
        goes to the Text tab (the table) and, through :meth:`log_hparams`, to the HParams tab.

        Args:
            metrics: the ``metrics.json`` dict or its path.
            step: global step.
            per_category: with ``scalars``, also log ``per_category/<method>/<cat>`` (per-category mean).
            table: log the Markdown tables as text under ``headline/``.
            scalars: log ``metrics/<method>/median|mean|std`` (and symmetry-aware) scalars.

        A ``collapse`` section (:func:`rgbdpose.evaluation.metrics.collapse_flags`) is logged as text under
        ``metrics/collapse``: ``n_flagged = N`` and the guard's line.

        Returns:
            The flat ``metrics/<method>/<stat>`` dict (written as scalars only with ``scalars``).
        """
        metrics = load_metrics(metrics)
        flat = flatten_metrics(metrics)
        for tag, v in flat.items() if scalars else ():
            self.writer.add_scalar(tag, v, step)
        if per_category and scalars:
            for m, s in metrics["methods"].items():
                for cat, c in (s.get("per_category") or {}).items():
                    if c.get("mean") is not None:
                        self.writer.add_scalar(f"per_category/{m}/{cat}", float(c["mean"]), step)
        if table:  # "headline/1_…" sorts first in the Text tab
            self.writer.add_text("headline/1_results", format_markdown_table(metrics), step)
            self.writer.add_text("headline/2_accuracy_per_category", per_category_table(metrics), step)
            if metrics.get("hyperparameters"):
                self.writer.add_text("headline/3_weights_alpha_scales", choices_table(metrics), step)
        edges = metrics.get("selection_edges")
        if edges and edges.get("of"):
            lines = [f"{k}: " + ", ".join(f"{a} {v['on_edge']}/{v['of']}" for a, v in e.items())
                     for k, e in edges["per_method"].items()]
            self.writer.add_text("metrics/selection_edges", f"on an edge: {edges['on_edge']} of {edges['of']}\n\n"
                                 + "\n\n".join(lines), step)
        collapse = format_collapse(metrics)
        if collapse:
            n = int(metrics["collapse"].get("n_flagged", 0))
            self.writer.add_text("metrics/collapse", f"n_flagged = {n}\n\n{collapse}", step)
        return flat

    def log_learning(
        self,
        history: Mapping[str, Any],
        tag: str = "mkl_learned",
        *,
        kernel_names: Sequence[str] = ("rgb", "depth"),
        max_points: int | None = 300,
    ) -> None:
        """Log a learned-MKL history: every learned quantity as a curve over the steps.

        Tags: ``<tag>/loss``, ``<tag>/eta_<kernel>`` (the weights; of two on the simplex only the
        first, the second being its mirror image), ``<tag>/log10_alpha`` (the ridge λ, ``alpha``),
        ``<tag>/log10_<kernel>_scale`` (the bandwidths, ``scales``; both span decades, so log10),
        ``<tag>/lr``, each at steps 0..S−1; and, per evaluation of the visual-scale search
        (``rgb_search``), ``<tag>/rgb_search/rgb_scale``, ``.../loss`` and ``.../grad_u`` at steps
        0..E−1. A value that never changes (λ when it is not learned) is left out: no flat cards.

        Args:
            history: ``{"loss": [L], "weights": [[K], ...], "alpha": [λ], "scales": [[K], ...],
                "lr": [...], "rgb_search": [{"rgb_scale", "loss", "grad_u"}, ...]}`` (any but
                one of ``loss``/``weights`` may be missing).
            tag: prefix, e.g. ``"mkl_learned/mug"``.
            kernel_names: names for the K weights and scales (``0``, ``1``... when K differs).
            max_points: at most about this many points per curve: every k-th step and the last
                (a default run's 900 steps x 7 curves x 11 categories were 69 000 scalar events
                and 7 s of the run; TensorBoard shows 1000 points a curve at most anyway).
                None logs every step.
        """
        if not isinstance(tag, str) or not tag:
            raise ValueError(f"expected a non-empty str tag, got {tag!r}")
        if max_points is not None and (isinstance(max_points, bool) or not isinstance(max_points, int) or max_points < 2):
            raise ValueError(f"expected max_points as an int >= 2 or None, got {max_points!r}")
        loss, weights = history_arrays(history)
        n = max((len(history.get(k) or ()) for k in ("loss", "weights", "alpha", "lr", "scales")), default=0)
        stride = 1 if max_points is None or n <= max_points else -(-n // (max_points - 1))
        series: dict[str, dict[int, float]] = {}  # tag -> {step: value}
        if loss is not None:
            series[f"{tag}/loss"] = dict(enumerate(map(float, loss)))
        if weights is not None:
            names = weight_names(weights.shape[1], kernel_names)
            # two weights on the simplex mirror each other (η_depth = 1 − η_rgb): the first is the curve
            keep = 1 if weights.shape[1] == 2 and np.allclose(weights.sum(axis=1), 1.0, atol=1e-6) else len(names)
            for j, nm in enumerate(names[:keep]):
                series[f"{tag}/eta_{nm}"] = dict(enumerate(map(float, weights[:, j])))
        series[f"{tag}/log10_alpha"] = {s: _log10(v) for s, v in enumerate(history.get("alpha") or ()) if v is not None}
        series[f"{tag}/lr"] = {s: float(v) for s, v in enumerate(history.get("lr") or ()) if v is not None}
        scales = history.get("scales")
        if scales:
            rows = np.asarray(scales, dtype=np.float64)
            rows = rows[:, None] if rows.ndim == 1 else rows
            for j, nm in enumerate(weight_names(rows.shape[1], kernel_names)):
                series[f"{tag}/log10_{nm}_scale"] = {s: _log10(v) for s, v in enumerate(rows[:, j])}
        steps: dict[int, list] = {}  # step -> its values, written as one event a step (below)
        for name, curve in series.items():
            if not is_curve(curve.values()):
                continue  # a value that never changes (λ when it is not learned, L-BFGS's lr) is no curve
            for step, value in curve.items():
                if step % stride == 0 or step == n - 1:
                    steps.setdefault(step, []).append(Summary.Value(tag=name, simple_value=value))
        # One event per step holding every curve's value at it (the Summary proto holds several
        # tagged values; TensorBoard reads each tag as its own scalar curve, as from add_scalar):
        # a seventh of add_scalar's events and of its per-call work, which was most of the
        # report's TensorBoard time (1.7 s of a cached default run's 2.9 s).
        writer = self.writer._get_file_writer()
        for step in sorted(steps):
            writer.add_summary(Summary(value=steps[step]), step)
        search = history.get("rgb_search") or ()
        for k in ("rgb_scale", "loss", "grad_u"):
            curve = [float(e[k]) for e in search if e.get(k) is not None]
            if is_curve(curve):  # a few points: all
                for s, v in enumerate(curve):
                    self.writer.add_scalar(f"{tag}/rgb_search/{k}", v, s)

    # -- images --------------------------------------------------------------------------------
    def log_figure(
        self, tag: str, path_or_figure: str | os.PathLike | Figure, step: int = 0
    ) -> None:
        """Log an image from a PNG (or any PIL-readable) file, or render a matplotlib figure.

        Args:
            tag: image tag, e.g. ``"figures/per_category"``.
            path_or_figure: a file path or a :class:`matplotlib.figure.Figure` (not closed).
            step: global step.
        """
        if isinstance(path_or_figure, (str, os.PathLike)):
            if not os.path.isfile(path_or_figure):
                raise ValueError(f"expected an existing image file, got {os.fspath(path_or_figure)!r}")
            with Image.open(path_or_figure) as im:
                arr = np.asarray(im.convert("RGB"))
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            if not isinstance(path_or_figure, Figure):
                raise TypeError(
                    "expected path_or_figure as a path or a matplotlib Figure, "
                    f"got {type(path_or_figure).__name__}"
                )
            canvas = path_or_figure.canvas
            if not isinstance(canvas, FigureCanvasAgg):
                canvas = FigureCanvasAgg(path_or_figure)
            canvas.draw()
            arr = np.asarray(canvas.buffer_rgba())[..., :3].copy()
        self.writer.add_image(tag, arr, step, dataformats="HWC")

    # -- hparams -------------------------------------------------------------------------------
    def log_hparams(
        self, hparams: Mapping[str, Any], metrics: Mapping[str, Any], step: int = 0,
        columns: Sequence[str] = (), differs: Sequence[str] = (),
    ) -> dict[str, float]:
        """Log one hparams-plugin session (a row of the ablation table) into this run.

        Unlike ``SummaryWriter.add_hparams`` this writes into the logger's own folder (no
        sub-run), so every run folder is one row when TensorBoard is pointed at ``runs/``.
        Each run carries its own experiment summary (the column list), and the HParams
        dashboard uses the first one it reads: runs meant to be viewed together should log
        the same hparam keys, each with values of one type (as
        :func:`rgbdpose.experiment.reporting.hparams` does), and list the same metric
        columns (``columns``: every metric any of them may log).

        Args:
            hparams: name -> value; values other than bool/number/str are logged as ``str(v)``.
            metrics: a flat ``{name: number}``, or a ``metrics.json`` dict (with ``"methods"``),
                which is flattened to ``hparam/<method>/median|mean|std``.
            step: global step.
            columns: metric names the column list holds, in this order, before those of
                ``metrics`` it lacks (a run without that metric shows an empty cell). The
                dashboard shows the first five metric columns and hides the others.
            differs: hparam names marked as varying between the runs (a sweep's swept keys):
                TensorBoard lists those first, then the others by name, and the dashboard
                ticks (shows) the first five; without any, the five first by name.

        Returns:
            The flat metric dict written.
        """
        flat, summaries = hparams_summaries(hparams, metrics, columns, differs)
        fw = self.writer._get_file_writer()  # torch's writer has no public way to add a summary
        for summ in summaries:
            fw.add_summary(summ, step)
        for k, v in flat.items():
            self.writer.add_scalar(k, v, step)
        return flat

    # -- projector -----------------------------------------------------------------------------
    def log_embedding(
        self,
        coords: Any,
        labels: Sequence[Any] | None = None,
        thumbnails: Any = None,
        tag: str = "embedding",
        *,
        metadata_header: Sequence[str] | None = None,
        step: int = 0,
        max_thumbnail: int = 48,
    ) -> None:
        """Log points for the embedding projector, with labels and image thumbnails.

        Args:
            coords: ``(N, d)`` coordinates (e.g. the Laplacian eigenmap coordinates).
            labels: ``N`` labels (one column), or ``N`` rows with ``metadata_header``.
            thumbnails: ``(N, 3, h, w)`` or ``(N, 1, h, w)`` images in [0, 1]; resized so the
                longer side is at most ``max_thumbnail`` px (the sprite must stay under 8192 px).
            tag: embedding name.
            metadata_header: column names when ``labels`` holds rows.
            step: global step (names the subfolder; use a new step or tag per call).
            max_thumbnail: longest thumbnail side in pixels.
        """
        mat = torch.as_tensor(
            coords.detach().cpu() if isinstance(coords, torch.Tensor) else np.asarray(coords)
        ).double()
        if mat.ndim != 2 or mat.shape[0] == 0:
            raise ValueError(f"expected coords of shape (N, d), got {tuple(mat.shape)}")
        n = mat.shape[0]
        if labels is not None:
            labels = list(labels)
            if len(labels) != n:
                raise ValueError(f"expected {n} labels (one per point), got {len(labels)}")
            if metadata_header is not None:
                metadata_header = [str(h) for h in metadata_header]
                bad = [r for r in labels if not isinstance(r, Sequence) or isinstance(r, str)
                       or len(r) != len(metadata_header)]
                if bad:
                    raise ValueError(
                        f"expected label rows of {len(metadata_header)} fields to match "
                        f"metadata_header, got e.g. {bad[0]!r}"
                    )
                labels = [[str(x) for x in r] for r in labels]
            else:
                labels = [str(x) for x in labels]
        label_img = None
        if thumbnails is not None:
            t = thumbnails.detach().cpu() if isinstance(thumbnails, torch.Tensor) else torch.as_tensor(np.asarray(thumbnails))
            if t.ndim != 4 or t.shape[0] != n or t.shape[1] not in (1, 3):
                raise ValueError(
                    f"expected thumbnails of shape ({n}, 3, h, w), got {tuple(t.shape)}"
                )
            t = t.float() / 255.0 if t.dtype == torch.uint8 else t.float()
            if t.shape[1] == 1:
                t = t.expand(-1, 3, -1, -1)
            # The projector cuts the sprite into square cells (and torch's sprite maker
            # assumes square images), so pad to a square, centred, then shrink.
            h, w = t.shape[2], t.shape[3]
            side = max(h, w)
            if h != w:
                top, left = (side - h) // 2, (side - w) // 2
                t = torch.nn.functional.pad(t, (left, side - w - left, top, side - h - top))
            if side > max_thumbnail:
                t = torch.nn.functional.interpolate(t, size=(max_thumbnail, max_thumbnail), mode="area")
                side = max_thumbnail
            cells = math.ceil(math.sqrt(n))
            if cells * side > 8192:
                raise ValueError(
                    f"expected a sprite under 8192 px a side, got {cells} x {side} px;"
                    " lower max_thumbnail or log fewer points"
                )
            label_img = t.clamp(0, 1)
        self.writer.add_embedding(
            mat, metadata=labels, label_img=label_img, global_step=step, tag=tag,
            metadata_header=metadata_header,
        )
