"""Pose regression on precomputed kernels: kernel ridge, multi-kernel ridge (MKR), held-out residuals.

Targets are unit-circle vectors ``V = (cos θ, sin θ)``; see :mod:`rgbdpose.regression.circular`.
This package never imports :mod:`rgbdpose.kernels` (imports point down the architecture).
"""

from .circular import angles_to_targets, targets_to_angles
from .nearest import NearestPose
from .ridge import (
    KernelRidge,
    MultiKernelRidge,
    RidgeSolveWarning,
    grouped_heldout_residuals,
    loo_residuals,
    ridge_solve,
)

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
]
