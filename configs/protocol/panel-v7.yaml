# The frozen evidence protocol, version 7 (issue 35: a weighting never below the better single kernel,
# and at least MKL-F on the default renders). Committed before any of its confirmation renders
# existed (no cached render with a seed from 801 on); after that commit nothing in this file changes.
#
#   python -m rgbdpose.experiment.panel configs/protocol/panel-v7.yaml --split confirmation
name: panel-v7
frozen: "2026-12-24"
# The configuration under test: configs/default.yaml at this commit. New since panel-v6:
# mkl-gated-shift (ShiftWeighting; docs/regression.md): mkl-gated's weights (the permutation gate, then
# the F-measure's), then one move: where both kernels pass, η_rgb goes to the least held-out error η*
# of a 101-point grid (the cross-elevation folds, embedded like the test video, at the configured λ)
# only if η* > η_F (more weight on the visual kernel) and the mean held-out angular error falls by
# more than regression.shift_threshold_deg = 4 degrees. It is the candidate the README would recommend.
# Why (development, all on seen renders, offline from per-category held-out curves over the grid,
# composed with each run's own MKL-F and MKL-gated weights; the method reproduces the offline rule
# exactly on render 601 of shape-only-oos20): the folds' least-error η follows the test's where the
# depth kernel's test rows mislead (the 20-neighbour map: the folds' gain there has a median of 3.0
# degrees against 0.4-1.3 in the other variants), and elsewhere following the folds loses the fusion
# gain. Threshold 4 is the middle of the plateau 3.5-5 on both sets; moves towards depth lost on the
# hard renders (panel-v6's: -0.22 against MKL-F), so the move is one-sided.
# mkl-gated-shift - gsgb / - mkl-f on panel-v6's 24 renders | on panel-v5's 26 renders:
#   default          +0.48 / -0.003  |  +0.55 / -0.012
#   kinect           +0.38 / +0.002  |  +0.44 / -0.003
#   hard             +0.08 / +0.069  |  +0.22 / +0.026
#   shape-only       +0.75 / +0.159  |  +0.31 / +0.022
#   shape-only-oos20 +0.21 / +0.602  |  +0.31 / +0.486
#   texture-only     +0.00 / +0.212  |  +0.00 / +0.276   (the gate closes on depth)
#   shape-texture    +1.27 / +0.000  |  +1.40 / +0.000
# (means over renders of the per-render category means; no intervals offline). The same renders as
# panel-v6 otherwise: 6 default renders, 3 per other variant.
config: configs/default.yaml
overrides:
  - methods=[dhog,gsgb,mkl-f,mkl-learned,mkl-gated,mkl-gated-learned,mkl-gated-shift]
  - threads=1
  - progress=false
  - report.figures=false
  - report.projector=false
  - report.weight_sweep_points=0
variants:
  default:
    overrides: []
    development: [701, 702, 703, 704, 705, 706]
    confirmation: [801, 802, 803, 804, 805, 806]
  kinect:
    overrides: [data.turntable.rgb_degradation=kinect]
    development: [701, 702, 703]
    confirmation: [801, 802, 803]
  hard:   # configs/ablation/hard.yaml's keys
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3]
    development: [701, 702, 703]
    confirmation: [801, 802, 803]
  shape-only:
    overrides: [data.turntable.variant=shape-only]
    development: [701, 702, 703]
    confirmation: [801, 802, 803]
  shape-only-oos20:   # the informative-depth variant: the same renders, the 20-neighbour dHOG map
    overrides: [data.turntable.variant=shape-only, embedding.dhog_oos_neighbors=20]
    development: [701, 702, 703]
    confirmation: [801, 802, 803]
  texture-only:
    overrides: [data.turntable.variant=texture-only]
    development: [701, 702, 703]
    confirmation: [801, 802, 803]
  shape-texture:
    overrides: [data.turntable.variant=shape-texture]
    development: [701, 702, 703]
    confirmation: [801, 802, 803]
# The family: per variant, method - baseline pooled over its renders (7 x 10 = 70 comparisons).
comparisons:
  - {method: mkl-gated-shift, baseline: gsgb}
  - {method: mkl-gated-shift, baseline: mkl-f}
  - {method: mkl-gated-learned, baseline: gsgb}
  - {method: mkl-gated-learned, baseline: mkl-f}
  - {method: mkl-learned, baseline: mkl-f}
  - {method: mkl-learned, baseline: gsgb}
  - {method: mkl-gated, baseline: gsgb}
  - {method: mkl-f, baseline: gsgb}
  - {method: gsgb, baseline: dhog}
  - {method: dhog, baseline: chance}
# The analysis: as panel-v1 (rgbdpose.evaluation.pooled.panel_bootstrap, three levels, 95 %
# percentile interval, two-sided bootstrap p), Holm over the 70 comparisons at alpha 0.05.
analysis:
  n_boot: 2000
  seed: 0
  level: 0.95
  alpha: 0.05
  correction: holm
# Written before the confirmation renders existed: issue 35's criteria and what development predicts.
expectations:
  every variant: "mkl-gated-shift - gsgb >= -0.10 pooled and its interval not wholly below 0 (development: +0.00 to +1.40 in all seven on both sets of renders; shape-only-oos20 +0.21 / +0.31 with wide intervals and hard +0.08 / +0.22 the closest)"
  texture-only: "mkl-gated-shift - gsgb = 0 exactly (the gate closes on depth, as in panels v5 and v6)"
  default: "mkl-gated-shift - mkl-f >= 0 pooled: predicted to fall short by about 0.01 (development -0.003 and -0.012: the gate's closures), its interval not wholly below 0; mkl-learned - mkl-f >= 0: predicted to fall short by about 0.01 (four panels at -0.01 to 0.00)"
  replication: "mkl-gated-learned - gsgb in shape-only-oos20 below -0.10 again is possible (v6: -0.24); mkl-gated-shift - mkl-f in shape-only-oos20 > 0 (development +0.60 / +0.49)"
  better single kernel: "gsgb - dhog > 0 in every variant (development: every render)"
