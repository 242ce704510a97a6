# The frozen evidence protocol, version 8 (issue 35: a weighting never below the better single kernel,
# and at least MKL-F on the default renders). Committed before any of its confirmation renders
# existed (no cached render with a seed from 901 to 906); after that commit nothing in this file changes.
#
#   python -m rgbdpose.experiment.panel configs/protocol/panel-v8.yaml --split confirmation
name: panel-v8
frozen: "2026-12-24"
# The configuration under test: configs/default.yaml at this commit. New since panel-v7:
# mkl-checked-shift (CheckedShiftWeighting; docs/regression.md): mkl-gated-shift, except that a gate
# closure stands only when the kernel it keeps carries the yaw on the held-out folds (mean held-out
# angular error below 90 - regression.gate_chance_margin_deg = 82 degrees); otherwise the F-measure's
# weights come back (then mkl-gated-shift's move). Why (development, offline, on seen renders: the
# per-category held-out and test curves over a 101-point eta grid of panels v6 and v7, composed with
# each run's own MKL-F and MKL-gated weights; the method reproduces the offline rule on render 803):
# panel-v7's gap to MKL-F on the default renders came from closures on the ball, where both kernels
# are at chance on held-out data (91.0 +- 3.1 degrees over 24 closures) because the in-sample gate
# passes the visual kernel through its pose prior; there a closure only adds noise against MKL-F.
# The margin 8 is the middle of the plateau 79-84 (striped_drum in texture-only, 71.6-78.8, keeps its
# closure; the ball, 84.3-97.6, does not) and about 2.6 standard deviations of the ball's spread.
# What it cannot fix (measured, same data): closures where depth alone is at chance on held-out data
# but adds a little to the test (flashlight 803, stapler 804: -0.68, -0.79 points); no held-out rule
# tried (fused-vs-kept gain in degrees or standard errors, a two-sided chance check) separates them
# from texture-only's useless depth, which each such rule reopened (-0.09 to -0.16 against gsGB).
# rule - gsgb / rule - mkl-f, means over renders of per-render category means (no intervals offline):
#                    mkl-checked-shift             | mkl-gated-shift (panel-v7's method)
#                    v7's 24 renders  v6's 24      | v7's 24         v6's 24
#   default          +0.335 / -0.012  +0.483 / +0.004 | +0.321 / -0.025  +0.477 / -0.003
#   kinect           +0.296 / -0.017  +0.377 / +0.000 | +0.291 / -0.022  +0.379 / +0.002
#   hard             -0.077 / +0.003  +0.014 / +0.000 | -0.062 / +0.017  +0.083 / +0.069
#   shape-only       +0.215 / +0.363  +0.751 / +0.159 | the same
#   shape-only-oos20 +0.197 / +0.454  +0.208 / +0.602 | the same
#   texture-only     +0.000 / +0.172  +0.000 / +0.212 | the same (every closure stands)
#   shape-texture    +1.363 / -0.015  +1.266 / +0.000 | the same
# On panel-v5's default renders (8 of 26 collected): mkl-checked-shift -0.016, mkl-gated-shift -0.012
# against MKL-F (there gsGB beat MKL-F on the ball more often).
config: configs/default.yaml
overrides:
  - methods=[dhog,gsgb,mkl-f,mkl-learned,mkl-gated-shift,mkl-checked-shift]
  - threads=1
  - progress=false
  - report.figures=false
  - report.projector=false
  - report.weight_sweep_points=0
variants:
  default:
    overrides: []
    development: [801, 802, 803, 804, 805, 806]
    confirmation: [901, 902, 903, 904, 905, 906]
  kinect:
    overrides: [data.turntable.rgb_degradation=kinect]
    development: [801, 802, 803]
    confirmation: [901, 902, 903]
  hard:   # configs/ablation/hard.yaml's keys
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3]
    development: [801, 802, 803]
    confirmation: [901, 902, 903]
  shape-only:
    overrides: [data.turntable.variant=shape-only]
    development: [801, 802, 803]
    confirmation: [901, 902, 903]
  shape-only-oos20:   # the informative-depth variant: the same renders, the 20-neighbour dHOG map
    overrides: [data.turntable.variant=shape-only, embedding.dhog_oos_neighbors=20]
    development: [801, 802, 803]
    confirmation: [901, 902, 903]
  texture-only:
    overrides: [data.turntable.variant=texture-only]
    development: [801, 802, 803]
    confirmation: [901, 902, 903]
  shape-texture:
    overrides: [data.turntable.variant=shape-texture]
    development: [801, 802, 803]
    confirmation: [901, 902, 903]
# The family: per variant, method - baseline pooled over its renders (7 x 8 = 56 comparisons).
comparisons:
  - {method: mkl-checked-shift, baseline: gsgb}
  - {method: mkl-checked-shift, baseline: mkl-f}
  - {method: mkl-gated-shift, baseline: gsgb}
  - {method: mkl-gated-shift, baseline: mkl-f}
  - {method: mkl-learned, baseline: mkl-f}
  - {method: mkl-learned, baseline: gsgb}
  - {method: mkl-f, baseline: gsgb}
  - {method: gsgb, baseline: dhog}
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
  every variant: "mkl-checked-shift - gsgb >= -0.10 pooled and its interval not wholly below 0 (development: -0.08 to +1.36; hard the closest, -0.077 on v7's renders, where it sits near MKL-F, which was -0.08 there); mkl-gated-shift likewise replicates panel-v7's pass"
  texture-only: "mkl-checked-shift - gsgb = 0 exactly (every closure keeps a kernel far below chance)"
  default: "mkl-checked-shift - mkl-f >= 0 pooled: predicted to fall short by about 0.01 (development -0.012, +0.004, -0.016; the closures on weak-depth categories stay), its interval not wholly below 0, and nearer 0 than mkl-gated-shift's (-0.025, -0.003, -0.012); mkl-learned - mkl-f >= 0: predicted to fall short by about 0.01 (five panels at -0.01 to 0.00)"
  replication: "mkl-checked-shift - mkl-f in shape-only-oos20 > 0 (development +0.45 / +0.60)"
  better single kernel: "gsgb - dhog > 0 in every variant (development: every render)"
