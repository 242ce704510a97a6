# Development panel of protocol v5 (issue 35): the held-out scheme the fold-reading weightings score on.
# Its development renders are protocol v4's confirmation renders (seeds 501-508), seen since
# 2026-12-24 and so development data now.
# The hypothesis (docs/learning.md, protocol v4): the cross-elevation folds (fit on 30°, score 60°,
# and back) judge fusion unlike the 45° test video, which lies between the training elevations. On
# panel-v4's renders the folds' own best η_rgb is 0.78 on average, the test video's 0.52; the folds
# put gsGB's error at 60.0° where the test gives 48.8°, dHOG's at 84.7° against 84.9°.
# What would refute it: with an interpolating scheme (yaw-blocks: alternate 45° yaw arcs of each
# training video held out, their yaws kept at the other elevation; kfold: random frames), the folds' best η is as far
# from the test's (mean |gap| >= 0.38 on the default renders) and its test accuracy no better than
# the cross-elevation folds' (72.99 %), and mkl-select / mkl-learned no better against MKL-F.
# The cross-elevation arm is panel-v4's confirmation panel itself (runs/panel-v4-confirmation, same
# settings otherwise).
#
#   python -m rgbdpose.experiment.panel configs/protocol/v5-dev.yaml --split development --out runs/v5-dev
#   python scripts/weighting_diagnostics.py runs/v5-dev
name: v5-dev
frozen: "2026-12-24"
config: configs/default.yaml
overrides:
  - methods=[dhog,gsgb,mkl-f,mkl-m,mkl-alignf,mkl-pwmk,mkl-select,mkl-learned]
  - threads=1
  - progress=false
  - report.figures=false
  - report.projector=false
  - report.weight_sweep_points=11
variants:
  default-yb8:
    overrides: [regression.heldout=yaw-blocks, regression.cv=2, regression.yaw_arcs=8]
    development: [501, 502, 503, 504, 505, 506, 507, 508]
    confirmation: []
  texture-only-yb8:
    overrides: [data.turntable.variant=texture-only, regression.heldout=yaw-blocks, regression.cv=2, regression.yaw_arcs=8]
    development: [501, 502, 503]
    confirmation: []
  hard-yb8:
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3, regression.heldout=yaw-blocks, regression.cv=2, regression.yaw_arcs=8]
    development: [501, 502, 503]
    confirmation: []
  shape-only-oos20-yb8:
    overrides: [data.turntable.variant=shape-only, embedding.dhog_oos_neighbors=20, regression.heldout=yaw-blocks, regression.cv=2, regression.yaw_arcs=8]
    development: [501, 502, 503]
    confirmation: []
  default-kf2:
    overrides: [regression.heldout=kfold, regression.cv=2]
    development: [501, 502, 503, 504, 505, 506, 507, 508]
    confirmation: []
  texture-only-kf2:
    overrides: [data.turntable.variant=texture-only, regression.heldout=kfold, regression.cv=2]
    development: [501, 502, 503]
    confirmation: []
  hard-kf2:
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3, regression.heldout=kfold, regression.cv=2]
    development: [501, 502, 503]
    confirmation: []
  shape-only-oos20-kf2:
    overrides: [data.turntable.variant=shape-only, embedding.dhog_oos_neighbors=20, regression.heldout=kfold, regression.cv=2]
    development: [501, 502, 503]
    confirmation: []
  # yaw arcs of 180° (yaw_arcs = cv = 2), stopped after four renders: a held-out image's own video
  # keeps only the opposite half circle, and the folds put gsGB at 121° and dHOG at 129°, worse than
  # chance (90°), where the test gives 46°; mkl-select then picked depth alone in 14 of 44 categories.
  default-yb2:
    overrides: [regression.heldout=yaw-blocks, regression.cv=2, regression.yaw_arcs=2]
    development: [501, 502, 503, 504]
    confirmation: []
comparisons:
  - {method: mkl-f, baseline: gsgb}
  - {method: mkl-m, baseline: gsgb}
  - {method: mkl-alignf, baseline: gsgb}
  - {method: mkl-pwmk, baseline: gsgb}
  - {method: mkl-select, baseline: gsgb}
  - {method: mkl-learned, baseline: gsgb}
  - {method: mkl-select, baseline: mkl-f}
  - {method: mkl-learned, baseline: mkl-f}
analysis:
  n_boot: 2000
  seed: 0
  level: 0.95
  alpha: 0.05
  correction: holm
