"""The benchmarks and scripts are not run by the tests (they take minutes), but every name they
import from rgbdpose must exist: a rename in the package would otherwise break them silently."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
FILES = sorted([*REPO.glob("benchmarks/*.py"), *REPO.glob("scripts/*.py"), REPO / "train.py", REPO / "eval.py",
                REPO / "predict.py"])


def _rgbdpose_imports(path: Path) -> list[tuple[str, str, int]]:
    """(module, name, line) of every ``from rgbdpose... import name`` in the file, nested ones too."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "rgbdpose":
            out += [(node.module, alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.Import):
            out += [(alias.name, "", node.lineno) for alias in node.names if alias.name.split(".")[0] == "rgbdpose"]
    return out


def _missing(path: Path) -> list[str]:
    """The imported names that do not exist (a name may also be a submodule)."""
    missing = []
    for module, name, line in _rgbdpose_imports(path):
        try:
            mod = importlib.import_module(module)
        except ImportError:  # the module itself is gone (moved or renamed)
            missing.append(f"line {line}: {module} does not exist")
            continue
        if name and name != "*" and not hasattr(mod, name):
            try:
                importlib.import_module(f"{module}.{name}")
            except ImportError:
                missing.append(f"line {line}: from {module} import {name}")
    return missing


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(REPO)))
def test_every_imported_name_exists(path):
    missing = _missing(path)
    assert not missing, f"{path.relative_to(REPO)} imports names that do not exist: {missing}"


def test_the_check_finds_a_missing_name(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from rgbdpose.regression.pose import DEFAULT_ALPHA_GRID\n"
                   "from rgbdpose.evaluation.metrics import pose_accuracy\n"
                   "from rgbdpose.regressor import PoseRegressor\n")
    assert _rgbdpose_imports(bad) == [("rgbdpose.regression.pose", "DEFAULT_ALPHA_GRID", 1),
                                      ("rgbdpose.evaluation.metrics", "pose_accuracy", 2),
                                      ("rgbdpose.regressor", "PoseRegressor", 3)]
    assert _missing(bad) == ["line 1: from rgbdpose.regression.pose import DEFAULT_ALPHA_GRID",
                             "line 3: rgbdpose.regressor does not exist"]
