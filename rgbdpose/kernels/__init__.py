"""Image kernels: the visual mean-map set kernel, the depth RBF kernel, normalisation, bandwidths.

``image`` holds the exact kernels, the cosine normalisation and the median-heuristic bandwidth;
``random_features`` the random-Fourier approximation of the set kernel. How the kernels are
weighted and combined for regression is in :mod:`rgbdpose.regression.mkl`; this package imports
nothing from :mod:`rgbdpose.regression`.
"""

from .image import __all__, median_heuristic, normalize_kernel, rbf_kernel, set_kernel, set_kernel_diag  # noqa: F401
