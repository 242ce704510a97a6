"""Pooling a panel of renders: per-render rows equal each run's own numbers, the pooled row its images'."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from rgbdpose.config import load_config
from rgbdpose.evaluation.pooled import holm, panel_bootstrap
from rgbdpose.experiment import panel as panel_cli
from rgbdpose.experiment import run_training
from rgbdpose.report import compare
from rgbdpose.report.panel import (CHANCE, format_panel_markdown, format_panel_summary, pool_panels, resolve_method,
                                   write_panel)
from test_experiment import SMALL

REPO = Path(__file__).resolve().parents[1]
TINY = SMALL + ["methods=[dhog,gsgb,mkl-f]", "report.figures=false", "report.tensorboard=false"]


@pytest.fixture(scope="module")
def renders(tmp_path_factory):
    """Three renders of the tiny set (render seeds 0, 1, 2), one run each."""
    root = tmp_path_factory.mktemp("panel")
    cache = tmp_path_factory.mktemp("cache")
    for s in (0, 1, 2):
        cfg = load_config(REPO / "configs" / "default.yaml",
                          TINY + [f"data.turntable.seed={s}", f"data.cache_dir={cache}", f"out={root / f'seed-{s}'}"])
        run_training(cfg, echo=lambda *_: None)
    return root


def test_pooled_numbers_come_from_the_runs(renders, tmp_path):
    runs = [compare.load_run(p) for p in compare.find_runs([renders])]
    comps = [{"method": "mkl-f", "baseline": "gsgb"}, {"method": "dhog", "baseline": CHANCE}]
    pooled = pool_panels(runs, comps, n_boot=300)
    assert len(pooled["panels"]) == 1 and pooled["family_size"] == 2
    panel = pooled["panels"][0]
    assert panel["renders"] == [0, 1, 2]
    row = panel["comparisons"][0]
    assert (row["method"], row["baseline"]) == ("MKL-F", "gsGB")
    for r, run in zip(row["per_render"], runs):
        m = json.loads((run.path / "metrics.json").read_text())["methods"]
        # predictions.csv keeps angles to 3 decimals: the difference matches metrics.json to ~1e-3
        assert r["diff"] == pytest.approx(m["MKL-F"]["mean"] - m["gsGB"]["mean"], abs=2e-3)
    a = np.concatenate([r.predictions.accuracy("MKL-F") for r in runs])
    b = np.concatenate([r.predictions.accuracy("gsGB") for r in runs])
    labels = np.concatenate([[repr(s)] * len(r.predictions.paths) for s, r in zip((0, 1, 2), runs)])
    cats = np.concatenate([r.predictions.categories for r in runs])
    ref = panel_bootstrap(a, b, labels, cats, n_boot=300)
    assert row["pooled"]["diff"] == pytest.approx(a.mean() - b.mean())
    assert (row["pooled"]["low"], row["pooled"]["high"]) == (ref["low"], ref["high"])
    chance = panel["comparisons"][1]["pooled"]
    dhog = np.concatenate([r.predictions.accuracy("dHOG") for r in runs])
    assert chance["diff"] == pytest.approx(dhog.mean() - 50.0)
    adj, sig = holm([row["pooled"]["p"], chance["p"]])
    assert [row["pooled"]["p_holm"], chance["p_holm"]] == adj
    md = format_panel_markdown(pooled)
    assert "MKL-F − gsGB" in md and "render 2" in md and "Holm" in md
    # the pooled means are the means over every image of the panel
    assert panel["means"]["dHOG"] == pytest.approx(dhog.mean())
    summary = format_panel_summary(pooled)
    assert summary.splitlines()[2].startswith(f"| {panel['name']} | 3 | {dhog.mean():.2f} |")
    paths = write_panel(pooled, tmp_path)
    assert all(p.is_file() for p in paths)
    assert json.loads((tmp_path / "panel.json").read_text())["family_size"] == 2


def test_runs_that_differ_in_more_than_the_render_are_separate_panels(renders):
    runs = [compare.load_run(p) for p in compare.find_runs([renders])]
    runs[2].config["regression"]["alpha"] = 123.0  # as if the third run had another setting
    pooled = pool_panels(runs, [{"method": "mkl-f", "baseline": "gsgb"}], n_boot=100)
    assert sorted(len(p["renders"]) for p in pooled["panels"]) == [1, 2]


def test_bad_method_and_duplicate_render_are_named(renders):
    runs = [compare.load_run(p) for p in compare.find_runs([renders])]
    with pytest.raises(ValueError, match="'mkl-m' is not in these runs"):
        pool_panels(runs, [{"method": "mkl-m", "baseline": "gsgb"}], n_boot=50)
    with pytest.raises(ValueError, match="same data.turntable.seed"):
        pool_panels(runs, panels={"p": [0, 0]}, comparisons=[{"method": "mkl-f", "baseline": "gsgb"}], n_boot=50)
    assert resolve_method("mkl-f", ["MKL-F"]) == "MKL-F" and resolve_method("MKL-F", ["MKL-F"]) == "MKL-F"


def test_compare_command_pools_by_the_render_seed(renders, tmp_path, capsys):
    code = compare.main([str(renders), "--pool-by", "data.turntable.seed", "--out", str(tmp_path), "--n-boot", "200"])
    assert code == 0
    out = capsys.readouterr().out
    assert "pooled" in out and "MKL-F − gsGB" in out
    assert (tmp_path / "panel.png").is_file()


def _protocol(tmp_path, **changes):
    proto = yaml.safe_load((REPO / "configs" / "protocol" / "panel-v1.yaml").read_text())
    proto.update(changes)
    path = tmp_path / "proto.yaml"
    path.write_text(yaml.safe_dump(proto))
    return path


def test_protocol_file_is_checked(tmp_path):
    proto = panel_cli.load_protocol(REPO / "configs" / "protocol" / "panel-v1.yaml")
    # development and confirmation never share a seed, and every variant has both
    for v in proto["variants"].values():
        assert v["confirmation"] and not set(v["development"]) & set(v["confirmation"])
    jobs = panel_cli.panel_jobs(proto, "confirmation", ["hard"], tmp_path)
    assert [j[1] for j in jobs] == proto["variants"]["hard"]["confirmation"]
    assert "data.turntable.variant=hard" in jobs[0][2] and f"out={tmp_path / 'hard' / 'seed-201'}" in jobs[0][2]
    bad = _protocol(tmp_path, variants={"default": {"overrides": [], "development": [1], "confirmation": [1]}})
    with pytest.raises(ValueError, match="for development and confirmation"):
        panel_cli.load_protocol(bad)
    with pytest.raises(ValueError, match="--variants: nope"):
        panel_cli.panel_jobs(proto, "confirmation", ["nope"], tmp_path)
    assert panel_cli.main([str(tmp_path / "missing.yaml")]) == 2


def test_panel_report_pools_finished_runs(renders, tmp_path):
    proto = {"name": "t", "path": "t.yaml", "config": "configs/default.yaml", "overrides": [],
             "variants": {"tiny": {"overrides": [], "development": [0, 1, 2], "confirmation": [9]}},
             "comparisons": [{"method": "mkl-f", "baseline": "gsgb"}],
             "analysis": {"n_boot": 100, "seed": 0, "level": 0.95, "alpha": 0.05}}
    out = tmp_path / "panel"
    (out / "tiny").mkdir(parents=True)
    for s in (0, 1, 2):
        (out / "tiny" / f"seed-{s}").symlink_to(renders / f"seed-{s}")
    pooled = panel_cli.report_panel(proto, "development", out)
    assert pooled["panels"][0]["name"] == "tiny" and pooled["panels"][0]["renders"] == [0, 1, 2]
    with pytest.raises(FileNotFoundError, match="has not finished"):
        panel_cli.report_panel(proto, "confirmation", out)
