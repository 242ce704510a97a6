"""Image kernels (set and RBF kernels, normalisation) and kernel weighting for MKL.

``image`` holds the visual mean-map set kernel and the depth RBF kernel; ``weighting`` holds
the strategies that produce the kernel weights η (average, F-measure, M-measure, centred
alignment, learned) and the weighted kernel sum (paper eq. 4).
"""

from .image import (
    RBFKernel,
    SetKernel,
    median_heuristic,
    normalize_kernel,
    rbf_kernel,
    set_kernel,
    set_kernel_diag,
)
from .weighting import (
    WEIGHTINGS,
    LearnedWeights,
    WeightedKernelSum,
    average_weights,
    centered_alignment_weights,
    combine_kernels,
    f_measure_weights,
    get_weighting,
    kernel_alignment,
    learned_weights,
    m_measure_weights,
)

__all__ = [
    "rbf_kernel",
    "set_kernel",
    "set_kernel_diag",
    "median_heuristic",
    "normalize_kernel",
    "RBFKernel",
    "SetKernel",
    "average_weights",
    "f_measure_weights",
    "centered_alignment_weights",
    "m_measure_weights",
    "learned_weights",
    "LearnedWeights",
    "combine_kernels",
    "kernel_alignment",
    "WeightedKernelSum",
    "WEIGHTINGS",
    "get_weighting",
]
