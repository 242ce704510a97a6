"""The layer contracts (.importlinter) hold, cover every module, and would catch an upward import or a cycle."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LINT = Path(sys.executable).with_name("lint-imports")

pytestmark = pytest.mark.skipif(not LINT.exists(), reason="import-linter is not installed (pip install -e '.[dev]')")


def _lint(root: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(LINT), "--config", str(root / ".importlinter")], cwd=root, capture_output=True,
                          text=True, timeout=300, env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"})


def _copy(tmp_path: Path) -> Path:
    shutil.copytree(REPO / "rgbdpose", tmp_path / "rgbdpose", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(REPO / ".importlinter", tmp_path / ".importlinter")
    return tmp_path / "rgbdpose"


def test_the_package_keeps_its_layers():
    p = _lint(REPO)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-2000:]
    assert "3 kept, 0 broken" in p.stdout


@pytest.mark.parametrize("module, target, arrow", [
    ("features/hog.py", "rgbdpose.regression import registry", "rgbdpose.features.hog -> rgbdpose.regression.registry"),
    # inside the regression stage: the ridge algebra must not reach up to the searches
    ("regression/ridge/solve.py", "rgbdpose.regression.search import grid",
     "rgbdpose.regression.ridge.solve -> rgbdpose.regression.search.grid"),
    # the root modules are layers too: a helper at the bottom must not reach up to the engine,
    ("errors.py", "rgbdpose.experiment import artifacts", "rgbdpose.errors -> rgbdpose.experiment.artifacts"),
    # and the typed config sits under the engine
    ("config.py", "rgbdpose.experiment import artifacts", "rgbdpose.config -> rgbdpose.experiment.artifacts"),
])
def test_an_upward_import_breaks_the_contract(tmp_path, module, target, arrow):
    path = _copy(tmp_path) / module
    path.write_text(path.read_text() + f"\nfrom {target}  # noqa: E402,F401 (upward on purpose)\n")
    p = _lint(tmp_path)
    assert p.returncode != 0
    assert "BROKEN" in p.stdout and arrow in p.stdout


def test_a_module_without_a_layer_breaks_the_contract(tmp_path):
    (_copy(tmp_path) / "helpers.py").write_text('"""A root module the contract does not place."""\n')
    p = _lint(tmp_path)
    assert p.returncode != 0
    assert "not listed as layers" in p.stdout and "rgbdpose.helpers" in p.stdout


def test_an_import_cycle_breaks_the_contract(tmp_path):
    # global_embedding imports estimator_state; a lazy import back is a cycle all the same
    path = _copy(tmp_path) / "embedding" / "estimator_state.py"
    path.write_text(path.read_text() + "\n\ndef _back():\n    from rgbdpose.embedding import global_embedding  # noqa: F401\n")
    p = _lint(tmp_path)
    assert p.returncode != 0
    assert "No cycles are allowed in rgbdpose.embedding" in p.stdout
