#!/usr/bin/env bash
# Create .venv (once) and install rgbdpose with its test extras.
# torch is pinned to 2.13.0 here only because a CPU wheel of it lies on the build machines;
# the package itself accepts any torch >= 2.1.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
if ! .venv/bin/python -c "import torch" >/dev/null 2>&1; then
  .venv/bin/pip install -q "torch==${TORCH_VERSION:-2.13.0}"
fi
.venv/bin/pip install -q -e ".[dev]"
