# The fast profile (issue 36): a panel render in about half the default's time, for ablations that
# need many renders. Not the paper's exact pipeline, and its renders are a different dataset version
# from the default's (cached under their own key):
# - one colour sample a pixel (the default draws 2x2 and averages): edges alias, crops change by a
#   few grey levels; pybullet's rasteriser costs in proportion to the samples (docs/benchmarks.md);
# - the crop's own pixel window (render_window=crop; the default's box window can cut a crop);
# - the local graph's ARPACK eigensolver in single precision (about half its time; eigenvectors
#   within a cosine of 0.99999 of double precision's);
# - the random-Fourier mean map in place of the exact set kernel (docs/embedding.md).
# The local graph's neighbour search stays exact: at this size the approximate one saves its own
# time but not the held-out folds' (measured, docs/benchmarks.md).
# Compare with configs/default.yaml; protocol results (docs/protocol.md) hold for the default only.
data:
  turntable:
    supersample: 1
    render_window: crop
embedding:
  solver_precision: single
kernels:
  set_kernel: rff
  rff_frequencies: 1024
