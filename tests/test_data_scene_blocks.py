"""The renderer's sub-sample reduction: the slice additions of ``rgbdpose.data.scene`` against NumPy's
multi-axis mean and sum (the implementation they replaced, 2026-12-24), to the bit, on random blocks
and on the raw buffers of rendered frames."""

import dataclasses

import numpy as np
import pytest

from rgbdpose.data import scene
from rgbdpose.data.sensor import linearize_depth_buffer
from rgbdpose.data.turntable import render_frames
from rgbdpose.data.turntable_settings import TurntableSettings, hard_variant


@pytest.mark.parametrize("ss", [1, 2, 3, 4])
def test_block_reductions_equal_numpy_to_the_bit(ss):
    rng = np.random.default_rng(ss)
    h, w = 37, 29
    rgb = (rng.integers(0, 256, (h * ss, w * ss, 3)).astype(np.float64) / 255.0).reshape(h, ss, w, ss, 3)
    assert np.array_equal(scene.block_mean_rgb(rgb), rgb.mean(axis=(1, 3)))
    inv = (1.0 / rng.uniform(0.4, 1.6, (h * ss, w * ss)) * rng.integers(0, 2, (h * ss, w * ss))).reshape(h, ss, w, ss)
    assert np.array_equal(scene.block_sum(inv), inv.sum(axis=(1, 3)))


def _reference(rgba, zbuf, seg, h, w, ss, object_ids, near, far):
    """render_window's reduction as it was before 2026-12-24 (NumPy's reductions)."""
    rgba = np.asarray(rgba, dtype=np.float64).reshape(h * ss, w * ss, 4)[..., :3] / 255.0
    zbuf = np.asarray(zbuf, dtype=np.float64).reshape(h * ss, w * ss)
    seg = np.asarray(seg).reshape(h * ss, w * ss)
    z = linearize_depth_buffer(zbuf, near, far)
    drawn = zbuf < 1.0 - 1e-7
    obj = np.isin(seg & ((1 << 24) - 1), list(object_ids)) & drawn

    def blocks(a):
        return a.reshape(h, ss, w, ss, *a.shape[2:])

    rgb = blocks(rgba).mean(axis=(1, 3))
    mask = blocks(obj.astype(np.float64)).mean(axis=(1, 3)) >= 0.5
    inv = np.where(drawn, 1.0 / z, 0.0)
    fg, bg = blocks(obj.astype(np.float64)), blocks((drawn & ~obj).astype(np.float64))
    sel = np.where(mask[:, None, :, None], fg, bg)
    cnt, s_inv = sel.sum(axis=(1, 3)), (blocks(inv) * sel).sum(axis=(1, 3))
    return rgb, np.where(cnt > 0, cnt / np.where(s_inv > 0, s_inv, 1.0), 0.0), mask


@pytest.mark.parametrize("variant,categories", [("default", ("coffee_mug", "duck", "food_box")), ("hard", ("ball",)),
                                              ("one-sample", ("coffee_mug", "stapler", "water_bottle"))])
def test_rendered_frames_resolve_as_before(monkeypatch, variant, categories):
    pytest.importorskip("pybullet")
    st = TurntableSettings(seed=3, views_per_video=4)
    if variant == "hard":  # 160x120 frames, 4x4 sub-samples
        st = hard_variant(st)
    if variant == "one-sample":  # the default set (dataset version 2): its own path
        st = dataclasses.replace(st, supersample=1, render_window="crop")
    seen = []
    real = scene.resolve_samples

    def spy(*args):
        out = real(*args)
        seen.append((args, out))
        return out

    monkeypatch.setattr(scene, "resolve_samples", spy)
    renderer = scene.SceneRenderer(supersample=st.supersample, shadows=st.shadows)
    try:
        for cat in categories:
            for _ in render_frames(st, cat, 1, 2, frames=None, renderer=renderer):
                pass
    finally:
        renderer.close()
    assert len(seen) >= 4 * len(categories)
    assert seen[0][0][5] == st.supersample
    for args, (rgb, z, mask) in seen:
        ref = _reference(*args)
        assert np.array_equal(rgb, ref[0]) and np.array_equal(z, ref[1]) and np.array_equal(mask, ref[2])
        assert rgb.tobytes() == ref[0].tobytes() and z.tobytes() == ref[1].tobytes()  # signed zeros too
        assert mask.any()


@pytest.mark.parametrize("ids", [[], [3], [5, 2, 9], [0, 1, 2, 3, 4, 5, 6]])
def test_body_lookup_is_isin(ids):
    """The mask's table lookup against np.isin, background (-1's low 24 bits) and ids above the
    largest included."""
    rng = np.random.default_rng(len(ids))
    seg = rng.integers(-1, 14, (40, 33)).astype(np.int32)
    body = seg & ((1 << 24) - 1)
    assert np.array_equal(scene._on_bodies(body, ids), np.isin(body, ids))
