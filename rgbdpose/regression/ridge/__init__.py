"""Kernel ridge on precomputed kernels: the solves, the estimators, and the model of a method's row.

* ``solve``: the ridge solve and the held-out residuals (leave-one-out, grouped), as functions.
* ``estimators``: ``KernelRidge`` (paper eq. 1), ``MultiKernelRidge`` (MKR, eq. 2-3), and the mean
  diagonals a relative λ multiplies.
* ``nearest``: the nearest-pose baseline on the same kernels.
* ``fits``: the regressor of a registry row (which of these is fitted, and how it predicts).

Imports only the regression package's shared modules (``validation``, ``settings``, ``kernel_sum``).
"""
