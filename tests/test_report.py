"""Tests for rgbdpose.report: the table, the figures (read back as pixels) and TensorBoard
(read back with tensorboard's own EventAccumulator)."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import torch
from PIL import Image

from rgbdpose.report import (
    TensorBoardLogger,
    format_markdown_table,
    format_table,
    learning_curve_plot,
    per_category_bar_chart,
    polar_prediction_plot,
    pose_arrow_grid,
    sweep_marker_positions,
    weight_sweep_plot,
)

CATS = ["apple", "bowl", "coffee_mug"]
METHODS = ["dHOG", "gsGB", "MKR", "MKL-F", "MKL-M", "MKL-learned", "NN-pose"]


def _metrics() -> dict:
    """Synthetic metrics.json with known, distinct numbers per method."""
    out = {"methods": {}, "weights": {},
           "protocol": {"train_videos": [1, 4], "test_videos": [2], "n_train": 240, "n_test": 120},
           "timing_s": {"fit": 1.0}}
    for j, m in enumerate(METHODS):
        per = {c: {"median": 40.0 + 7 * j + k, "mean": 35.0 + 7 * j + 2 * k, "n": 40}
               for k, c in enumerate(CATS)}
        out["methods"][m] = {
            "median": 50.125 + 5 * j, "mean": 45.5 + 4 * j, "std_over_categories": 3.0 + j / 4,
            "per_category": per,
            "symmetry_aware": {"median": 60.0 + j, "mean": 55.25 + j},
        }
        out["weights"][m] = {c: {"rgb": 0.6, "depth": 0.4} for c in CATS}
    return out


def _png(path) -> np.ndarray:
    with Image.open(path) as im:
        assert im.format == "PNG"
        return np.asarray(im.convert("RGB")).astype(np.int32)


def _check_png(path, min_w=300, min_h=200) -> np.ndarray:
    arr = _png(path)
    h, w = arr.shape[:2]
    assert w >= min_w and h >= min_h, (w, h)
    assert w <= 6000 and h <= 6000, (w, h)
    assert arr.std() > 0, "blank image"
    assert os.stat(path).st_mode & 0o044 == 0o044  # group/other can read it
    # Atomic write leaves no temp file behind.
    assert not [f for f in os.listdir(os.path.dirname(path)) if f.endswith(".tmp")]
    return arr


# --------------------------------------------------------------------------------------------
# Table
# --------------------------------------------------------------------------------------------
def test_table_has_every_number_and_paper_block():
    m = _metrics()
    text = format_table(m)
    lines = text.splitlines()
    header = next(ln for ln in lines if ln.startswith("Method"))
    for col in ("Median Pose", "Avg Pose", "St. Dev."):
        assert col in header
    for j, name in enumerate(METHODS):
        s = m["methods"][name]
        label = {"dHOG": "dHOG (Depth)", "gsGB": "gsGB (RGB)", "MKR": "MKR (RGB+D)",
                 "MKL-F": "MKL-F (RGB+D)", "MKL-M": "MKL-M (RGB+D)",
                 "MKL-learned": "MKL-learned (RGB+D)"}.get(name, name)
        row = next(ln for ln in lines if ln.startswith(label + " "))
        cells = row[len(label):].split()
        expect = [f"{s['median']:.2f}", f"{s['mean']:.2f}", f"{s['std_over_categories']:.2f}",
                  f"{s['symmetry_aware']['median']:.2f}", f"{s['symmetry_aware']['mean']:.2f}"]
        assert cells == expect, (name, cells)
    # 50.125 rounds half-to-even in f-strings: the table must show what Python shows.
    assert "50.12" in text
    # Paper's order: the first rows are dHOG, gsGB, MKR, ...
    first_rows = [ln.split()[0] for ln in lines[3:9]]
    assert first_rows == ["dHOG", "gsGB", "MKR", "MKL-F", "MKL-M", "MKL-learned"]
    # Legend and paper reference block, numbers exactly as printed in the paper.
    flat = " ".join(text.split())  # the legend is wrapped
    assert "pooled test images" in flat and "across categories of the per-category mean" in flat
    assert "Paper (El-Gaaly et al. 2012, Table 1, real RGB-D Object dataset — a different dataset)" in text
    paper = text.split("Paper (El-Gaaly")[1]
    for row in (["dHOG", "(Depth)", "51.25", "50.62", "5.16"], ["gsGB", "(RGB)", "77.8", "72.06", "14.39"],
                ["MKR", "(RGB+D)", "85.0", "74.58", "13.69"], ["MKL-F", "(RGB+D)", "86.3", "75.50", "12.71"],
                ["MKL-M", "(RGB+D)", "86.7", "74.76", "14.21"], ["Lai", "et", "al.", "2011", "71.40", "56.80", "–"]):
        assert any(ln.split() == row for ln in paper.splitlines()), row
    assert "n_train = 240" in text and "n_test = 120" in text


def test_table_options_and_path(tmp_path):
    m = _metrics()
    p = tmp_path / "metrics.json"
    p.write_text(json.dumps(m))
    assert format_table(p) == format_table(m)
    short = format_table(m, methods=["MKR", "dHOG"], paper=False, symmetry=False)
    assert "Paper (" not in short and "Sym." not in short and "gsGB" not in short
    body = [ln.split()[0] for ln in short.splitlines() if ln.startswith(("MKR", "dHOG"))]
    assert body == ["MKR", "dHOG"]
    # Missing symmetry-aware numbers show a dash rather than failing.
    del m["methods"]["MKR"]["symmetry_aware"]
    row = next(ln for ln in format_table(m).splitlines() if ln.startswith("MKR"))
    assert row.split()[-2:] == ["–", "–"]


def _parse_md(text: str) -> list[list[list[str]]]:
    """Markdown -> list of tables, each a list of rows of cells (separator rows dropped)."""
    tables, cur = [], []
    for ln in text.splitlines() + [""]:
        if ln.startswith("|"):
            cells = [c.strip() for c in ln.strip().strip("|").split("|")]
            if not all(set(c) <= set("-:") for c in cells):
                cur.append(cells)
        elif cur:
            tables.append(cur)
            cur = []
    return tables


def test_markdown_table_parses_into_rows():
    m = _metrics()
    tables = _parse_md(format_markdown_table(m))
    assert len(tables) == 2
    ours, paper = tables
    assert ours[0][:4] == ["Method", "Median Pose (%)", "Avg Pose (%)", "St. Dev. (%)"]
    assert len(ours) == 1 + len(METHODS)
    by_label = {r[0]: r[1:] for r in ours[1:]}
    s = m["methods"]["MKL-F"]
    assert by_label["MKL-F (RGB+D)"] == [f"{s['median']:.2f}", f"{s['mean']:.2f}",
                                         f"{s['std_over_categories']:.2f}", f"{s['symmetry_aware']['median']:.2f}",
                                         f"{s['symmetry_aware']['mean']:.2f}"]
    assert "NN-pose" in by_label
    assert [r[0] for r in paper[1:]] == ["dHOG (Depth)", "gsGB (RGB)", "MKR (RGB+D)",
                                         "MKL-F (RGB+D)", "MKL-M (RGB+D)", "Lai et al. 2011"]
    assert paper[2][1:] == ["77.8", "72.06", "14.39"]
    assert "a different dataset" in format_markdown_table(m)
    assert len(_parse_md(format_markdown_table(m, paper=False))) == 1


@pytest.mark.parametrize(
    "bad, exc, msg",
    [
        ([1, 2], TypeError, "expected a metrics mapping"),
        ({"foo": 1}, ValueError, "methods"),
        ({"methods": {"MKR": {"median": 1.0}}}, ValueError, "missing"),
        ({"methods": {"MKR": {"median": "85", "mean": 1.0, "std_over_categories": 1.0}}},
         TypeError, "expected a number"),
    ],
)
def test_table_bad_input(bad, exc, msg):
    with pytest.raises(exc, match=msg):
        format_table(bad)


def test_table_unknown_method():
    with pytest.raises(ValueError, match="unknown"):
        format_markdown_table(_metrics(), methods=["MKL-X"])


# --------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------
def test_per_category_bar_chart(tmp_path):
    m = _metrics()
    p = per_category_bar_chart(m, tmp_path / "bars.png")
    arr = _check_png(p, 500, 300)
    # MKL-F bars are tab:green (44, 160, 44); a method left out must leave no trace of its colour.
    green = (np.abs(arr - [44, 160, 44]).sum(-1) < 30).sum()
    assert green > 50
    p2 = per_category_bar_chart(m, tmp_path / "bars2.png", methods=["dHOG", "gsGB"], stat="median")
    arr2 = _check_png(p2, 500, 300)
    assert (np.abs(arr2 - [44, 160, 44]).sum(-1) < 30).sum() == 0
    with pytest.raises(ValueError, match="stat"):
        per_category_bar_chart(m, tmp_path / "x.png", stat="max")
    with pytest.raises(ValueError, match=".png"):
        per_category_bar_chart(m, tmp_path / "x.jpg")


def _image_box(arr: np.ndarray):
    """Bounding box (r0, r1, c0, c1) of the black image area in a rendered figure."""
    dark = (arr < 25).all(-1)
    rows = np.where(dark.sum(1) > 0.5 * dark.sum(1).max())[0]
    cols = np.where(dark.sum(0) > 0.5 * dark.sum(0).max())[0]
    return rows.min(), rows.max(), cols.min(), cols.max()


def _colour_mask(arr, rgb):
    # Pure-ish colour: the named channel(s) high, the others low (anti-aliasing tolerated).
    r, g, b = arr[..., 0], arr[..., 1], arr[..., 2]
    if rgb == "red":
        return (r > 150) & (g < 70) & (b < 70)
    if rgb == "green":
        return (g > 120) & (r < 70) & (b < 70)
    return (b > 150) & (r < 70) & (g < 140) & (b > g + 60)


def test_pose_arrows_colour_and_angle(tmp_path):
    img = torch.zeros(1, 3, 64, 64)
    # true 0 deg: red to the right; RGB+D 90 deg: green up; RGB 180 deg: blue to the left.
    p = pose_arrow_grid(img, [0.0], [90.0], [180.0], tmp_path / "arrows.png", titles=[""],
                        circle=False)
    arr = _check_png(p, 100, 100)
    r0, r1, c0, c1 = _image_box(arr)
    assert (r1 - r0) > 80 and (c1 - c0) > 80
    cy, cx = (r0 + r1) / 2, (c0 + c1) / 2
    inside = np.zeros(arr.shape[:2], bool)
    inside[r0:r1 + 1, c0:c1 + 1] = True
    half = (c1 - c0) / 2
    for colour, check in [
        ("red", lambda y, x: (x > cx + 0.5 * half).any() and (x < cx - 4).sum() == 0 and np.abs(y - cy).max() < 6),
        ("green", lambda y, x: (y < cy - 0.5 * half).any() and (y > cy + 4).sum() == 0 and np.abs(x - cx).max() < 6),
        ("blue", lambda y, x: (x < cx - 0.5 * half).any() and (x > cx + 4).sum() == 0 and np.abs(y - cy).max() < 6),
    ]:
        ys, xs = np.nonzero(_colour_mask(arr, colour) & inside)
        assert ys.size > 20, colour
        assert check(ys, xs), colour
    # The legend carries the same colours outside the image.
    assert (_colour_mask(arr, "red") & ~inside).any()


def test_pose_arrows_diagonal_and_batch(tmp_path):
    torch.manual_seed(0)
    # 45 deg: up and to the right on screen (counter-clockwise from +x, rows grow downwards).
    p = pose_arrow_grid(np.zeros((1, 3, 48, 64)), [45.0], None, None, tmp_path / "d.png",
                        titles=[""], circle=False, legend=False)
    arr = _png(p)
    r0, r1, c0, c1 = _image_box(arr)
    cy, cx = (r0 + r1) / 2, (c0 + c1) / 2
    ys, xs = np.nonzero(_colour_mask(arr, "red"))
    far = (xs - cx) ** 2 + (ys - cy) ** 2 > 15 ** 2
    ang = np.degrees(np.arctan2(cy - ys[far], xs[far] - cx))
    assert abs(np.median(ang) - 45.0) < 4.0
    assert not _colour_mask(arr, "green").any() and not _colour_mask(arr, "blue").any()
    # A batch of real-looking images, uint8 and grayscale inputs.
    imgs = (torch.rand(6, 1, 40, 40) * 255).to(torch.uint8)
    p = pose_arrow_grid(imgs, torch.rand(6) * 360, torch.rand(6) * 360, torch.rand(6) * 360,
                        tmp_path / "grid.png")
    _check_png(p, 400, 150)
    with pytest.raises(ValueError, match=r"\(N, 3, H, W\)"):
        pose_arrow_grid(torch.zeros(3, 8, 8), [0.0], [0.0], [0.0], tmp_path / "x.png")
    with pytest.raises(ValueError, match="length 2"):
        pose_arrow_grid(torch.zeros(2, 3, 8, 8), [0.0], [0.0, 1.0], [0.0, 1.0], tmp_path / "x.png")


def test_polar_prediction_plot(tmp_path):
    rng = np.random.default_rng(0)
    t = rng.uniform(0, 360, 200)
    preds = {"gsGB": t + rng.normal(0, 30, 200), "MKL-F": t + rng.normal(0, 5, 200)}
    p = polar_prediction_plot(t, preds, tmp_path / "polar.png", title="synthetic")
    arr = _check_png(p, 600, 300)
    blue = (np.abs(arr - [31, 119, 180]).sum(-1) < 60).sum()  # gsGB: tab:blue
    green = (np.abs(arr - [44, 160, 44]).sum(-1) < 60).sum()  # MKL-F: tab:green
    assert blue > 100 and green > 100
    with pytest.raises(ValueError, match="length 200"):
        polar_prediction_plot(t, {"MKR": t[:5]}, tmp_path / "x.png")
    with pytest.raises(TypeError, match="dict"):
        polar_prediction_plot(t, [t], tmp_path / "x.png")


def test_sweep_markers_on_curve(tmp_path):
    eta = np.linspace(0, 1, 11)
    acc = 60.0 + 20.0 * eta  # a straight line, so the interpolation is exact
    pos = sweep_marker_positions(eta, acc, {"MKL-F": 0.35, "MKL-M": (0.5, 99.0)})
    assert pos["MKL-F"] == pytest.approx((0.35, 67.0))
    assert pos["MKL-M"] == pytest.approx((0.5, 70.0))  # snapped onto the curve
    assert sweep_marker_positions(eta, acc, {"M": (0.5, 99.0)}, snap=False)["M"] == (0.5, 99.0)

    # In the picture: the marker's centre lies on the black curve.
    p = weight_sweep_plot(eta, acc, {"MKL-F": 0.35}, tmp_path / "sweep.png", legend=False)
    arr = _check_png(p, 400, 300)
    marker = np.abs(arr - [44, 160, 44]).sum(-1) < 40  # MKL-F: tab:green
    ys, xs = np.nonzero(marker)
    assert ys.size > 30
    my, mx = ys.mean(), xs.mean()
    black = (arr < 60).all(-1)
    # Just outside the marker, left and right, the curve passes within a few px of its row
    # (extrapolated along the line's slope).
    rad = (xs.max() - xs.min()) / 2 + 4
    rows_l = np.nonzero(black[:, int(mx - rad)])[0]
    rows_r = np.nonzero(black[:, int(mx + rad)])[0]
    slope = (np.nonzero(black[:, int(mx + 3 * rad)])[0], np.nonzero(black[:, int(mx - 3 * rad)])[0])
    assert rows_l.size and rows_r.size and slope[0].size and slope[1].size
    mid = (rows_l[np.argmin(np.abs(rows_l - my))] + rows_r[np.argmin(np.abs(rows_r - my))]) / 2
    assert abs(mid - my) < 3.0
    # Two methods at nearly the same η_rgb (the default set's MKL-F and MKL-learned, 0.70 and
    # 0.69): the first stays visible around the second instead of hidden under it.
    p = weight_sweep_plot(eta, acc, {"MKL-F": 0.70, "MKL-learned": 0.69}, tmp_path / "both.png", legend=False)
    arr = _check_png(p, 400, 300)
    green = np.abs(arr - [44, 160, 44]).sum(-1) < 40  # MKL-F
    purple = np.abs(arr - [148, 103, 189]).sum(-1) < 40  # MKL-learned: tab:purple
    assert purple.sum() > 30 and green.sum() > 30
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        weight_sweep_plot(eta, acc, {"F": 1.5}, tmp_path / "x.png")
    with pytest.raises(ValueError, match="shape"):
        weight_sweep_plot(eta, acc[:3], {}, tmp_path / "x.png")


def test_learning_curve_plot(tmp_path):
    steps = np.arange(30)
    hist = {"loss": list(np.exp(-steps / 5.0) + 0.1),
            "weights": [[0.5 + 0.01 * s, 0.5 - 0.01 * s] for s in steps]}
    _check_png(learning_curve_plot(hist, tmp_path / "learn.png"), 500, 250)
    _check_png(learning_curve_plot({"loss": [3.0, 2.0, 1.0]}, tmp_path / "loss.png"), 250, 200)
    with pytest.raises(ValueError, match="loss"):
        learning_curve_plot({}, tmp_path / "x.png")


# --------------------------------------------------------------------------------------------
# TensorBoard
# --------------------------------------------------------------------------------------------
def _accumulator(log_dir):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ea = EventAccumulator(str(log_dir), size_guidance={"scalars": 0, "images": 0, "tensors": 0})
    ea.Reload()
    return ea


def test_tensorboard_scalars_images_hparams(tmp_path):
    from tensorboard.plugins.hparams import plugin_data_pb2

    m = _metrics()
    fig_path = weight_sweep_plot([0, 0.5, 1], [60, 80, 70], {"MKL-F": 0.5}, tmp_path / "s.png")
    hist = {"loss": [1.0, 0.5, 0.25], "weights": [[0.5, 0.5], [0.6, 0.4], [0.7, 0.3]]}
    log_dir = tmp_path / "tb"
    with TensorBoardLogger(log_dir) as tb:
        tb.log_metrics(m, step=0, per_category=True, scalars=True)
        tb.log_learning(hist, "mkl_learned/apple")
        tb.log_figure("figures/sweep", fig_path)
        from matplotlib.figure import Figure

        fig = Figure(figsize=(2, 1.5))
        fig.add_subplot(1, 1, 1).plot([0, 1], [1, 0])
        tb.log_figure("figures/inline", fig, step=3)
        tb.log_hparams({"weighting": "fixed", "eta_rgb": 0.25, "gb_points": 45, "tags": [1, 2]},
                       {"accuracy/median": 81.5})

    ea = _accumulator(log_dir)
    tags = ea.Tags()
    s = m["methods"]["MKL-M"]
    for stat, key in (("median", "median"), ("mean", "mean"), ("std", "std_over_categories")):
        (ev,) = ea.Scalars(f"metrics/MKL-M/{stat}")
        assert ev.value == pytest.approx(s[key]) and ev.step == 0
    assert ea.Scalars("metrics/MKR/symmetry_aware_mean")[0].value == pytest.approx(55.25 + 2)
    assert ea.Scalars("per_category/gsGB/bowl")[0].value == pytest.approx(35.0 + 7 + 2)
    loss = ea.Scalars("mkl_learned/apple/loss")
    assert [e.step for e in loss] == [0, 1, 2]
    assert [e.value for e in loss] == pytest.approx([1.0, 0.5, 0.25])
    assert [e.value for e in ea.Scalars("mkl_learned/apple/eta_rgb")] == pytest.approx([0.5, 0.6, 0.7])
    assert "mkl_learned/apple/eta_depth" not in tags["scalars"]  # 1 - eta_rgb, a mirror image

    assert "figures/sweep" in tags["images"] and "figures/inline" in tags["images"]
    (im,) = ea.Images("figures/sweep")
    w, h = Image.open(fig_path).size
    assert (im.width, im.height) == (w, h)
    (im2,) = ea.Images("figures/inline")
    assert im2.step == 3 and (im2.width, im2.height) == (200, 150)

    # hparams plugin: the session start holds our values, the experiment lists the metric.
    content = ea.PluginTagToContent("hparams")
    assert set(content) >= {"_hparams_/experiment", "_hparams_/session_start_info"}
    start = plugin_data_pb2.HParamsPluginData.FromString(content["_hparams_/session_start_info"])
    hp = start.session_start_info.hparams
    assert hp["weighting"].string_value == "fixed"
    assert hp["eta_rgb"].number_value == pytest.approx(0.25)
    assert hp["gb_points"].number_value == 45
    assert hp["tags"].string_value == "[1, 2]"
    exp = plugin_data_pb2.HParamsPluginData.FromString(content["_hparams_/experiment"])
    assert [mi.name.tag for mi in exp.experiment.metric_infos] == ["accuracy/median"]
    assert ea.Scalars("accuracy/median")[0].value == pytest.approx(81.5)
    (txt,) = ea.Tensors("headline/1_results/text_summary")
    table_md = txt.tensor_proto.string_val[0].decode()
    assert "| MKL-M (RGB+D) | 70.12 | 61.50 | 4.00 |" in table_md
    # Everything went into one run folder (no sub-run as SummaryWriter.add_hparams makes).
    assert [d for d in os.listdir(log_dir) if (log_dir / d).is_dir()] == []


def test_tensorboard_hparams_from_metrics_json(tmp_path):
    from tensorboard.plugins.hparams import plugin_data_pb2

    with TensorBoardLogger(tmp_path) as tb:
        flat = tb.log_hparams({"weighting": "M"}, _metrics())
    assert flat["hparam/MKL-F/median"] == pytest.approx(50.125 + 15)
    ea = _accumulator(tmp_path)
    exp = plugin_data_pb2.HParamsPluginData.FromString(
        ea.PluginTagToContent("hparams")["_hparams_/experiment"])
    names = {mi.name.tag for mi in exp.experiment.metric_infos}
    assert {"hparam/MKL-F/median", "hparam/dHOG/std"} <= names
    assert ea.Scalars("hparam/MKL-F/median")[0].value == pytest.approx(65.125)
    with pytest.raises(TypeError, match="number"):
        TensorBoardLogger(tmp_path / "b").log_hparams({"a": 1}, {"acc": "high"})


def test_tensorboard_hparams_of_two_differing_runs_have_the_same_columns(tmp_path):
    # The HParams dashboard takes its columns (names and types) from the first run it reads:
    # two runs that differ in settings, methods included, must log the same keys, each of one type.
    from pathlib import Path

    from tensorboard.plugins.hparams import plugin_data_pb2

    from rgbdpose.config import load_config
    from rgbdpose.experiment.reporting import hparams, metric_columns

    default = Path(__file__).resolve().parents[1] / "configs" / "default.yaml"
    overrides = {"a": [], "b": ["methods=[mkr]", "embedding.gb_dim=auto", "embedding.dhog_pose_prior=null",
                              "kernels.normalize=none", "kernels.set_kernel=rff", "seed=3"]}
    logged = {"a": {"hparam/MKR/mean": 60.0, "hparam/gsGB/mean": 70.0}, "b": {"hparam/MKR/mean": 61.0}}
    sessions, experiments, metric_names = {}, {}, {}
    for name, over in overrides.items():
        with TensorBoardLogger(tmp_path / name / "tb") as tb:
            tb.log_hparams(hparams(load_config(default, over)), logged[name], columns=metric_columns())
        acc = _accumulator(tmp_path / name / "tb")
        content = acc.PluginTagToContent("hparams")
        parse = plugin_data_pb2.HParamsPluginData.FromString
        sessions[name] = dict(parse(content["_hparams_/session_start_info"]).session_start_info.hparams)
        exp = parse(content["_hparams_/experiment"]).experiment
        experiments[name] = [(h.name, h.type) for h in exp.hparam_infos]
        metric_names[name] = [m.name.tag for m in exp.metric_infos]
        assert set(acc.Tags()["scalars"]) == set(logged[name])  # only the metrics it has are written
    # the same metric columns in both, though run b has no gsGB: every registry method's mean is one
    assert metric_names["a"] == metric_names["b"] and {"hparam/gsGB/mean", "hparam/MKL-F/minus_gsGB"} <= set(metric_names["a"])
    a, b = sessions["a"], sessions["b"]
    assert set(a) == set(b) and {"methods", "normalize", "gb_dim", "set_kernel", "seed"} <= set(a)
    assert {k: a[k].WhichOneof("kind") for k in a} == {k: b[k].WhichOneof("kind") for k in b}
    assert experiments["a"] == experiments["b"]
    # numbers where the setting is one (auto is 0), a bool where it is one (null follows pose_prior)
    assert (a["gb_dim"].number_value, b["gb_dim"].number_value, a["dhog_dim"].number_value) == (100, 0, 75)
    assert (a["dhog_pose_prior"].bool_value, b["dhog_pose_prior"].bool_value) == (False, True)
    assert {h: t for h, t in experiments["a"] if h in ("gb_dim", "dhog_dim", "alpha", "seed", "dhog_pose_prior")} == {
        "gb_dim": 3, "dhog_dim": 3, "alpha": 3, "seed": 3, "dhog_pose_prior": 2}  # DATA_TYPE_FLOAT64, DATA_TYPE_BOOL
    assert (a["methods"].string_value, b["methods"].string_value) == ("dhog,gsgb,mkr,mkl-f,mkl-m,mkl-learned,mkl-select", "mkr")
    assert (a["seed"].number_value, b["seed"].number_value) == (0, 3)


def test_tensorboard_metrics_are_text_not_one_point_scalars_by_default(tmp_path):
    # A number logged once is a one-point card in the Scalars tab: by default the table goes
    # to the Text tab and no scalar is written.
    with TensorBoardLogger(tmp_path) as tb:
        flat = tb.log_metrics(_metrics(), per_category=True)
    ea = _accumulator(tmp_path)
    assert flat["metrics/MKL-M/median"] == pytest.approx(50.125 + 20)
    assert ea.Tags()["scalars"] == []
    assert "headline/1_results/text_summary" in ea.Tags()["tensors"]
    (txt,) = ea.Tensors("headline/2_accuracy_per_category/text_summary")
    assert txt.tensor_proto.string_val[0].decode().startswith("| category |")


def test_tensorboard_learning_logs_every_learned_hyperparameter_as_a_curve(tmp_path):
    # learned MKL's history: per step loss, weights (eta), alpha (lambda), scales [rgb, depth], lr;
    # per evaluation of the visual-scale search: rgb_scale, loss, grad_u.
    hist = {"loss": [1.0, 0.5, 0.25, 0.2], "weights": [[0.5, 0.5], [0.6, 0.4], [0.7, 0.3], [0.7, 0.3]],
            "alpha": [0.1, 0.05, 0.02, 0.02], "scales": [[2.0, 1.0], [2.0, 1.5], [3.0, 1.25], [3.0, 1.2]],
            "lr": [0.1, 0.1, 0.05, 0.05],
            "rgb_search": [{"rgb_scale": 2.0, "loss": 0.5, "grad_u": -1.0},
                           {"rgb_scale": 3.0, "loss": 0.2, "grad_u": 0.25}]}
    with TensorBoardLogger(tmp_path) as tb:
        tb.log_learning(hist, "MKL-learned/coffee_mug")
        tb.log_learning({"loss": [3.0, 2.0]}, "CNN-RGBD/coffee_mug")  # a loss alone: one curve
    ea = _accumulator(tmp_path)

    def curve(tag):
        ev = ea.Scalars(f"MKL-learned/coffee_mug/{tag}")
        assert [e.step for e in ev] == list(range(len(ev)))
        return [e.value for e in ev]

    assert curve("loss") == pytest.approx(hist["loss"])
    assert curve("eta_rgb") == pytest.approx([0.5, 0.6, 0.7, 0.7])
    # λ and the scales span decades where they run away: log10 curves
    assert curve("log10_alpha") == pytest.approx(np.log10(hist["alpha"]))
    assert curve("log10_rgb_scale") == pytest.approx(np.log10([2.0, 2.0, 3.0, 3.0]))
    assert curve("log10_depth_scale") == pytest.approx(np.log10([1.0, 1.5, 1.25, 1.2]))
    assert curve("lr") == pytest.approx(hist["lr"])  # it changes, so it is a curve
    assert curve("rgb_search/rgb_scale") == pytest.approx([2.0, 3.0])
    assert curve("rgb_search/grad_u") == pytest.approx([-1.0, 0.25])
    assert curve("rgb_search/loss") == pytest.approx([0.5, 0.2])
    assert [t for t in ea.Tags()["scalars"] if t.startswith("CNN-RGBD/")] == ["CNN-RGBD/coffee_mug/loss"]


def _experiment(log_dir):
    from tensorboard.plugins.hparams import plugin_data_pb2

    content = _accumulator(log_dir).PluginTagToContent("hparams")
    return plugin_data_pb2.HParamsPluginData.FromString(content["_hparams_/experiment"]).experiment


def test_tensorboard_hparams_swept_keys_first_and_the_ones_shown(tmp_path):
    # The plugin's backend sorts the hparam columns by (not differs, name) and the dashboard
    # ticks the first five: the swept keys are marked as differing, so they are the ones shown.
    from pathlib import Path

    from tensorboard.plugins.hparams.backend_context import _sort_and_reduce_to_hparams_limit

    from rgbdpose.config import load_config
    from rgbdpose.experiment.reporting import hparam_names, hparams

    default = Path(__file__).resolve().parents[1] / "configs" / "default.yaml"
    cfg = load_config(default, ["kernels.normalize=none", "embedding.n_neighbors=7"])
    swept = ["kernels.normalize", "embedding.n_neighbors", "seed"]
    hp = hparams(cfg, swept)
    assert list(hp)[:3] == ["normalize", "embedding.n_neighbors", "seed"]
    assert (hp["normalize"], hp["embedding.n_neighbors"], hp["seed"]) == ("none", "7", 0)
    assert set(hparams(cfg)) == set(hp) - {"embedding.n_neighbors"}  # the fixed list, not swept: as before
    assert list(hparams(cfg))[:2] == ["methods", "normalize"]
    assert hparam_names(swept) == ["normalize", "embedding.n_neighbors", "seed"]
    with TensorBoardLogger(tmp_path / "a") as tb:
        tb.log_hparams(hp, {"hparam/MKR/mean": 60.0}, differs=hparam_names(swept))
    exp = _experiment(tmp_path / "a")
    assert [h.name for h in exp.hparam_infos][:3] == ["normalize", "embedding.n_neighbors", "seed"]
    assert {h.name for h in exp.hparam_infos if h.differs} == set(hparam_names(swept))
    _sort_and_reduce_to_hparams_limit(exp)  # what the dashboard receives, in its order
    shown = [h.name for h in exp.hparam_infos][:5]
    assert set(hparam_names(swept)) <= set(shown) and shown[:3] == sorted(hparam_names(swept))
    # without a sweep: the five first by name, as TensorBoard always did
    with TensorBoardLogger(tmp_path / "b") as tb:
        tb.log_hparams(hparams(cfg), {"hparam/MKR/mean": 60.0})
    exp = _experiment(tmp_path / "b")
    assert not any(h.differs for h in exp.hparam_infos)
    with pytest.raises(ValueError, match="differs"):
        TensorBoardLogger(tmp_path / "c").log_hparams({"a": 1}, {"m": 1.0}, differs=["b"])


def test_metric_columns_are_those_of_the_given_methods_means_first():
    from rgbdpose.experiment.reporting import metric_columns

    cols = metric_columns(["MKR", "gsGB"])
    assert cols[:4] == ["hparam/gsGB/mean", "hparam/MKR/mean", "hparam/gsGB/median", "hparam/MKR/median"]
    assert {c.split("/")[1] for c in cols} == {"gsGB", "MKR"}
    assert "hparam/MKR/minus_gsGB" in cols and "hparam/gsGB/minus_gsGB" not in cols
    assert "hparam/dHOG/mean" in metric_columns() and len(metric_columns()) > len(cols)  # None: the registry


def test_tensorboard_projector(tmp_path):
    g = torch.Generator().manual_seed(0)
    n = 10
    coords = torch.randn(n, 4, generator=g, dtype=torch.float64)
    labels = [f"pose {i * 36}" for i in range(n)]
    thumbs = torch.rand(n, 3, 20, 30, generator=g)  # not square: padded to 30 x 30
    with TensorBoardLogger(tmp_path) as tb:
        tb.log_embedding(coords, labels, thumbs, tag="laplacian/apple")
        tb.log_embedding(coords.numpy(), [[c, str(i)] for i, c in enumerate(labels)], None,
                         tag="rows", metadata_header=["pose", "index"])
    cfg = (tmp_path / "projector_config.pbtxt").read_text()
    assert "laplacian%2fapple" in cfg.lower() and "sprite.png" in cfg and "single_image_dim" in cfg
    sub = tmp_path / "00000" / "laplacian%2fapple"
    sprite = Image.open(sub / "sprite.png")
    assert sprite.size == (4 * 30, 4 * 30)  # ceil(sqrt(10)) = 4 cells a side
    meta = (sub / "metadata.tsv").read_text().splitlines()
    assert meta == labels
    vals = np.loadtxt(sub / "tensors.tsv", delimiter="\t")
    np.testing.assert_allclose(vals, coords.numpy(), rtol=1e-5, atol=1e-6)
    rows = (tmp_path / "00000" / "rows" / "metadata.tsv").read_text().splitlines()
    assert rows[0] == "pose\tindex" and rows[1] == "pose 0\t0"
    with pytest.raises(ValueError, match="10 labels"):
        TensorBoardLogger(tmp_path / "c").log_embedding(coords, labels[:3])
    with pytest.raises(ValueError, match="thumbnails"):
        TensorBoardLogger(tmp_path / "d").log_embedding(coords, labels, torch.rand(n, 2, 8, 8))


def test_bar_chart_wraps_many_categories(tmp_path):
    m = {"methods": {"MKR": {"median": 1.0, "mean": 1.0, "std_over_categories": 1.0,
                             "per_category": {f"c{i:02d}": {"median": 60.0, "mean": 55.0, "n": 3}
                                              for i in range(30)}}}}
    one = _png(per_category_bar_chart(m, tmp_path / "one.png", per_row=30))
    three = _png(per_category_bar_chart(m, tmp_path / "three.png", per_row=10))
    assert three.shape[0] > 2 * one.shape[0] * 0.8  # three stacked rows are much taller
    assert three.shape[1] < one.shape[1]


def test_a_long_learning_history_is_logged_at_most_max_points_a_curve_with_its_ends(tmp_path):
    from rgbdpose.report.tensorboard import TensorBoardLogger

    n = 1000
    hist = {"loss": [1.0 / (s + 1) for s in range(n)], "weights": [[0.5, 0.5]] * n, "alpha": [0.01] * n}
    with TensorBoardLogger(tmp_path) as tb:
        tb.log_learning(hist, "MKL-learned/duck", max_points=100)
    ev = _accumulator(tmp_path).Scalars("MKL-learned/duck/loss")
    steps = [e.step for e in ev]
    assert steps[0] == 0 and steps[-1] == n - 1 and len(steps) <= 101
    assert [e.value for e in ev] == pytest.approx([hist["loss"][s] for s in steps])
    with pytest.raises(ValueError, match="max_points"):
        TensorBoardLogger(tmp_path / "x").log_learning(hist, "t", max_points=1)
