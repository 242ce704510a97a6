# Development panel of issue 31: which objective learned MKL uses. Development renders only (the
# panel-v1 development seeds); it decides the default of regression.learned.objective and
# .bounded (and learn_alpha, learn_bandwidths, which every variant sets: their defaults were true when
# the first eight variants ran), which panel-v2.yaml then tests on confirmation renders it names and nobody rendered
# before it was committed.
#
#   python -m rgbdpose.experiment.panel configs/protocol/learned-dev.yaml --split development
name: learned-dev
frozen: "2026-12-22"
config: configs/default.yaml
overrides:
  - methods=[gsgb,mkl-f,mkl-learned]
  - threads=1
  - progress=false
  - report.figures=false
  - report.projector=false
  - report.weight_sweep_points=0
# One variant per candidate objective (the render settings agree, so each render is made once).
variants:
  unbounded:   # the objective of panel-v1: held-out cosine loss on the cross-elevation folds, no bounds
    overrides: [regression.learned.objective=heldout, regression.learned.bounded=false,
                regression.learned.learn_alpha=true, regression.learned.learn_bandwidths=true]
    development: [1, 2, 3]
    confirmation: []
  heldout:     # the same loss, λ and the scales kept in LEARNED_RANGES
    overrides: [regression.learned.objective=heldout, regression.learned.bounded=true,
                regression.learned.learn_alpha=true, regression.learned.learn_bandwidths=true]
    development: [1, 2, 3]
    confirmation: []
  loo:         # closed-form leave-one-out cosine loss of all training images, bounded
    overrides: [regression.learned.objective=loo, regression.learned.bounded=true,
                regression.learned.learn_alpha=true, regression.learned.learn_bandwidths=true]
    development: [1, 2, 3]
    confirmation: []
  evidence:    # Gaussian-process log marginal likelihood of all training images, bounded
    overrides: [regression.learned.objective=marginal-likelihood, regression.learned.bounded=true,
                regression.learned.learn_alpha=true, regression.learned.learn_bandwidths=true]
    development: [1, 2, 3]
    confirmation: []
  # added after the four above had run (same renders): fewer learned values per category
  weights-only:   # η alone on the held-out folds, λ and the scales fixed at the closed-form methods' values
    overrides: [regression.learned.objective=heldout, regression.learned.learn_alpha=false,
                regression.learned.learn_bandwidths=false]
    development: [1, 2, 3]
    confirmation: []
  weights-only-loo:
    overrides: [regression.learned.objective=loo, regression.learned.learn_alpha=false,
                regression.learned.learn_bandwidths=false]
    development: [1, 2, 3]
    confirmation: []
  weights-lambda:  # η and a bounded λ on the held-out folds, the scales fixed
    overrides: [regression.learned.objective=heldout, regression.learned.learn_alpha=true,
                regression.learned.learn_bandwidths=false]
    development: [1, 2, 3]
    confirmation: []
  hard-unbounded:
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3,
                regression.learned.objective=heldout, regression.learned.bounded=false,
                regression.learned.learn_alpha=true, regression.learned.learn_bandwidths=true]
    development: [1]
    confirmation: []
  hard-heldout:
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3,
                regression.learned.objective=heldout, regression.learned.bounded=true,
                regression.learned.learn_alpha=true, regression.learned.learn_bandwidths=true]
    development: [1]
    confirmation: []
  hard-loo:
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3,
                regression.learned.objective=loo, regression.learned.bounded=true,
                regression.learned.learn_alpha=true, regression.learned.learn_bandwidths=true]
    development: [1]
    confirmation: []
  hard-evidence:
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3,
                regression.learned.objective=marginal-likelihood, regression.learned.bounded=true,
                regression.learned.learn_alpha=true, regression.learned.learn_bandwidths=true]
    development: [1]
    confirmation: []
comparisons:
  - {method: mkl-learned, baseline: mkl-f}
  - {method: mkl-learned, baseline: gsgb}
  - {method: mkl-f, baseline: gsgb}
analysis:
  n_boot: 2000
  seed: 0
  level: 0.95
  alpha: 0.05
  correction: holm
