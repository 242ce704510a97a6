"""Every benchmark runs at its smallest size (``--quick``) and writes its JSON, so a change in the
package that breaks a benchmark fails here. The numbers are not checked (speed belongs in the
benchmarks, never in a test), except the one property the set-kernel benchmark exists to show.

The data-bound benchmarks share one tiny rendered set (coffee_mug x 1 instance x 10 views),
rendered once per module; ``gpu_check.sh`` only runs these scripts on a GPU and is checked by
``bash -n``. The quick runs take 10-50 s each on 2 cores (a fresh interpreter, torch, and for some
child processes or torchrun), so they are marked ``slow``: ``.ci/run`` runs them after the
default test run (``pytest -m slow``).
"""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from rgbdpose.data import TurntableSettings, ensure_turntable

REPO = Path(__file__).resolve().parents[1]
BENCHMARKS = sorted(p.name for p in (REPO / "benchmarks").glob("*.py"))


@pytest.fixture(scope="module")
def bench_cache(tmp_path_factory):
    """A stage cache holding the tiny set the --quick runs of protocol_scale and approximations render,
    and that set's dataset root."""
    cache = tmp_path_factory.mktemp("bench-cache")
    root = ensure_turntable(cache, TurntableSettings(categories=("coffee_mug",), instances_per_category=1,
                                                     views_per_video=10), workers=1, progress=False)
    return cache, Path(root)


def _quick_args(name: str, cache: Path, root: Path, tmp: Path) -> list[str]:
    return {
        "ard_step.py": [],
        "features.py": [],
        "embedding.py": [],
        "set_kernel_grad.py": ["--no-memory"],
        "set_kernel_chunks.py": [],
        "protocol_scale.py": ["--cache-dir", str(cache)],
        "approximations.py": ["--cache-dir", str(cache)],
        "selection.py": ["--data-root", str(root), "--category", "coffee_mug", "--cache-dir", str(tmp / "c")],
        "distributed_speedup.py": ["--data-root", str(root), "--categories", "coffee_mug", "--work", str(tmp / "w")],
        "real_size.py": ["--cache-dir", str(cache), "--work", str(tmp / "w")],
        "panel.py": ["--cache-dir", str(cache), "--work", str(tmp / "w")],
        "render_window.py": [],
        "knn_selection.py": [],
    }[name]


def test_every_benchmark_has_a_smoke_run():
    assert set(BENCHMARKS) == {"approximations.py", "ard_step.py", "distributed_speedup.py", "embedding.py", "features.py",
                               "knn_selection.py", "panel.py", "protocol_scale.py", "real_size.py", "render_window.py", "selection.py", "set_kernel_chunks.py", "set_kernel_grad.py"}


@pytest.mark.slow
@pytest.mark.parametrize("name", BENCHMARKS)
def test_benchmark_quick_run_writes_its_json(name, bench_cache, tmp_path):
    out = tmp_path / "out.json"
    cmd = [sys.executable, str(REPO / "benchmarks" / name), "--quick", "--out", str(out),
           *_quick_args(name, *bench_cache, tmp_path)]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg", "PYTHONPATH": str(REPO)}
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300, env=env)
    assert p.returncode == 0, (p.stdout[-2000:], p.stderr[-3000:])
    assert json.loads(out.read_text()), "empty result"


def test_gpu_check_script_parses():
    p = subprocess.run(["bash", "-n", str(REPO / "benchmarks" / "gpu_check.sh")], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr


def test_set_kernel_grad_exact_gradient_saves_memory(tmp_path):
    spec = importlib.util.spec_from_file_location("set_kernel_grad", REPO / "benchmarks" / "set_kernel_grad.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    out = tmp_path / "set_kernel_grad.json"
    bench.main(["--quick", "--no-memory", "--out", str(out)])
    rows = json.loads(out.read_text())["rows"]
    assert {r["method"] for r in rows} == {"exact", "autograd"}
    small = {r["method"]: r for r in rows if r["A"] == 20}
    assert small["exact"]["saved_mb"] < small["autograd"]["saved_mb"] / 10
