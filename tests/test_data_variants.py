"""The controlled render variants: where the pose information is, by construction."""

import dataclasses

import numpy as np
import pytest
from PIL import Image

from rgbdpose.data.objects import (CATEGORY_SYMMETRY, DEFAULT_CATEGORIES, STRIPED_CATEGORIES, part_points,
                                   make_instance)
from rgbdpose.data.settings import EmbeddedSetSettings
from rgbdpose.data.turntable import ensure_turntable
from rgbdpose.data.turntable_settings import (ASYMMETRIC_CATEGORIES, CONTROLLED_VARIANTS, TurntableSettings,
                                              variant_settings)

TINY = TurntableSettings(categories=("duck",), instances_per_category=1, views_per_video=3, videos=(1,),
                         elevations_deg=(30.0,))


def test_default_set_is_unchanged_by_the_variants():
    # the embedded set keeps its categories and its cache key (flat_shading is left out at its default)
    assert DEFAULT_CATEGORIES == tuple(sorted(c for c in CATEGORY_SYMMETRY if not c.startswith("striped_")))
    assert TurntableSettings().categories == DEFAULT_CATEGORIES
    assert TurntableSettings().key() == "d1dbc1105af4"
    assert "flat_shading" not in TurntableSettings().to_dict()


def test_variant_settings():
    s = TurntableSettings(seed=7)
    shape = variant_settings(s, "shape-only")
    assert shape.categories == ASYMMETRIC_CATEGORIES and shape.textureless and shape.flat_shading and shape.seed == 7
    tex = variant_settings(s, "texture-only")
    assert tex.categories == STRIPED_CATEGORIES and not tex.textureless and tex.flat_shading
    both = variant_settings(s, "shape-texture")
    assert both.categories == ASYMMETRIC_CATEGORIES and not both.textureless and both.flat_shading
    assert len({shape.key(), tex.key(), both.key(), s.key()}) == 4
    assert variant_settings(s, "shape-only", ("duck",)).categories == ("duck",)
    assert EmbeddedSetSettings(variant="texture-only", seed=3).render_settings() == variant_settings(
        TurntableSettings(seed=3, supersample=1, render_window="crop"), "texture-only")
    with pytest.raises(ValueError, match="variant must be one of"):
        variant_settings(s, "nope")
    assert set(CONTROLLED_VARIANTS) == {"shape-only", "texture-only", "shape-texture"}


def test_supersample_key_is_the_variants_own_unless_set():
    from rgbdpose.settings import SettingsError

    # dataset version 2: one sample a pixel where the variant fixes none, the hard set its own 4
    for variant in ("default", "shape-only", "texture-only", "shape-texture"):
        assert EmbeddedSetSettings(variant=variant).render_settings().supersample == 1
    assert EmbeddedSetSettings(rgb_degradation="kinect").render_settings().supersample == 1
    assert EmbeddedSetSettings(variant="hard").render_settings().supersample == 4
    # the default's value given explicitly is the same set (same cache key); another is another set
    v2 = TurntableSettings(supersample=1, render_window="crop")
    assert EmbeddedSetSettings(supersample=1).render_settings().key() == v2.key()
    two = EmbeddedSetSettings(supersample=2).render_settings()
    assert two.supersample == 2 and two.key() != v2.key()
    assert EmbeddedSetSettings(supersample=2, render_window="box").render_settings().key() == TurntableSettings().key()
    assert EmbeddedSetSettings(variant="hard", supersample=1).render_settings().supersample == 1
    with pytest.raises(SettingsError, match="data.turntable.supersample must be None or a positive integer"):
        EmbeddedSetSettings(supersample=0)


@pytest.mark.parametrize("category", STRIPED_CATEGORIES)
def test_stripes_stand_under_one_disparity_step_and_break_the_symmetry(category):
    sensor = TurntableSettings().sensor()
    z = TurntableSettings().camera_distance_m
    step = z * z / (sensor.focal_px * sensor.baseline_m) / sensor.disparity_subpixel  # depth step at the object
    for instance in (1, 2, 3):
        spec = make_instance(category, instance, seed=0)
        body = spec.parts[0]
        stripes = [p for p in spec.parts if p.kind == "box"]
        assert len(stripes) == 3 and body.kind == "cylinder"
        r = body.dims[0]
        for p in stripes:
            pts = part_points(p)
            radial = np.hypot(pts[:, 0], pts[:, 1])
            assert radial.max() - r < step  # the depth sensor cannot resolve a stripe
            assert radial.min() > r - 1e-9 or radial.max() > r  # on the surface, not inside
        az = sorted(np.degrees(np.arctan2(p.pos[1], p.pos[0])) % 360 for p in stripes)
        # three stripes of three colours: no rotation but the identity maps them onto themselves
        assert len({p.rgba for p in stripes}) == 3
        assert len(set(np.round(az, 3))) == 3


def _object_pixels(root, category):
    out = []
    for crop in sorted((root / category).rglob("*_crop.png")):
        rgb = np.asarray(Image.open(crop), dtype=np.float64)
        mask = np.asarray(Image.open(str(crop).replace("_crop.png", "_maskcrop.png"))) > 0
        # the interior: pixels whose 4 neighbours are object too (anti-aliased edges left out)
        inner = mask.copy()
        inner[1:-1, 1:-1] &= mask[:-2, 1:-1] & mask[2:, 1:-1] & mask[1:-1, :-2] & mask[1:-1, 2:]
        inner[[0, -1], :] = False
        inner[:, [0, -1]] = False
        out.append(rgb[inner])
    return np.concatenate(out)


def test_flat_shading_shows_one_colour_where_lit_shading_shows_the_shape(tmp_path):
    lit = ensure_turntable(tmp_path, dataclasses.replace(TINY, textureless=True), workers=1, progress=False)
    flat = ensure_turntable(tmp_path, dataclasses.replace(TINY, textureless=True, flat_shading=True), workers=1,
                            progress=False)
    sd_flat = _object_pixels(flat, "duck").std(axis=0)
    sd_lit = _object_pixels(lit, "duck").std(axis=0)
    # flat: one colour plus the 8-bit noise (std 2) alone; lit: shading varies over the surface
    assert (sd_flat < 2.0 * TINY.rgb_noise + 0.5).all(), sd_flat
    assert (sd_lit > 3.0 * sd_flat).all(), (sd_lit, sd_flat)


def test_the_render_command_renders_what_a_run_reads(tmp_path, capsys):
    """python -m rgbdpose.data.turntable renders the set train.py would read (dataset version 2
    by default; version 1 with --supersample 2 --window box), under the same cache key."""
    import json

    from rgbdpose.data.turntable import main

    args = ["--views", "2", "--instances", "1", "--categories", "ball", "--no-progress", "--workers", "1"]
    assert main(["--out", str(tmp_path / "v2"), *args]) == 0
    want = EmbeddedSetSettings(instances_per_category=1, views_per_video=2, categories=("ball",)).render_settings()
    (root,) = (tmp_path / "v2").glob("turntable-*/rgbd-dataset")
    assert root.parent.name == f"turntable-{want.key()}"
    assert TurntableSettings.from_dict(json.loads((root / "settings.json").read_text())["settings"]) == want
    assert want.supersample == 1 and want.render_window == "crop"
    assert main(["--out", str(tmp_path / "v1"), *args, "--supersample", "2", "--window", "box"]) == 0
    v1 = EmbeddedSetSettings(instances_per_category=1, views_per_video=2, categories=("ball",), supersample=2,
                             render_window="box").render_settings()
    assert (tmp_path / "v1" / f"turntable-{v1.key()}" / "rgbd-dataset" / "settings.json").is_file()
