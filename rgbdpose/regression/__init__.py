"""Pose regression on precomputed kernels: ridge solves, the estimators, and kernel weights for MKL.

Modules, each importing only those above it in this list (the algebra never :mod:`rgbdpose.kernels`):

* ``validation``: the argument checks and the working dtype, shared by all of them.
* ``circular``: angles to unit-circle targets ``V = (cos θ, sin θ)`` and back.
* ``ridge``: the kernel ridge solve and held-out residuals, as functions.
* ``estimators``: ``KernelRidge`` (paper eq. 1) and ``MultiKernelRidge`` (MKR, eq. 2-3).
* ``heldout``: the held-out schemes and the λ path from one eigendecomposition.
* ``alignment``: the MKL literature's weights (alignf, held-out-row alignment, PWMK, the one-SE rule).
* ``mkl``: closed-form kernel weights η and the weighted kernel sum (eq. 4).
* ``learned``: η (with λ and bandwidths) learned through the ridge solve.
* ``nearest``: the nearest-neighbour pose baseline.
* ``strategies``: what a method's registry row carries (its weighting, search and regressor).
* ``pose``: :class:`~rgbdpose.regression.pose.PoseRegressor`, the stage object: the one module here
  that reads the kernel stage (:mod:`rgbdpose.kernels.stage`) and the method registry. Neither
  it nor ``strategies`` is imported by this package's ``__init__`` (the registry imports
  ``strategies``, and ``pose`` the registry); import them by their full path.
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
