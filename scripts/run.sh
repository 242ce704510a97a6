#!/usr/bin/env bash
# The README's main command: set up (idempotent), then train + evaluate on the embedded set.
# One process per CPU this shell may use (its affinity mask; at most 16), through torchrun: the
# categories are split across them, each rank gets cores // processes torch threads, and rank 0
# writes the results (docs/usage.md "Several processes"). RGBDPOSE_PROCESSES=N sets the count;
# 1 runs one plain process. Bytecode is kept under .venv/pycache (scripts/pycache.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/pycache.sh
bash scripts/setup.sh --run
n=${RGBDPOSE_PROCESSES:-$(.venv/bin/python -c "import os; f = getattr(os, 'sched_getaffinity', None); print(min(16, len(f(0)) if f else os.cpu_count() or 1))")}
if ! [[ "$n" =~ ^[1-9][0-9]*$ ]]; then
  echo "RGBDPOSE_PROCESSES must be a positive integer, got '$n'" >&2
  exit 2
fi
if [ "$n" -le 1 ]; then
  exec .venv/bin/python train.py "$@"
fi
# OMP_NUM_THREADS as torchrun would set it (without its warning); each rank then sets its threads
exec env OMP_NUM_THREADS=1 .venv/bin/python -m torch.distributed.run --standalone --nproc_per_node="$n" train.py "$@"
