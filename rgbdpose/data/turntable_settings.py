"""The settings of the rendered turntable set: what it holds, its seeded geometry, its cache key.

:class:`TurntableSettings` fixes every input of the renderer; the same settings give the same
bytes, and :meth:`TurntableSettings.key` (a hash of the settings and :data:`RENDERER_VERSION`)
names the cached set. The per-video poses, cameras and colour-camera gains derived from the
seed live here too, so the renderer and the tests share them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import zlib
from dataclasses import dataclass

import numpy as np

from .camera import Camera, camera_for
from .colour_camera import KinectRGB, recording_gains
from .objects import CATEGORY_SYMMETRY, DEFAULT_CATEGORIES, STRIPED_CATEGORIES
from .occluders import Occluders
from .sensor import SensorNoise
from .window import RENDER_WINDOWS

__all__ = ["TurntableSettings", "RENDERER_VERSION", "RGB_DEGRADATIONS", "RENDER_WINDOWS", "TURNTABLE_VARIANTS", "HARD_KINECT_RGB",
           "HARD_OVERRIDES", "hard_variant", "CONTROLLED_VARIANTS", "ASYMMETRIC_CATEGORIES", "variant_settings"]

#: Bump when the renderer's output changes for the same settings (it is part of the cache key).
RENDERER_VERSION = "1"

#: Values of ``TurntableSettings.rgb_degradation``.
RGB_DEGRADATIONS = ("none", "kinect")
#: Settings that exist only for a degraded set: left out of ``to_dict`` (and so of the cache
#: key and settings.json) when ``rgb_degradation = "none"``, so a clean set's key does not
#: depend on them.
_DEGRADATION_FIELDS = ("rgb_degradation", "kinect_rgb", "occluders")
#: Settings that only the "hard" variant moves, with their defaults: left out of ``to_dict`` (the
#: cache key, settings.json) while at the default, so the clean and kinect sets keep their keys.
_VARIANT_FIELDS = {"textureless": False, "video_noise_ev": 0.0, "flat_shading": False}
#: Settings of how the renderer works, left out of ``to_dict`` while at the default, so the sets
#: rendered before them keep their keys.
_RENDER_FIELDS = {"render_window": "box"}
_SENSOR = SensorNoise()


@dataclass(frozen=True)
class TurntableSettings:
    """Everything that determines the rendered set (and its cache key).

    Attributes:
        categories: categories to render (see ``scene.CATEGORY_SYMMETRY``).
        instances_per_category: instances per category (named ``<category>_1`` …).
        views_per_video: annotated views per video (360° / views apart).
        videos: video numbers, paired with ``elevations_deg``.
        elevations_deg: camera elevation per video (degrees above the table).
        frame_step: frame-number step between annotated frames (1, 1 + step, …).
        seed: master seed; the same seed gives the same bytes.
        camera_distance_m: camera-to-target distance.
        camera_distance_jitter_m: per-video uniform jitter of that distance.
        target_height_m: height of the camera's look-at point above the turntable.
        focal_px, cx, cy, width, height: the virtual Kinect (640×480, f = 570.3).
        near_m, far_m: clip planes of the renderer.
        supersample: RGB anti-aliasing factor (render at k× and box-filter).
        shadows: TinyRenderer shadows.
        crop_margin_frac, crop_margin_px: crop margin around the mask bounding
            box: max(px, frac · longer side).
        rgb_noise: std of Gaussian RGB noise in 8-bit units.
        noise_coef, disparity_subpixel, baseline_m, edge_threshold_m,
            edge_dropout, hole_rate, hole_sigma_px, max_range_m: the depth sensor
            model (see :class:`rgbdpose.data.sensor.SensorNoise`).
        rgb_degradation, kinect_rgb, occluders: the colour camera model ("kinect") and the
            partial occluders of the degraded set.
        textureless: every object in one uniform colour, no mesh texture
            (:func:`rgbdpose.data.objects.make_textureless`).
        video_noise_ev: (kinect only) half-range, in EV, of a per-video gain 2**U(±ev) of the
            colour camera's noise: shot-noise variance and read-noise std × gain, as an analog
            gain does; 0 = the same noise in every video.
        render_window: the pixel window rasterised a frame (:mod:`rgbdpose.data.window`): box
            (the projected bounding box, padded), crop (the crop's own window), full (the
            whole frame, the reference).
    """

    categories: tuple[str, ...] = DEFAULT_CATEGORIES
    instances_per_category: int = 3
    views_per_video: int = 50
    videos: tuple[int, ...] = (1, 2, 4)
    elevations_deg: tuple[float, ...] = (30.0, 45.0, 60.0)
    frame_step: int = 5
    seed: int = 0
    camera_distance_m: float = 0.9
    camera_distance_jitter_m: float = 0.03
    target_height_m: float = 0.06
    # the camera's intrinsics and clipping planes, with the virtual Kinect's as defaults
    focal_px: float = Camera.f
    cx: float = Camera.cx
    cy: float = Camera.cy
    width: int = Camera.width
    height: int = Camera.height
    near_m: float = 0.1
    far_m: float = 4.0
    supersample: int = 2
    shadows: bool = False
    crop_margin_frac: float = 0.08
    crop_margin_px: int = 4
    rgb_noise: float = 2.0
    # the depth sensor model's fields, flat (so they key the cache one by one), with its defaults
    noise_coef: float = _SENSOR.noise_coef
    disparity_subpixel: int = _SENSOR.disparity_subpixel
    baseline_m: float = _SENSOR.baseline_m
    edge_threshold_m: float = _SENSOR.edge_threshold_m
    edge_dropout: float = _SENSOR.edge_dropout
    hole_rate: float = _SENSOR.hole_rate
    hole_sigma_px: float = _SENSOR.hole_sigma_px
    max_range_m: float = _SENSOR.max_range_m
    rgb_degradation: str = "none"
    kinect_rgb: KinectRGB = KinectRGB()
    occluders: Occluders = Occluders()
    textureless: bool = False
    video_noise_ev: float = 0.0
    flat_shading: bool = False
    render_window: str = "box"

    def __post_init__(self) -> None:
        unknown = [c for c in self.categories if c not in CATEGORY_SYMMETRY]
        if unknown or not self.categories:
            raise ValueError(f"categories must be a non-empty subset of {sorted(CATEGORY_SYMMETRY)}, got {self.categories}")
        if len(self.videos) != len(self.elevations_deg):
            raise ValueError(f"videos {self.videos} and elevations_deg {self.elevations_deg} must pair up")
        for name in ("instances_per_category", "views_per_video", "frame_step", "supersample"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        self.sensor()  # validates the noise parameters
        if self.rgb_degradation not in RGB_DEGRADATIONS:
            raise ValueError(f"rgb_degradation must be one of {', '.join(RGB_DEGRADATIONS)}, got {self.rgb_degradation!r}")
        if not isinstance(self.kinect_rgb, KinectRGB) or not isinstance(self.occluders, Occluders):
            raise TypeError("kinect_rgb must be a KinectRGB and occluders an Occluders")
        if self.render_window not in RENDER_WINDOWS:
            raise ValueError(f"render_window must be one of {', '.join(RENDER_WINDOWS)}, got {self.render_window!r}")
        if not (np.isfinite(self.video_noise_ev) and self.video_noise_ev >= 0):
            raise ValueError(f"video_noise_ev must be a finite number >= 0, got {self.video_noise_ev!r}")

    def sensor(self) -> SensorNoise:
        """The depth sensor model these settings describe."""
        return SensorNoise(**{f.name: getattr(self, f.name) for f in dataclasses.fields(SensorNoise)})

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        if self.rgb_degradation == "none":
            for k in _DEGRADATION_FIELDS:
                del d[k]
        for k, default in {**_VARIANT_FIELDS, **_RENDER_FIELDS}.items():
            if d[k] == default:
                del d[k]

        def plain(v):
            if isinstance(v, dict):
                return {k: plain(x) for k, x in v.items()}
            return list(v) if isinstance(v, tuple) else v

        return plain(d)

    @classmethod
    def from_dict(cls, d: dict) -> "TurntableSettings":
        fields = {f.name: f for f in dataclasses.fields(cls)}
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k in fields}
        for name, kind in (("kinect_rgb", KinectRGB), ("occluders", Occluders)):
            if isinstance(kw.get(name), dict):
                kw[name] = kind(**{k: tuple(v) if isinstance(v, list) else v for k, v in kw[name].items()})
        return cls(**kw)

    def key(self) -> str:
        """Cache key: a hash of the settings and the renderer version."""
        blob = json.dumps({"settings": self.to_dict(), "renderer": RENDERER_VERSION}, sort_keys=True)
        return hashlib.sha1(blob.encode()).hexdigest()[:12]

    # -- derived geometry (shared by the renderer and the tests) ----------------
    def start_angle(self, category: str, instance: int, video: int) -> float:
        """The turntable's (seeded) starting pose angle of one video, degrees."""
        rng = np.random.default_rng([self.seed, zlib.crc32(category.encode()), instance, video, 7])
        return float(rng.uniform(0, 360))

    def poses(self, category: str, instance: int, video: int) -> list[tuple[int, float]]:
        """(frame number, pose in degrees) of each annotated view of a video."""
        s = self.start_angle(category, instance, video)
        n = self.views_per_video
        return [(1 + j * self.frame_step, (s + 360.0 * j / n) % 360.0) for j in range(n)]

    def recording_gains(self, category: str, instance: int, video: int) -> tuple[float, np.ndarray]:
        """Exposure factor and white-balance gains (R, G, B) of one video of the "kinect" set."""
        rng = np.random.default_rng([self.seed, zlib.crc32(category.encode()), instance, video, 13])
        return recording_gains(self.kinect_rgb, rng)

    def recording_noise_gain(self, category: str, instance: int, video: int) -> float:
        """The colour camera's noise gain of one video (1 when ``video_noise_ev`` = 0)."""
        if self.video_noise_ev == 0:
            return 1.0
        rng = np.random.default_rng([self.seed, zlib.crc32(category.encode()), instance, video, 23])
        return float(2.0 ** rng.uniform(-self.video_noise_ev, self.video_noise_ev))

    def camera(self, category: str, instance: int, video: int) -> Camera:
        """The camera of one video (elevation by video, seeded distance jitter)."""
        el = self.elevations_deg[list(self.videos).index(video)]
        rng = np.random.default_rng([self.seed, zlib.crc32(category.encode()), instance, video, 11])
        dist = self.camera_distance_m + rng.uniform(-1, 1) * self.camera_distance_jitter_m
        return camera_for(el, dist, self.target_height_m, f=self.focal_px, cx=self.cx, cy=self.cy,
                          width=self.width, height=self.height, near=self.near_m, far=self.far_m)


# -- the "hard" variant -----------------------------------------------------------------------
#: Values of ``data.turntable.variant``: the embedded set, the hard set, and the three controlled
#: variants whose pose information is placed on purpose (:data:`CONTROLLED_VARIANTS`).
TURNTABLE_VARIANTS = ("default", "hard", "shape-only", "texture-only", "shape-texture")

#: The hard set's colour camera: the "kinect" model with twice the per-video exposure and
#: white-balance drift, 1.4× its shot- and 1.5× its read-noise std (before the per-video
#: noise gain, ``video_noise_ev``), and about half its blur in pixels (the
#: 160×120 frame's pixels are 4× larger; supersample = 4 box-filters each over the
#: 640×480 frame's pixels). [recon] Chosen to be hard, not measured.
HARD_KINECT_RGB = KinectRGB(defocus_sigma_px=0.4, motion_blur_px=0.5, exposure_ev=2.0 / 3.0, exposure_flicker=0.03,
                            wb_sigma=0.16, shot_noise=4e-3, read_noise=4.5e-3, bayer=True)

#: What ``hard_variant`` sets (everything else, the seed, categories, poses and geometry
#: included, stays as given): textureless objects; a 160×120 sensor (focal and principal point
#: / 4, so crops are ~4× smaller: 15-50 px); the kinect colour camera with
#: :data:`HARD_KINECT_RGB` and a per-video noise gain 2**U(±1); no occluders; noisier depth
#: (2× axial noise, 5 % holes in smaller blobs). Two depth constants are per pixel and are
#: scaled to keep their 640×480 meaning: the disparity step stays 1/8 px of the 640-px IR
#: camera (4 × 8 sub-pixel steps of the 160-px frame), and the discontinuity threshold, a
#: depth span over a 3×3 window whose pixels are now 4× wider, is 4 × 2 cm (at 2 cm, a third
#: of the object's pixels are dropped as edges).
HARD_OVERRIDES: dict = dict(
    textureless=True,
    width=160, height=120, focal_px=_SENSOR.focal_px / 4, cx=80.0, cy=60.0,
    supersample=4, crop_margin_px=2,
    rgb_degradation="kinect", kinect_rgb=HARD_KINECT_RGB, occluders=Occluders(prob=0.0), video_noise_ev=1.0,
    noise_coef=2 * _SENSOR.noise_coef, disparity_subpixel=4 * _SENSOR.disparity_subpixel,
    hole_rate=0.05, hole_sigma_px=1.0, edge_threshold_m=4 * _SENSOR.edge_threshold_m,
)


def hard_variant(settings: TurntableSettings = TurntableSettings()) -> TurntableSettings:
    """The "hard" variant of ``settings`` (:data:`HARD_OVERRIDES`); cached under its own key."""
    return dataclasses.replace(settings, **HARD_OVERRIDES)


# -- the controlled variants: where the pose information is, by construction -------------------
#: The asymmetric shapes of the shape-only and shape-texture variants: objects whose geometry
#: tells the yaw (a handle, a head, a cab, a lamp; no symmetric body). Box- and mesh-built.
ASYMMETRIC_CATEGORIES: tuple[str, ...] = ("coffee_mug", "duck", "flashlight", "stapler", "toy_truck")

#: What each controlled variant sets (the seed, poses, cameras and sensors stay as given). All
#: three are lit by ambient light alone (``flat_shading``), so that the colour image holds the
#: silhouette and the painted colours, never shading:
#:   shape-only: the asymmetric shapes in one uniform colour each: the yaw is in the shape
#:       (the depth image; the colour image has only the silhouette);
#:   texture-only: solids of revolution with three vertical stripes each (STRIPED_CATEGORIES):
#:       the yaw is in the paint only; the stripes stand under one disparity step off the
#:       surface, so depth holds no yaw;
#:   shape-texture: the asymmetric shapes with their own multi-coloured parts (and the duck's
#:       texture): the yaw is in both.
CONTROLLED_VARIANTS: dict[str, dict] = {
    "shape-only": dict(categories=ASYMMETRIC_CATEGORIES, textureless=True, flat_shading=True),
    "texture-only": dict(categories=STRIPED_CATEGORIES, flat_shading=True),
    "shape-texture": dict(categories=ASYMMETRIC_CATEGORIES, flat_shading=True),
}


def variant_settings(settings: TurntableSettings, variant: str, categories: tuple[str, ...] | None = None
                     ) -> TurntableSettings:
    """``settings`` as the named variant of :data:`TURNTABLE_VARIANTS`; ``categories`` (if given)
    replaces the variant's own categories."""
    if variant not in TURNTABLE_VARIANTS:
        raise ValueError(f"data.turntable.variant must be one of {', '.join(TURNTABLE_VARIANTS)}, got {variant!r}")
    if variant == "hard":
        settings = hard_variant(settings)
    elif variant in CONTROLLED_VARIANTS:
        settings = dataclasses.replace(settings, **CONTROLLED_VARIANTS[variant])
    if categories is not None:
        settings = dataclasses.replace(settings, categories=tuple(categories))
    return settings
