#!/usr/bin/env bash
# The fusion ablation table (docs/fusion.md): one run per row on the embedded set, then one
# comparison (medians, means, paired-bootstrap intervals) with report.compare.
#   bash scripts/ablation_fusion.sh [OUT_DIR] [extra overrides...]
# Rows share the descriptor and embedding caches; MKL-learned runs only in the defaults row (its
# exact-kernel bandwidth search is the slowest fit). Rows are ordered by what they ask: the
# settings the 2026-12-18 default changed, one at a time; the selection schemes; the fusion
# questions of docs/fusion.md.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/ablation-fusion}
shift || true
PY=${PYTHON:-.venv/bin/python}
BASE=(progress=false report.figures=false report.projector=false "$@")
FAST="methods=[dhog,gsgb,mkr,mkl-f,mkl-m,mkl-avg]"
source scripts/rows.sh
mkdir -p "$OUT"
run defaults
# the settings the new default changed (docs/selection.md), one at a time back to the old value
run normalize-cosine kernels.normalize=cosine "$FAST"
run dhog-oos-20 embedding.dhog_oos_neighbors=20 "$FAST"
run crop-128 data.crop_size=128 features.gb_reference_size=160 "$FAST"
run sigma-old embedding.spatial_bandwidth=0.1 embedding.feature_bandwidth=median "$FAST"
# the selection schemes
run grid-refit regression.tuning=grid "$FAST"
# grid-shared needed regression.fold_embedding=shared, retired on 2026-12-22; its row stays in docs/fusion.md.
# the fusion questions of docs/fusion.md
run depth-prior embedding.dhog_pose_prior=true "$FAST"
run raw-dhog kernels.depth_features=raw "$FAST"
run no-pose-prior embedding.pose_prior=false "$FAST"
run oos-train-rows kernels.train_rows=out-of-sample "$FAST"
run per-instance data.model_level=instance "$FAST"
# is the fusion gain depth information or the regularisation of a near-constant kernel? G made
# constant (a depth bandwidth 10^4 times the median heuristic: G = 1 to 1e-8)
run depth-constant kernels.depth_bandwidth_scale=10000 "$FAST"
run kinect-rgb --config configs/ablation/kinect_rgb.yaml "$FAST"
run hard --config configs/ablation/hard.yaml "$FAST"
for d in "$OUT"/*/; do [ -f "$d/metrics.json" ] || { echo "rows still running; compare later with:"; echo "  $PY -m rgbdpose.report.compare $OUT/*/ --baseline $OUT/defaults --out $OUT"; exit 0; }; done
"$PY" -m rgbdpose.report.compare "$OUT"/*/ --baseline "$OUT/defaults" --out "$OUT"
