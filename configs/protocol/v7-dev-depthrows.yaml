# Development only (issue 35, after protocol v6): G's training rows embedded by the same out-of-sample
# map as its test rows (kernels.train_rows=depth-out-of-sample), on seen renders (panel-v5's and
# panel-v6's confirmation renders). The in-sample arm is those panels' own runs (same settings
# otherwise). Nothing here is confirmed: a finding is a hypothesis for a later protocol.
#
#   python -m rgbdpose.experiment.panel configs/protocol/v7-dev-depthrows.yaml --split development
name: v7-dev-depthrows
frozen: "2026-12-24"
config: configs/default.yaml
overrides:
  - methods=[dhog,gsgb,mkl-f,mkl-learned,mkl-gated,mkl-gated-learned]
  - threads=1
  - progress=false
  - report.figures=false
  - report.projector=false
  - report.weight_sweep_points=0
  - kernels.train_rows=depth-out-of-sample
variants:
  shape-only-oos20:
    overrides: [data.turntable.variant=shape-only, embedding.dhog_oos_neighbors=20]
    development: [601, 602, 603, 701, 702, 703]
    confirmation: []
  default:
    overrides: []
    development: [601, 602, 603, 604]
    confirmation: []
comparisons:
  - {method: mkl-f, baseline: gsgb}
  - {method: mkl-learned, baseline: gsgb}
  - {method: mkl-gated-learned, baseline: gsgb}
  - {method: mkl-gated-learned, baseline: mkl-f}
  - {method: dhog, baseline: chance}
analysis:
  n_boot: 2000
  seed: 0
  level: 0.95
  alpha: 0.05
  correction: holm
