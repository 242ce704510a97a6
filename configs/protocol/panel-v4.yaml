# The frozen evidence protocol, version 4 (issue 35: kernel weightings that adapt to what each kernel
# carries). Committed before any of its confirmation renders existed; after that commit nothing in
# this file changes. A finding made on its results is a new protocol (panel-v5.yaml, new seeds).
#
#   python -m rgbdpose.experiment.panel configs/protocol/panel-v4.yaml --split confirmation
name: panel-v4
frozen: "2026-12-24"
# The configuration under test: configs/default.yaml at this commit. What changed since panel-v3:
# mkl-select's rule (the weighting the README recommends), chosen on the development panel
# configs/protocol/v4-dev.yaml, whose renders are panel-v3's confirmation renders (seeds 401-408,
# seen since 2026-12-23, development data now), scored offline and exactly from the held-out errors
# the rule reads (scripts/select_trace.py, scripts/select_rules.py; docs/results/v4-dev-rules.md):
#  - the single-kernel step has a margin of its own: the visual kernel is the reference unless the
#    depth kernel's held-out error is lower by more than regression.select_single_margin = 2
#    standard errors of the paired per-image difference (panel-v3: the lower error, margin 0; that
#    took the depth kernel alone in 7 of 88 default categories and lost -2.49 on hard render 403);
#  - the fusion step keeps the F-measure fusion unless that reference beats it by more than 0.5
#    standard errors (regression.select_margin = -0.5; panel-v3: fusion only if it won by 1 SE).
#  The rule of the choice, as panel-v3's: the worst development variant at least gsGB less 0.10,
#  then the largest gain on the default renders, and not on the edge of either grid (fusion
#  margins -1, -0.5, 0, 0.5, 1; single margins 0, 1, 2, 3, inf). Development numbers, rule − gsGB
#  (default / worst variant): chosen (2, -0.5) +0.21 / -0.07 (texture-only); (2, 0) +0.15 / -0.07;
#  (2, -1) +0.29 / -0.48 (shape-only-oos20); panel-v3's (0, 1) +0.10 / -0.90 (hard); MKL-F +0.49 /
#  -0.27 (texture-only). Against MKL-F on the default development renders the chosen rule is
#  -0.28: no rule of the grid that keeps the worst variant within 0.10 of gsGB comes within 0.10
#  of MKL-F there (docs/results/v4-dev-rules.md).
# Unchanged since panel-v3: every other weighting and learned MKL (prior strength 1).
# gsGB is the better single kernel in every variant on every development render: "against the
# better single kernel" is "against gsgb" below.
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
    confirmation: [501, 502, 503, 504, 505, 506, 507, 508]
  kinect:
    overrides: [data.turntable.rgb_degradation=kinect]
    development: [1]
    confirmation: [501, 502, 503]
  hard:   # configs/ablation/hard.yaml's keys
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3]
    development: [1]
    confirmation: [501, 502, 503]
  shape-only:
    overrides: [data.turntable.variant=shape-only]
    development: [1]
    confirmation: [501, 502, 503]
  shape-only-oos20:   # the informative-depth variant: the same renders, the 20-neighbour dHOG map
    overrides: [data.turntable.variant=shape-only, embedding.dhog_oos_neighbors=20]
    development: [1]
    confirmation: [501, 502, 503]
  texture-only:
    overrides: [data.turntable.variant=texture-only]
    development: [1]
    confirmation: [501, 502, 503]
  shape-texture:
    overrides: [data.turntable.variant=shape-texture]
    development: [1]
    confirmation: [501, 502, 503]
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
# Written before the confirmation renders existed: issue 35's criteria and what the development
# panel predicts for them.
expectations:
  every variant: "mkl-select − gsgb ≥ −0.10 pooled and its interval not wholly below 0 (development: worst −0.07, texture-only)"
  default: "mkl-select − mkl-f ≥ 0 (the development renders predict a failure: −0.28); mkl-learned − mkl-f ≥ 0 pooled, interval not wholly below 0 (panel-v3: −0.01 [−0.02, +0.00])"
  texture-only: "mkl-learned not significantly below gsgb"
