"""Predicting new frames with a trained run reproduces the run's own test predictions."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rgbdpose.angles import circular_distance
from rgbdpose.cli.predict import predict_main
from rgbdpose.config import load_config
from rgbdpose.errors import ExperimentError
from rgbdpose.experiment import run_training
from rgbdpose.inference import PoseModel, read_crop
from rgbdpose.regression.registry import METHOD_NAMES, REGISTRY
from test_experiment import SMALL

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(scope="module")
def run(tmp_path_factory, cache):
    out = tmp_path_factory.mktemp("run") / "r"
    cfg = load_config(REPO / "configs" / "default.yaml",
                      SMALL + ["methods=[dhog,gsgb,mkr,mkl-f,mkl-learned]", "report.figures=false",
                               "report.tensorboard=false", f"data.cache_dir={cache}", f"out={out}"])
    run_training(cfg, echo=lambda *_: None)
    return out


#: What makes a run of every registry method take seconds: few steps of the guarded descents
#: (mkl-ard's larger step moves it off mkl-learned's solution, so its own state is what predicts),
#: a small CNN, and only the fixed λ and bandwidths learned MKL learns by default.
EVERY_METHOD = ["methods=[" + ",".join(METHOD_NAMES) + "]", "kernels.set_kernel=exact",  # mkl-ard needs it
                "regression.learned.learn_alpha=false",
                "regression.learned.learn_bandwidths=false", "regression.ard.steps=6", "regression.ard.lr=0.3",
                "regression.depth_e2e.steps=3", "cnn.steps=10", "cnn.lr_grid=[0.003]", "cnn.input_size=32",
                "features.n_keypoints=20", "report.weight_sweep_points=0", "report.figures=false",
                "report.tensorboard=false", "threads=1"]


@pytest.fixture(scope="module")
def every_method_run(tmp_path_factory, cache):
    """One tiny run with every method of the registry (the CNN, MKL-ARD, the depth branch, the nearest-pose baselines)."""
    out = tmp_path_factory.mktemp("every") / "r"
    cfg = load_config(REPO / "configs" / "default.yaml", SMALL + EVERY_METHOD + [f"data.cache_dir={cache}", f"out={out}"])
    run_training(cfg, echo=lambda *_: None)
    return out


def _predictions(run):
    rows = list(csv.DictReader(open(run / "predictions.csv")))
    table = {}
    for r in rows:
        table.setdefault(r["path"], {})[r["method"]] = float(r["pred_deg"])
    return table


def _gap(a, b):
    import torch

    return float(circular_distance(torch.tensor(a) - torch.tensor(b)).abs().max())


def test_api_reproduces_the_runs_predictions(run):
    table = _predictions(run)
    for category in ("coffee_mug", "food_box"):
        model = PoseModel.load(run, category)
        assert set(model.methods) == {"dHOG", "gsGB", "MKR", "MKL-F", "MKL-learned"}
        stems = sorted(p for p in table if f"/{category}/" in p)
        assert stems
        pred = model.predict_batch([read_crop(s) for s in stems])
        for m in model.methods:
            # predictions.csv keeps 3 decimals
            assert _gap(pred[m], [table[s][m] for s in stems]) < 1.5e-3, m
        one = model.predict(*read_crop(stems[0]))  # a frame alone: the same as in the batch
        # float rounding of the batch: the default rff visual kernel's mean maps are float32 inner
        # products of 2 048 features whose rounding depends on the batch's size (measured 4.5e-4
        # and 1.6e-3 degrees for gsGB on two renders of this test; 1e-4 held for the exact kernel)
        assert all(abs(one[m] - pred[m][0]) < 5e-3 for m in model.methods), {m: one[m] - pred[m][0] for m in model.methods}


def test_arrays_in_other_forms_give_the_same_yaw(run):
    table = _predictions(run)
    stem = sorted(p for p in table if "/coffee_mug/" in p)[0]
    rgb, depth, mask = read_crop(stem)
    model = PoseModel.load(run, "coffee_mug")
    a = model.predict(rgb, depth, mask)
    b = model.predict(rgb.transpose(2, 0, 1) / 255.0, depth.astype(np.float64) / 1000.0, mask)
    assert all(abs(a[m] - b[m]) < 1e-4 for m in a)


def test_command_writes_csv_and_json(run, tmp_path):
    table = _predictions(run)
    root = Path(next(iter(table))).parents[2]  # the dataset root
    out = tmp_path / "p.json"
    assert predict_main(["--run", str(run), "--methods", "MKL-F,gsGB", "--out", str(out), str(root / "food_box")]) == 0
    rows = json.loads(out.read_text())
    assert {r["category"] for r in rows} == {"food_box"}
    assert len(rows) == len(list((root / "food_box").rglob("*_crop.png")))  # every video's frames in the folder
    for r in rows:
        if r["frame"] in table:
            assert abs(r["MKL-F"] - table[r["frame"]]["MKL-F"]) < 2e-3
    out_csv = tmp_path / "p.csv"
    assert predict_main(["--run", str(run), "--category", "coffee_mug", "--out", str(out_csv),
                         sorted(table)[0] + "_crop.png"]) == 0
    assert out_csv.read_text().startswith("frame,category,")


def test_bad_inputs_get_one_line_naming_them(run, tmp_path, capsys):
    bad = tmp_path / "x_1_2_3_crop.png"
    bad.write_bytes(b"not a png")
    (tmp_path / "x_1_2_3_depthcrop.png").write_bytes(b"nope")
    assert predict_main(["--run", str(run), "--category", "coffee_mug", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    # one error line naming the file (then the commands' usual "--debug" hint)
    assert len([ln for ln in err if ln.startswith("error:")]) == 1 and str(bad) in err[0]
    assert predict_main(["--run", str(run), str(tmp_path / "missing_1_1_1")]) == 2
    assert "missing_1_1_1" in capsys.readouterr().err
    with pytest.raises(ExperimentError, match="has no model for 'duck'"):
        PoseModel.load(run, "duck")
    with pytest.raises(ValueError, match="expected depth of shape"):
        PoseModel.load(run, "coffee_mug").predict(np.zeros((10, 10, 3), np.uint8), np.zeros((5, 5), np.uint16))


def test_a_missing_mask_is_a_choice_with_a_warning(run):
    model = PoseModel.load(run, "coffee_mug")
    stem = next(iter(_predictions(run)))
    rgb, depth, _ = read_crop(stem)
    with pytest.warns(UserWarning, match="no object mask given.*mask='depth'"):
        implicit = model.predict(rgb, depth)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the explicit choice says nothing
        explicit = model.predict(rgb, depth, "depth")
        by_hand = model.predict(rgb, depth, depth > 0)
    assert implicit == explicit == by_hand
    with pytest.raises(ValueError, match="mask as an \\(H, W\\) array or 'depth'"):
        model.predict(rgb, depth, "silhouette")


def test_methods_as_the_config_spells_them(run, tmp_path):
    frames = [s for s in _predictions(run) if "coffee_mug" in s][:2]
    out_a, out_b = tmp_path / "a.csv", tmp_path / "b.csv"
    assert predict_main(["--run", str(run), *frames, "--methods", "mkl-f,gsgb", "--out", str(out_a)]) == 0
    assert predict_main(["--run", str(run), *frames, "--methods", "MKL-F,gsGB", "--out", str(out_b)]) == 0
    rows = list(csv.DictReader(open(out_a)))
    assert list(rows[0]) == ["frame", "category", "MKL-F", "gsGB"]
    assert out_a.read_text() == out_b.read_text()
    with pytest.raises(ExperimentError, match="--methods: mkl-x not in the run"):
        PoseModel.load(run, "coffee_mug").resolve_methods(["mkl-x"])
    with pytest.raises(ExperimentError, match="--methods: mkl-m not in the run"):  # a method it did not train
        PoseModel.load(run, "coffee_mug").resolve_methods(["mkl-m"])


def test_a_missing_run_folder_is_named_as_missing(tmp_path):
    with pytest.raises(ExperimentError, match="run folder .*nowhere does not exist"):
        PoseModel.load(tmp_path / "nowhere", "coffee_mug")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ExperimentError, match="is not a finished train.py run"):
        PoseModel.load(tmp_path / "empty", "coffee_mug")


def test_prediction_paths_resolve_from_any_folder(run, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # not where the run was made
    rows = list(csv.DictReader(open(run / "predictions.csv")))
    assert rows and all(Path(r["path"]).is_absolute() for r in rows)
    for r in rows[:: max(1, len(rows) // 5)]:
        assert Path(r["path"] + "_crop.png").is_file(), r["path"]


def test_every_registry_method_predicts_as_in_the_run(every_method_run):
    run, table = every_method_run, _predictions(every_method_run)
    keys = {m.key for m in REGISTRY}
    assert {m for row in table.values() for m in row} == keys  # the run trained every method
    # mkl-ard and the depth branch predict from their own state, not from mkl-learned's start
    mug = [s for s in table if "/coffee_mug/" in s]
    for key in ("MKL-ARD", "MKL-depth-e2e"):
        assert _gap([table[s][key] for s in mug], [table[s]["MKL-learned"] for s in mug]) > 1.0, key
    for category in ("coffee_mug", "food_box"):
        model = PoseModel.load(run, category)
        assert set(model.methods) == keys
        stems = sorted(s for s in table if f"/{category}/" in s)
        pred = model.predict_batch([read_crop(s) for s in stems])
        for m in model.methods:
            assert _gap(pred[m], [table[s][m] for s in stems]) < 1.5e-3, (category, m)


def test_predict_py_reproduces_every_method(every_method_run, tmp_path):
    run, table = every_method_run, _predictions(every_method_run)
    out = tmp_path / "every.csv"
    done = subprocess.run([sys.executable, str(REPO / "predict.py"), "--run", str(run), "--out", str(out), *sorted(table)],
                          cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = list(csv.DictReader(open(out)))
    assert sorted(r["frame"] for r in rows) == sorted(table)
    assert set(rows[0]) == {"frame", "category"} | {m.key for m in REGISTRY}
    for key in (m.key for m in REGISTRY):
        assert _gap([float(r[key]) for r in rows], [table[r["frame"]][key] for r in rows]) < 2e-3, key
