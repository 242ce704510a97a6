"""Tests for the "hard" variant of the embedded turntable set (data.turntable.variant = hard), on a tiny set."""

import dataclasses
import json

import numpy as np
import pytest
from PIL import Image
from scipy import ndimage

from rgbdpose.config import ConfigError, load_config
from rgbdpose.data import RGBDObjectDataset, TurntableSettings, ensure_turntable
from rgbdpose.data.colour_camera import KinectRGB, srgb_to_linear
from rgbdpose.data.objects import make_instance
from rgbdpose.data.settings import EmbeddedSetSettings
from rgbdpose.data.turntable_settings import HARD_KINECT_RGB, HARD_OVERRIDES, hard_variant

#: One instance of a textured mesh (the duck) and of a many-coloured primitive object (the mug).
BASE = TurntableSettings(categories=("coffee_mug", "duck"), instances_per_category=1, views_per_video=4, seed=3)
HARD = hard_variant(BASE)
#: The clean set with the textureless objects alone (same camera, light and noise as BASE).
FLAT = dataclasses.replace(BASE, textureless=True)


@pytest.fixture(scope="module")
def roots(tmp_path_factory):
    cache = tmp_path_factory.mktemp("cache_hard")
    return {name: ensure_turntable(cache, st, workers=1, progress=False)
            for name, st in (("hard", HARD), ("clean", BASE), ("flat", FLAT))}


def _frames(root, cat):
    """(video, rgb float (H, W, 3), depth (H, W), eroded mask, loc) of every frame of ``cat``_1."""
    out = []
    for f in sorted((root / cat / f"{cat}_1").glob("*_crop.png")):
        stem = str(f)[: -len("_crop.png")]
        video = int(stem.rsplit("_", 2)[1])
        rgb = np.asarray(Image.open(f)).astype(float)
        dep = np.asarray(Image.open(f"{stem}_depthcrop.png")).astype(float)
        mask = np.asarray(Image.open(f"{stem}_maskcrop.png")) > 0
        loc = tuple(int(v) for v in open(f"{stem}_loc.txt").read().split(","))
        out.append((video, rgb, dep, mask, loc))
    return out


def _within_object_chroma_variance(root, cat):
    """Mean over frames of the variance of the chromaticity rgb / (r + g + b) inside the object
    (mask eroded by a pixel; dark pixels, whose chromaticity is noise, left out): shading changes
    brightness, not chromaticity, so this measures the object's texture and colour pattern."""
    v = []
    for _, rgb, _, mask, _ in _frames(root, cat):
        x = rgb[ndimage.binary_erosion(mask)]
        x = x[x.sum(1) > 60]
        v.append((x / x.sum(1, keepdims=True)).var(0).sum())
    return float(np.mean(v))


def _per_video_colour_spread(root, cat):
    """Range over the videos of log(R/G) + range of log(B/G) of the mean linear object colour per video."""
    per_video = {}
    for video, rgb, _, mask, _ in _frames(root, cat):
        per_video.setdefault(video, []).append(srgb_to_linear(rgb[mask] / 255).mean(0))
    c = np.array([np.mean(m, 0) for m in per_video.values()])
    return float(np.ptp(np.log(c[:, 0] / c[:, 1])) + np.ptp(np.log(c[:, 2] / c[:, 1])))


def test_default_keys_unchanged_and_the_hard_set_has_its_own():
    clean = TurntableSettings()
    kinect = dataclasses.replace(clean, rgb_degradation="kinect")
    assert clean.key() == "d1dbc1105af4" and kinect.key() == "3fad59437417"  # every earlier run's sets
    assert not {"textureless", "video_noise_ev"} & (set(clean.to_dict()) | set(kinect.to_dict()))
    hard = hard_variant()
    assert hard.key() == "3cfefa1c8138" and hard.key() not in (clean.key(), kinect.key())  # docs/data.md
    assert TurntableSettings.from_dict(hard.to_dict()) == hard
    d = hard.to_dict()
    assert d["textureless"] is True and (d["width"], d["height"]) == (160, 120)
    assert d["focal_px"] == pytest.approx(clean.focal_px / 4) and (d["cx"], d["cy"]) == (80.0, 60.0)
    # a stronger colour drift than the kinect set's, and noisier depth
    assert hard.kinect_rgb.exposure_ev > KinectRGB().exposure_ev and hard.kinect_rgb.wb_sigma > KinectRGB().wb_sigma
    assert hard.noise_coef > clean.noise_coef and hard.hole_rate > clean.hole_rate
    # the variant keeps what it does not set (seed, categories, views)
    assert (HARD.seed, HARD.categories, HARD.views_per_video) == (3, ("coffee_mug", "duck"), 4)
    with pytest.raises(ValueError, match="video_noise_ev"):
        TurntableSettings(video_noise_ev=-1.0)


def test_the_config_selects_the_hard_variant(tmp_path):
    cfg = load_config("configs/ablation/hard.yaml", [])
    assert cfg.data.turntable.variant == "hard" and cfg.data.crop_size == 64
    # the hard set keeps its own 4x4 sub-samples; every run renders the crop's window (dataset v2)
    assert EmbeddedSetSettings(variant="hard").render_settings() == hard_variant(TurntableSettings(render_window="crop"))
    assert EmbeddedSetSettings(variant="hard").render_settings().supersample == 4
    assert EmbeddedSetSettings(variant="hard", rgb_degradation="kinect").render_settings() == hard_variant(
        TurntableSettings(render_window="crop"))
    # dataset version 2 (2026-12-24): one sample a pixel, the crop's window; version 1's key is
    # the cached sets' of protocols v1-v8, reached by setting its two values
    assert EmbeddedSetSettings().render_settings() == TurntableSettings(supersample=1, render_window="crop")
    assert EmbeddedSetSettings().render_settings().key() == "b5211c64ba96"
    assert EmbeddedSetSettings(supersample=2, render_window="box").render_settings().key() == "d1dbc1105af4"
    with pytest.raises(ConfigError, match="variant"):
        load_config(None, ["data.turntable.variant=extreme"])


def test_make_textureless_keeps_the_shape_and_takes_one_colour():
    for cat in ("coffee_mug", "duck", "toy_truck", "water_bottle"):
        a, b = make_instance(cat, 1, 3), make_instance(cat, 1, 3, textureless=True)
        assert len({p.rgba for p in b.parts}) == 1 and not any(p.texture for p in b.parts)
        assert b.parts[0].rgba in {p.rgba for p in a.parts}
        assert [(p.kind, p.dims, p.pos, p.euler) for p in a.parts] == [(p.kind, p.dims, p.pos, p.euler) for p in b.parts]
        assert a.ref_yaw_deg == b.ref_yaw_deg and np.array_equal(a.corners, b.corners)


def test_hard_frames_are_small_same_labels_and_readable(roots):
    hard, clean = roots["hard"], roots["clean"]
    assert json.loads((hard / "settings.json").read_text())["settings"]["width"] == 160
    for cat in HARD.categories:
        fh, fc = _frames(hard, cat), _frames(clean, cat)
        assert len(fh) == len(fc) == 3 * 4
        for (_, rgb_h, dep_h, mask_h, (x, y)), (_, rgb_c, _, _, _) in zip(fh, fc):
            h, w = mask_h.shape
            assert 1 <= x and x + w - 1 <= 160 and 1 <= y and y + h - 1 <= 120  # inside the 160×120 frame
            assert max(h, w) <= 60 and 0.15 < max(h, w) / max(rgb_c.shape[:2]) < 0.4  # ~1/4 of the clean crop
            assert mask_h.mean() > 0.2 and rgb_h[mask_h].mean() > 20  # the object is there, not black
            d = dep_h[mask_h]
            assert 0.7 < (d > 0).mean() < 0.97 and 600 < np.median(d[d > 0]) < 1200
    ds = RGBDObjectDataset(hard, videos=(1, 2, 4))
    ref = RGBDObjectDataset(clean, videos=(1, 2, 4))
    assert len(ds) == 2 * 3 * 4 and [r.pose for r in ds.records] == [r.pose for r in ref.records]


@pytest.mark.parametrize("cat", ["coffee_mug", "duck"])
def test_textureless_colour(roots, cat):
    clean = _within_object_chroma_variance(roots["clean"], cat)
    # the textureless objects alone (clean camera): the pattern is gone, shading is left
    assert _within_object_chroma_variance(roots["flat"], cat) < 0.2 * clean
    # and through the hard set's camera, noise and Bayer fringes included, still below the textured object
    assert _within_object_chroma_variance(roots["hard"], cat) < 0.8 * clean


@pytest.mark.parametrize("cat", ["coffee_mug", "duck"])
def test_hard_colour_differs_more_between_videos(roots, cat):
    # each video (elevation) has its own exposure and white balance, twice the kinect set's drift
    assert _per_video_colour_spread(roots["hard"], cat) > 3 * _per_video_colour_spread(roots["clean"], cat)
    gains = [HARD.recording_gains(cat, 1, v)[1] for v in HARD.videos]
    assert np.ptp([np.log(g[0]) for g in gains]) > 0 and HARD_KINECT_RGB == HARD_OVERRIDES["kinect_rgb"]
    # and its own noise gain
    assert len({HARD.recording_noise_gain(cat, 1, v) for v in HARD.videos}) == 3
    assert BASE.recording_noise_gain(cat, 1, 1) == 1.0
