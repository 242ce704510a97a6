"""Tests for the renderer's pixel window (rgbdpose.data.window, ``data.turntable.render_window``).

The equivalence tests render frames of every category with the ``crop`` window and with the whole
640×480 frame (``full``) and compare the crops; they take about a second of CPU a full frame.
"""

import dataclasses

import numpy as np
import pytest

from rgbdpose.data.camera import camera_for
from rgbdpose.data.objects import DEFAULT_CATEGORIES, Part
from rgbdpose.data.scene import SceneRenderer
from rgbdpose.data.settings import EmbeddedSetSettings
from rgbdpose.data.turntable import render_frames
from rgbdpose.data.turntable_settings import TurntableSettings, hard_variant
from rgbdpose.data.window import (RENDER_WINDOWS, crop_box, crop_differences, crop_fits, crop_window, silhouette_points,
                                  window_for)

#: Largest differences a ``crop`` crop may show against the full frame's. The same pixels are
#: rasterised through a different projection matrix, so a sub-sample at an edge or a texel boundary
#: may fall the other way: one of a pixel's 4 sub-samples moves its mean by a quarter of the colour
#: step there (measured on 28 frames: 5 grey levels at most, at 9 of 12 100 pixels; 1 on most
#: frames), and the clean depth moves by float rounding (0.002 mm), which at a pixel whose depth
#: lies that close to a disparity step flips the sensor's depth by one step (toy_truck, video 1:
#: 1117.7008 vs 1117.7012 mm -> 1115 vs 1118; a step is 4.2 mm at 1.2 m). No mask pixel has
#: differed. A window one pixel off moves ``loc`` (or every pixel), so it fails these.
TOL = dict(rgb_max=8, depth_max_mm=5, depth_px=3, mask_px=0, clean_max_mm=0.01)


def test_default_keys_unchanged_and_other_windows_keyed():
    st = TurntableSettings()
    assert st.render_window == "box" and "render_window" not in st.to_dict()
    assert st.key() == "d1dbc1105af4" and hard_variant(st).key() == "3cfefa1c8138"
    assert dataclasses.replace(st, rgb_degradation="kinect").key() == "3fad59437417"
    # a run's default is dataset version 2 (one sample a pixel, the crop's window); version 1's
    # values give version 1's key, the cached sets of every earlier run
    assert EmbeddedSetSettings(supersample=2, render_window="box").render_settings().key() == "d1dbc1105af4"
    assert EmbeddedSetSettings().render_settings().key() == "b5211c64ba96"
    keys = {w: dataclasses.replace(st, render_window=w).key() for w in RENDER_WINDOWS}
    assert len(set(keys.values())) == 3 and keys["box"] == st.key()
    crop = EmbeddedSetSettings(render_window="crop").render_settings()
    assert crop.render_window == "crop" and crop.to_dict()["render_window"] == "crop"
    assert TurntableSettings.from_dict(crop.to_dict()) == crop


def test_bad_window_raises():
    with pytest.raises(ValueError, match="render_window must be one of box, crop, full, got 'tight'"):
        TurntableSettings(render_window="tight")
    with pytest.raises(ValueError, match="render_window must be one of"):
        window_for("tight", camera_for(45, 0.9), np.zeros((8, 3)), np.zeros((8, 3)), 0.0, 0.08, 4)


def test_crop_box_known_answer_and_fits():
    mask = np.zeros((50, 60), bool)
    mask[10:20, 5:30] = True  # 10 × 25: margin max(4, round(0.08 · 25)) = 4
    assert crop_box(mask, 0.08, 4) == (6, 24, 1, 34)
    assert crop_box(mask, 0.4, 4) == (0, 30, -5, 40)  # margin 10, unclipped
    cam = camera_for(45, 0.9)
    assert crop_fits((6, 24, 1, 34), (100, 100, 60, 50), cam)
    assert not crop_fits((0, 30, -5, 40), (100, 100, 60, 50), cam)  # cut on the left, inside the frame
    assert crop_fits((0, 30, -5, 40), (1, 100, 60, 50), cam)  # cut where the frame ends: the full frame cuts it too
    with pytest.raises(ValueError, match="empty mask"):
        crop_box(np.zeros((3, 3), bool), 0.08, 4)


@pytest.mark.parametrize("part", [Part("cylinder", (0.04, 0.1), (0.01, 0.0, 0.05), (0.3, 0.0, 0.2), (1, 1, 1, 1)),
                                  Part("sphere", (0.05,), (0.0, 0.02, 0.05), (0.0, 0.0, 0.0), (1, 1, 1, 1))])
def test_silhouette_points_contain_round_parts(part):
    """In every direction the bound reaches at least as far as the true cylinder or sphere."""
    pts = silhouette_points(part)
    dirs = np.random.default_rng(0).standard_normal((2000, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    reach = (pts - np.asarray(part.pos)) @ dirs.T
    if part.kind == "sphere":
        true = np.full(len(dirs), part.dims[0])
    else:  # support of a cylinder: r·|d⊥| + h/2·|d∥| along its (rotated) axis
        from rgbdpose.data.objects import _rot

        axis = _rot(part.euler)[:, 2]
        along = np.abs(dirs @ axis)
        true = part.dims[0] * np.sqrt(1 - along**2) + part.dims[1] / 2 * along
    assert np.all(reach.max(0) >= true - 1e-12)
    assert np.all(reach.max(0) <= true * 1.01)  # and not much further


def _frames(st, category, video, n=1):
    frames = [f for f, _ in st.poses(category, 1, video)]
    return frames[:: len(frames) // n][:n]


def _compare(st, cases, renderer):
    worst = []
    for category, video in cases:
        frames = _frames(st, category, video)
        got = {w: list(render_frames(dataclasses.replace(st, render_window=w), category, 1, video, frames, renderer))
               for w in ("crop", "full")}
        for a, b in zip(got["crop"], got["full"]):
            assert a[0] == b[0] and a[1] == b[1]  # frame and pose
            worst.append((category, video, crop_differences(a[2], b[2])))
    return worst


def _assert_within(worst):
    for category, video, d in worst:
        assert d["same_box"], (category, video, d)
        for k, tol in TOL.items():
            assert d[k] <= tol, (category, video, k, d)


@pytest.fixture(scope="module")
def renderer():
    r = SceneRenderer(supersample=2, shadows=False)
    yield r
    r.close()


def test_crop_window_gives_the_full_frames_crops_every_category(renderer):
    """One frame of every category (videos in turn): the crop window's crops are the full frame's."""
    st = TurntableSettings()
    cases = [(c, st.videos[i % len(st.videos)]) for i, c in enumerate(DEFAULT_CATEGORIES)]
    _assert_within(_compare(st, cases, renderer))


@pytest.mark.slow
def test_crop_window_gives_the_full_frames_crops_hard_and_kinect():
    """The 160×120 hard variant (supersample 4) and the kinect set (its occluders are rendered in the same window)."""
    hard = hard_variant(TurntableSettings(categories=("coffee_mug", "ball")))
    r = SceneRenderer(supersample=hard.supersample, shadows=False)
    try:
        _assert_within(_compare(hard, [("coffee_mug", 1), ("ball", 4)], r))
    finally:
        r.close()
    kinect = TurntableSettings(rgb_degradation="kinect", categories=("toy_truck",))
    r = SceneRenderer(supersample=2, shadows=False)
    try:
        _assert_within(_compare(kinect, [("toy_truck", 2)], r))
    finally:
        r.close()


def test_a_window_one_pixel_off_fails_the_tolerances(renderer, monkeypatch):
    """The tolerances have teeth: a crop window whose pixels come from one pixel to the right fails them."""
    st = TurntableSettings(categories=("cup",))
    full = list(render_frames(dataclasses.replace(st, render_window="full"), "cup", 1, 2, _frames(st, "cup", 2), renderer))
    orig = SceneRenderer.render_window
    monkeypatch.setattr(SceneRenderer, "render_window",
                        lambda self, cam, x0, y0, w, h, light=None: orig(self, cam, x0 + 1, y0, w, h, light))
    off = list(render_frames(dataclasses.replace(st, render_window="crop"), "cup", 1, 2, _frames(st, "cup", 2), renderer))
    d = crop_differences(off[0][2], full[0][2])
    assert not d["same_box"] or any(d[k] > tol for k, tol in TOL.items())
