"""Image kernels: the visual mean-map set kernel, the depth RBF kernel, normalisation, bandwidths.

``image`` holds the exact kernels, the cosine normalisation and the median-heuristic bandwidth;
``exact`` the set kernel as an autograd function with an exact, memory-light gradient (for
learning the bandwidth); ``random_features`` the random-Fourier approximation of the set kernel.
How the kernels are weighted and combined for regression is in :mod:`rgbdpose.regression.weighting.closed_form`;
this package imports nothing from :mod:`rgbdpose.regression`.
"""

from .exact import (exact_set_kernel, exact_set_kernel_ard, exact_set_kernel_diag, kernel_at_bandwidth,  # noqa: F401
                    set_kernel_with_slope, set_kernels_with_slopes)
from .image import median_heuristic, normalize_kernel, rbf_kernel, set_kernel, set_kernel_diag  # noqa: F401
from .image import __all__ as _image_all

__all__ = [*_image_all, "exact_set_kernel", "exact_set_kernel_ard", "exact_set_kernel_diag", "kernel_at_bandwidth",
           "set_kernel_with_slope", "set_kernels_with_slopes"]
