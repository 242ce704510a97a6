#!/usr/bin/env bash
# Create .venv (once) and install rgbdpose into it.
#   bash scripts/setup.sh          the package with its test extras (what the tests need)
#   bash scripts/setup.sh --run    the package alone (what train.py and eval.py need; scripts/run.sh)
# torch is pinned to 2.13.0 here only because a CPU wheel of it lies on the build machines;
# the package itself accepts any torch >= 2.1. Files are not byte-compiled at install time
# (--no-compile): Python compiles the modules a run imports on first use, which is far less
# than every file of torch, scipy and matplotlib (scripts/run.sh and .ci/run keep that bytecode
# under .venv/pycache: scripts/pycache.sh). A stamp in .venv records what was installed for
# which pyproject.toml, so a second call installs nothing.
set -euo pipefail
cd "$(dirname "$0")/.."
case "${1:-}" in
  "") extras="[dev]" ;;
  --run) extras="" ;;
  *) echo "usage: bash scripts/setup.sh [--run]  (got '$1')" >&2; exit 2 ;;
esac
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
stamp_of() { echo ".venv/.rgbdpose-installed$1-$(cksum < pyproject.toml | cut -d' ' -f1)"; }
# the test extras include everything --run installs (delete the stamp, or .venv, to reinstall)
if [ -e "$(stamp_of "$extras")" ] || { [ -z "$extras" ] && [ -e "$(stamp_of "[dev]")" ]; }; then
  exit 0
fi
if ! .venv/bin/python -c "import torch" >/dev/null 2>&1; then
  .venv/bin/pip install -q --no-compile "torch==${TORCH_VERSION:-2.13.0}"
fi
# The package's own build needs setuptools >= 64 (PEP 660); where the venv has it (Python 3.11's
# venv does), pip builds with it instead of in a fresh isolated environment (about 2.5 s)
isolation=
if .venv/bin/python -c "import sys, setuptools; sys.exit(int(setuptools.__version__.split('.')[0]) < 64)" 2>/dev/null; then
  isolation=--no-build-isolation
fi
.venv/bin/pip install -q --no-compile $isolation -e ".${extras}"
touch "$(stamp_of "$extras")"
