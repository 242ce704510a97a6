"""Command-line error handling of train.py: one readable line, no traceback, exit codes.

Most cases fail before any work and take ~2 s each (the interpreter and torch import).
The data cases use a tiny rendered turntable set (2 categories x 1 instance x 6 views),
rendered once per session into a temporary folder.
"""

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import rgbdpose.experiment
from rgbdpose import cli
from rgbdpose.data import TurntableSettings, ensure_turntable
from tests.cli_helpers import SMALL, assert_user_error

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture
def damaged_root(tiny_root, tmp_path):
    """A copy of the tiny set with one truncated RGB crop in the training videos."""
    root = tmp_path / "rgbd-dataset"
    shutil.copytree(tiny_root, root)
    bad = root / "ball" / "ball_1" / "ball_1_1_6_crop.png"
    assert bad.is_file()
    bad.write_bytes(bad.read_bytes()[:100])
    return root, bad


def train(tmp_path, *args, timeout=120):
    cmd = [sys.executable, "train.py", *args, f"data.cache_dir={tmp_path / 'cache'}", f"out={tmp_path / 'run'}"]
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=timeout,
                       env={**__import__("os").environ, "MPLBACKEND": "Agg"})
    return p



def test_washington_config_without_root(tmp_path):
    p = train(tmp_path, "--config", "configs/washington.yaml", *SMALL)
    assert_user_error(p, "data.root", "required")


def test_root_that_does_not_exist(tmp_path):
    p = train(tmp_path, f"data.root={tmp_path / 'nowhere'}", *SMALL)
    assert_user_error(p, "data.root", "nowhere", "not a folder")


def test_root_with_no_matching_files(tmp_path):
    root = tmp_path / "rgbd-dataset"
    (root / "mug" / "mug_1").mkdir(parents=True)
    (root / "mug" / "mug_1" / "readme.txt").write_text("no frames here")
    p = train(tmp_path, f"data.root={root}", *SMALL)
    assert_user_error(p, str(root), "no matching frames")


def test_unknown_method(tmp_path, tiny_root):
    p = train(tmp_path, f"data.root={tiny_root}", *SMALL, "methods=[dhog,mkl-fancy]")
    assert_user_error(p, "unknown method 'mkl-fancy'", "mkl-f")


def test_config_typo_on_the_command_line(tmp_path, tiny_root):
    p = train(tmp_path, f"data.root={tiny_root}", *SMALL, "embeding.gb_dim=3")
    assert_user_error(p, "embeding", "embedding")  # names the bad key and suggests the right one


def test_config_typo_in_a_file(tmp_path):
    cfg = tmp_path / "typo.yaml"
    cfg.write_text("embedding:\n  gb_dimm: 3\n")
    p = train(tmp_path, "--config", str(cfg))
    assert_user_error(p, "gb_dimm", str(cfg))


def test_wrong_type(tmp_path, tiny_root):
    p = train(tmp_path, f"data.root={tiny_root}", *SMALL, "embedding.n_neighbors=many")
    assert_user_error(p, "embedding.n_neighbors", "'many'")


def test_too_few_training_images_for_the_embedding_dimension(tmp_path, tiny_root):
    p = train(tmp_path, f"data.root={tiny_root}", *SMALL, "embedding.dhog_dim=500")
    line = assert_user_error(p, "embedding.dhog_dim=500", "training images")
    assert "ball" in line or "coffee_mug" in line, line  # names the category


@pytest.fixture(scope="session")
def sixty_root(tmp_path_factory):
    """One category with 60 training images (30 views in each of videos 1 and 4): fewer than
    the paper's dhog_dim = 75."""
    cache = tmp_path_factory.mktemp("turntable60")
    settings = TurntableSettings(categories=("coffee_mug",), instances_per_category=1, views_per_video=30)
    return Path(ensure_turntable(cache, settings, workers=1, progress=False))


def test_washington_config_runs_on_a_category_with_60_training_images(tmp_path, sixty_root):
    p = train(tmp_path, "--config", "configs/washington.yaml", f"data.root={sixty_root}", "progress=false", timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    said = [ln for ln in p.stderr.splitlines() if "auto uses" in ln]
    assert said == ["warning: embedding dimensions of category coffee_mug (60 training images, 2700 local "
                    "features): auto uses dhog_dim=59 (not the paper's 75)"], p.stderr[-3000:]
    m = __import__("json").loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["protocol"]["n_train"] == 60 and m["protocol"]["n_test"] == 30
    assert set(m["methods"]) == {"dHOG", "gsGB", "MKR", "MKL-F", "MKL-M", "MKL-learned"}
    ckpt = torch.load(tmp_path / "run" / "models" / "coffee_mug.pt", weights_only=True)
    assert ckpt["embedding"]["params"]["dhog_dim"] == "auto"
    assert ckpt["embedding"]["global"]["params"]["n_components"] == 59
    assert ckpt["embedding"]["local"]["params"]["n_components"] == 100  # 2700 features: the paper's
    # the same data with the paper's number asked for explicitly: one error line, with the way out
    p = train(tmp_path, "--config", "configs/washington.yaml", f"data.root={sixty_root}", "progress=false",
              "embedding.dhog_dim=75", "methods=[dhog]")
    assert_user_error(p, "embedding.dhog_dim=75", "training images (60)", "coffee_mug", "embedding.dhog_dim=auto")


def test_damaged_file_stops_the_run_and_names_it(tmp_path, damaged_root):
    root, bad = damaged_root
    p = train(tmp_path, f"data.root={root}", *SMALL)
    assert_user_error(p, str(bad), "corrupt or truncated")


def test_damaged_file_is_skipped_with_skip_bad(tmp_path, damaged_root):
    root, bad = damaged_root
    p = train(tmp_path, f"data.root={root}", *SMALL, "data.skip_bad=true", "methods=[dhog]")
    assert p.returncode == 0, p.stderr[-3000:]
    assert "Traceback" not in p.stderr
    assert (tmp_path / "run" / "metrics.json").is_file()
    warn = [ln for ln in p.stderr.splitlines() if ln.startswith("warning: ")]
    assert any(str(bad) in ln and "skipping bad frame" in ln for ln in warn), p.stderr[-3000:]
    assert any("dropped 1 bad frame" in ln for ln in warn), p.stderr[-3000:]
    # Warnings are one line each: no echoed source lines such as "train_ds.validate(...)".
    assert not any(ln.startswith("  ") for ln in p.stderr.splitlines()), p.stderr[-3000:]


def test_debug_shows_the_traceback(tmp_path):
    p = train(tmp_path, "--debug", f"data.root={tmp_path / 'nowhere'}", *SMALL)
    assert p.returncode != 0
    assert "Traceback" in p.stderr and "ConfigError" in p.stderr and "nowhere" in p.stderr


def test_usage_error_from_argparse(tmp_path):
    p = train(tmp_path, "--no-such-flag")
    assert p.returncode == 2 and "Traceback" not in p.stderr and "--no-such-flag" in p.stderr


# -- in-process: out-of-memory and the exit-code mapping --------------------------------------


def _raiser(exc):
    def fn():
        raise exc

    return fn


@pytest.mark.parametrize("exc", [
    torch.OutOfMemoryError("CUDA out of memory. Tried to allocate 2.00 GiB"),
    MemoryError("Unable to allocate 80.0 GiB for an array with shape (100000, 100000)"),
    RuntimeError("[enforce fail at alloc_cpu.cpp:83] DefaultCPUAllocator: can't allocate memory: you tried to "
                 "allocate 85899345920 bytes"),
])
def test_out_of_memory_gives_a_hint_and_exit_3(exc, capsys):
    assert cli.run_command(_raiser(exc), debug=False) == cli.EXIT_OOM
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.startswith("error: out of memory") and "features.batch_size" in err and "embedding.gb_dim" in err


def test_out_of_memory_through_train_main(monkeypatch, capsys, tmp_path):
    def boom(cfg, *a, **k):
        raise torch.OutOfMemoryError("CUDA out of memory. Tried to allocate 20.00 MiB")

    monkeypatch.setattr(rgbdpose.experiment, "run_training", boom)
    rc = cli.train_main([f"data.cache_dir={tmp_path}", f"out={tmp_path / 'run'}"])
    assert rc == cli.EXIT_OOM
    assert "features.batch_size" in capsys.readouterr().err


def test_debug_reraises_in_process():
    with pytest.raises(torch.OutOfMemoryError):
        cli.run_command(_raiser(torch.OutOfMemoryError("CUDA out of memory")), debug=True)


@pytest.mark.parametrize("exc, code", [
    (ValueError("embedding.gb_dim=5 is too large"), 2),
    (FileNotFoundError("x.yaml"), 2),
    (KeyboardInterrupt(), 130),
    (ZeroDivisionError("bug"), 1),
])
def test_exit_codes(exc, code, capsys):
    assert cli.run_command(_raiser(exc), debug=False) == code
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.strip()
    assert np.sum([ln.startswith(("error:", "interrupted:")) for ln in err.splitlines()]) == 1
