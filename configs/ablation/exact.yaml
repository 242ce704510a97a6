# The exact profile: the pipeline and dataset of every run before 2026-12-24 (dataset version 1),
# for comparison with the default (issue 36 made the fast choices the default, docs/benchmarks.md):
# - 2x2 colour sub-samples a pixel, box-filtered (the default, dataset version 2, draws one);
# - the turned object's padded bounding box as the pixel window (it can cut a crop; the default
#   renders the crop's own window);
# - the local graph's ARPACK eigensolver in double precision (the default: single);
# - the exact mean-map set kernel, its bandwidth selected on kernels.scale_grid (the default: the
#   random-Fourier mean map at the fixed bandwidth).
# Its renders are the cached sets of protocols v1-v8 (docs/protocol.md); about twice the default's
# time for a fresh render. An explicit supersample applies to every variant: for the hard variant's
# version 1 add data.turntable.supersample=4 (its own), as panel v1-v8's hard runs had.
data:
  turntable:
    supersample: 2
    render_window: box
embedding:
  solver_precision: double
kernels:
  set_kernel: exact
