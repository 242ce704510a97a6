"""Smoke test of benchmarks/set_kernel_grad.py: its quick run completes and writes its JSON."""

import importlib.util
import json
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_quick_run_writes_rows(tmp_path):
    spec = importlib.util.spec_from_file_location("set_kernel_grad", REPO / "benchmarks" / "set_kernel_grad.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    out = tmp_path / "set_kernel_grad.json"
    bench.main(["--quick", "--no-memory", "--out", str(out)])
    rows = json.loads(out.read_text())["rows"]
    assert {r["method"] for r in rows} == {"exact", "autograd"}
    small = {r["method"]: r for r in rows if r["A"] == 20}
    assert small["exact"]["saved_mb"] < small["autograd"]["saved_mb"] / 10
