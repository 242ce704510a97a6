#!/usr/bin/env bash
# The README's evidence at the new default (docs/selection.md): the headline run, the old
# selection beside it, the issue's untuned fixed configuration, and the Kinect-colour and hard
# data settings. One run per row; two copies share the rows (each claims a row first).
#   bash scripts/evidence_default.sh [OUT_DIR] [extra overrides...]
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/evidence}
shift || true
PY=${PYTHON:-.venv/bin/python}
BASE=(progress=false report.projector=false "$@")
QUIET=(report.figures=false report.weight_sweep_points=0)
ROWS=(dhog,gsgb,mkr,mkl-f,mkl-m,mkl-avg,mkl-learned)
run() {  # name, overrides...
  local name=$1; shift
  if [ -f "$OUT/$name/metrics.json" ]; then echo "== $name: done"; return; fi
  mkdir "$OUT/.claim-$name" 2>/dev/null || { echo "== $name: taken by another copy"; return; }
  echo "== $name: $*"
  "$PY" train.py "$@" out="$OUT/$name" "${BASE[@]}" > "$OUT/$name.log" 2>&1 || { echo "!! $name failed (see $OUT/$name.log)"; return 0; }
}
mkdir -p "$OUT"
run default "methods=[$ROWS]"
run kinect-rgb --config configs/ablation/kinect_rgb.yaml "methods=[$ROWS]" "${QUIET[@]}"
run hard --config configs/ablation/hard.yaml "methods=[$ROWS]" "${QUIET[@]}"
run old-selection regression.fold_embedding=shared regression.bracket=false "methods=[$ROWS]" "${QUIET[@]}"
# the untuned configuration measured in issue 20 (one fixed lambda, no normalisation, dense dHOG
# out-of-sample map, 96-pixel crops, 5-fold M-measure on the in-sample rows it was measured with)
run fixed-config regression.select=fixed regression.alpha=0.01 "kernels.scale_grid=[]" kernels.normalize=none \
  embedding.dhog_oos_neighbors=null embedding.pose_prior=true embedding.sigma_x=0.25 embedding.sigma_f=1.1 \
  data.crop_size=96 features.gb_reference_size=96 regression.heldout=kfold regression.fold_embedding=shared \
  "methods=[$ROWS]" "${QUIET[@]}"
