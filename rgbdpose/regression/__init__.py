"""Pose regression on precomputed kernels: ridge solves, the estimators, and kernel weights for MKL.

One folder a responsibility, each importing only those below it (a contract of ``.importlinter``):

* ``pose``: :class:`~rgbdpose.regression.pose.PoseRegressor`, the stage object, the one module
  here that reads the method registry; ``registry``: the method table (each row a weighting, a
  search and a regressor). Neither is imported by this ``__init__``; import them by their full path.
* ``search/``: the search objects of the rows (configured, grid, learned, ARD, depth branch), the
  frozen result they return, the grid and learned MKL's scale search, the η sweep.
* ``weighting/``: the weighting objects, the closed-form and literature weights, learned η (with
  λ and bandwidths), the objectives, early stopping, ARD and the depth branch.
* ``heldout/``: the held-out data as one type (leave-one-out, groups, folds), the fold kernels,
  the λ path from one eigendecomposition.
* ``ridge/``: the ridge solves, ``KernelRidge`` (paper eq. 1), ``MultiKernelRidge`` (MKR, eq. 2-3),
  the nearest-pose baseline, and the regressor objects of the rows.
* ``kernel_sum``, ``settings``, ``validation``, ``circular``: what every folder shares (the weighted
  kernel sum of eq. 4, the settings, the argument checks, angles to unit-circle targets and back).
"""

from rgbdpose.regression.circular import angles_to_targets, targets_to_angles
from rgbdpose.regression.ridge.estimators import KernelRidge, MultiKernelRidge
from rgbdpose.regression.weighting.learned import LearnedWeights, learned_weights
from rgbdpose.regression.kernel_sum import WeightedKernelSum, combine_kernels, weighted_sum
from rgbdpose.regression.weighting.closed_form import (
    average_weights,
    centered_alignment_weights,
    f_measure_weights,
    kernel_alignment,
    m_measure_from_mse,
    m_measure_weights,
)
from rgbdpose.regression.ridge.nearest import NearestPose
from rgbdpose.regression.ridge.solve import RidgeSolveWarning, grouped_heldout_residuals, loo_residuals, ridge_solve

__all__ = [
    "angles_to_targets",
    "targets_to_angles",
    "ridge_solve",
    "loo_residuals",
    "grouped_heldout_residuals",
    "KernelRidge",
    "MultiKernelRidge",
    "RidgeSolveWarning",
    "NearestPose",
    "average_weights",
    "f_measure_weights",
    "centered_alignment_weights",
    "m_measure_weights",
    "m_measure_from_mse",
    "learned_weights",
    "LearnedWeights",
    "combine_kernels",
    "weighted_sum",
    "kernel_alignment",
    "WeightedKernelSum",
]
