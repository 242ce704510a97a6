"""Settings of the data stage: which images a run reads, how they are split and cropped.

The only definition of these fields: ``data:`` in the run configuration is built from this
class (:mod:`rgbdpose.settings`). ``data.turntable`` chooses among the embedded set's renders;
the renderer's full description, which keys its cache, is
:class:`rgbdpose.data.turntable.TurntableSettings`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal, Optional, Tuple

from rgbdpose.data.turntable_settings import (HARD_OVERRIDES, RENDER_WINDOWS, RGB_DEGRADATIONS, TURNTABLE_VARIANTS,
                                              TurntableSettings, variant_settings)
from rgbdpose.settings import optional_positive_int, positive_int, setting, validate

_RENDER = TurntableSettings()
#: The colour sub-samples per pixel of dataset version 2 (2026-12-24 on) where the variant fixes
#: none: one a pixel. Version 1 (every set before) drew 2x2.
DATASET_SUPERSAMPLE = 1


def variant_fixes_supersample(variant: str) -> bool:
    """Whether the variant sets its own sub-samples (the hard set's 160x120 sensor: 4)."""
    return variant == "hard" and "supersample" in HARD_OVERRIDES

__all__ = ["DataSettings", "EmbeddedSetSettings"]


@dataclass(frozen=True)
class EmbeddedSetSettings:
    """The embedded rendered turntable set (used when ``data.root`` is null): the fields of
    :class:`TurntableSettings` a run may choose, with its defaults."""

    #: Instances rendered per category (<category>_1, _2, ...).
    instances_per_category: int = setting(_RENDER.instances_per_category, check=positive_int)
    #: Annotated views per video (one turn of the turntable, 360° / views apart).
    views_per_video: int = setting(_RENDER.views_per_video, check=positive_int)
    #: The render seed: instance shapes, colours, start angles, camera jitter, sensor noise.
    #: Another seed is another render of the same layout (the panels of docs/protocol.md).
    seed: int = _RENDER.seed
    #: Categories to render; null = every category of the renderer.
    categories: Optional[Tuple[str, ...]] = None
    #: none: the clean render; kinect: a Kinect v1 colour camera model (blur, per-video
    #: exposure and white-balance drift, Bayer sampling, shot + read noise) and partial
    #: occluders in some frames (see docs/data.md). Rendered and cached as a separate set.
    rgb_degradation: Literal[RGB_DEGRADATIONS] = _RENDER.rgb_degradation
    #: default: the set above; hard: the same instances and poses, textureless (one colour per
    #: object), a 160×120 sensor (small crops), the kinect colour camera with twice its per-video
    #: drift and noise, a per-video noise gain, no occluders, noisier depth (HARD_OVERRIDES,
    #: docs/data.md). It sets its own colour camera, so rgb_degradation makes no difference to it.
    #: shape-only, texture-only, shape-texture: the controlled variants (CONTROLLED_VARIANTS,
    #: docs/data.md), lit by ambient light alone, whose yaw is told by the shape only (asymmetric
    #: shapes, one colour each), by painted stripes only (solids of revolution), or by both.
    #: Each is rendered and cached as a separate set.
    variant: Literal[TURNTABLE_VARIANTS] = "default"
    #: The pixel window the renderer rasterises a frame (docs/data.md). crop (the default since
    #: dataset version 2, 2026-12-24): the crop's own window, bounded from the parts' geometry, so
    #: the crop is the one the full frame gives; box: the projected bounding box of the turned
    #: object, padded by 6 px, the crop cut inside it (dataset version 1: every set before
    #: 2026-12-24; it can cut a crop); full: the whole 640×480 frame, the slow reference. Each is
    #: rendered and cached as a separate set.
    render_window: Literal[RENDER_WINDOWS] = "crop"
    #: Colour sub-samples per pixel along each axis (rendered at k× and box-filtered); null: the
    #: variant's own where it fixes one (the hard set's 4), else DATASET_SUPERSAMPLE = 1 (dataset
    #: version 2; a default frame renders 2.8× as fast as at 2, with aliased edges,
    #: docs/benchmarks.md). 2 with render_window=box gives dataset version 1, every set before
    #: 2026-12-24 (configs/ablation/exact.yaml).
    supersample: Optional[int] = setting(None, check=optional_positive_int)

    def __post_init__(self) -> None:
        validate(self, "data.turntable")

    def render_settings(self) -> TurntableSettings:
        """The renderer's settings of this choice (everything else at the renderer's defaults)."""
        kw = {k: getattr(self, k) for k in ("instances_per_category", "views_per_video", "seed", "rgb_degradation",
                                            "render_window")}
        cats = None if self.categories is None else tuple(self.categories)
        st = variant_settings(TurntableSettings(**kw), self.variant, cats)
        ss = self.supersample
        if ss is None:
            ss = st.supersample if variant_fixes_supersample(self.variant) else DATASET_SUPERSAMPLE
        return dataclasses.replace(st, supersample=ss)


@dataclass(frozen=True)
class DataSettings:
    """Where the images come from and which videos train and test."""

    #: Root of an RGB-D Object dataset (``rgbd-dataset/``); null = render the embedded set.
    root: Optional[str] = None
    #: Set by configs for real data: a null root is then an error, not the embedded set.
    require_root: bool = False
    #: Where rendered data, features and embeddings are cached.
    cache_dir: str = "data_cache"
    #: Categories to read and fit (null = every category found).
    categories: Optional[Tuple[str, ...]] = None
    #: The protocol: train on the 30° and 60° elevations (videos 1 and 4), test on 45° (2).
    train_videos: Tuple[int, ...] = (1, 4)
    #: The test videos (45° elevation in the protocol).
    test_videos: Tuple[int, ...] = (2,)
    #: Keep every n-th annotated frame (the real set is annotated on every 5th frame).
    frame_step: int = setting(1, check=positive_int)
    #: Skip damaged frames with a warning instead of stopping.
    skip_bad: bool = False
    #: Crops are letterboxed to crop_size × crop_size before feature extraction.
    crop_size: int = setting(96, check=positive_int)
    #: Fit one model per category (the paper) or per instance.
    model_level: Literal["category", "instance"] = "category"
    turntable: EmbeddedSetSettings = field(default_factory=EmbeddedSetSettings)

    def __post_init__(self) -> None:
        validate(self, "data")
