# Development panel of issue 35 (kernel weightings that adapt to what each kernel carries). Development
# renders only (panel-v1's development seeds, rendered before this file): it chooses among the candidates
# below, which configs/protocol/panel-v3.yaml then tests on confirmation renders it names and nobody
# rendered before it was committed. Every variant runs every weighting; the suffixes are options on the
# same renders (each render is made once):
#   (none)  the defaults: mkl-select at 1 standard error, alignment weights read in sample, learned η free
#   -A      regression.select_margin=0 (mkl-select fuses on any held-out gain) and a weak prior on
#           learned η, regression.learned.prior_strength=1 (each option changes a different method)
#   -B      regression.weight_rows=heldout (mkl-f, mkl-ca, mkl-alignf and mkl-select's fused candidate
#           scored on the folds' held-out rows) and a strong prior, prior_strength=10
#   -oos20  embedding.dhog_oos_neighbors=20 (the depth branch's 20-neighbour out-of-sample map, item 5)
#   -C      added after the variants above had run on texture-only, shape-texture and shape-only (same
#           renders): regression.select_margin=-1 (mkl-select keeps the fused kernel unless a single
#           kernel is better by more than one standard error) and prior_strength=3
#   -D      added after -C had run (same renders): regression.select_margin=2, so that the margins
#           measured are -1, 0, 1, 2 and a choice of 1 is not on the edge of its grid
#   -oos20-rows  added after default-oos20 had run: the 20-neighbour map with the training rows embedded
#           like the test rows (kernels.train_rows=out-of-sample), the test of the hypothesis that
#           fusion under the 20-neighbour map loses because its test rows differ from its training rows
# report.weight_sweep_points=11 records the fixed-η sweep with its held-out errors (item 4).
#
#   python -m rgbdpose.experiment.panel configs/protocol/weighting-dev.yaml --split development
name: weighting-dev
frozen: "2026-12-23"
config: configs/default.yaml
overrides:
  - methods=[dhog,gsgb,mkr,mkl-f,mkl-m,mkl-avg,mkl-ca,mkl-alignf,mkl-pwmk,mkl-select,mkl-learned]
  - threads=1
  - progress=false
  - report.figures=false
  - report.projector=false
  - report.weight_sweep_points=11
variants:
  default:
    overrides: []
    development: [1, 2, 3]
    confirmation: []
  default-A:
    overrides: [regression.select_margin=0, regression.learned.prior_strength=1]
    development: [1, 2, 3]
    confirmation: []
  default-B:
    overrides: [regression.weight_rows=heldout, regression.learned.prior_strength=10]
    development: [1, 2, 3]
    confirmation: []
  default-C:
    overrides: [regression.select_margin=-1, regression.learned.prior_strength=3]
    development: [1, 2, 3]
    confirmation: []
  default-D:
    overrides: [regression.select_margin=2]
    development: [1, 2, 3]
    confirmation: []
  default-oos20:
    overrides: [embedding.dhog_oos_neighbors=20]
    development: [1, 2, 3]
    confirmation: []
  default-oos20-rows:
    overrides: [embedding.dhog_oos_neighbors=20, kernels.train_rows=out-of-sample]
    development: [1]
    confirmation: []
  default-rows:
    overrides: [kernels.train_rows=out-of-sample]
    development: [1]
    confirmation: []
  kinect:
    overrides: [data.turntable.rgb_degradation=kinect]
    development: [1]
    confirmation: []
  hard:
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3]
    development: [1]
    confirmation: []
  hard-A:
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3, regression.select_margin=0, regression.learned.prior_strength=1]
    development: [1]
    confirmation: []
  hard-B:
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3, regression.weight_rows=heldout, regression.learned.prior_strength=10]
    development: [1]
    confirmation: []
  hard-C:
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3, regression.select_margin=-1, regression.learned.prior_strength=3]
    development: [1]
    confirmation: []
  hard-D:
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3, regression.select_margin=2]
    development: [1]
    confirmation: []
  hard-oos20:
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3, embedding.dhog_oos_neighbors=20]
    development: [1]
    confirmation: []
  shape-only:
    overrides: [data.turntable.variant=shape-only]
    development: [1]
    confirmation: []
  shape-only-oos20:
    overrides: [data.turntable.variant=shape-only, embedding.dhog_oos_neighbors=20]
    development: [1]
    confirmation: []
  shape-only-oos20-A:
    overrides: [data.turntable.variant=shape-only, embedding.dhog_oos_neighbors=20, regression.select_margin=0, regression.learned.prior_strength=1]
    development: [1]
    confirmation: []
  shape-only-oos20-B:
    overrides: [data.turntable.variant=shape-only, embedding.dhog_oos_neighbors=20, regression.weight_rows=heldout, regression.learned.prior_strength=10]
    development: [1]
    confirmation: []
  shape-only-oos20-C:
    overrides: [data.turntable.variant=shape-only, embedding.dhog_oos_neighbors=20, regression.select_margin=-1, regression.learned.prior_strength=3]
    development: [1]
    confirmation: []
  shape-only-oos20-D:
    overrides: [data.turntable.variant=shape-only, embedding.dhog_oos_neighbors=20, regression.select_margin=2]
    development: [1]
    confirmation: []
  texture-only:
    overrides: [data.turntable.variant=texture-only]
    development: [1]
    confirmation: []
  texture-only-A:
    overrides: [data.turntable.variant=texture-only, regression.select_margin=0, regression.learned.prior_strength=1]
    development: [1]
    confirmation: []
  texture-only-B:
    overrides: [data.turntable.variant=texture-only, regression.weight_rows=heldout, regression.learned.prior_strength=10]
    development: [1]
    confirmation: []
  texture-only-C:
    overrides: [data.turntable.variant=texture-only, regression.select_margin=-1, regression.learned.prior_strength=3]
    development: [1]
    confirmation: []
  texture-only-D:
    overrides: [data.turntable.variant=texture-only, regression.select_margin=2]
    development: [1]
    confirmation: []
  texture-only-oos20:
    overrides: [data.turntable.variant=texture-only, embedding.dhog_oos_neighbors=20]
    development: [1]
    confirmation: []
  shape-texture:
    overrides: [data.turntable.variant=shape-texture]
    development: [1]
    confirmation: []
  shape-texture-A:
    overrides: [data.turntable.variant=shape-texture, regression.select_margin=0, regression.learned.prior_strength=1]
    development: [1]
    confirmation: []
  shape-texture-B:
    overrides: [data.turntable.variant=shape-texture, regression.weight_rows=heldout, regression.learned.prior_strength=10]
    development: [1]
    confirmation: []
  shape-texture-C:
    overrides: [data.turntable.variant=shape-texture, regression.select_margin=-1, regression.learned.prior_strength=3]
    development: [1]
    confirmation: []
  shape-texture-D:
    overrides: [data.turntable.variant=shape-texture, regression.select_margin=2]
    development: [1]
    confirmation: []
  shape-texture-oos20:
    overrides: [data.turntable.variant=shape-texture, embedding.dhog_oos_neighbors=20]
    development: [1]
    confirmation: []

comparisons:
  - {method: mkr, baseline: gsgb}
  - {method: mkl-f, baseline: gsgb}
  - {method: mkl-m, baseline: gsgb}
  - {method: mkl-avg, baseline: gsgb}
  - {method: mkl-ca, baseline: gsgb}
  - {method: mkl-alignf, baseline: gsgb}
  - {method: mkl-pwmk, baseline: gsgb}
  - {method: mkl-select, baseline: gsgb}
  - {method: mkl-learned, baseline: gsgb}
  - {method: mkl-select, baseline: mkl-f}
  - {method: mkl-learned, baseline: mkl-f}
  - {method: dhog, baseline: chance}
analysis:
  n_boot: 2000
  seed: 0
  level: 0.95
  alpha: 0.05
  correction: holm
