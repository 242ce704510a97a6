#!/usr/bin/env bash
# The README's main command: set up (idempotent), then train + evaluate on the embedded set.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/python train.py "$@"
