"""scripts/weighting_diagnostics.py and scripts/weight_spread.py on hand-made runs with known answers."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


def _load(name):
    spec = importlib.util.spec_from_file_location(name, REPO / "scripts" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_diagnostics_summary_known_answer():
    diag = _load("weighting_diagnostics")
    eta = np.linspace(0, 1, 5)
    # category a: held-out error least at η 0.75, test accuracy best at η 0.5; b: both at η 1
    a = {"group": "a", "eta": eta, "acc": np.array([50.0, 70, 80, 79, 75]), "held": np.array([90.0, 60, 55, 50, 52]),
         "select": "fused"}
    b = {"group": "b", "eta": eta, "acc": np.array([50.0, 60, 70, 80, 90]), "held": np.array([90.0, 70, 60, 50, 40]),
         "select": "rgb"}
    s = diag.summarise([a, b])
    assert s["eta_heldout"] == pytest.approx((0.75 + 1.0) / 2) and s["eta_test"] == pytest.approx((0.5 + 1.0) / 2)
    assert s["eta_gap"] == pytest.approx(0.125)
    assert s["acc_at_heldout_eta"] == pytest.approx((79 + 90) / 2) and s["acc_at_test_eta"] == pytest.approx((80 + 90) / 2)
    assert s["acc_rgb"] == pytest.approx((75 + 90) / 2)
    assert s["heldout_rgb_deg"] == pytest.approx(46.0) and s["heldout_depth_deg"] == pytest.approx(90.0)
    assert s["test_depth_deg"] == pytest.approx(90.0)
    assert s["select"] == {"rgb": 1, "depth": 0, "fused": 1}
    assert -1 <= s["corr"] <= 1


def test_diagnostics_from_f_known_answer():
    diag = _load("weighting_diagnostics")
    eta = np.linspace(0, 1, 5)
    # a: at η_F 0.5 the held-out error falls towards η 1 and the test accuracy rises there (agree);
    # b: at η_F 0.25 the held-out error falls towards η 0 while the test accuracy rises towards 1 (disagree)
    a = {"group": "a", "eta": eta, "acc": np.array([50.0, 60, 70, 80, 90]), "held": np.array([90.0, 80, 70, 60, 50]),
         "select": None, "eta_f": 0.5, "eta_learned": 0.75}
    b = {"group": "b", "eta": eta, "acc": np.array([50.0, 60, 70, 80, 90]), "held": np.array([40.0, 50, 60, 70, 80]),
         "select": None, "eta_f": 0.25, "eta_learned": 0.0}
    s = diag.from_f([a, b])
    assert s["categories"] == 2 and s["agree_n"] == 2 and s["agree"] == pytest.approx(0.5)
    assert s["acc_at_f"] == pytest.approx((70 + 60) / 2)
    # the folds' picks are η 1 (acc 90) and η 0 (acc 50); the test's η 1 in both
    assert s["acc_at_heldout_pick_minus_f"] == pytest.approx(((90 - 70) + (50 - 60)) / 2)
    assert s["acc_at_test_pick_minus_f"] == pytest.approx(((90 - 70) + (90 - 60)) / 2)
    assert s["learned_minus_f_on_curve"] == pytest.approx(((80 - 70) + (50 - 60)) / 2)
    assert s["binom_p"] == pytest.approx(1.0)
    assert diag.from_f([{**a, "eta_f": None}]) == {"categories": 0}


def test_weight_spread_known_answer(tmp_path):
    spread = _load("weight_spread")
    for seed, (d_f, d_l) in enumerate([(0.2, 0.0), (0.3, 0.5), (0.25, 1.0)]):
        run = tmp_path / f"seed-{seed}"
        run.mkdir()
        w = {"MKL-F": {"cup": {"rgb": 1 - d_f, "depth": d_f}}, "MKL-learned": {"cup": {"rgb": 1 - d_l, "depth": d_l}}}
        (run / "metrics.json").write_text(json.dumps({"weights": w}))
    s = spread.spreads([tmp_path])
    assert s["MKL-F"]["median_sd"] == pytest.approx(0.05) and s["MKL-F"]["corner_share"] == 0.0
    assert s["MKL-learned"]["median_sd"] == pytest.approx(0.5) and s["MKL-learned"]["corner_share"] == pytest.approx(2 / 3)
    assert s["MKL-F"]["renders"] == 3 and s["MKL-F"]["categories"] == 1
    assert spread.main([str(tmp_path / "missing")]) == 2


def _rule_groups():
    import torch

    t = lambda rows: torch.tensor(rows, dtype=torch.float64)  # noqa: E731
    # a: depth a little better than RGB (1.19 SE), the fusion far worse; b: RGB clearly best, the
    # fusion worse than RGB by 0.1° (2.45 SE)
    a = t([[10.0, 12.0, 11.0, 13.0], [9.5, 12.5, 10.0, 12.5], [30.0, 30.0, 30.0, 30.0]])
    b = t([[20.0, 22.0, 21.0, 23.0], [80.0, 85.0, 82.0, 90.0], [20.2, 22.0, 21.1, 23.1]])
    acc = {"a": {"gsGB": np.array([80.0, 70.0]), "dHOG": np.array([90.0, 90.0]), "MKL-F": np.array([60.0, 60.0])},
           "b": {"gsGB": np.array([50.0, 50.0]), "dHOG": np.array([10.0, 10.0]), "MKL-F": np.array([56.0, 56.0])}}
    return {"a": (a, acc["a"]), "b": (b, acc["b"])}


def test_select_rules_known_choices():
    rules = _load("select_rules")
    g = _rule_groups()
    assert rules.choose("margin:1", g) == {"a": 1, "b": 0}  # panel-v3's rule: the lower single error
    assert rules.choose("ref:2:-0.5", g) == {"a": 0, "b": 0}  # depth's 1.19 SE is not 2
    assert rules.choose("ref:1:-0.5", g) == {"a": 1, "b": 0}
    assert rules.choose("ref:inf:-3", g) == {"a": 0, "b": 2}  # fusion unless RGB wins by 3 SE
    assert rules.choose("chance:2:-inf", g) == {"a": 2, "b": 2}  # both kernels below 90° by > 2 SE
    pooled = rules.choose("pooled:1", g)
    assert len(set(pooled.values())) == 1
    with pytest.raises(ValueError, match="unknown rule"):
        rules.choose("best:1", g)


def test_select_rules_score_is_the_chosen_methods_accuracy():
    rules = _load("select_rules")
    runs = [(1, _rule_groups()), (2, _rule_groups())]
    row = rules.score("ref:1:-0.5", runs, n_boot=50)  # a: dHOG (+15 on its 2 images), b: gsGB (0)
    assert row["picks"] == [2, 2, 0]
    assert row["vs_gsgb"][0] == pytest.approx(15.0 / 2)
    assert row["vs_mklf"][0] == pytest.approx(((90 - 60) * 2 + (50 - 56) * 2) / 4)
