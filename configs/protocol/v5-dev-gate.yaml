# Development panel of protocol v5 (issue 35): mkl-gated, the F-measure weights with a kernel's
# weight set to 0 when a label-permutation test of its centred alignment with the yaw targets does
# not tell it from chance (rgbdpose/regression/weighting/gate.py). Development renders: protocol
# v3's and v4's confirmation renders (seeds 401-408 and 501-508), both seen, so development data now.
# Only the methods the comparison reads; none reads held-out folds, so a run costs its cached stages.
#
#   python -m rgbdpose.experiment.panel configs/protocol/v5-dev-gate.yaml --split development --out runs/v5-dev-gate
name: v5-dev-gate
frozen: "2026-12-24"
config: configs/default.yaml
overrides:
  - methods=[dhog,gsgb,mkl-f,mkl-gated]
  - threads=1
  - progress=false
  - report.figures=false
  - report.projector=false
  - report.weight_sweep_points=0
variants:
  default:
    overrides: []
    development: [401, 402, 403, 404, 405, 406, 407, 408, 501, 502, 503, 504, 505, 506, 507, 508]
    confirmation: []
  kinect:
    overrides: [data.turntable.rgb_degradation=kinect]
    development: [401, 402, 403, 501, 502, 503]
    confirmation: []
  hard:
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3]
    development: [401, 402, 403, 501, 502, 503]
    confirmation: []
  shape-only:
    overrides: [data.turntable.variant=shape-only]
    development: [401, 402, 403, 501, 502, 503]
    confirmation: []
  shape-only-oos20:
    overrides: [data.turntable.variant=shape-only, embedding.dhog_oos_neighbors=20]
    development: [401, 402, 403, 501, 502, 503]
    confirmation: []
  texture-only:
    overrides: [data.turntable.variant=texture-only]
    development: [401, 402, 403, 501, 502, 503]
    confirmation: []
  shape-texture:
    overrides: [data.turntable.variant=shape-texture]
    development: [401, 402, 403, 501, 502, 503]
    confirmation: []
comparisons:
  - {method: mkl-f, baseline: gsgb}
  - {method: mkl-gated, baseline: gsgb}
  - {method: mkl-gated, baseline: mkl-f}
analysis:
  n_boot: 2000
  seed: 0
  level: 0.95
  alpha: 0.05
  correction: holm
