"""Smoke test of benchmarks/ard_step.py: its --smoke run completes and writes its JSON."""

import json

from tests.reference import load_benchmark


def test_smoke_run_writes_rows(tmp_path):
    bench = load_benchmark("ard_step")
    out = tmp_path / "ard_step.json"
    bench.main(["--quick", "--out", str(out)])
    rows = json.loads(out.read_text())["rows"]
    assert [r["branch"] for r in rows] == ["ard", "depth-e2e"]
    assert all(r["step_s"] > 0 and r["images"] == 40 for r in rows)
    assert all(r["peak_mb"] is None or r["peak_mb"] >= 0 for r in rows)
