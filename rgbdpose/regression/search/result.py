"""What a search is given and what it returns: :class:`SearchTask` in, a frozen :class:`SearchResult` out.

A search (:mod:`rgbdpose.regression.search.searches`) is a function of the task, the kernel stage
and the held-out data; it writes nothing on the regressor, which assigns the result once in
``fit`` (like scikit-learn's ``GridSearchCV`` and its ``best_params_``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional

from torch import Tensor

__all__ = ["SearchTask", "SearchResult"]


@dataclass(frozen=True)
class SearchTask:
    """One method's search on one category's training images.

    Attributes:
        weighting: the method's :class:`rgbdpose.regression.weighting.weightings.Weighting`.
        uses: the image kernels it reads, of ``("rgb", "depth")``.
        settings: the :class:`rgbdpose.regression.settings.RegressionSettings`.
        V: ``(n, 2)`` unit-circle targets of the training images.
        poses: ``(n,)`` training poses in degrees (the learned searches' monitor split).
        dhog: ``(n, D)`` training dHOG descriptors (the depth branch learns from them), or None.
    """

    weighting: Any
    uses: tuple
    settings: Any
    V: Tensor
    poses: Tensor
    dhog: Optional[Tensor] = None


@dataclass(frozen=True)
class SearchResult:
    """The values a search chose, and how it chose them.

    Attributes:
        weights: ``(2,)`` η (float64, CPU), or None for a method that combines no kernels.
        alpha: the absolute λ, or None where ``alpha_rel`` is given.
        alpha_rel: λ relative to the fitted kernel's mean diagonal (the regressor makes it absolute), or None.
        rgb_scale, depth_scale: the chosen bandwidth scales.
        edges: per value (``alpha``, ``rgb_scale``, ``depth_scale``), whether it ended on an edge of
            its search, or None.
        history: a learned search's curves, or None.
        table: a grid search's rows (every candidate's held-out error), or None.
        grid: a grid search's final axes (after any widening), or None.
        learned: what an end-to-end search learned beyond λ, the scales and η (plain types and
            tensors, saved with the model), or None.
    """

    weights: Optional[Tensor]
    alpha: Optional[float]
    alpha_rel: Optional[float]
    rgb_scale: float
    depth_scale: float
    edges: Optional[dict] = None
    history: Optional[dict] = None
    table: Optional[list] = None
    grid: Optional[dict] = None
    learned: Optional[dict] = None
