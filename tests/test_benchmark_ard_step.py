"""Smoke test of benchmarks/ard_step.py: its --smoke run completes and writes its JSON."""

import importlib.util
import json
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_smoke_run_writes_rows(tmp_path):
    spec = importlib.util.spec_from_file_location("ard_step", REPO / "benchmarks" / "ard_step.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    out = tmp_path / "ard_step.json"
    bench.main(["--smoke", "--out", str(out)])
    rows = json.loads(out.read_text())["rows"]
    assert [r["branch"] for r in rows] == ["ard", "depth-e2e"]
    assert all(r["step_s"] > 0 and r["images"] == 40 for r in rows)
    assert all(r["peak_mb"] is None or r["peak_mb"] >= 0 for r in rows)
