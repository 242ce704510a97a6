"""TensorBoard curves of a guarded descent: the objective and the unseen split, step by step.

A history of :func:`rgbdpose.regression.weighting.early_stopping.guarded_descent` (``learn_ard``,
``learn_depth_branch``) becomes, under ``<tag>`` (e.g. ``"mkl_ard/mug"``, one per category):

* ``<tag>/objective``, ``<tag>/monitor``, ``<tag>/penalty``, ``<tag>/lr``: scalars per evaluation
  (the monitor only where it exists), so the two loss curves lie side by side;
* ``<tag>/<key>`` for every other per-step number, and ``<tag>/eta_K`` for η (``eta_G`` = 1 − ``eta_K``
  is its mirror image, left out);
* ``<tag>/<key>`` histograms per step for per-dimension values (the ARD log-scales);
* ``<tag>/stopping`` (text): the best and the stopped step, numbers logged once.

Only curves are scalars: a value that never changes (a zero penalty, a constant learning rate)
and a single point are left out, as :func:`is_curve` says.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

__all__ = ["log_guarded_history", "is_curve"]


def is_curve(values) -> bool:
    """Whether these values of one tag make a curve worth a scalar card: two or more points, not all
    the same (NaN and inf count as values, so a run that breaks still shows)."""
    vals = [float(v) for v in values]
    return len(vals) > 1 and len({repr(v) for v in vals}) > 1


def log_guarded_history(writer, history: Mapping, tag: str) -> int:
    """Write a guarded-descent history to a ``torch.utils.tensorboard.SummaryWriter``.

    Args:
        writer: an open ``SummaryWriter`` (flushed here, not closed).
        history: the ``history`` dict of a guarded descent.
        tag: prefix of every tag written.

    Returns:
        The number of evaluations logged.
    """
    if "objective" not in history:
        raise ValueError(f"expected a guarded-descent history with an 'objective' curve, got keys {sorted(history)}")
    n = len(history["objective"])
    for key, values in history.items():
        if not isinstance(values, list) or len(values) != n:
            continue  # best_step, stopped_step and anything not per step
        if key == "weights" and all(isinstance(v, list) and len(v) == 2 for v in values if v is not None):
            key, values = "eta_K", [None if v is None else v[0] for v in values]  # eta_G = 1 - eta_K
        if any(isinstance(v, list) for v in values):
            for step, v in enumerate(values):
                if v is not None:
                    writer.add_histogram(f"{tag}/{key}", np.asarray(v, dtype=np.float64), step)
            continue
        curve = {s: float(v) for s, v in enumerate(values) if v is not None and math.isfinite(float(v))}
        if is_curve(curve.values()):
            for step, v in curve.items():
                writer.add_scalar(f"{tag}/{key}", v, step)
    if "best_step" in history or "stopped_step" in history:
        writer.add_text(f"{tag}/stopping", f"best step {history.get('best_step')}, stopped at step "
                        f"{history.get('stopped_step')}, of {n} evaluations", 0)
    writer.flush()
    return n
