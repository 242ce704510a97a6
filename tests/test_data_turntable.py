"""Tests for the embedded turntable renderer (rgbdpose.data.turntable, its settings, scene and sensors) on tiny sets."""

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
from rgbdpose.data.colour_camera import (
    KinectRGB,
    _motion_kernel,
    bayer_mosaic,
    blur_rgb,
    degrade_rgb,
    demosaic_bilinear,
    linear_to_srgb,
    shot_read_noise,
    srgb_to_linear,
)
from rgbdpose.data.occluders import Occluders
from rgbdpose.data.scene import render_plane_depth
from rgbdpose.data.sensor import SensorNoise, blob_hole_mask, discontinuity_mask, linearize_depth_buffer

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


@pytest.mark.parametrize("shape", [(1, 1), (2, 5), (37, 29), (96, 80)])
def test_discontinuity_mask_equals_scipys_3x3_filters(shape):
    """The sliced 3x3 extrema against ndimage's maximum/minimum filters (mode nearest), the
    implementation they replaced, with missing pixels (0) and edges on the border."""
    from scipy import ndimage

    rng = np.random.default_rng(shape[0])
    z = rng.uniform(0.5, 1.5, shape) * (rng.random(shape) > 0.2)
    z[: shape[0] // 2] += 0.05  # a step
    valid = z > 0
    hi = ndimage.maximum_filter(np.where(valid, z, -np.inf), size=3, mode="nearest")
    lo = ndimage.minimum_filter(np.where(valid, z, np.inf), size=3, mode="nearest")
    ref = valid & np.isfinite(hi) & np.isfinite(lo) & (hi - lo > 0.02)
    assert np.array_equal(discontinuity_mask(z, 0.02), ref)
    assert np.array_equal(discontinuity_mask(np.zeros(shape), 0.02), np.zeros(shape, bool))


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


# -- the Kinect colour camera and the occluders (rgb_degradation = "kinect") ------------------
CLEAN_CAM = KinectRGB(defocus_sigma_px=0.0, motion_blur_px=0.0, shot_noise=0.0, read_noise=0.0, bayer=False)
#: Every frame gets occluder candidates, so the occlusion checks see many occluded frames.
KINECT = dataclasses.replace(TINY, rgb_degradation="kinect", occluders=Occluders(prob=1.0))


@pytest.fixture(scope="module")
def tiny_kinect(tmp_path_factory):
    return ensure_turntable(tmp_path_factory.mktemp("cache_kinect"), KINECT, workers=1, progress=False)


def test_clean_set_key_and_settings_unchanged_by_the_option():
    # the default clean set's key (its cache folder is data_cache/turntable-d1dbc1105af4)
    assert TurntableSettings().key() == "d1dbc1105af4"
    d = TurntableSettings().to_dict()
    assert not {"rgb_degradation", "kinect_rgb", "occluders"} & set(d)
    k = dataclasses.replace(TurntableSettings(), rgb_degradation="kinect")
    assert k.key() != TurntableSettings().key()
    assert TurntableSettings.from_dict(k.to_dict()) == k and TurntableSettings.from_dict(d) == TurntableSettings()
    # a changed camera constant is another set
    assert dataclasses.replace(k, kinect_rgb=KinectRGB(read_noise=0.01)).key() != k.key()
    with pytest.raises(ValueError, match="rgb_degradation"):
        TurntableSettings(rgb_degradation="jpeg")
    with pytest.raises(ValueError, match="read_noise"):
        KinectRGB(read_noise=-1.0)
    with pytest.raises(ValueError, match="coverage_min"):
        Occluders(coverage_min=0.5, coverage_max=0.2)


def test_srgb_round_trip_and_known_values():
    v = np.linspace(0, 1, 101)
    np.testing.assert_allclose(linear_to_srgb(srgb_to_linear(v)), v, atol=1e-12)
    assert srgb_to_linear(np.array(0.5)) == pytest.approx(0.21404, abs=1e-5)  # IEC 61966-2-1


@pytest.mark.parametrize("level", [0.02, 0.2, 0.7])
def test_shot_and_read_noise_std_in_a_flat_region(level):
    a, read = 2e-3, 3e-3
    x = shot_read_noise(np.full((200, 200), level), a, read, np.random.default_rng(0))
    assert x.mean() == pytest.approx(level, abs=4 * math.sqrt(a * level + read**2) / 200)
    assert x.std() == pytest.approx(math.sqrt(a * level + read**2), rel=0.03)


def test_bayer_demosaic_known_answers():
    rng = np.random.default_rng(1)
    img = rng.uniform(0, 1, (12, 10, 3))
    for phase in [(0, 0), (1, 0), (0, 1), (1, 1)]:
        raw = bayer_mosaic(img, phase)
        ch = np.argmax([np.isclose(raw, img[..., c]) for c in range(3)], axis=0)
        assert (np.bincount(ch.ravel(), minlength=3) == [30, 60, 30]).all()  # RGGB: half the sites green
        back = demosaic_bilinear(raw, phase)
        np.testing.assert_array_equal(np.take_along_axis(back, ch[..., None], 2)[..., 0], raw)  # samples kept
    # a constant image comes back exactly (borders too), a linear ramp exactly inside
    const = np.ones((9, 11, 3)) * [0.2, 0.5, 0.7]
    np.testing.assert_allclose(demosaic_bilinear(bayer_mosaic(const)), const, atol=1e-15)
    yy, xx = np.mgrid[0:16, 0:16].astype(float)
    ramp = np.stack([0.01 * xx + 0.02 * yy, 0.03 * xx, 0.5 - 0.01 * yy], -1)
    np.testing.assert_allclose(demosaic_bilinear(bayer_mosaic(ramp, (1, 0)), (1, 0))[1:-1, 1:-1], ramp[1:-1, 1:-1],
                               atol=1e-12)


def test_demosaiced_noise_follows_the_interpolation_weights():
    # flat mosaic with noise σ: G is measured at half the sites and the mean of 4 elsewhere,
    # var = σ²(1/2 + 1/2·1/4); R is measured at 1/4, the mean of 2 at 1/2, of 4 at 1/4 of the sites.
    sigma = 0.01
    raw = 0.3 + sigma * np.random.default_rng(2).standard_normal((300, 300))
    out = demosaic_bilinear(raw)[2:-2, 2:-2]
    assert out[..., 1].var() == pytest.approx(sigma**2 * (0.5 + 0.5 / 4), rel=0.04)
    assert out[..., 0].var() == pytest.approx(sigma**2 * (0.25 + 0.5 / 2 + 0.25 / 4), rel=0.04)


def test_full_camera_noise_in_a_flat_grey_region():
    cam = KinectRGB(defocus_sigma_px=0.0, motion_blur_px=0.0, exposure_ev=0.0)
    out = degrade_rgb(np.full((200, 200, 3), 0.5), cam, np.random.default_rng(3)).astype(float)
    x = srgb_to_linear(0.5)
    slope = 1.055 / 2.4 * x ** (1 / 2.4 - 1) * 255  # d(sRGB·255)/d(linear) at x
    sd_raw = math.sqrt(cam.shot_noise * x + cam.read_noise**2)
    g = out[2:-2, 2:-2, 1]
    expected = math.sqrt((slope * sd_raw) ** 2 * (0.5 + 0.5 / 4) + 1 / 12)  # + 8-bit rounding
    assert g.std() == pytest.approx(expected, rel=0.05)
    assert g.mean() == pytest.approx(127.5, abs=1.0)


def test_blur_attenuates_sinusoids_as_predicted():
    h, w = 64, 256
    f = 1 / 8  # cycles per pixel
    yy, xx = np.mgrid[0:h, 0:w].astype(float)

    def amplitude(img, along_x):
        t = xx if along_x else yy
        c = img[16:-16, 16:-16, 0] - img[16:-16, 16:-16, 0].mean()
        basis = np.cos(2 * np.pi * f * t[16:-16, 16:-16])
        return 2 * (c * basis).mean()

    wave_y = (0.5 + 0.3 * np.cos(2 * np.pi * f * yy))[..., None]
    sigma = 1.2
    got = amplitude(blur_rgb(wave_y, sigma, 0.0), False) / amplitude(wave_y, False)
    assert got == pytest.approx(math.exp(-2 * math.pi**2 * sigma**2 * f**2), rel=0.01)  # Gaussian transfer
    # motion blur acts along x only; length 2 px is the kernel [1/4, 1/2, 1/4]: transfer (1 + cos 2πf)/2
    np.testing.assert_allclose(blur_rgb(wave_y, 0.0, 2.0), wave_y, atol=1e-12)
    np.testing.assert_allclose(_motion_kernel(2.0), [0.25, 0.5, 0.25])
    np.testing.assert_allclose(_motion_kernel(1.0), [0.125, 0.75, 0.125])
    wave_x = (0.5 + 0.3 * np.cos(2 * np.pi * f * xx))[..., None]
    got = amplitude(blur_rgb(wave_x, 0.0, 2.0), True) / amplitude(wave_x, True)
    assert got == pytest.approx((1 + math.cos(2 * math.pi * f)) / 2, rel=1e-6)
    # the default camera lowers the high-frequency energy of a random texture, without noise
    tex = np.random.default_rng(4).uniform(0.1, 0.9, (64, 64, 3))
    cam = dataclasses.replace(KinectRGB(), shot_noise=0.0, read_noise=0.0, bayer=False)
    out = degrade_rgb(tex, cam, np.random.default_rng(0)).astype(float) / 255

    def hf(img):
        return (np.diff(img, axis=0) ** 2).mean() + (np.diff(img, axis=1) ** 2).mean()

    assert hf(out) < 0.3 * hf(tex)


def test_exposure_and_white_balance_scale_channel_means_by_the_recording_gains():
    gains = {v: KINECT.recording_gains("coffee_mug", 1, v) for v in KINECT.videos}
    for v in KINECT.videos:  # seeded: the same recording has the same gains
        e, wb = KINECT.recording_gains("coffee_mug", 1, v)
        assert e == gains[v][0] and np.array_equal(wb, gains[v][1])
    exposures = [g[0] for g in gains.values()]
    assert len(set(exposures)) == 3 and all(2 ** (-1 / 3) <= e <= 2 ** (1 / 3) for e in exposures)
    assert all(g[1][1] == 1.0 for g in gains.values()) and len({g[1][0] for g in gains.values()}) == 3
    colour = np.array([0.35, 0.5, 0.3])  # sRGB, far from clipping under the gains
    img = np.ones((40, 40, 3)) * colour
    for exposure, wb in gains.values():
        out = degrade_rgb(img, CLEAN_CAM, np.random.default_rng(0), exposure=exposure, wb=wb)
        want = np.round(linear_to_srgb(srgb_to_linear(colour) * exposure * wb) * 255)  # exact up to 8 bits
        assert (out.reshape(-1, 3) == want).all()


def _read_stem(root, stem):
    inst = root / stem.rsplit("_", 2)[0].rsplit("_", 1)[0] / stem.rsplit("_", 2)[0]
    rgb = np.asarray(Image.open(inst / f"{stem}_crop.png")).astype(float)
    dep = np.asarray(Image.open(inst / f"{stem}_depthcrop.png")).astype(float)
    mask = np.asarray(Image.open(inst / f"{stem}_maskcrop.png")) > 0
    return rgb, dep, mask


def test_kinect_set_keeps_labels_crops_and_is_deterministic(tiny, tiny_kinect, tmp_path):
    _, clean = tiny
    files = _files(clean)
    assert _files(tiny_kinect) == sorted(files + ["occluders.json"])
    texts = [f for f in files if f.endswith(("_pose.txt", "_loc.txt", "symmetry.json"))]
    match, mismatch, errors = filecmp.cmpfiles(clean, tiny_kinect, texts, shallow=False)
    assert not mismatch and not errors and len(match) == 2 * 3 * 6 * 2 + 1
    crops = [f for f in files if f.endswith("_crop.png")]
    assert all(Image.open(clean / f).size == Image.open(tiny_kinect / f).size for f in crops)
    assert not any(filecmp.cmp(clean / f, tiny_kinect / f, shallow=False) for f in crops)
    again = tt.render_turntable(tmp_path / "again", KINECT, workers=2, progress=False)
    match, mismatch, errors = filecmp.cmpfiles(tiny_kinect, again, _files(again), shallow=False)
    assert not mismatch and not errors
    ds = RGBDObjectDataset(tiny_kinect, videos=(1, 2, 4))
    assert len(ds) == 2 * 3 * 6 and ds.n_skipped_no_pose == 0


def test_occluders_hide_a_bounded_part_in_rgb_and_depth(tiny, tiny_kinect):
    _, clean = tiny
    hidden = json.loads((tiny_kinect / "occluders.json").read_text())
    occ = KINECT.occluders
    assert len(hidden) >= 0.8 * 2 * 3 * 6  # prob = 1: most frames find a candidate within bounds
    closer = []
    for stem, frac in hidden.items():
        assert occ.coverage_min <= frac <= occ.coverage_max
        _, dep_c, mask_c = _read_stem(clean, stem)
        _, dep_k, mask_k = _read_stem(tiny_kinect, stem)
        assert not (mask_k & ~mask_c).any()  # the visible object is part of the unoccluded one
        assert 1 - mask_k.sum() / mask_c.sum() == pytest.approx(frac, abs=1e-4)
        gone = mask_c & ~mask_k
        both = gone & (dep_c > 0) & (dep_k > 0)
        closer.append((dep_k[both] < dep_c[both] - 5).mean())  # the occluder stands in front (mm)
        # away from the occluder, depth is the clean set's, noise and holes included
        far = ~ndimage_dilate(dep_k != dep_c, 3)
        assert far.mean() > 0.3
    assert np.mean(closer) > 0.95
    unoccluded = [s for s in (f[: -len("_crop.png")].rsplit("/", 1)[-1] for f in _files(clean) if f.endswith("_crop.png"))
                  if s not in hidden]
    for stem in unoccluded:
        _, dep_c, mask_c = _read_stem(clean, stem)
        _, dep_k, mask_k = _read_stem(tiny_kinect, stem)
        assert np.array_equal(mask_c, mask_k) and np.array_equal(dep_c, dep_k)


def ndimage_dilate(a, r):
    from scipy import ndimage

    return ndimage.binary_dilation(a, iterations=r)


def test_kinect_video_drift_shows_in_the_rendered_colours(tiny, tiny_kinect):
    # per video, the ratio of mean linear colour (degraded / clean) over unoccluded frames is
    # the recording's exposure × white balance (noise and blur keep the mean; flicker averages out)
    _, clean = tiny
    hidden = json.loads((tiny_kinect / "occluders.json").read_text())
    for cat in KINECT.categories:
        for v in KINECT.videos:
            exposure, wb = KINECT.recording_gains(cat, 1, v)
            s_c, s_k = np.zeros(3), np.zeros(3)
            for frame, _ in KINECT.poses(cat, 1, v):
                stem = f"{cat}_1_{v}_{frame}"
                if stem in hidden:
                    continue
                rgb_c, _, _ = _read_stem(clean, stem)
                rgb_k, _, _ = _read_stem(tiny_kinect, stem)
                keep = (rgb_c.max(-1) < 200) & (rgb_c.min(-1) > 30)  # no clipping, no floor
                s_c += srgb_to_linear(rgb_c[keep] / 255).sum(0)
                s_k += srgb_to_linear(rgb_k[keep] / 255).sum(0)
            if s_c[1] == 0:
                continue
            np.testing.assert_allclose(s_k / s_c, exposure * wb, rtol=0.06)


def test_comparison_sheet(tiny, tiny_kinect, tmp_path):
    _, clean = tiny
    p = tt.write_comparison_sheet(clean, tiny_kinect, tmp_path / "cmp.png", tile=64)
    im = np.asarray(Image.open(p))
    assert im.shape[0] == 2 * 64 and im.shape[1] == 110 + 8 * 64 and im.std() > 10
