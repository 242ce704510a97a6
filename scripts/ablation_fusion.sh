#!/usr/bin/env bash
# The fusion ablation table (docs/fusion.md): one run per row on the embedded set, then one
# comparison (medians, means, paired-bootstrap intervals) with report.compare.
#   bash scripts/ablation_fusion.sh [OUT_DIR] [extra overrides...]
# Rows share the descriptor and embedding caches; the learned weights run only in the rows
# about them (held-out scheme, fixed lambda), to keep the table under an hour on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/ablation-fusion}
shift || true
PY=${PYTHON:-.venv/bin/python}
BASE=(progress=false report.figures=false report.projector=false "$@")
FAST="methods=[dhog,gsgb,mkr,mkl-f,mkl-m,mkl-avg]"
run() {  # name, overrides...
  local name=$1; shift
  if [ -f "$OUT/$name/metrics.json" ]; then echo "== $name: done"; return; fi
  # a claim, so that two copies of this script share the rows (e.g. one per core)
  mkdir "$OUT/.claim-$name" 2>/dev/null || { echo "== $name: taken by another copy"; return; }
  echo "== $name: $*"
  # the row's own arguments first (a --config FILE among them), then the shared ones
  "$PY" train.py "$@" out="$OUT/$name" "${BASE[@]}" > "$OUT/$name.log" 2>&1 || { echo "!! $name failed (see $OUT/$name.log)"; return 0; }
}
mkdir -p "$OUT"
run defaults
run oos-train-rows kernels.train_rows=out-of-sample "$FAST"
run depth-prior embedding.dhog_pose_prior=true "$FAST"
run raw-dhog kernels.depth_features=raw "$FAST"
run dense-dhog-oos embedding.dhog_oos_neighbors=null "$FAST"
run fixed-lambda regression.select=fixed
run normalize-none kernels.normalize=none "$FAST"
run normalize-center kernels.normalize=center "$FAST"
run dhog-dim-20 embedding.dhog_dim=20 "$FAST"
run kinect-rgb --config configs/ablation/kinect_rgb.yaml "$FAST"
run heldout-loo regression.heldout=loo "methods=[gsgb,mkl-m,mkl-learned]"
run per-instance data.model_level=instance "$FAST"
run no-pose-prior embedding.pose_prior=false "$FAST"
run dhog-dim-10 embedding.dhog_dim=10 "$FAST"
run dhog-dim-40 embedding.dhog_dim=40 "$FAST"
run normalize-trace kernels.normalize=trace "$FAST"
for d in "$OUT"/*/; do [ -f "$d/metrics.json" ] || { echo "rows still running; compare later with:"; echo "  $PY -m rgbdpose.report.compare $OUT/*/ --baseline $OUT/defaults --out $OUT"; exit 0; }; done
"$PY" -m rgbdpose.report.compare "$OUT"/*/ --baseline "$OUT/defaults" --out "$OUT"
