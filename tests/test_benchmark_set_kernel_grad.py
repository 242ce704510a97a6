"""Smoke test of benchmarks/set_kernel_grad.py: its quick run completes and writes its JSON."""

import json

from tests.reference import load_benchmark


def test_quick_run_writes_rows(tmp_path):
    bench = load_benchmark("set_kernel_grad")
    out = tmp_path / "set_kernel_grad.json"
    bench.main(["--quick", "--no-memory", "--out", str(out)])
    rows = json.loads(out.read_text())["rows"]
    assert {r["method"] for r in rows} == {"exact", "autograd"}
    small = {r["method"]: r for r in rows if r["A"] == 20}
    assert small["exact"]["saved_mb"] < small["autograd"]["saved_mb"] / 10
