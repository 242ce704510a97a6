# Sourced by scripts/run.sh and .ci/run (from the repository root): keep the bytecode of every
# module a run imports under .venv/pycache, so that later processes load it instead of compiling
# torch, scipy, matplotlib and the rest from source again (about 9 s a process, 3 s with bytecode).
# The package is installed with --no-compile (scripts/setup.sh), and where PYTHONDONTWRITEBYTECODE
# is set nothing would ever be cached; with the prefix, nothing is written beside the sources
# either. Left alone: a PYTHONPYCACHEPREFIX the caller set, and RGBDPOSE_BYTECODE=0.
if [ "${RGBDPOSE_BYTECODE:-1}" != 0 ] && [ -z "${PYTHONPYCACHEPREFIX:-}" ]; then
  export PYTHONPYCACHEPREFIX="$PWD/.venv/pycache"
  unset PYTHONDONTWRITEBYTECODE
fi
