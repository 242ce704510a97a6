"""The panel command through submitit's local executor: a panel killed after its first run resumes to the
uninterrupted panel's pooled report; bad launcher options and failed runs are named."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from cli_helpers import SMALL
from rgbdpose.experiment import panel as panel_cli

REPO = Path(__file__).resolve().parents[1]
#: The smallest panel run: two categories of one instance, six views a video, two methods.
TINY = ["data.turntable.categories=[coffee_mug,food_box]", "data.turntable.instances_per_category=1",
        "data.turntable.views_per_video=6", "threads=1", *SMALL]


def _protocol(tmp_path: Path, cache: Path, overrides=()) -> Path:
    proto = {"name": "tiny", "config": str(REPO / "configs" / "default.yaml"),
             "overrides": [*TINY, f"data.cache_dir={cache}", *overrides],
             "variants": {"tiny": {"overrides": [], "development": [0, 1], "confirmation": [9]}},
             "comparisons": [{"method": "gsgb", "baseline": "dhog"}, {"method": "dhog", "baseline": "chance"}],
             "analysis": {"n_boot": 200, "seed": 0, "level": 0.95, "alpha": 0.05}}
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(proto))
    return path


def _command(proto: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "rgbdpose.experiment.panel", str(proto), "--out", str(out), "--jobs", "1", *extra]


def _pooled(out: Path) -> dict:
    """The pooled report with the panel's own folder taken out of the run paths."""
    return json.loads((out / "panel.json").read_text().replace(str(out), "OUT"))


# slow: five processes that each import torch and two renders; about a minute of CPU on two cores
@pytest.mark.slow
def test_a_killed_panel_resumes_to_the_uninterrupted_report(tmp_path, capsys):
    proto = _protocol(tmp_path, tmp_path / "cache")
    killed, fresh = tmp_path / "killed", tmp_path / "fresh"
    first = killed / "tiny" / "seed-0" / "metrics.json"
    with open(tmp_path / "killed.log", "w") as log:
        # its own session, so that the kill reaches submitit's job processes too
        p = subprocess.Popen(_command(proto, killed), cwd=REPO, stdout=log, stderr=subprocess.STDOUT,
                             start_new_session=True)
        t0 = time.time()
        while not first.is_file() and p.poll() is None and time.time() - t0 < 1200:
            time.sleep(0.05)
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=60)
    assert first.is_file(), (tmp_path / "killed.log").read_text()[-3000:]
    assert not (killed / "tiny" / "seed-1" / "metrics.json").is_file() and not (killed / "panel.json").exists()
    # the resumed and the uninterrupted panel in this process (the same code as the command's, one start less)
    assert panel_cli.main([str(proto), "--out", str(killed), "--jobs", "1"]) == 0
    out = capsys.readouterr().out
    assert "tiny seed 0: kept 0 s" in out and "tiny seed 1: ok" in out, out
    assert panel_cli.main([str(proto), "--out", str(fresh), "--jobs", "2"]) == 0
    assert _pooled(killed) == _pooled(fresh)
    assert [p["renders"] for p in _pooled(fresh)["panels"]] == [[0, 1]]


def test_a_failed_run_is_named_with_its_log(tmp_path, capsys):
    proto = _protocol(tmp_path, tmp_path / "cache", ["embedding.gb_dim=-1"])
    code = panel_cli.main([str(proto), "--out", str(tmp_path / "out"), "--split", "confirmation"])
    captured = capsys.readouterr()
    assert code == 2
    assert "[1/1] tiny seed 9: FAILED (exit 2)" in captured.out, captured.out
    log = tmp_path / "out" / "tiny" / "seed-9.log"
    assert f"error: runs failed: tiny seed 9 (see {log})" in captured.err, captured.err
    assert "embedding.gb_dim" in log.read_text()


@pytest.mark.parametrize("args, needle", [
    (["--jobs", "0"], "--jobs must be a positive integer, got 0"),
    (["--time", "-5"], "--time must be a positive integer, got -5"),
    (["--partition", "gpu"], "--partition: SLURM options; add --launcher slurm"),
    (["--launcher", "slurm", "--mem-gb", "0"], "--mem-gb must be > 0, got 0.0"),
])
def test_bad_launcher_options_are_named(tmp_path, capsys, args, needle):
    assert panel_cli.main([str(_protocol(tmp_path, tmp_path / "cache")), "--out", str(tmp_path), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and needle in err, err


@pytest.mark.skipif(shutil.which("srun") is not None, reason="a SLURM cluster: the panel would submit")
def test_slurm_without_slurm_is_a_clear_error(tmp_path, capsys):
    assert panel_cli.main([str(_protocol(tmp_path, tmp_path / "cache")), "--out", str(tmp_path), "--launcher",
                           "slurm", "--partition", "cpu", "--time", "30"]) == 2
    err = capsys.readouterr().err
    assert "--launcher slurm" in err and "srun" in err, err
