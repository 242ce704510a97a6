#!/usr/bin/env bash
# The protocol decision on the DEVELOPMENT set (docs/selection.md): the embedded renderer with
# another seed (data.turntable.seed=1: other instance shapes, colours, noise and camera jitter),
# same categories and layout. The embedded default's test video only reports; these rows decide
# the default selection scheme. One run per row, then one comparison.
#   bash scripts/protocol_dev.sh [OUT_DIR] [extra overrides...]
# Two copies share the rows (one per core): each claims a row before it runs it.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/protocol-dev}
shift || true
PY=${PYTHON:-.venv/bin/python}
BASE=(data.turntable.seed=1 progress=false report.figures=false report.projector=false report.weight_sweep_points=0
      "methods=[dhog,gsgb,mkr,mkl-f,mkl-m,mkl-avg,mkl-learned]" "$@")
run() {  # name, overrides...
  local name=$1; shift
  if [ -f "$OUT/$name/metrics.json" ]; then echo "== $name: done"; return; fi
  mkdir "$OUT/.claim-$name" 2>/dev/null || { echo "== $name: taken by another copy"; return; }
  echo "== $name: $*"
  "$PY" train.py "$@" out="$OUT/$name" "${BASE[@]}" > "$OUT/$name.log" 2>&1 || { echo "!! $name failed (see $OUT/$name.log)"; return 0; }
}
mkdir -p "$OUT"
run fixed regression.select=fixed
run xelev-refit regression.heldout=cross-elevation regression.fold_embedding=refit
run xelev-shared regression.heldout=cross-elevation regression.fold_embedding=shared
run kfold-refit regression.heldout=kfold regression.fold_embedding=refit
run loo regression.heldout=loo
run xelev-refit-nobracket regression.heldout=cross-elevation regression.fold_embedding=refit regression.bracket=false
