# The frozen evidence protocol, version 2 (issue 31: learned MKL). Committed before any of its
# confirmation renders existed; after that commit nothing in this file changes. A finding made on
# its results is a new protocol (panel-v3.yaml, with new confirmation seeds), never an edit.
#
#   python -m rgbdpose.experiment.panel configs/protocol/panel-v2.yaml --split confirmation
name: panel-v2
frozen: "2026-12-22"
# The configuration under test: configs/default.yaml at this commit. What changed since panel-v1 is
# learned MKL's default, chosen on the development panel configs/protocol/learned-dev.yaml (default
# seeds 1-3, hard seed 1; docs/learning.md): η alone is learned, by L-BFGS on the held-out cosine
# loss of the cross-elevation folds, at the closed-form methods' λ (0.01) and bandwidth scales
# (1, 1) (regression.learned.learn_alpha=false, learn_bandwidths=false). Candidates measured there,
# MKL-learned − MKL-F pooled over the three default renders: η only −0.12 [−0.56, +0.24]; η and a
# bounded λ −0.10 [−0.40, +0.20] (λ at its range's end in some categories); η, λ and both scales
# bounded −0.36; unbounded (panel-v1's) −0.15 with λ to 1e-10 and depth scales to 1e12;
# leave-one-out −0.43; GP evidence −0.40. Every run: one thread, no figures.
config: configs/default.yaml
overrides:
  - methods=[dhog,gsgb,mkl-f,mkl-avg,mkl-learned]
  - threads=1
  - progress=false
  - report.figures=false
  - report.projector=false
  - report.weight_sweep_points=0
variants:
  default:
    overrides: []
    development: [1, 2, 3]
    confirmation: [301, 302, 303, 304, 305, 306, 307, 308]
  # the same renders, learned MKL learning λ and both bandwidth scales as well, inside
  # LEARNED_RANGES (reported: do the bounded values stay in range, and what does learning them cost)
  default-learn-all:
    overrides: [regression.learned.learn_alpha=true, regression.learned.learn_bandwidths=true]
    development: [1, 2, 3]
    confirmation: [301, 302, 303, 304, 305, 306, 307, 308]
  hard:   # configs/ablation/hard.yaml's keys (panel-v1: learned MKL collapsed on hidden hard renders)
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3]
    development: [1]
    confirmation: [301, 302, 303]
  texture-only:   # panel-v1: learned MKL −9.8 against gsGB on one render
    overrides: [data.turntable.variant=texture-only]
    development: [1]
    confirmation: [301, 302, 303]
# The family: per variant, method − baseline pooled over its renders.
comparisons:
  - {method: mkl-learned, baseline: mkl-f}
  - {method: mkl-learned, baseline: gsgb}
  - {method: mkl-f, baseline: gsgb}
# The analysis: as panel-v1 (rgbdpose.evaluation.pooled.panel_bootstrap, three levels, 95 %
# percentile interval, two-sided bootstrap p), Holm over the 12 comparisons at alpha 0.05.
analysis:
  n_boot: 2000
  seed: 0
  level: 0.95
  alpha: 0.05
  correction: holm
# Written before the confirmation renders existed: issue 31's criteria on the default variant.
expectations:
  default: "mkl-learned − mkl-f ≥ −0.25 pooled and its interval not wholly below 0; no collapse flag"
  default-learn-all: "every learned λ and scale inside LEARNED_RANGES"
  hard: "no collapse flag for mkl-learned"
  texture-only: "no collapse flag for mkl-learned"
