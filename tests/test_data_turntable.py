"""Tests for the embedded turntable renderer (rgbdpose.data.turntable / scene / sensor) on tiny sets."""

import dataclasses
import filecmp
import json
import math
import os

import numpy as np
import pytest
from PIL import Image
from scipy.spatial import cKDTree

from rgbdpose.data import RGBDObjectDataset, TurntableSettings, ensure_turntable, load_symmetry, write_contact_sheet
from rgbdpose.data import turntable as tt
from rgbdpose.data.scene import render_plane_depth
from rgbdpose.data.sensor import SensorNoise, blob_hole_mask, linearize_depth_buffer

TINY = TurntableSettings(categories=("coffee_mug", "toy_truck"), instances_per_category=1, views_per_video=6, seed=3)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    cache = tmp_path_factory.mktemp("cache")
    root = ensure_turntable(cache, TINY, workers=1, progress=False)
    return cache, root


def _files(root):
    return sorted(os.path.relpath(os.path.join(d, f), root) for d, _, fs in os.walk(root) for f in fs)


def test_layout_symmetry_and_reader(tiny):
    _, root = tiny
    assert root.name == "rgbd-dataset" and root.parent.name == f"turntable-{TINY.key()}"
    assert load_symmetry(root) == {"coffee_mug": 1, "toy_truck": 1}
    ds = RGBDObjectDataset(root, videos=(1, 2, 4))
    assert len(ds) == 2 * 3 * 6 and ds.categories == ["coffee_mug", "toy_truck"]
    assert ds.n_skipped_no_pose == 0
    assert sorted({r.frame for r in ds.records}) == [1, 6, 11, 16, 21, 26]
    s = ds[0]
    h, w = s["rgb"].shape[1:]
    assert 40 <= h <= 250 and 40 <= w <= 250
    x, y = s["loc"]
    assert 1 <= x and x + w - 1 <= 640 and 1 <= y and y + h - 1 <= 480
    assert s["mask"].float().mean() > 0.2 and s["rgb"].mean() > 0.1  # not black, object present
    dep = s["depth"][s["mask"]]
    assert (dep > 0).float().mean() > 0.8 and 0.6 < dep[dep > 0].median() < 1.2
    # the mask does not touch the crop border (margin around the object)
    m = s["mask"][0]
    assert not m[0].any() and not m[-1].any() and not m[:, 0].any() and not m[:, -1].any()


def test_same_seed_same_bytes_and_cache(tiny, tmp_path, monkeypatch):
    cache, root = tiny
    other = tt.render_turntable(tmp_path / "again", TINY, workers=2, progress=False)
    files = _files(root)
    assert files == _files(other) and len(files) == 2 * 3 * 6 * 5 + 2
    match, mismatch, errors = filecmp.cmpfiles(root, other, files, shallow=False)
    assert not mismatch and not errors
    # a different seed changes the bytes
    diff = tt.render_turntable(tmp_path / "seed4", dataclasses.replace(TINY, seed=4, categories=("coffee_mug",)),
                               workers=1, progress=False)
    f = "coffee_mug/coffee_mug_1/coffee_mug_1_1_1_crop.png"
    assert not filecmp.cmp(root / f, diff / f, shallow=False)
    # the second call renders nothing
    monkeypatch.setattr(tt, "render_turntable", lambda *a, **k: pytest.fail("re-rendered a cached set"))
    assert ensure_turntable(cache, TINY, workers=1, progress=False) == root
    assert TINY.key() != dataclasses.replace(TINY, hole_rate=0.1).key()


def test_depth_buffer_formula_known_values():
    near, far = 0.1, 4.0
    assert linearize_depth_buffer(np.array([0.0]), near, far)[0] == pytest.approx(near)
    assert linearize_depth_buffer(np.array([1.0]), near, far)[0] == pytest.approx(far)
    # invert the OpenGL mapping zbuf = (1/near - 1/z) / (1/near - 1/far) for z = 1 m
    zb = (1 / near - 1) / (1 / near - 1 / far)
    assert linearize_depth_buffer(np.array([zb]), near, far)[0] == pytest.approx(1.0)


@pytest.mark.parametrize("distance", [0.6, 1.0, 1.6])
def test_plane_depth_matches_geometry_within_noise(distance):
    noise = SensorNoise(hole_rate=0.0)
    depth, clean = render_plane_depth(distance, (48, 64), noise, seed=1)
    # clean depth is along the optical axis: constant over a fronto-parallel plane (the ray length is not)
    np.testing.assert_allclose(clean, distance, atol=2e-4)
    assert (depth > 0).all()
    z_mm = depth.astype(np.float64)
    sigma_noise = noise.noise_coef * distance**2 * 1000
    step = distance**2 / (noise.baseline_m * noise.focal_px * noise.disparity_subpixel) * 1000
    sigma = math.sqrt(sigma_noise**2 + step**2 / 12 + 1 / 12)
    n = z_mm.size
    assert abs(z_mm.mean() - distance * 1000) < 4 * sigma / math.sqrt(n) + step / 2
    assert 0.8 * sigma < z_mm.std() < 1.25 * sigma


@pytest.mark.parametrize("rate", [0.0, 0.05, 0.2])
def test_hole_rate_matches_setting(rate):
    depth, _ = render_plane_depth(1.0, (64, 64), SensorNoise(hole_rate=rate), seed=2)
    assert abs((depth == 0).mean() - rate) < 0.005
    # blobs, not salt-and-pepper: most holes have a hole neighbour
    holes = blob_hole_mask((80, 80), 0.1, 2.5, np.random.default_rng(0))
    nb = np.zeros_like(holes)
    nb[1:] |= holes[:-1]; nb[:-1] |= holes[1:]; nb[:, 1:] |= holes[:, :-1]; nb[:, :-1] |= holes[:, 1:]
    assert (holes & nb).sum() > 0.8 * holes.sum()


def _object_cloud(root, settings, category, video):
    """Masked depth of every frame of a video, back-projected and turned into the pose-label frame."""
    pts = []
    name = f"{category}_1"
    cam = settings.camera(category, 1, video)
    R, t = cam.R, cam.t
    for frame, pose in settings.poses(category, 1, video):
        stem = root / category / name / f"{name}_{video}_{frame}"
        d = np.asarray(Image.open(f"{stem}_depthcrop.png")).astype(np.float64) / 1000
        m = np.asarray(Image.open(f"{stem}_maskcrop.png")) > 0
        label = float(open(f"{stem}_pose.txt").read())
        assert label == pytest.approx(pose, abs=1e-3)
        x0, y0 = map(int, open(f"{stem}_loc.txt").read().split(","))
        v, u = np.nonzero(m & (d > 0))
        z = d[v, u]
        # Bo's depthtocloud.m: u_full = u + x_loc - 1 with 1-based u
        uf, vf = u + 1 + x0 - 1, v + 1 + y0 - 1
        pc = np.stack([(uf - cam.cx) * z / cam.f, (vf - cam.cy) * z / cam.f, z], 1)
        pw = (pc - t) @ R  # camera -> world
        a = -math.radians(label)
        rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
        pts.append(pw @ rz.T)
    return np.concatenate(pts)


def _chamfer(a, b):
    """Symmetric 99th-percentile nearest-neighbour distance (sensitive to a misplaced handle)."""
    return max(np.quantile(cKDTree(b).query(a)[0], 0.99), np.quantile(cKDTree(a).query(b)[0], 0.99))


@pytest.mark.parametrize("category", ["coffee_mug", "toy_truck"])
def test_pose_labels_consistent_across_videos(tiny, category):
    _, root = tiny
    # labels: each video starts at its own angle and steps 360/N; same reference in every video
    starts = [TINY.poses(category, 1, v)[0][1] for v in TINY.videos]
    assert len(set(round(s, 3) for s in starts)) == 3
    clouds = {v: _object_cloud(root, TINY, category, v) for v in (1, 2, 4)}
    for v in (2, 4):
        good = _chamfer(clouds[1], clouds[v])
        a = math.radians(90)
        rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
        wrong = _chamfer(clouds[1], clouds[v] @ rz.T)
        assert good < 0.008, good  # same object surface within a few mm of sensor noise
        assert wrong > 2 * good, (good, wrong)


def test_contact_sheet(tiny, tmp_path):
    _, root = tiny
    p = write_contact_sheet(root, tmp_path / "sheet.png")
    im = np.asarray(Image.open(p))
    assert im.ndim == 3 and im.shape[0] >= 2 * 100 and im.std() > 10


def test_settings_validation():
    with pytest.raises(ValueError, match="categories"):
        TurntableSettings(categories=("unicorn",))
    with pytest.raises(ValueError, match="hole_rate"):
        TurntableSettings(hole_rate=1.5)
    with pytest.raises(ValueError, match="pair up"):
        TurntableSettings(videos=(1, 2))
    with pytest.raises(TypeError, match="TurntableSettings"):
        ensure_turntable("/tmp/x", settings={"seed": 1})
    assert len(TurntableSettings().categories) >= 10
    sym = json.loads(json.dumps({c: 1 for c in TurntableSettings().categories}))
    assert len(sym) >= 10
