"""Tests for rgbdpose.report.compare on two real (tiny) runs."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

from rgbdpose.config import load_config
from rgbdpose.evaluation.metrics import paired_bootstrap, read_predictions
from rgbdpose.experiment import run_training
from rgbdpose.report import compare, seeds
from test_experiment import SMALL

REPO = Path(__file__).resolve().parents[1]
# the tiny two-category set of the experiment tests, with three methods and no figures
TINY = SMALL + ["methods=[gsgb,mkr,mkl-f]", "report.figures=false", "report.tensorboard=false"]


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """A two-run sweep over regression.alpha, in one parent folder, sharing one cache."""
    root = tmp_path_factory.mktemp("sweep")
    cache = tmp_path_factory.mktemp("cache")
    for name, alpha in (("a", 0.01), ("b", 0.1)):
        cfg = load_config(REPO / "configs" / "default.yaml",
                          TINY + [f"regression.alpha={alpha}", f"data.cache_dir={cache}", f"out={root / name}"])
        run_training(cfg, echo=lambda *_: None)
    return root


def _metrics(run):
    return json.loads((run / "metrics.json").read_text())["methods"]


def test_two_runs_numbers_equal_their_metrics(sweep):
    runs = [compare.load_run(p) for p in compare.find_runs([sweep])]
    assert [r.name for r in runs] == ["a", "b"]
    comp = compare.compare_runs(runs, n_boot=400)
    assert comp["settings"] == {"regression.alpha": [0.01, 0.1]}
    assert comp["methods"] == ["gsGB", "MKR", "MKL-F"]
    assert comp["baseline"] == {"kind": "run", "name": "a"}
    ma, mb = _metrics(sweep / "a"), _metrics(sweep / "b")
    for row, m_json in zip(comp["runs"], (ma, mb)):
        assert row["settings"] == {"regression.alpha": 0.01 if row["name"] == "a" else 0.1}
        for m, e in row["methods"].items():
            assert e["median"] == m_json[m]["median"] and e["mean"] == m_json[m]["mean"]
            assert e["low"] <= e["mean"] + 1e-2 and e["mean"] - 1e-2 <= e["high"]
    for m in comp["methods"]:
        a, b = comp["runs"][0]["methods"][m], comp["runs"][1]["methods"][m]
        assert a["diff"] is None and a["n_paired"] is None  # the baseline run itself
        # predictions.csv holds angles to 3 decimals: the paired difference matches metrics.json to ~1e-3 %
        assert b["diff"] == pytest.approx(mb[m]["mean"] - ma[m]["mean"], abs=2e-3)
        assert b["n_paired"] == 2 * 8
    # the interval is the bootstrap's on the run's predictions
    t = read_predictions(sweep / "b")
    own = paired_bootstrap(t.accuracy("MKR"), np.zeros(16), t.categories, n_boot=400)
    assert (comp["runs"][1]["methods"]["MKR"]["low"], comp["runs"][1]["methods"]["MKR"]["high"]) == (own["low"], own["high"])


def test_method_baseline(sweep):
    runs = [compare.load_run(sweep / "a")]
    comp = compare.compare_runs(runs, baseline="gsGB", n_boot=300)
    row = comp["runs"][0]["methods"]
    m = _metrics(sweep / "a")
    assert row["gsGB"]["diff"] is None
    t = read_predictions(sweep / "a")
    for k in ("MKR", "MKL-F"):
        want = paired_bootstrap(t.accuracy(k), t.accuracy("gsGB"), t.categories, n_boot=300)
        assert (row[k]["diff"], row[k]["diff_low"], row[k]["diff_high"]) == (want["diff"], want["low"], want["high"])
        assert row[k]["diff"] == pytest.approx(m[k]["mean"] - m["gsGB"]["mean"], abs=2e-3)


def test_cli_writes_table_csv_and_figure(sweep, tmp_path, capsys):
    out = tmp_path / "cmp"
    assert compare.main([str(sweep / "a"), str(sweep / "b"), "--baseline", "gsGB", "--out", str(out),
                         "--n-boot", "200"]) == 0
    md = (out / "compare.md").read_text()
    assert "regression.alpha" in md and "MKR (RGB+D) median / mean [95%]" in md and md in capsys.readouterr().out
    rows = list(csv.DictReader(open(out / "compare.csv")))
    ma = _metrics(sweep / "a")
    assert [r["run"] for r in rows] == ["a", "b"] and rows[0]["regression.alpha"] == "0.01"
    assert float(rows[0]["MKR.mean"]) == ma["MKR"]["mean"] and float(rows[0]["MKR.median"]) == ma["MKR"]["median"]
    assert rows[0]["gsGB.diff"] == "" and rows[0]["baseline"] == "method:gsGB"
    im = np.asarray(Image.open(out / "compare.png"))
    assert im.ndim == 3 and im.std() > 5
    # a parent folder is the default output place
    assert compare.main([str(sweep), "--n-boot", "50"]) == 0 and (sweep / "compare.md").is_file()


def test_errors_are_named(sweep, tmp_path, capsys):
    assert compare.main([str(tmp_path / "nope")]) == 2
    assert "does not exist" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert compare.main([str(tmp_path / "empty")]) == 2
    assert "no run" in capsys.readouterr().err
    assert compare.main([str(sweep / "a"), "--baseline", "MKL-X"]) == 2
    assert "neither a method" in capsys.readouterr().err
    with pytest.raises(ValueError, match="named twice"):
        compare.find_runs([sweep / "a", sweep / "a"])


def test_changed_settings_of_plain_configs():
    cfgs = [{"seed": 0, "out": "x", "a": {"b": 1, "c": "u"}, "data": {"cache_dir": "p"}},
            {"seed": 1, "out": "y", "a": {"b": 1, "c": "v"}, "data": {"cache_dir": "q"}},
            {"seed": 1, "out": "z", "a": {"b": 1}}]
    assert compare.changed_settings(cfgs) == {"a.c": ["u", "v", None], "seed": [0, 1, 1]}


# -- the spread over seeds, on hand-made runs ------------------------------------------------


def _fake_run(root: Path, name: str, seed: int, means: dict, **settings) -> Path:
    """A run folder with the three files compare reads; ``means`` is each method's metrics.json mean.

    ``settings`` are ``section_key=value`` overrides of a small config (``kernels_normalize="none"``).
    """
    config = {"seed": seed, "out": str(root / name), "progress": False, "data": {"cache_dir": f"cache_{name}"},
              "kernels": {"normalize": "cosine"}, "regression": {"alpha": 0.01}}
    for key, value in settings.items():
        section, field = key.split("_", 1)
        config[section][field] = value
    run = root / name
    run.mkdir()
    (run / "config.yaml").write_text(yaml.safe_dump(config))
    (run / "metrics.json").write_text(json.dumps(
        {"methods": {m: {"median": v + 3.0, "mean": v, "std_over_categories": 2.0} for m, v in means.items()}}))
    rng = np.random.default_rng(seed)
    rows = ["path,category,instance,video,true_deg,method,pred_deg"]
    for cat in ("mug", "box"):
        for frame in range(4):
            true = 30.0 * frame
            for m in means:
                rows.append(f"{cat}/{cat}_1_2_{frame},{cat},{cat}_1,2,{true:.3f},{m},{true + rng.normal(0, 20):.3f}")
    (run / "predictions.csv").write_text("\n".join(rows) + "\n")
    return run


@pytest.fixture
def seed_runs(tmp_path):
    """Three seeds of one setting, two seeds of another normalisation, and one run on its own."""
    rng = np.random.default_rng(7)
    root = tmp_path / "runs"
    root.mkdir()
    means = {}
    specs = [("c0", 0, {}), ("c1", 1, {}), ("c2", 2, {}), ("n0", 0, {"kernels_normalize": "none"}),
             ("n1", 1, {"kernels_normalize": "none"}), ("x0", 0, {"regression_alpha": 0.1})]
    for name, seed, settings in specs:
        means[name] = {"MKR": float(rng.uniform(50, 80)), "MKL-F": float(rng.uniform(50, 80))}
        if name != "c2":  # gsGB in two of the three seeds only
            means[name]["gsGB"] = float(rng.uniform(40, 60))
        _fake_run(root, name, seed, means[name], **settings)
    return root, means


def _spread(values):
    v = np.array(values)
    return {"n": len(v), "mean": v.mean(), "std": v.std(ddof=1), "min": v.min(), "max": v.max()}


def test_seed_spread_per_group_and_method(seed_runs):
    root, means = seed_runs
    runs = [compare.load_run(p) for p in compare.find_runs([root])]
    comp = compare.compare_runs(runs, n_boot=50)
    assert comp["settings"]["seed"] == [0, 1, 2, 0, 1, 0]
    # x0 (another alpha) has no second seed; n0, n1 (another normalize) are a group of their own
    assert [g["runs"] for g in comp["seeds"]] == [["c0", "c1", "c2"], ["n0", "n1"]]
    assert [g["seeds"] for g in comp["seeds"]] == [[0, 1, 2], [0, 1]]
    assert comp["seeds"][0]["settings"] == {"kernels.normalize": "cosine", "regression.alpha": 0.01}
    assert comp["seeds"][1]["settings"] == {"kernels.normalize": "none", "regression.alpha": 0.01}
    for g in comp["seeds"]:
        assert list(g["methods"]) == [m for m in comp["methods"] if m in g["methods"]]  # table order
        for m, got in g["methods"].items():
            want = _spread([means[r][m] for r in g["runs"] if m in means[r]])
            assert got["n"] == want["n"]
            for f in ("mean", "std", "min", "max"):
                assert got[f] == pytest.approx(want[f], rel=1e-12)
    assert comp["seeds"][0]["methods"]["gsGB"]["n"] == 2  # c2 has no gsGB


def test_seed_spread_in_markdown_and_csv(seed_runs, tmp_path):
    root, means = seed_runs
    out = tmp_path / "cmp"
    assert compare.main([str(root), "--out", str(out), "--n-boot", "50"]) == 0
    md = (out / "compare.md").read_text()
    assert "### Across seeds" in md
    want = _spread([means[r]["MKR"] for r in ("c0", "c1", "c2")])
    row = (f"| c0, c1, c2 | 0, 1, 2 | cosine | 0.01 | MKR | 3 | {want['mean']:.2f} | {want['std']:.2f} | "
           f"{want['min']:.2f} | {want['max']:.2f} |")
    assert row in md
    rows = list(csv.DictReader(open(out / "compare_seeds.csv")))
    assert [(r["runs"], r["method"]) for r in rows] == [
        ("c0, c1, c2", "gsGB"), ("c0, c1, c2", "MKR"), ("c0, c1, c2", "MKL-F"),
        ("n0, n1", "gsGB"), ("n0, n1", "MKR"), ("n0, n1", "MKL-F")]
    mkr = rows[1]
    assert mkr["kernels.normalize"] == "cosine" and mkr["seeds"] == "0, 1, 2" and mkr["n"] == "3"
    for f in ("mean", "std", "min", "max"):
        assert float(mkr[f]) == pytest.approx(want[f], rel=1e-12)


def test_no_seed_group_without_two_runs_of_one_setting(sweep, tmp_path):
    comp = compare.compare_runs([compare.load_run(sweep / "a"), compare.load_run(sweep / "b")], n_boot=20)
    assert comp["seeds"] == []  # two runs, two alphas: no spread
    assert "Across seeds" not in compare.format_compare_markdown(comp)
    assert seeds.format_seeds_csv([]) == "runs,seeds,method,n,mean,std,min,max\r\n"


def test_seed_groups_ignore_bookkeeping_keys():
    cfgs = [{"seed": 0, "out": "x", "progress": True, "data": {"cache_dir": "p"}, "a": {"b": 1}},
            {"seed": 1, "out": "y", "progress": False, "data": {"cache_dir": "q"}, "a": {"b": 1}},
            {"seed": 2, "out": "z", "a": {"b": 2}},
            {"out": "w", "a": {"b": 1}}]  # an older run without seed: None
    assert seeds.seed_groups(cfgs) == [[0, 1, 3]]
