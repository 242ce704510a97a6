"""The embedded default dataset: a rendered, Washington-style RGB-D turntable set.

``ensure_turntable(cache_dir)`` renders (once) a set of table-top objects on a
turntable with pybullet's CPU TinyRenderer and writes it in exactly the layout
of the RGB-D Object dataset (Lai et al., ICRA 2011), so that
:class:`rgbdpose.data.RGBDObjectDataset` reads both::

    <root>/<category>/<category>_<k>/<category>_<k>_<video>_<frame>_{crop,depthcrop,maskcrop}.png
                                                                   _{loc,pose}.txt
    <root>/symmetry.json      category -> n-fold symmetry (1 none, 2 two-fold, 0 continuous)
    <root>/settings.json      the settings that made it
    <root>/occluders.json     (rgb_degradation = kinect only) hidden fraction of each occluded frame

Videos 1, 2, 4 are camera elevations 30°, 45°, 60°. Each video turns the object
through 360° in ``views_per_video`` equal steps, starting at its own seeded
angle; annotated frames are numbered 1, 1 + frame_step, … as in the real
dataset after its every-5th-frame subsampling. ``pose.txt`` is the object's yaw
(degrees) against a fixed per-instance reference, the same in all videos.

Command line::

    python -m rgbdpose.data.turntable --out DIR [--views N] [--seed S] [--instances K] [--workers W]
                                      [--rgb-degradation none|kinect] [--variant default|hard]

``rgb_degradation = "kinect"`` renders the same scenes (same poses, crops and depth noise)
through a Kinect v1 colour camera model (:class:`rgbdpose.data.colour_camera.KinectRGB`: blur,
exposure and white-balance drift per video, Bayer sampling, shot and read noise) and puts
partial occluders in front of the object in some frames (:class:`rgbdpose.data.occluders.Occluders`,
real geometry, so in the depth map as well). ``"none"`` is the clean set; the degradation
settings are then left out of its cache key and settings.json.

``variant = "hard"`` (:func:`rgbdpose.data.turntable_settings.hard_variant`) renders the same
instances and poses textureless (one uniform colour per object), through a 160×120 sensor, with
a stronger per-video colour drift and noise and noisier depth; it too is its own cached set.

The settings and their cache key are :mod:`rgbdpose.data.turntable_settings`, the scene and
its renderer :mod:`rgbdpose.data.scene`, the contact sheets :mod:`rgbdpose.data.contact_sheet`;
this module renders, writes and caches the set. See docs/data.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import sys
import time
import zlib
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from .colour_camera import degrade_rgb
from .contact_sheet import write_comparison_sheet, write_contact_sheet
from .objects import CATEGORY_SYMMETRY, make_instance
from .occluders import occluder_candidates
from .png import write_png
from .scene import SceneRenderer
from .turntable_settings import (HARD_OVERRIDES, RENDER_WINDOWS, RENDERER_VERSION, RGB_DEGRADATIONS, TURNTABLE_VARIANTS, TurntableSettings,
                                 hard_variant)

# The settings and the contact sheets are re-exported, so this module is the set's one entry point.
__all__ = ["TurntableSettings", "RENDERER_VERSION", "RGB_DEGRADATIONS", "TURNTABLE_VARIANTS", "hard_variant",
           "ensure_turntable", "render_turntable", "render_frames", "write_contact_sheet", "write_comparison_sheet", "dataset_dir"]


def dataset_dir(cache_dir: str | os.PathLike, settings: TurntableSettings) -> Path:
    """Where ``ensure_turntable`` puts (or finds) the dataset root for these settings."""
    return Path(cache_dir) / f"turntable-{settings.key()}" / "rgbd-dataset"


# -- worker side -------------------------------------------------------------------
_RENDERER: SceneRenderer | None = None


def _worker_init(supersample: int, shadows: bool) -> None:
    global _RENDERER
    _RENDERER = SceneRenderer(supersample=supersample, shadows=shadows)


#: zlib level of each file of a frame. The colour crop is stored (level 0): its sensor noise
#: leaves deflate little to find (a coffee mug's video: 24.0 kB raw a crop, 17.4 kB at level 1),
#: and storing it saves about 0.5 ms a frame writing and 0.15 ms reading it (docs/benchmarks.md),
#: for 6.7 kB more a frame on disk. Depth (5.1 kB of 16.0 at level 1) and mask (0.4 of 8.0) keep
#: level 1. The decoded pixels are the same at any level.
_PNG_LEVEL = {"crop": 0, "depthcrop": 1, "maskcrop": 1}


def _save_png(arr: np.ndarray, path: Path, level: int = 1) -> None:
    # rgbdpose.data.png: the same decoded pixels as Pillow's compress_level=1 files, in a fraction
    # of Pillow's time for these small crops (docs/benchmarks.md)
    write_png(arr, path, level)


def render_frames(settings: TurntableSettings, category: str, instance: int, video: int,
                  frames: Sequence[int] | None = None, renderer: SceneRenderer | None = None
                  ) -> Iterator[tuple[int, float, dict]]:
    """Render the views of one (category, instance, video), as the set holds them.

    Args:
        settings: what to render.
        category, instance, video: which recording.
        frames: the frame numbers to render (default every annotated one); each frame's
            randomness is its own, so a subset renders the same bytes as the whole video.
        renderer: a renderer to reuse (default the worker's own).

    Yields:
        ``(frame, pose, res)``: ``res`` is :meth:`SceneRenderer.render_crop`'s dict.
    """
    st = settings
    r = renderer
    if r is None:
        if _RENDERER is None:  # in-process use
            _worker_init(st.supersample, st.shadows)
        r = _RENDERER
    spec = make_instance(category, instance, st.seed, textureless=st.textureless)
    r.load_object(spec)
    cam = st.camera(category, instance, video)
    noise = st.sensor()
    cat_key = zlib.crc32(category.encode())
    kinect = st.rgb_degradation == "kinect"
    if kinect:
        exposure, wb = st.recording_gains(category, instance, video)
        colour_camera = st.kinect_rgb
        if st.video_noise_ev > 0:  # this video's analog gain
            g = st.recording_noise_gain(category, instance, video)
            colour_camera = dataclasses.replace(colour_camera, shot_noise=colour_camera.shot_noise * g,
                                                read_noise=colour_camera.read_noise * g)
    for frame, pose in st.poses(category, instance, video):
        if frames is not None and frame not in frames:
            continue
        rng = np.random.default_rng([st.seed, cat_key, instance, video, frame])
        extra = {}
        if kinect:
            # The colour camera and the occluders draw from their own streams, so the light
            # and the depth noise of a frame are those of the clean set.
            rgb_rng = np.random.default_rng([st.seed, cat_key, instance, video, frame, 17])
            occ_rng = np.random.default_rng([st.seed, cat_key, instance, video, frame, 19])
            gain = exposure * float(np.exp(st.kinect_rgb.exposure_flicker * rgb_rng.standard_normal()))

            def camera_model(rgb, loc, gain=gain, rgb_rng=rgb_rng):
                phase = ((loc[0] - 1) % 2, (loc[1] - 1) % 2)
                return degrade_rgb(rgb, colour_camera, rgb_rng, exposure=gain, wb=wb, phase=phase)

            extra = dict(rgb_model=camera_model, occluders=occluder_candidates(spec, cam, st.occluders, occ_rng),
                         coverage=(st.occluders.coverage_min, st.occluders.coverage_max))
        res = r.render_crop(cam, spec.ref_yaw_deg + pose, rng, noise=noise, margin_frac=st.crop_margin_frac,
                            margin_px=st.crop_margin_px, rgb_noise=st.rgb_noise, flat=st.flat_shading,
                            window=st.render_window, **extra)
        yield frame, pose, res


def _render_task(args) -> tuple[int, dict[str, float]]:
    """Render every view of one (category, instance, video) into ``root``."""
    settings_dict, category, instance, video, root = args
    st = TurntableSettings.from_dict(settings_dict)
    name = f"{category}_{instance}"
    out = Path(root) / category / name
    out.mkdir(parents=True, exist_ok=True)
    hidden = {}
    for frame, pose, res in render_frames(st, category, instance, video):
        stem = out / f"{name}_{video}_{frame}"
        if res["coverage"] > 0:
            hidden[stem.name] = round(res["coverage"], 4)
        for kind, key in (("crop", "rgb"), ("depthcrop", "depth"), ("maskcrop", "mask")):
            _save_png(res[key], Path(f"{stem}_{kind}.png"), _PNG_LEVEL[kind])
        Path(f"{stem}_loc.txt").write_text(f"{res['loc'][0]},{res['loc'][1]}\n")
        Path(f"{stem}_pose.txt").write_text(f"{pose:.4f}\n")
    return len(st.poses(category, instance, video)), hidden


def render_turntable(root: str | os.PathLike, settings: TurntableSettings = TurntableSettings(), workers: int = 2,
                     progress: bool = True) -> Path:
    """Render the whole set into ``root`` (no caching; see :func:`ensure_turntable`).

    Returns:
        ``root`` as a Path.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    tasks = [(settings.to_dict(), c, k, v, str(root))
             for c in settings.categories for k in range(1, settings.instances_per_category + 1)
             for v in settings.videos]
    total = len(tasks) * settings.views_per_video
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total, desc="rendering turntable", unit="frame", file=sys.stderr)
    hidden: dict[str, float] = {}
    try:
        if workers <= 1:
            for t in tasks:
                n, h = _render_task(t)
                hidden.update(h)
                if bar is not None:
                    bar.update(n)
        else:
            import multiprocessing as mp

            method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
            ctx = mp.get_context(method)
            with ctx.Pool(workers, initializer=_worker_init, initargs=(settings.supersample, settings.shadows)) as pool:
                for n, h in pool.imap_unordered(_render_task, tasks):
                    hidden.update(h)
                    if bar is not None:
                        bar.update(n)
    finally:
        if bar is not None:
            bar.close()
    sym = {c: CATEGORY_SYMMETRY[c] for c in settings.categories}
    (root / "symmetry.json").write_text(json.dumps(sym, indent=2, sort_keys=True) + "\n")
    (root / "settings.json").write_text(
        json.dumps({"settings": settings.to_dict(), "renderer": RENDERER_VERSION}, indent=2, sort_keys=True) + "\n")
    if settings.rgb_degradation != "none":
        (root / "occluders.json").write_text(json.dumps(hidden, indent=1, sort_keys=True) + "\n")
    return root


def ensure_turntable(cache_dir: str | os.PathLike, settings: TurntableSettings = TurntableSettings(),
                     workers: int = 2, progress: bool = True) -> Path:
    """Return the root of the rendered set for ``settings``, rendering it first if needed.

    The set lives in ``cache_dir/turntable-<key>/rgbd-dataset`` where ``key``
    hashes the settings and :data:`RENDERER_VERSION`. It is rendered into a
    temporary folder beside it and renamed into place, so an interrupted run
    leaves no half-written set; a second call re-renders nothing.

    Args:
        cache_dir: cache folder (created if needed).
        settings: what to render.
        workers: worker processes (each with its own pybullet connection).
        progress: show a tqdm progress bar.

    Returns:
        Path of the dataset root (pass it to ``RGBDObjectDataset``).
    """
    if not isinstance(settings, TurntableSettings):
        raise TypeError(f"settings must be a TurntableSettings, got {type(settings).__name__}")
    final = dataset_dir(cache_dir, settings)
    if (final / "symmetry.json").is_file():
        return final
    final.parent.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.parent.parent / f".tmp-{final.parent.name}-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        t0 = time.perf_counter()
        render_turntable(tmp / "rgbd-dataset", settings, workers=workers, progress=progress)
        elapsed = time.perf_counter() - t0
        (tmp / "render_time.txt").write_text(f"{elapsed:.1f} s with {workers} workers\n")
        try:
            os.rename(tmp, final.parent)
        except OSError:
            if not (final / "symmetry.json").is_file():  # someone else won the race, or a real error
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return final


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rgbdpose.data.turntable", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="cache folder; the set goes to OUT/turntable-<key>/rgbd-dataset")
    d = TurntableSettings()
    ap.add_argument("--views", type=int, default=d.views_per_video, help="annotated views per video")
    ap.add_argument("--seed", type=int, default=d.seed)
    ap.add_argument("--instances", type=int, default=d.instances_per_category)
    ap.add_argument("--categories", nargs="+", default=list(d.categories), choices=sorted(CATEGORY_SYMMETRY))
    ap.add_argument("--hole-rate", type=float, default=None,
                    help=f"depth hole fraction (default {d.hole_rate}; the hard variant's {HARD_OVERRIDES['hole_rate']})")
    ap.add_argument("--rgb-degradation", default=d.rgb_degradation, choices=RGB_DEGRADATIONS,
                    help="kinect: Kinect v1 colour camera model and partial occluders")
    ap.add_argument("--variant", default="default", choices=TURNTABLE_VARIANTS,
                    help="hard: textureless objects, 160x120 frames, stronger colour drift and noise, noisier depth; "
                         "shape-only / texture-only / shape-texture: the controlled variants (docs/data.md)")
    ap.add_argument("--supersample", type=int, default=None,
                    help="colour sub-samples a pixel per axis (default: as train.py, dataset version 2: 1, "
                         "the hard variant 4; version 1: 2)")
    ap.add_argument("--window", default="crop", choices=RENDER_WINDOWS,
                    help="render window (default crop, as train.py; version 1: box)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    from .settings import EmbeddedSetSettings  # the run's choice of set, so this renders what train.py reads

    cats = tuple(a.categories) if a.categories != list(d.categories) else None
    try:
        st = EmbeddedSetSettings(instances_per_category=a.instances, views_per_video=a.views, seed=a.seed,
                                 categories=cats, rgb_degradation=a.rgb_degradation, variant=a.variant,
                                 render_window=a.window, supersample=a.supersample).render_settings()
    except ValueError as e:
        ap.error(str(e))
    if a.hole_rate is not None:
        st = dataclasses.replace(st, hole_rate=a.hole_rate)
    t0 = time.perf_counter()
    root = ensure_turntable(a.out, st, workers=a.workers, progress=not a.no_progress)
    sheet = write_contact_sheet(root, root.parent / "contact_sheet.png")
    print(f"dataset: {root}\ncontact sheet: {sheet}\n({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
