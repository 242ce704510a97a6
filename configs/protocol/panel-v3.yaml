# The frozen evidence protocol, version 3 (issue 35: kernel weightings that adapt to what each kernel
# carries). Committed before any of its confirmation renders existed; after that commit nothing in
# this file changes. A finding made on its results is a new protocol (panel-v4.yaml, new seeds).
#
#   python -m rgbdpose.experiment.panel configs/protocol/panel-v3.yaml --split confirmation
name: panel-v3
frozen: "2026-12-23"
# The configuration under test: configs/default.yaml at this commit. What changed since panel-v2,
# each chosen on the development panel configs/protocol/weighting-dev.yaml (development renders
# only, panel-v1's development seeds; docs/results/weighting-dev.md):
#  - the MKL literature's weightings as registry rows: mkl-ca (Cortes et al.'s align), mkl-alignf
#    (alignf), mkl-pwmk (Tanabe et al.'s performance weights, δ = 0), and mkl-select, the one-
#    standard-error rule (the better single kernel on the held-out training images unless the
#    F-measure fusion beats it there by more than regression.select_margin = 1 standard error of
#    the paired per-image difference). mkl-select is the weighting the README recommends. The rule
#    of the choice, of the margins measured (-1, 0, 1, 2): the worst development variant at least
#    the better single kernel less 0.10, then the largest gain on the default renders. Mean
#    differences to gsGB on the development renders (default 1-3 / worst variant): margin -1
#    +0.32 / -0.22 (shape-only-oos20), 0 +0.19 / -0.21, 1 +0.07 / -0.03 (texture-only),
#    2 +0.03 / 0.00; MKL-F +0.30 / -0.28.
#  - learned MKL's η with a prior centred on the F-measure weights,
#    regression.learned.prior_strength = 1 (of 0, 1, 3, 10 measured; rule: the worst development
#    variant against gsGB, the default renders' difference to MKL-F being within 0.01 for 1, 3, 10).
#    MKL-learned − gsGB (default / shape-only-oos20): τ 0 +0.17 / -0.47, 1 +0.29 / -0.11,
#    3 +0.30 / -0.19, 10 +0.30 / -0.26.
#  - kept: the dense dHOG out-of-sample map (embedding.dhog_oos_neighbors=20 lowered every fused
#    method on the development renders), the alignment weights read in sample
#    (regression.weight_rows=heldout lowered MKL-F on the default renders).
# gsGB is the better single kernel in every variant (on every development render dHOG is at most
# 63 % and gsGB at least 67 %): "against the better single kernel" is "against gsgb" below.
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
    confirmation: [401, 402, 403, 404, 405, 406, 407, 408]
  kinect:
    overrides: [data.turntable.rgb_degradation=kinect]
    development: [1]
    confirmation: [401, 402, 403]
  hard:   # configs/ablation/hard.yaml's keys
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3]
    development: [1]
    confirmation: [401, 402, 403]
  shape-only:
    overrides: [data.turntable.variant=shape-only]
    development: [1]
    confirmation: [401, 402, 403]
  shape-only-oos20:   # the informative-depth variant: the same renders, the 20-neighbour dHOG map
    overrides: [data.turntable.variant=shape-only, embedding.dhog_oos_neighbors=20]
    development: [1]
    confirmation: [401, 402, 403]
  texture-only:
    overrides: [data.turntable.variant=texture-only]
    development: [1]
    confirmation: [401, 402, 403]
  shape-texture:
    overrides: [data.turntable.variant=shape-texture]
    development: [1]
    confirmation: [401, 402, 403]
# The family: per variant, method − baseline pooled over its renders.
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
# The analysis: as panel-v1 (rgbdpose.evaluation.pooled.panel_bootstrap, three levels, 95 %
# percentile interval, two-sided bootstrap p), Holm over the 84 comparisons at alpha 0.05.
analysis:
  n_boot: 2000
  seed: 0
  level: 0.95
  alpha: 0.05
  correction: holm
# Written before the confirmation renders existed: issue 35's criteria.
expectations:
  every variant: "mkl-select − gsgb ≥ −0.10 pooled and its interval not wholly below 0"
  default: "mkl-select − mkl-f ≥ 0 (the development renders predict a failure: +0.07 against MKL-F's +0.30 over gsGB); mkl-learned − mkl-f ≥ 0 pooled, interval not wholly below 0"
  texture-only: "mkl-learned not significantly below gsgb"
