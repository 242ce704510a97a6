"""scripts/setup.sh: what it installs for the run and for the tests, and that a second call installs nothing.

The script runs in a copy of its folder layout whose ``.venv/bin/python`` and ``pip`` are fakes
that log their arguments, so no package is installed and the test takes milliseconds.
"""

import os
import shutil
import stat
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _fake(path: Path, log: Path, rc: int = 0, setuptools_rc: int = 0) -> None:
    """A logging stand-in; as python, ``import torch`` exits ``rc`` and the setuptools check ``setuptools_rc``."""
    path.write_text(f'#!/usr/bin/env bash\necho "$(basename "$0") $*" >> "{log}"\n'
                    f'case "$*" in *setuptools*) exit {setuptools_rc} ;; esac\nexit {rc}\n')
    path.chmod(path.stat().st_mode | stat.S_IEXEC)


@pytest.fixture
def layout(tmp_path):
    (tmp_path / "scripts").mkdir()
    shutil.copy(REPO / "scripts" / "setup.sh", tmp_path / "scripts" / "setup.sh")
    shutil.copy(REPO / "pyproject.toml", tmp_path / "pyproject.toml")
    bin_ = tmp_path / ".venv" / "bin"
    bin_.mkdir(parents=True)
    log = tmp_path / "calls.log"
    _fake(bin_ / "python", log, rc=0)  # "import torch" succeeds
    _fake(bin_ / "pip", log)
    return tmp_path, log


def _setup(root: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(root / "scripts" / "setup.sh"), *args], capture_output=True, text=True,
                          env={**os.environ, "PYTHON": "false"})


def _calls(log: Path) -> list[str]:
    return log.read_text().splitlines() if log.exists() else []


def test_run_installs_the_package_alone_and_tests_add_the_extras(layout):
    root, log = layout
    assert _setup(root, "--run").returncode == 0
    assert [c for c in _calls(log) if c.startswith("pip")] == ["pip install -q --no-compile --no-build-isolation -e ."]
    assert _setup(root).returncode == 0
    assert [c for c in _calls(log) if c.startswith("pip")][-1] == "pip install -q --no-compile --no-build-isolation -e .[dev]"


def test_without_a_recent_setuptools_the_build_is_isolated(layout):
    root, log = layout
    _fake(root / ".venv" / "bin" / "python", log, rc=0, setuptools_rc=1)
    assert _setup(root, "--run").returncode == 0
    assert [c for c in _calls(log) if c.startswith("pip")] == ["pip install -q --no-compile -e ."]


def test_second_call_installs_nothing(layout):
    root, log = layout
    assert _setup(root).returncode == 0
    n = len(_calls(log))
    assert _setup(root).returncode == 0 and _setup(root, "--run").returncode == 0  # [dev] covers --run
    assert len(_calls(log)) == n


def test_changed_pyproject_installs_again(layout):
    root, log = layout
    assert _setup(root, "--run").returncode == 0
    n = len(_calls(log))
    with open(root / "pyproject.toml", "a") as f:
        f.write("\n# changed\n")
    assert _setup(root, "--run").returncode == 0
    assert len(_calls(log)) > n


def test_missing_torch_is_installed_first(layout):
    root, log = layout
    _fake(root / ".venv" / "bin" / "python", log, rc=1)  # "import torch" fails
    assert _setup(root, "--run").returncode == 0
    pips = [c for c in _calls(log) if c.startswith("pip")]
    assert pips[0].startswith("pip install -q --no-compile torch==")
    assert pips[1] == "pip install -q --no-compile --no-build-isolation -e ."


def test_unknown_argument_is_refused(layout):
    root, log = layout
    p = _setup(root, "--tests")
    assert p.returncode == 2 and "--tests" in p.stderr
    assert _calls(log) == []


@pytest.mark.parametrize("script", sorted(p.name for p in (REPO / "scripts").glob("*.sh")))
def test_scripts_parse(script):
    p = subprocess.run(["bash", "-n", str(REPO / "scripts" / script)], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr


@pytest.fixture
def run_layout(layout):
    """The same layout with scripts/run.sh, whose fake python also logs the bytecode settings it got."""
    root, log = layout
    for name in ("run.sh", "pycache.sh"):
        shutil.copy(REPO / "scripts" / name, root / "scripts" / name)
    py = root / ".venv" / "bin" / "python"
    py.write_text(f'#!/usr/bin/env bash\necho "python $* prefix=${{PYTHONPYCACHEPREFIX-unset}} '
                  f'nowrite=${{PYTHONDONTWRITEBYTECODE-unset}}" >> "{log}"\n')
    py.chmod(py.stat().st_mode | stat.S_IEXEC)
    return root, log


def _run(root: Path, **env) -> list[str]:
    base = {k: v for k, v in os.environ.items() if k not in ("PYTHONPYCACHEPREFIX", "RGBDPOSE_BYTECODE")}
    p = subprocess.run(["bash", str(root / "scripts" / "run.sh"), "seed=1"], capture_output=True, text=True,
                       env={**base, "PYTHON": "false", "RGBDPOSE_PROCESSES": "1", **env})
    assert p.returncode == 0, p.stderr
    return [c for c in _calls(root / "calls.log") if c.startswith("python train.py")]


def test_run_keeps_bytecode_under_the_venv(run_layout):
    root, _ = run_layout
    # PYTHONDONTWRITEBYTECODE would leave every process compiling from source: lifted, with the prefix
    assert _run(root, PYTHONDONTWRITEBYTECODE="1") == [f"python train.py seed=1 prefix={root}/.venv/pycache nowrite=unset"]


def test_run_leaves_a_callers_prefix_and_the_opt_out_alone(run_layout):
    root, _ = run_layout
    assert _run(root, PYTHONPYCACHEPREFIX="/elsewhere", PYTHONDONTWRITEBYTECODE="1") == \
        ["python train.py seed=1 prefix=/elsewhere nowrite=1"]
    assert _run(root, RGBDPOSE_BYTECODE="0", PYTHONDONTWRITEBYTECODE="1")[-1] == "python train.py seed=1 prefix=unset nowrite=1"
