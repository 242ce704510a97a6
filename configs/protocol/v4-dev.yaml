# Development panel of protocol v4 (issue 35): the margin of mkl-select's one-standard-error rule.
# Its development renders are protocol v3's confirmation renders (seeds 401-408), seen since
# 2026-12-23 and so development data now; protocol v4 (configs/protocol/panel-v4.yaml) tests what
# this panel chooses on new seeds rendered after it is committed.
# The question: v3's margin of 1 standard error (fusion only when it beats the better single kernel
# on the held-out folds by more than one SE) lost to MKL-F on the default renders (-0.39) and, in one
# hard render, chose the depth kernel alone in three categories (-2.49 against gsGB). A margin
# m <= 0 keeps the fused kernel unless a single kernel beats it by more than |m| SE. Margins
# measured here: -2, -1, 0 (margin 1 is protocol v3's confirmation panel, runs/panel-v3-confirmation).
# Only the methods the rule reads are run (dhog, gsgb, mkl-f, mkl-select); mkl-select's candidates
# are those same fits (lambda fixed), so its columns are comparable with v3's.
#
#   python -m rgbdpose.experiment.panel configs/protocol/v4-dev.yaml --split development --out runs/v4-dev
name: v4-dev
frozen: "2026-12-24"
config: configs/default.yaml
overrides:
  - methods=[dhog,gsgb,mkl-f,mkl-select]
  - threads=1
  - progress=false
  - report.figures=false
  - report.projector=false
  - report.weight_sweep_points=0
variants:
  default-m-2:
    overrides: [regression.select_margin=-2]
    development: [401, 402, 403, 404, 405, 406, 407, 408]
    confirmation: []
  kinect-m-2:
    overrides: [data.turntable.rgb_degradation=kinect, regression.select_margin=-2]
    development: [401, 402, 403]
    confirmation: []
  hard-m-2:
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3, regression.select_margin=-2]
    development: [401, 402, 403]
    confirmation: []
  shape-only-m-2:
    overrides: [data.turntable.variant=shape-only, regression.select_margin=-2]
    development: [401, 402, 403]
    confirmation: []
  shape-only-oos20-m-2:
    overrides: [data.turntable.variant=shape-only, embedding.dhog_oos_neighbors=20, regression.select_margin=-2]
    development: [401, 402, 403]
    confirmation: []
  texture-only-m-2:
    overrides: [data.turntable.variant=texture-only, regression.select_margin=-2]
    development: [401, 402, 403]
    confirmation: []
  shape-texture-m-2:
    overrides: [data.turntable.variant=shape-texture, regression.select_margin=-2]
    development: [401, 402, 403]
    confirmation: []
  default-m-1:
    overrides: [regression.select_margin=-1]
    development: [401, 402, 403, 404, 405, 406, 407, 408]
    confirmation: []
  kinect-m-1:
    overrides: [data.turntable.rgb_degradation=kinect, regression.select_margin=-1]
    development: [401, 402, 403]
    confirmation: []
  hard-m-1:
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3, regression.select_margin=-1]
    development: [401, 402, 403]
    confirmation: []
  shape-only-m-1:
    overrides: [data.turntable.variant=shape-only, regression.select_margin=-1]
    development: [401, 402, 403]
    confirmation: []
  shape-only-oos20-m-1:
    overrides: [data.turntable.variant=shape-only, embedding.dhog_oos_neighbors=20, regression.select_margin=-1]
    development: [401, 402, 403]
    confirmation: []
  texture-only-m-1:
    overrides: [data.turntable.variant=texture-only, regression.select_margin=-1]
    development: [401, 402, 403]
    confirmation: []
  shape-texture-m-1:
    overrides: [data.turntable.variant=shape-texture, regression.select_margin=-1]
    development: [401, 402, 403]
    confirmation: []
  default-m0:
    overrides: [regression.select_margin=0]
    development: [401, 402, 403, 404, 405, 406, 407, 408]
    confirmation: []
  kinect-m0:
    overrides: [data.turntable.rgb_degradation=kinect, regression.select_margin=0]
    development: [401, 402, 403]
    confirmation: []
  hard-m0:
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3, regression.select_margin=0]
    development: [401, 402, 403]
    confirmation: []
  shape-only-m0:
    overrides: [data.turntable.variant=shape-only, regression.select_margin=0]
    development: [401, 402, 403]
    confirmation: []
  shape-only-oos20-m0:
    overrides: [data.turntable.variant=shape-only, embedding.dhog_oos_neighbors=20, regression.select_margin=0]
    development: [401, 402, 403]
    confirmation: []
  texture-only-m0:
    overrides: [data.turntable.variant=texture-only, regression.select_margin=0]
    development: [401, 402, 403]
    confirmation: []
  shape-texture-m0:
    overrides: [data.turntable.variant=shape-texture, regression.select_margin=0]
    development: [401, 402, 403]
    confirmation: []
comparisons:
  - {method: mkl-f, baseline: gsgb}
  - {method: mkl-select, baseline: gsgb}
  - {method: mkl-select, baseline: mkl-f}
analysis:
  n_boot: 2000
  seed: 0
  level: 0.95
  alpha: 0.05
  correction: holm
