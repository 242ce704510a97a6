"""The renderer's pixel window (``data.turntable.render_window``): box, crop and full, on the same frames.

Renders the same frames (instance 1 of each category, ``--frames`` spread over each video's turn)
with each window of :data:`rgbdpose.data.window.RENDER_WINDOWS` in one process, one renderer
per window, and reports per window: the pixels rasterised a frame, the time a frame (the
renderer's ``render_window`` calls, and all of ``render_crop``: light, crop, depth sensor, colour),
the ratio to ``box`` (today's default); and against ``full`` (the whole 640×480 frame) how the
crops differ: the same box (loc and size) or not, and then the largest difference in grey levels,
depth mm and mask pixels (:func:`rgbdpose.data.window.crop_differences`).

Usage::

    python benchmarks/render_window.py [--frames 2] [--categories ...] [--variant default|hard|...]
                                       [--videos 1 2 4] [--rgb-degradation none|kinect] [--windows box crop full]
                                       [--out benchmarks/results/render_window.json]
    python benchmarks/render_window.py --quick      # one frame of one category: a smoke run
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rgbdpose.atomic import write_json  # noqa: E402
from rgbdpose.data.scene import SceneRenderer  # noqa: E402
from rgbdpose.data.turntable import render_frames  # noqa: E402
from rgbdpose.data.turntable_settings import RGB_DEGRADATIONS, TURNTABLE_VARIANTS, TurntableSettings, variant_settings  # noqa: E402
from rgbdpose.data.window import RENDER_WINDOWS, crop_differences  # noqa: E402


class TimedRenderer(SceneRenderer):
    """A renderer that counts the pixels and the time of its ``render_window`` calls."""

    def __init__(self, *a, **k) -> None:
        super().__init__(*a, **k)
        self.pixels = 0
        self.seconds = 0.0

    def render_window(self, cam, x0, y0, w, h, light=None):
        t0 = time.perf_counter()
        out = super().render_window(cam, x0, y0, w, h, light)
        self.seconds += time.perf_counter() - t0
        self.pixels += w * h
        return out


def frames_of(st: TurntableSettings, n: int) -> list[int]:
    """``n`` frame numbers spread over a video's turn."""
    frames = [f for f, _ in st.poses(st.categories[0], 1, st.videos[0])]
    return frames[:: max(1, len(frames) // n)][:n]


def measure(st: TurntableSettings, windows: list[str], n_frames: int) -> list[dict]:
    """One row per (category, video, frame): each window's pixels and times, and the crops' differences to full."""
    renderers = {w: TimedRenderer(st.supersample, st.shadows) for w in windows}
    rows = []
    try:
        for c in st.categories:
            for v in st.videos:
                frames = frames_of(st, n_frames)
                res = {}
                for w in windows:
                    r = renderers[w]
                    r.pixels, r.seconds, t0 = 0, 0.0, time.perf_counter()
                    got = list(render_frames(dataclasses.replace(st, render_window=w), c, 1, v, frames, renderer=r))
                    res[w] = dict(out=got, total_s=time.perf_counter() - t0, window_s=r.seconds, pixels=r.pixels)
                for i, frame in enumerate(frames):
                    row = dict(category=c, video=v, frame=frame)
                    for w in windows:
                        k = len(frames)
                        row[w] = dict(pixels=res[w]["pixels"] / k, window_ms=1000 * res[w]["window_s"] / k,
                                      frame_ms=1000 * res[w]["total_s"] / k)
                        if "full" in windows and w != "full":
                            a, b = res[w]["out"][i], res["full"]["out"][i]
                            row[w]["vs_full"] = crop_differences(a[2], b[2]) | {"pose": abs(a[1] - b[1])}
                    crop = res[windows[0]]["out"][i][2]["rgb"]
                    row["crop_px"] = int(crop.shape[0] * crop.shape[1])
                    rows.append(row)
    finally:
        for r in renderers.values():
            r.close()
    return rows


def summarise(rows: list[dict], windows: list[str]) -> dict:
    """Per window: mean pixels and times a frame, the ratio of box's time to its, and the worst differences to full."""
    out = {}
    for w in windows:
        px = np.mean([r[w]["pixels"] for r in rows])
        s = dict(pixels=float(px), window_ms=float(np.mean([r[w]["window_ms"] for r in rows])),
                 frame_ms=float(np.mean([r[w]["frame_ms"] for r in rows])))
        if "box" in windows:
            s["box_time_over_this"] = float(np.mean([r["box"]["frame_ms"] for r in rows]) / s["frame_ms"])
        d = [r[w]["vs_full"] for r in rows if "vs_full" in r[w]]
        if d:
            same = [x for x in d if x["same_box"]]
            s["vs_full"] = dict(frames=len(d), same_box=len(same),
                                **{k: max(x[k] for x in same) if same else None
                                   for k in ("rgb_max", "depth_max_mm", "depth_px", "clean_max_mm", "mask_px", "coverage", "pose")})
        out[w] = s
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=2, help="frames a video")
    ap.add_argument("--categories", nargs="+", default=None)
    ap.add_argument("--videos", nargs="+", type=int, default=None, help="a subset of the videos (1 2 4)")
    ap.add_argument("--variant", default="default", choices=TURNTABLE_VARIANTS)
    ap.add_argument("--rgb-degradation", default="none", choices=RGB_DEGRADATIONS)
    ap.add_argument("--windows", nargs="+", default=list(RENDER_WINDOWS), choices=RENDER_WINDOWS)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "render_window.json"))
    ap.add_argument("--quick", action="store_true", help="one frame of one category, one video")
    a = ap.parse_args(argv)
    st = variant_settings(TurntableSettings(rgb_degradation=a.rgb_degradation), a.variant,
                          tuple(a.categories) if a.categories else None)
    if a.quick:
        st = dataclasses.replace(st, categories=st.categories[:1])
        a.videos = st.videos[:1]
    if a.videos:
        keep = [i for i, v in enumerate(st.videos) if v in a.videos]
        st = dataclasses.replace(st, videos=tuple(st.videos[i] for i in keep),
                                 elevations_deg=tuple(st.elevations_deg[i] for i in keep))
    t0 = time.perf_counter()
    rows = measure(st, a.windows, 1 if a.quick else a.frames)
    summary = summarise(rows, a.windows)
    print(f"{len(rows)} frames ({a.variant}, rgb_degradation={a.rgb_degradation}); median crop "
          f"{np.median([r['crop_px'] for r in rows]):.0f} px")
    print(f"{'window':>7} {'px a frame':>11} {'render_window ms':>17} {'frame ms':>9} {'box / this':>11} "
          f"{'same box':>9} {'grey max':>9} {'mm max':>7} {'mask px':>8}")
    for w, s in summary.items():
        v = s.get("vs_full", {})
        print(f"{w:>7} {s['pixels']:>11.0f} {s['window_ms']:>17.1f} {s['frame_ms']:>9.1f} "
              f"{s.get('box_time_over_this', float('nan')):>11.2f} "
              f"{(str(v['same_box']) + '/' + str(v['frames'])) if v else '–':>9} {str(v.get('rgb_max', '–')):>9} "
              f"{str(v.get('depth_max_mm', '–')):>7} {str(v.get('mask_px', '–')):>8}")
    write_json(Path(a.out), dict(variant=a.variant, rgb_degradation=a.rgb_degradation, windows=a.windows,
                                 frames_per_video=1 if a.quick else a.frames, quick=a.quick, summary=summary, rows=rows,
                                 wall_s=round(time.perf_counter() - t0, 1),
                                 machine=platform.processor() or platform.machine(), python=platform.python_version()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
