# The frozen evidence protocol, version 6 (issue 35: a weighting never below the better single kernel,
# and at least MKL-F on the default renders). Committed before any of its confirmation renders
# existed (no cached render with a seed from 701 on); after that commit nothing in this file changes.
#
#   python -m rgbdpose.experiment.panel configs/protocol/panel-v6.yaml --split confirmation
name: panel-v6
frozen: "2026-12-24"
# The configuration under test: configs/default.yaml at this commit. New since panel-v5:
# mkl-gated-learned (LearnedWeighting(gate=True); docs/regression.md): mkl-gated's permutation test
# first (same level 0.05, 200 permutations, seed 0); where exactly one kernel passes, that kernel
# alone; otherwise mkl-learned's descent, unchanged. It is the candidate the README would recommend.
# Why (development, all on seen renders): protocol v5 confirmed mkl-gated in texture-only (exactly
# RGB alone) and its loss in shape-only-oos20 (-0.18); mkl-learned was above MKL-F in
# shape-only-oos20 on all three panels (+0.14, +0.28, +0.20), where the held-out slope at MKL-F's η
# points the test's way (docs/learning.md, the direction test), and within 0.03 of gsGB or above it
# in every variant but texture-only. Offline (scripts/gated_learned_offline.py: the method's exact
# predictions composed from each run's mkl-gated and mkl-learned), mkl-gated-learned - gsgb / - mkl-f
# on panel-v5's 26 renders and on panels v3/v4's 52:
#   default        +0.55 / -0.01 [-0.05, +0.03]   |  +0.41 / -0.03 [-0.07, +0.01]
#   kinect         +0.44 / -0.00                  |  +0.30 / -0.07
#   hard           +0.21 / +0.02                  |  +0.09 / +0.01
#   shape-only     +0.28 / -0.00                  |  +0.33 / +0.06
#   shape-only-oos20 +0.03 [-1.89, +1.90] / +0.20 |  +0.05 [-0.58, +0.76] / +0.25
#   texture-only   +0.00 [+0.00, +0.00] / +0.28   |  +0.00 [+0.00, +0.00] / +0.34
#   shape-texture  +1.41 / +0.02                  |  +0.96 / -0.05
# Fewer default renders than panel-v5 (6 against 8, 3 per other variant) so that the panel fits
# this session; the default intervals are wider for it. gsGB has been the better single kernel in every
# variant on every development render; the family checks it (gsgb - dhog).
config: configs/default.yaml
overrides:
  - methods=[dhog,gsgb,mkl-f,mkl-learned,mkl-gated,mkl-gated-learned]
  - threads=1
  - progress=false
  - report.figures=false
  - report.projector=false
  - report.weight_sweep_points=0
variants:
  default:
    overrides: []
    development: [601, 602, 603, 604, 605, 606, 607, 608]
    confirmation: [701, 702, 703, 704, 705, 706]
  kinect:
    overrides: [data.turntable.rgb_degradation=kinect]
    development: [601, 602, 603]
    confirmation: [701, 702, 703]
  hard:   # configs/ablation/hard.yaml's keys
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3]
    development: [601, 602, 603]
    confirmation: [701, 702, 703]
  shape-only:
    overrides: [data.turntable.variant=shape-only]
    development: [601, 602, 603]
    confirmation: [701, 702, 703]
  shape-only-oos20:   # the informative-depth variant: the same renders, the 20-neighbour dHOG map
    overrides: [data.turntable.variant=shape-only, embedding.dhog_oos_neighbors=20]
    development: [601, 602, 603]
    confirmation: [701, 702, 703]
  texture-only:
    overrides: [data.turntable.variant=texture-only]
    development: [601, 602, 603]
    confirmation: [701, 702, 703]
  shape-texture:
    overrides: [data.turntable.variant=shape-texture]
    development: [601, 602, 603]
    confirmation: [701, 702, 703]
# The family: per variant, method - baseline pooled over its renders (7 x 8 = 56 comparisons).
comparisons:
  - {method: mkl-gated-learned, baseline: gsgb}
  - {method: mkl-gated-learned, baseline: mkl-f}
  - {method: mkl-learned, baseline: mkl-f}
  - {method: mkl-learned, baseline: gsgb}
  - {method: mkl-gated, baseline: gsgb}
  - {method: mkl-f, baseline: gsgb}
  - {method: gsgb, baseline: dhog}
  - {method: dhog, baseline: chance}
# The analysis: as panel-v1 (rgbdpose.evaluation.pooled.panel_bootstrap, three levels, 95 %
# percentile interval, two-sided bootstrap p), Holm over the 56 comparisons at alpha 0.05.
analysis:
  n_boot: 2000
  seed: 0
  level: 0.95
  alpha: 0.05
  correction: holm
# Written before the confirmation renders existed: issue 35's criteria and what development predicts.
expectations:
  every variant: "mkl-gated-learned - gsgb >= -0.10 pooled and its interval not wholly below 0 (development: holds in all seven on both sets of renders; shape-only-oos20 +0.03 / +0.05 with wide intervals is the one at risk)"
  texture-only: "mkl-gated-learned - gsgb = 0 exactly (the gate closes on depth; development 36 of 36 categories); mkl-learned not significantly below gsgb after Holm"
  default: "mkl-gated-learned - mkl-f >= 0 pooled: predicted to fall short by 0.01-0.03 (development -0.01 [-0.05, +0.03] and -0.03 [-0.07, +0.01]), its interval not wholly below 0; mkl-learned - mkl-f >= 0: predicted to fall short by about 0.01 (three panels at -0.01)"
  better single kernel: "gsgb - dhog > 0 in every variant (development: every render)"
