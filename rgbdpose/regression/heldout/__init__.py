"""Held-out data of the training images: the schemes, the fold kernels, and held-out ridge predictions.

* ``paths``: the schemes' groups (cross-elevation, k-fold, leave-one-out), held-out residuals,
  and the held-out predictions of a whole λ grid from one eigendecomposition.
* ``fold_kernels``: the kernels of each held-out fold, embedded like the test video.

Imports ``ridge`` below it, and the kernel stage (which it is handed).
"""
