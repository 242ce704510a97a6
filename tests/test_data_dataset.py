"""Tests for rgbdpose.data.dataset and rgbdpose.data.collate on fixtures written in the real layout."""

import json
import warnings

import numpy as np
import pytest
import torch
from PIL import Image

from rgbdpose.data import DatasetError, DatasetWarning, RGBDObjectDataset, collate, load_symmetry
from rgbdpose.data.collate import letterbox


def write_frame(root, cat, inst, video, frame, *, size=(12, 10), pose=None, loc=(100, 50), mask=True, seed=0,
                depth_mode="I;16"):
    rng = np.random.default_rng(seed)
    h, w = size
    d = root / cat / f"{cat}_{inst}"
    d.mkdir(parents=True, exist_ok=True)
    stem = d / f"{cat}_{inst}_{video}_{frame}"
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    depth = rng.integers(500, 1500, (h, w)).astype(np.uint16)
    depth[0, 0] = 0
    m = np.zeros((h, w), np.uint8)
    m[2:-2, 2:-2] = 255
    Image.fromarray(rgb).save(f"{stem}_crop.png")
    if depth_mode == "I;16":
        Image.fromarray(depth).save(f"{stem}_depthcrop.png")
    else:
        Image.fromarray((depth // 10).astype(np.uint8)).save(f"{stem}_depthcrop.png")
    if mask:
        Image.fromarray(m).save(f"{stem}_maskcrop.png")
    (d / f"{stem.name}_loc.txt").write_text(f"{loc[0]},{loc[1]}")
    if pose is not None:
        (d / f"{stem.name}_pose.txt").write_text(f"{pose}\n")
    return stem, rgb, depth, m


@pytest.fixture
def good_root(tmp_path):
    root = tmp_path / "rgbd-dataset"
    truth = {}
    for video in (1, 2, 4):
        for j, frame in enumerate((1, 2, 6, 11)):
            pose = None if frame == 2 else (video * 100 + 5.0 * j) % 360 + 0.5
            stem, rgb, depth, m = write_frame(root, "coffee_mug", 1, video, frame, pose=pose, seed=video * 10 + frame)
            truth[str(stem)] = (rgb, depth, m, pose)
        write_frame(root, "ball", 2, video, 1, pose=370.0, seed=99 + video, loc=(7, 8))
    (root / "coffee_mug" / "coffee_mug_1" / "README.txt").write_text("not a frame")
    return root, truth


def test_reads_samples_and_parses_underscore_categories(good_root):
    root, truth = good_root
    ds = RGBDObjectDataset(root)
    assert ds.categories == ["ball", "coffee_mug"]
    # videos (1, 4): coffee_mug 3 annotated frames per video + ball 1 per video.
    assert len(ds) == 8
    assert ds.n_skipped_no_pose == 2 and ds.n_skipped_bad == 0
    mugs = [i for i, r in enumerate(ds.records) if r.category == "coffee_mug"]
    assert {ds.records[i].instance for i in mugs} == {"coffee_mug_1"}
    for i in mugs:
        s = ds[i]
        rgb, depth, m, pose = truth[s["path"]]
        assert s["rgb"].dtype == torch.float32 and s["rgb"].shape == (3, 12, 10)
        np.testing.assert_allclose(s["rgb"].numpy().transpose(1, 2, 0), rgb / 255.0, atol=1e-7)
        assert s["depth"].dtype == torch.float32 and s["depth"].shape == (1, 12, 10)
        np.testing.assert_allclose(s["depth"][0].numpy(), depth / 1000.0, rtol=1e-6)
        assert s["depth"][0, 0, 0] == 0
        assert s["mask"].dtype == torch.bool and torch.equal(s["mask"][0], torch.from_numpy(m > 0))
        assert s["pose"] == pytest.approx(pose)
        assert s["category"] == "coffee_mug" and s["video"] in (1, 4) and s["frame"] in (1, 6, 11)
        assert s["loc"] == (100, 50)
    ball = ds[[i for i, r in enumerate(ds.records) if r.category == "ball"][0]]
    assert ball["pose"] == pytest.approx(10.0)  # 370 wraps into [0, 360)
    assert ball["loc"] == (7, 8) and ball["instance"] == "ball_2"


def test_filters_videos_categories_frame_step(good_root):
    root, _ = good_root
    ds = RGBDObjectDataset(root, categories=["coffee_mug"], videos=(2,), frame_step=2)
    assert [r.frame for r in ds.records] == [1, 11]  # annotated 1, 6, 11 -> every 2nd
    ds = RGBDObjectDataset(root, categories=["coffee_mug"], videos=(1,), require_pose=False)
    assert [r.frame for r in ds.records] == [1, 2, 6, 11] and np.isnan(ds.records[1].pose)
    with pytest.raises(DatasetError, match="no category folder"):
        RGBDObjectDataset(root, categories=["teapot"])
    with pytest.raises(ValueError, match="frame_step"):
        RGBDObjectDataset(root, frame_step=0)


def test_missing_mask_uses_depth_and_warns_once(tmp_path):
    root = tmp_path / "r"
    for frame in (1, 6):
        write_frame(root, "food_bag", 1, 1, frame, pose=1.0, mask=False, seed=frame)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        ds = RGBDObjectDataset(root)
        samples = [ds[0], ds[1]]
    msgs = [str(w.message) for w in rec if issubclass(w.category, DatasetWarning)]
    assert len(msgs) == 1 and "maskcrop.png" in msgs[0]
    for s in samples:
        assert torch.equal(s["mask"], s["depth"] > 0)
        assert not s["mask"][0, 0, 0]


def test_root_without_frames(tmp_path):
    (tmp_path / "empty" / "cat").mkdir(parents=True)
    with pytest.raises(DatasetError, match="no matching frames") as e:
        RGBDObjectDataset(tmp_path / "empty")
    assert str(tmp_path / "empty") in str(e.value)
    with pytest.raises(DatasetError, match="not a directory"):
        RGBDObjectDataset(tmp_path / "nope")


def _corrupt(stem):
    p = f"{stem}_crop.png"
    data = open(p, "rb").read()
    open(p, "wb").write(data[: len(data) // 2])  # truncated
    return p


def _garbage(stem):
    p = f"{stem}_depthcrop.png"
    open(p, "wb").write(b"\x89PNG\r\n\x1a\n" + b"garbage" * 20)
    return p


def _size_mismatch(stem):
    p = f"{stem}_depthcrop.png"
    Image.fromarray(np.full((5, 5), 800, np.uint16)).save(p)
    return p


# (how to break a frame, when it is detected, message fragment)
LOAD_ERRORS = [
    (_corrupt, "corrupt or truncated"),
    (_garbage, "corrupt or truncated"),
    (_size_mismatch, "does not match"),
]


@pytest.mark.parametrize("breaker,msg", LOAD_ERRORS, ids=["truncated", "garbage", "size"])
def test_decode_errors_name_the_file(tmp_path, breaker, msg):
    root = tmp_path / "r"
    write_frame(root, "coffee_mug", 1, 1, 1, pose=3.0)
    stem, *_ = write_frame(root, "coffee_mug", 1, 1, 6, pose=4.0)
    bad = breaker(stem)
    ds = RGBDObjectDataset(root)
    ds[0]
    with pytest.raises(DatasetError, match=msg) as e:
        ds[1]
    assert bad in str(e.value)
    ds = RGBDObjectDataset(root, skip_bad=True)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        assert ds.validate(progress=False) == 1
    msgs = [str(w.message) for w in rec]
    assert sum("skipping bad frame" in m and bad in m for m in msgs) == 1 and any("dropped 1" in m for m in msgs)
    assert len(ds) == 1 and ds.n_skipped_bad == 1 and ds.records[0].frame == 1


def test_8bit_depth_is_rejected(tmp_path):
    root = tmp_path / "r"
    stem, *_ = write_frame(root, "cap", 1, 1, 1, pose=3.0, depth_mode="L")
    with pytest.raises(DatasetError, match="16-bit") as e:
        RGBDObjectDataset(root)[0]
    assert f"{stem}_depthcrop.png" in str(e.value) and "8-bit" in str(e.value)


@pytest.mark.parametrize("what", ["pose", "loc", "name", "missing_depth"])
def test_index_errors_name_the_file_and_skip_bad_counts(tmp_path, what):
    root = tmp_path / "r"
    write_frame(root, "coffee_mug", 1, 1, 1, pose=3.0)
    stem, *_ = write_frame(root, "coffee_mug", 1, 1, 6, pose=4.0)
    d = stem.parent
    if what == "pose":
        bad = f"{stem}_pose.txt"
        open(bad, "w").write("forty five\n")
        msg = "yaw angle"
    elif what == "loc":
        bad = f"{stem}_loc.txt"
        open(bad, "w").write("12;x\n")
        msg = "'x,y'"
    elif what == "name":
        bad = str(d / "coffee_mug_1_1_x_crop.png")
        Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(bad)
        msg = "malformed file name"
    else:
        bad = f"{stem}_depthcrop.png"
        (d / f"{stem.name}_depthcrop.png").unlink()
        msg = "missing"
    with pytest.raises(DatasetError, match=msg) as e:
        RGBDObjectDataset(root)
    assert bad in str(e.value)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        ds = RGBDObjectDataset(root, skip_bad=True)
    lines = [str(w.message) for w in rec if issubclass(w.category, DatasetWarning)]
    assert sum("skipping bad frame" in m and bad in m for m in lines) == 1
    assert any("skipped 1 bad frame" in m for m in lines)
    assert ds.n_skipped_bad == 1
    assert len(ds) == (2 if what == "name" else 1)


def test_load_symmetry(tmp_path):
    assert load_symmetry(tmp_path) == {}
    (tmp_path / "symmetry.json").write_text(json.dumps({"ball": 0, "food_box": 2, "mug": 1}))
    assert load_symmetry(tmp_path) == {"ball": 0, "food_box": 2, "mug": 1}
    (tmp_path / "symmetry.json").write_text(json.dumps({"ball": "round"}))
    with pytest.raises(DatasetError, match="symmetry.json"):
        load_symmetry(tmp_path)


# ---------------------------------------------------------------- collate
def _sample(h, w, seed, pose=1.0):
    g = torch.Generator().manual_seed(seed)
    depth = torch.rand(1, h, w, generator=g) + 0.5
    depth[depth < 0.7] = 0
    return {"rgb": torch.rand(3, h, w, generator=g), "depth": depth, "mask": depth > 0.9, "pose": pose,
            "category": "c", "instance": "c_1", "video": 1, "frame": seed, "loc": (3, 4), "path": f"p{seed}"}


def test_collate_letterbox_shapes_and_padding():
    b = collate([_sample(40, 20, 0, 10.0), _sample(30, 60, 1, 350.5)], size=(32, 32))
    assert b["rgb"].shape == (2, 3, 32, 32) and b["depth"].shape == (2, 1, 32, 32)
    assert b["mask"].shape == (2, 1, 32, 32) and b["mask"].dtype == torch.bool
    assert b["pose"].dtype == torch.float64 and b["pose"].tolist() == [10.0, 350.5]
    assert b["frame"].tolist() == [0, 1] and b["video"].dtype == torch.int64
    assert b["category"] == ["c", "c"] and b["path"] == ["p0", "p1"]
    # 40x20 -> 32x16 centred: columns 0..7 and 24..31 are padding.
    assert b["scale"][0].item() == pytest.approx(0.8) and b["offset"][0].tolist() == [8, 0]
    assert (b["rgb"][0, :, :, :8] == 0).all() and (b["depth"][0, :, :, 24:] == 0).all()
    assert not b["mask"][0, :, :, :8].any()
    # 30x60 -> 16x32 centred vertically.
    assert b["offset"][1].tolist() == [0, 8]
    assert (b["depth"][1, :, :8] == 0).all() and (b["depth"][1, :, 24:] == 0).all()


def test_collate_nearest_keeps_holes_and_values():
    s = _sample(37, 23, 3)
    b = collate([s], size=(64, 50))
    d, m = b["depth"][0], b["mask"][0]
    vals = set(np.unique(s["depth"].numpy()).tolist())
    assert set(np.unique(d.numpy()).tolist()) <= vals  # no new (blended) depths
    # Known answer for nearest-exact: output pixel i samples floor((i + 0.5) / s) of the source.
    sc, (ox, oy) = b["scale"][0].item(), b["offset"][0].tolist()
    nh, nw = 64, round(23 * sc)
    src_r = np.minimum(np.floor((np.arange(nh) + 0.5) * 37 / nh).astype(int), 36)
    src_c = np.minimum(np.floor((np.arange(nw) + 0.5) * 23 / nw).astype(int), 22)
    expect = s["depth"][0].numpy()[np.ix_(src_r, src_c)]
    np.testing.assert_array_equal(d[0, oy:oy + nh, ox:ox + nw].numpy(), expect)
    np.testing.assert_array_equal(m[0, oy:oy + nh, ox:ox + nw].numpy(), s["mask"][0].numpy()[np.ix_(src_r, src_c)])


def test_collate_rgb_matches_pil_antialiased_bilinear():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (90, 60, 3), dtype=np.uint8)
    s = _sample(90, 60, 0)
    s["rgb"] = torch.from_numpy(img.transpose(2, 0, 1).copy()).float() / 255
    r, *_ = letterbox(s["rgb"], s["depth"], s["mask"], (30, 20))
    ref = np.asarray(Image.fromarray(img).resize((20, 30), Image.BILINEAR)).astype(np.float64) / 255
    err = np.abs(r.numpy().transpose(1, 2, 0) - ref)
    assert err.max() < 3 / 255 and err.mean() < 1 / 255


def test_collate_size_none_and_bad_input():
    b = collate([_sample(8, 9, 0), _sample(8, 9, 1)], size=None)
    assert b["rgb"].shape == (2, 3, 8, 9) and torch.equal(b["depth"][1], _sample(8, 9, 1)["depth"])
    with pytest.raises(ValueError, match="equal crop sizes"):
        collate([_sample(8, 9, 0), _sample(9, 9, 1)], size=None)
    with pytest.raises(ValueError, match="non-empty"):
        collate([])
    bad = _sample(8, 9, 0)
    bad["depth"] = bad["depth"][:, :4]
    with pytest.raises(ValueError, match=r"expected depth and mask of shape \(1, 8, 9\)"):
        collate([bad])
    with pytest.raises(TypeError, match="size must be"):
        collate([_sample(8, 9, 0)], size="big")
