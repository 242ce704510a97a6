# The frozen evidence protocol, version 9 (issue 36: the faster default pipeline and its new
# dataset version). Committed before any of its confirmation renders existed (no cached render
# with a seed from 1001 to 1006, in any dataset version); after that commit nothing in this file
# changes.
#
#   python -m rgbdpose.experiment.panel configs/protocol/panel-v9.yaml --split confirmation
name: panel-v9
frozen: "2026-12-24"
# The configuration under test: configs/default.yaml at this commit. New since panel-v8 (issue 36,
# docs/benchmarks.md), all defaults now:
# - dataset version 2: one colour sample a pixel where the variant fixes none (the hard set keeps
#   its 4x4), and the crop's own render window (data.turntable.supersample null -> 1,
#   render_window crop); version 1 (2x2 sub-samples, the padded box window) is what panels
#   v1-v8 rendered, reachable with configs/ablation/exact.yaml;
# - the local graph's ARPACK eigensolver in single precision (embedding.solver_precision=single);
# - the random-Fourier mean map (1024 orthogonal frequencies) in place of the exact set kernel
#   (kernels.set_kernel=rff): the visual kernel exists at its fixed bandwidth only, so no method
#   selects the visual bandwidth on the scale grid any more (lambda and the depth bandwidth still);
# - exact speed-ups that leave results unchanged (same_results on renders 905 and 906 of panel-v8
#   at 0 difference): the kNN search on cdist's own squared products, check_affinity's symmetry by
#   one sort, lazy imports of scipy.stats and matplotlib.
# Development: none on dataset version 2 beyond the fast profile's two timing renders (9400,
# 9401, default variant: gsGB and MKL-F moved by -0.01 to -0.37 points against the exact profile
# on 9200/9201); every setting of the weightings (gate_chance_margin_deg 8 included) was chosen on
# version 1's renders. This panel asks whether panel-v8's results hold on the new pipeline.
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
    development: []
    confirmation: [1001, 1002, 1003, 1004, 1005, 1006]
  kinect:
    overrides: [data.turntable.rgb_degradation=kinect]
    development: []
    confirmation: [1001, 1002, 1003]
  hard:   # configs/ablation/hard.yaml's keys
    overrides: [data.turntable.variant=hard, data.crop_size=64, features.min_distance=3]
    development: []
    confirmation: [1001, 1002, 1003]
  shape-only:
    overrides: [data.turntable.variant=shape-only]
    development: []
    confirmation: [1001, 1002, 1003]
  shape-only-oos20:   # the informative-depth variant: the same renders, the 20-neighbour dHOG map
    overrides: [data.turntable.variant=shape-only, embedding.dhog_oos_neighbors=20]
    development: []
    confirmation: [1001, 1002, 1003]
  texture-only:
    overrides: [data.turntable.variant=texture-only]
    development: []
    confirmation: [1001, 1002, 1003]
  shape-texture:
    overrides: [data.turntable.variant=shape-texture]
    development: []
    confirmation: [1001, 1002, 1003]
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
# Written before the confirmation renders existed: panel-v8's results, carried over as hypotheses.
expectations:
  every variant: "mkl-checked-shift - gsgb >= -0.10 pooled and its interval not wholly below 0 (panel-v8: +0.00 to +0.51)"
  texture-only: "mkl-checked-shift - gsgb = 0 exactly (panel-v8: every closure keeps the visual kernel; an rff visual kernel should not change that)"
  default: "mkl-checked-shift - mkl-f >= -0.02 pooled, its interval containing 0 (panel-v8: +0.000 exactly; development on version 1 predicted about -0.01); mkl-learned - mkl-f within 0.02 of 0 (six panels at -0.01 to 0.00)"
  better single kernel: "gsgb - dhog > 0 in every variant (panel-v8: +3 to +26 points)"
  levels: "each variant's pooled gsGB and MKL-F accuracy within 2 points of panel-v8's (different renders and dataset version: descriptive, no test)"
