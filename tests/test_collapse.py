"""The collapse guard: a fused method far below the worse single kernel is flagged, in
metrics.json, in the printed table and in TensorBoard."""

import json

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from rgbdpose.evaluation.metrics import FUSED_METHODS, SINGLE_KERNEL_METHODS, collapse_flags, per_category_means
from rgbdpose.experiment.results import GroupResult, Labels
from rgbdpose.experiment.summary import NOTES, compute_metrics
from rgbdpose.regression.registry import REGISTRY
from rgbdpose.report import TensorBoardLogger, format_collapse, format_table

NO_FLAG_LINE = ("collapse guard: no fused method more than 2.0 points below the worse single kernel "
                "in any category")


def test_fused_and_single_methods_come_from_the_registry():
    assert SINGLE_KERNEL_METHODS == {"depth": "dHOG", "rgb": "gsGB"}
    both = [m.key for m in REGISTRY if m.kernels == ("rgb", "depth") and m.regressor.name not in ("nearest-pose", "cnn")]
    assert list(FUSED_METHODS) == both and "NN-pose" not in FUSED_METHODS and "CNN-RGBD" not in FUSED_METHODS


def test_synthetic_table_flags_exactly_the_collapsed_method():
    table = {
        "dHOG": {"mug": 75.0, "ball": 60.0},
        "gsGB": {"mug": 70.0, "ball": 80.0},   # worse single: mug gsGB 70, ball dHOG 60
        "MKL-F": {"mug": 67.0, "ball": 61.0},  # mug: 3 points below -> flagged
        "MKL-M": {"mug": 69.0, "ball": 59.0},  # 1 point below in both -> not flagged
        "MKR": {"mug": 72.0, "ball": 85.0},    # above -> not flagged
        "NN-pose": {"mug": 10.0, "ball": 10.0},  # a baseline, not a fused method
        "CNN-RGBD": {"mug": 10.0, "ball": 10.0},
    }
    r = collapse_flags(table, margin=2.0)
    assert r["margin"] == 2.0 and r["n_flagged"] == 1 and "note" not in r
    (f,) = r["flags"]
    assert f == {"category": "mug", "method": "MKL-F", "accuracy": 67.0, "worse_single": 70.0,
                 "worse_single_method": "gsGB", "gap": pytest.approx(3.0)}
    # a wider margin lets it through; a tighter one catches MKL-M too
    assert collapse_flags(table, margin=3.5)["n_flagged"] == 0
    tight = collapse_flags(table, margin=0.5)
    assert [(g["category"], g["method"]) for g in tight["flags"]] == [("ball", "MKL-M"), ("mug", "MKL-F"),
                                                                        ("mug", "MKL-M")]
    with pytest.raises(ValueError, match="margin"):
        collapse_flags(table, margin=-1)


def test_without_both_single_kernels_nothing_is_flagged_and_a_note_says_why():
    r = collapse_flags({"dHOG": {"mug": 75.0}, "MKL-F": {"mug": 10.0}})
    assert r["flags"] == [] and r["n_flagged"] == 0 and "gsGB" in r["note"] and "did not run" in r["note"]
    r = collapse_flags({"dHOG": {"mug": 75.0}, "gsGB": {"mug": 70.0}})
    assert r["n_flagged"] == 0 and "no fused method" in r["note"]
    assert format_collapse({"collapse": r}).startswith("collapse guard: not checked")


def _run(collapse: bool):
    """Two categories through compute_metrics; MKL-F predicts 90° off on mug when ``collapse``."""
    g = np.random.default_rng(0)
    results = []
    for cat in ("ball", "mug"):
        true = np.linspace(0, 350, 12)
        test = Labels(torch.tensor(true, dtype=torch.float64), torch.full((12,), 2), [cat] * 12,
                      [f"{cat}_1"] * 12, [f"{cat}_1_2_{i}.png" for i in range(12)])
        preds = {"dHOG": true + g.normal(0, 20, 12), "gsGB": true + g.normal(0, 25, 12),
                 "MKL-F": true + g.normal(0, 5, 12), "MKL-M": true + g.normal(0, 10, 12)}
        if collapse and cat == "mug":
            preds["MKL-F"] = true + 90.0
        results.append(GroupResult(cat, test, predictions={k: v % 360 for k, v in preds.items()}))
    cfg = OmegaConf.create({"methods": ["dhog", "gsgb", "mkl-f", "mkl-m"], "seed": 0,
                            "data": {"train_videos": [1], "test_videos": [2], "model_level": "category"}})
    return compute_metrics(results, cfg, {}, n_train=24, n_test=24, timing={})


def test_compute_metrics_flags_a_collapsed_fused_method(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    m = json.loads(json.dumps(_run(collapse=True)))  # as metrics.json holds it
    c = m["collapse"]
    assert "collapse" in m["notes"] and m["notes"]["collapse"] == NOTES["collapse"]
    assert c["margin"] == 2.0 and c["n_flagged"] == 1
    (f,) = c["flags"]
    assert (f["category"], f["method"]) == ("mug", "MKL-F") and f["accuracy"] == pytest.approx(50.0)
    per = per_category_means(m["methods"])
    worse = min(per["dHOG"]["mug"], per["gsGB"]["mug"])
    assert f["worse_single"] == pytest.approx(worse) and f["gap"] == pytest.approx(worse - 50.0) and f["gap"] > 2.0
    assert f["worse_single_method"] in ("dHOG", "gsGB") and per[f["worse_single_method"]]["mug"] == worse

    text = format_table(m)
    assert "collapse guard: 1 flagged" in text and "mug MKL-F 50.00 vs" in text
    # the line sits under our table, before the paper's block
    assert text.index("collapse guard") < text.index("Paper (El-Gaaly")

    with TensorBoardLogger(tmp_path / "tb") as tb:
        tb.log_metrics(m)
    ea = EventAccumulator(str(tmp_path / "tb"), size_guidance={"tensors": 0})
    ea.Reload()
    (txt,) = ea.Tensors("metrics/collapse/text_summary")
    assert txt.tensor_proto.string_val[0].decode().startswith("n_flagged = 1")
    assert "metrics/collapse" not in ea.Tags()["scalars"]


def test_a_healthy_run_prints_the_no_flag_line():
    m = _run(collapse=False)
    assert m["collapse"]["flags"] == [] and m["collapse"]["n_flagged"] == 0 and "note" not in m["collapse"]
    assert NO_FLAG_LINE in " ".join(format_table(m).split("\n  "))  # the line may wrap with an indent


def test_a_table_without_the_section_is_unchanged():
    m = {"methods": {"MKR": {"median": 85.0, "mean": 74.5, "std_over_categories": 13.0}}}
    assert format_collapse(m) is None and "collapse guard" not in format_table(m)
