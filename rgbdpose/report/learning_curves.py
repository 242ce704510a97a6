"""TensorBoard curves of a guarded descent: the objective and the unseen split, step by step.

A history of :func:`rgbdpose.regression.weighting.early_stopping.guarded_descent` (``learn_ard``,
``learn_depth_branch``) becomes, under ``<tag>`` (e.g. ``"mkl_ard/mug"``, one per category):

* ``<tag>/objective``, ``<tag>/monitor``, ``<tag>/penalty``, ``<tag>/lr``: scalars per evaluation
  (the monitor only where it exists), so the two loss curves lie side by side;
* ``<tag>/<key>`` for every other per-step number, and ``<tag>/eta_K``, ``<tag>/eta_G`` for η;
* ``<tag>/<key>`` histograms per step for per-dimension values (the ARD log-scales);
* ``<tag>/best_step`` and ``<tag>/stopped_step``: one scalar each, at step 0.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

__all__ = ["log_guarded_history"]

_ETA_NAMES = ("eta_K", "eta_G")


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
        for step, v in enumerate(values):
            if v is None:
                continue
            if key == "weights" and isinstance(v, list) and len(v) == len(_ETA_NAMES):
                for name, w in zip(_ETA_NAMES, v):
                    writer.add_scalar(f"{tag}/{name}", float(w), step)
            elif isinstance(v, list):
                writer.add_histogram(f"{tag}/{key}", np.asarray(v, dtype=np.float64), step)
            elif math.isfinite(float(v)):
                writer.add_scalar(f"{tag}/{key}", float(v), step)
    for key in ("best_step", "stopped_step"):
        if key in history:
            writer.add_scalar(f"{tag}/{key}", float(history[key]), 0)
    writer.flush()
    return n
