"""The launcher's settings and the sbatch script its SLURM executor would submit (no cluster needed: the
script is written, not submitted). The runs themselves go through the local executor in test_experiment_panel.py."""

import argparse
import shutil

import pytest

from rgbdpose.experiment import launcher
from rgbdpose.settings import SettingsError


def test_options_come_from_the_settings():
    ap = argparse.ArgumentParser()
    launcher.add_launcher_arguments(ap)
    assert launcher.launcher_settings(ap.parse_args([])) == launcher.LauncherSettings()
    got = launcher.launcher_settings(ap.parse_args(["--launcher", "slurm", "--jobs", "40", "--time", "60",
                                                    "--partition", "cpu", "--cpus", "2", "--mem-gb", "7.5"]))
    assert got == launcher.LauncherSettings("slurm", jobs=40, time=60, partition="cpu", cpus=2, mem_gb=7.5)
    with pytest.raises(SystemExit):  # argparse names the choices
        ap.parse_args(["--launcher", "pbs"])
    with pytest.raises(SettingsError, match="--cpus must be a positive integer, got 0"):
        launcher.LauncherSettings("slurm", cpus=0)
    with pytest.raises(SettingsError, match="--cpus, --mem-gb: SLURM options"):
        launcher.LauncherSettings(cpus=1, mem_gb=4)


def test_slurm_script_carries_the_options(tmp_path, monkeypatch):
    real_which = shutil.which
    monkeypatch.setattr(shutil, "which", lambda cmd, *a, **k: "/usr/bin/srun" if cmd == "srun" else real_which(cmd, *a, **k))
    settings = launcher.LauncherSettings("slurm", jobs=40, time=60, partition="cpu", mem_gb=8)
    ex = launcher._executor(settings, tmp_path)
    ex.parameters["map_count"] = 26  # as for an array of 26 runs
    script = ex._make_submission_file_text("python -u -m submitit.core._submit DIR", "uid")
    for line in ("#SBATCH --partition=cpu", "#SBATCH --time=60", "#SBATCH --cpus-per-task=1", "#SBATCH --mem=8GB",
                 "#SBATCH --array=0-25%26", "#SBATCH --job-name=rgbdpose-panel", "export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1"):
        assert line in script, (line, script)
    ex.parameters["map_count"] = 100
    assert "#SBATCH --array=0-99%40" in ex._make_submission_file_text("cmd", "uid")
    half = launcher._executor(launcher.LauncherSettings("slurm", mem_gb=7.5), tmp_path)
    assert "#SBATCH --mem=7680MB" in half._make_submission_file_text("cmd", "uid")


def test_bytecode_setup_follows_pycache_sh(tmp_path):
    from rgbdpose.experiment.launcher import bytecode_setup

    folder = tmp_path / "pycache"
    lines = bytecode_setup({"PYTHONDONTWRITEBYTECODE": "1"}, prefix=folder)
    assert lines == [f"export PYTHONPYCACHEPREFIX='{folder}'", "unset PYTHONDONTWRITEBYTECODE"]
    # left alone: bytecode written anyway, a prefix of the caller's, the switch off, a folder that cannot be written
    assert bytecode_setup({}, prefix=folder) == []
    assert bytecode_setup({"PYTHONDONTWRITEBYTECODE": "1", "PYTHONPYCACHEPREFIX": "/x"}, prefix=folder) == []
    assert bytecode_setup({"PYTHONDONTWRITEBYTECODE": "1", "RGBDPOSE_BYTECODE": "0"}, prefix=folder) == []
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        import os

        if not os.access(locked, os.W_OK):  # root writes anywhere: then the case cannot be built here
            assert bytecode_setup({"PYTHONDONTWRITEBYTECODE": "1"}, prefix=locked / "pycache") == []
    finally:
        locked.chmod(0o700)
