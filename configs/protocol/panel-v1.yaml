# The frozen evidence protocol, version 1 (issue 30). Committed before any of its confirmation
# renders existed; after that commit nothing in this file changes. A finding made on its results
# is a new protocol (panel-v2.yaml, with new confirmation seeds), never an edit of this one.
#
#   python -m rgbdpose.experiment.panel configs/protocol/panel-v1.yaml --split confirmation
#
# runs every (variant, seed) of the split below, then pools each variant's renders
# (python -m rgbdpose.report.compare --protocol ... RUN_DIR).
name: panel-v1
frozen: "2026-12-22"
# The configuration under test: the project's default as it stood at this commit (configs/
# default.yaml: λ = 0.01 for the closed-form methods, no kernel normalisation, the dense dHOG
# out-of-sample map, σ_x 0.25, σ_f 1.1, 96-pixel crops). Those settings were measured on the
# embedded default render's own test video before they were adopted (issue 30); this panel is
# their first test on renders that did not see them. Every run: one thread, no figures.
config: configs/default.yaml
overrides:
  - methods=[dhog,gsgb,mkr,mkl-f,mkl-m,mkl-avg,mkl-learned]
  - threads=1
  - progress=false
  - report.figures=false
  - report.projector=false
  - report.weight_sweep_points=0
# The renders. development seeds may decide anything (they were rendered before this file);
# confirmation seeds only report: none of them was rendered before this file was committed.
variants:
  default:
    overrides: []
    development: [1, 2, 3]
    confirmation: [201, 202, 203, 204, 205, 206, 207, 208]
  kinect:
    overrides: [data.turntable.rgb_degradation=kinect]
    development: [1]
    confirmation: [201, 202, 203]
  hard:   # configs/ablation/hard.yaml's keys
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3]
    development: [1]
    confirmation: [201, 202, 203]
  shape-only:
    overrides: [data.turntable.variant=shape-only]
    development: [1]
    confirmation: [201, 202, 203]
  # The option for the measured cause of shape-only's chance-level depth on its development render
  # (docs/protocol.md): the dHOG out-of-sample map over the 20 most similar training images instead
  # of all of them (dHOG alone 50.82 -> 62.95 there). Same renders as shape-only (shared cache).
  shape-only-oos20:
    overrides: [data.turntable.variant=shape-only, embedding.dhog_oos_neighbors=20]
    development: [1]
    confirmation: [201, 202, 203]
  texture-only:
    overrides: [data.turntable.variant=texture-only]
    development: [1]
    confirmation: [201, 202, 203]
  shape-texture:
    overrides: [data.turntable.variant=shape-texture]
    development: [1]
    confirmation: [201, 202, 203]
    # added to the family for this variant only: fusion against the depth kernel alone
    comparisons:
      - {method: mkr, baseline: dhog}
      - {method: mkl-f, baseline: dhog}
      - {method: mkl-m, baseline: dhog}
      - {method: mkl-avg, baseline: dhog}
# The family of comparisons, per variant: method − baseline, pooled over the variant's renders.
# "chance" is a constant 50 % (the mean accuracy of a uniformly random yaw).
comparisons:
  - {method: mkr, baseline: gsgb}
  - {method: mkl-f, baseline: gsgb}
  - {method: mkl-m, baseline: gsgb}
  - {method: mkl-avg, baseline: gsgb}
  - {method: mkl-learned, baseline: gsgb}
  - {method: mkl-learned, baseline: mkl-f}
  - {method: dhog, baseline: chance}
# The analysis: the paired three-level bootstrap of rgbdpose.evaluation.pooled.panel_bootstrap
# (renders, then categories within a render, then test images within a category; each level's
# deviations scaled to count its variance component once), its 95 % percentile interval and
# two-sided bootstrap p-value; Holm's correction over the whole family (every variant × every
# comparison above, and the shape-texture variant's own four: 53 tests) at alpha 0.05. One row per render (the two-level bootstrap of that
# run) and a pooled row per variant.
analysis:
  n_boot: 2000
  seed: 0
  level: 0.95
  alpha: 0.05
  correction: holm
# What each controlled variant is expected to show, written before it ran (the check whose answer
# is known by construction):
expectations:
  shape-only: "dhog − chance ≥ 10 points, pooled; every fused method significantly above gsgb"
  shape-only-oos20: "as shape-only; on its development render dhog − chance was +12.95 and MKL-F − gsgb −0.28"
  texture-only: "dhog − chance ≈ 0; no fused method significantly below gsgb"
  shape-texture: "each fused method at least the better single kernel (not significantly below it)"
