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
BASE=(data.turntable.seed=1 progress=false report.figures=false report.projector=false report.weight_sweep_points=0 "$@")
ALL="methods=[dhog,gsgb,mkr,mkl-f,mkl-m,mkl-avg,mkl-learned]"
FAST="methods=[dhog,gsgb,mkr,mkl-f,mkl-m,mkl-avg]"
source scripts/rows.sh
mkdir -p "$OUT"
# The rows of docs/selection.md. The protocol rows ran at the settings before 2026-12-18 (OLD) and
# with learned MKL's MSE objective of then (its scale search in the grid rows only); the 5-fold row
# without MKL-learned (its exact search on five fold embeddings was too slow for the session).
OLD=(kernels.normalize=cosine embedding.dhog_oos_neighbors=20 embedding.spatial_bandwidth=0.1 embedding.feature_bandwidth=median
     data.crop_size=128 features.gb_reference_size=160 regression.learned.loss=mse)
run fixed "${OLD[@]}" regression.tuning=fixed "$ALL"
run xelev-refit "${OLD[@]}" regression.tuning=grid regression.heldout=cross-elevation "$ALL"
# xelev-shared (folds sliced from the whole set's kernels) needs regression.fold_embedding=shared, retired
# on 2026-12-22 (folds are always embedded like the test); its numbers stay in docs/selection.md.
run kfold-refit "${OLD[@]}" regression.tuning=grid regression.heldout=kfold "$FAST"
run fixed-config regression.heldout=kfold "$FAST"  # ran with shared folds (retired since); fixed λ reads no fold
run new-default "$ALL"
