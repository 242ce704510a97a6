# The frozen evidence protocol, version 5 (issue 35: kernel weightings that adapt to what each kernel
# carries). Committed before any of its confirmation renders existed; after that commit nothing in
# this file changes. A finding made on its results is a new protocol (panel-v6.yaml, new seeds).
#
#   python -m rgbdpose.experiment.panel configs/protocol/panel-v5.yaml --split confirmation
name: panel-v5
frozen: "2026-12-24"
# The configuration under test: configs/default.yaml at this commit. What is new since panel-v4:
# mkl-gated (rgbdpose/regression/weighting/gate.py), the weighting this protocol tests as the one the
# README would recommend: the F-measure weights, with weight exactly 0 for a kernel whose centred
# alignment with the yaw targets (first or second circular harmonic) a label-permutation test does
# not tell from chance (200 permutations, level 0.05 Bonferroni-split over the two harmonics; set
# a priori, not chosen on a grid: an offline probe on the development renders, with permutations
# within each training video, gave the same decisions for levels 0.01 to 0.2 in all but 2 (v3's
# renders) and 6 (v4's) of 211 categories each). It reads the
# in-sample training kernels only (no held-out folds).
# Development (configs/protocol/v5-dev-gate.yaml; renders of panel-v3's and panel-v4's confirmation
# panels, seeds 401-408 and 501-508, seen, so development data now; docs/results/v5-dev-gate.md),
# pooled over 16 default and 6 renders per other variant, mkl-gated - gsgb / - mkl-f:
#   default +0.42 / -0.02 [-0.06, +0.01]; kinect +0.30 / -0.07; hard +0.09 / +0.01;
#   shape-only +0.25 / -0.02; shape-only-oos20 -0.15 [-1.10, +0.63] / +0.04 (MKL-F -0.20 there:
#   depth carries the yaw, and the fusion of its 20-neighbour test rows is what loses);
#   texture-only +0.00 [+0.00, +0.00] / +0.34 (the gate closed in all 24 categories); shape-texture
#   +0.98 / -0.03.
# Also measured in development and not adopted (configs/protocol/v5-dev.yaml,
# docs/results/v5-dev.md): the interpolating held-out schemes regression.heldout=yaw-blocks (8 arcs,
# 2 folds) and kfold (2 folds) for the fold-reading weightings; mkl-select got worse under both
# (default +0.05 and +0.31 against +0.22 on cross-elevation; hard -1.06 under yaw-blocks,
# shape-only-oos20 -5.82 under kfold). Held-out scheme, mkl-select's rule and learned MKL are
# panel-v4's, unchanged.
# gsGB is the better single kernel in every variant on every development render: "against the
# better single kernel" is "against gsgb" below.
config: configs/default.yaml
overrides:
  - methods=[dhog,gsgb,mkr,mkl-f,mkl-m,mkl-avg,mkl-ca,mkl-alignf,mkl-pwmk,mkl-select,mkl-learned,mkl-gated]
  - threads=1
  - progress=false
  - report.figures=false
  - report.projector=false
  - report.weight_sweep_points=11
variants:
  default:
    overrides: []
    development: [1, 2, 3]
    confirmation: [601, 602, 603, 604, 605, 606, 607, 608]
  kinect:
    overrides: [data.turntable.rgb_degradation=kinect]
    development: [1]
    confirmation: [601, 602, 603]
  hard:   # configs/ablation/hard.yaml's keys
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3]
    development: [1]
    confirmation: [601, 602, 603]
  shape-only:
    overrides: [data.turntable.variant=shape-only]
    development: [1]
    confirmation: [601, 602, 603]
  shape-only-oos20:   # the informative-depth variant: the same renders, the 20-neighbour dHOG map
    overrides: [data.turntable.variant=shape-only, embedding.dhog_oos_neighbors=20]
    development: [1]
    confirmation: [601, 602, 603]
  texture-only:
    overrides: [data.turntable.variant=texture-only]
    development: [1]
    confirmation: [601, 602, 603]
  shape-texture:
    overrides: [data.turntable.variant=shape-texture]
    development: [1]
    confirmation: [601, 602, 603]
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
  - {method: mkl-gated, baseline: gsgb}
  - {method: mkl-learned, baseline: gsgb}
  - {method: mkl-select, baseline: mkl-f}
  - {method: mkl-learned, baseline: mkl-f}
  - {method: mkl-gated, baseline: mkl-f}
  - {method: dhog, baseline: chance}
# The analysis: as panel-v1 (rgbdpose.evaluation.pooled.panel_bootstrap, three levels, 95 %
# percentile interval, two-sided bootstrap p), Holm over the 98 comparisons at alpha 0.05.
analysis:
  n_boot: 2000
  seed: 0
  level: 0.95
  alpha: 0.05
  correction: holm
# Written before the confirmation renders existed: issue 35's criteria and what the development
# panel predicts for them.
expectations:
  every variant: "mkl-gated − gsgb ≥ −0.10 pooled and its interval not wholly below 0 (development: holds in six of seven; fails shape-only-oos20, −0.15, interval not wholly below 0)"
  texture-only: "mkl-gated − gsgb = 0 (the gate closes on the depth kernel in every category; development 24 of 24); mkl-learned not significantly below gsgb"
  default: "mkl-gated − mkl-f ≥ 0 pooled (development −0.02 [−0.06, +0.01]: predicted to fall short by about 0.02, its interval not wholly below 0); mkl-learned − mkl-f ≥ 0 pooled, interval not wholly below 0 (panel-v4: −0.005 [−0.020, +0.008])"
