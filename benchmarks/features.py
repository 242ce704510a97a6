"""Throughput of the descriptors: select_keypoints + geometric_blur (or SIFT), and dHOG.

Prints a table and writes JSON (atomically) so later changes can be compared. The
skimage baseline is a Python loop of ``skimage.feature.hog`` over the same depth crops
(9 orientations, 9x9 cells of 96 // 9 px, 1x1 blocks, L2-Hys), run in the same process.
A second table times our separable Sobel (``rgbdpose.features.edges.sobel_gradients``)
against ``kornia.filters.spatial_gradient(mode="sobel", normalized=True)``, the same filter
(tested to agree), on ``--sobel-shape`` grey images: ours stays only while it is faster.

Usage:
    python benchmarks/features.py [--device cuda] [--size 96] [--batches 1 64 256] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from rgbdpose.features import dhog, geometric_blur, scale_radii, select_keypoints, sift_descriptors  # noqa: E402
from rgbdpose.features.edges import sobel_gradients  # noqa: E402


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def _time(fn, device: str, min_time: float = 0.5, max_reps: int = 50) -> float:
    """Median seconds per call (after one warm-up call)."""
    fn()
    _sync(device)
    times = []
    start = time.perf_counter()
    while len(times) < max_reps and (time.perf_counter() - start < min_time or len(times) < 3):
        t0 = time.perf_counter()
        fn()
        _sync(device)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def _atomic_write_json(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(data, f, indent=2)
    os.replace(tmp, path)


def sobel_row(shape, dev: str, min_time: float = 0.5) -> dict:
    """Median seconds of our Sobel and kornia's on one (B, 1, H, W) grey batch, and their ratio."""
    import kornia

    b, h, w = shape
    grey = torch.rand(b, 1, h, w, generator=torch.Generator().manual_seed(1)).to(dev)
    with torch.no_grad():
        ours = _time(lambda: sobel_gradients(grey), dev, min_time)
        theirs = _time(lambda: kornia.filters.spatial_gradient(grey, mode="sobel", order=1, normalized=True), dev,
                       min_time)
    return {"shape": [b, 1, h, w], "ours_s": ours, "kornia_s": theirs, "kornia_over_ours": theirs / ours}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--size", type=int, default=96)
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 64, 256])
    parser.add_argument("--k", type=int, default=45)
    parser.add_argument("--samples-per-sigma", type=float, default=3.0)
    parser.add_argument("--sobel-shape", type=int, nargs=3, default=[64, 128, 128], metavar=("B", "H", "W"))
    parser.add_argument("--min-time", type=float, default=0.5, help="seconds each timing runs for (at least 3 calls)")
    parser.add_argument("--quick", action="store_true", help="tiny sizes, short timings (a smoke test: seconds)")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "features.json"))
    args = parser.parse_args(argv)
    if args.quick:
        args.size, args.batches, args.k, args.sobel_shape, args.min_time = 48, [2], 10, [2, 32, 32], 0.0
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        parser.error("--device cuda requested but torch.cuda.is_available() is False")
    from skimage.feature import hog as sk_hog

    s, dev = args.size, args.device
    radii = scale_radii(size=s)
    ppc = s // 9
    gen = torch.Generator().manual_seed(0)
    rows = []
    for b in args.batches:
        rgb = torch.rand(b, 3, s, s, generator=gen)
        depth = 0.8 + 0.2 * torch.rand(b, 1, s, s, generator=gen)
        depth[:, :, : s // 8] = 0.0  # a missing band, as in Kinect crops
        rgb_d, depth_d = rgb.to(dev), depth.to(dev)

        def gb():
            kp, ok = select_keypoints(rgb_d, k=args.k)
            return geometric_blur(rgb_d, kp, ok, radii=radii,
                                  samples_per_sigma=args.samples_per_sigma)

        def sift():
            kp, ok = select_keypoints(rgb_d, k=args.k)
            return sift_descriptors(rgb_d, kp, ok, patch_size=2 * round(s * 40 / 160 / 2))

        with torch.no_grad():
            t_gb = _time(gb, dev, args.min_time)
            t_sift = _time(sift, dev, args.min_time)
            t_dhog = _time(lambda: dhog(depth_d), dev, args.min_time)
        depth_np = depth.numpy().astype(np.float64)[:, 0]
        t_sk = _time(lambda: [sk_hog(d, 9, (ppc, ppc), (1, 1), "L2-Hys") for d in depth_np],
                     "cpu", args.min_time, max_reps=10)
        rows.append({
            "batch": b,
            "gb_images_per_s": b / t_gb,
            "sift_images_per_s": b / t_sift,
            "dhog_images_per_s": b / t_dhog,
            "skimage_hog_images_per_s": b / t_sk,
            "dhog_speedup_vs_skimage": t_sk / t_dhog,
        })
    header = f"{'batch':>6} {'GB+kp img/s':>12} {'SIFT+kp img/s':>14} {'dHOG img/s':>12} {'skimage img/s':>14} {'dHOG/sk':>8}"
    print(f"device={dev} size={s}x{s} k={args.k} torch threads={torch.get_num_threads()}")
    print(header)
    for r in rows:
        print(f"{r['batch']:>6} {r['gb_images_per_s']:>12.1f} {r['sift_images_per_s']:>14.1f} {r['dhog_images_per_s']:>12.1f} "
              f"{r['skimage_hog_images_per_s']:>14.1f} {r['dhog_speedup_vs_skimage']:>8.1f}")
    sobel = sobel_row(args.sobel_shape, dev, args.min_time)
    print(f"Sobel on {tuple(args.sobel_shape)} grey images: ours {1e3 * sobel['ours_s']:.1f} ms, "
          f"kornia.filters.spatial_gradient {1e3 * sobel['kornia_s']:.1f} ms (kornia / ours = {sobel['kornia_over_ours']:.2f}x)")
    result = {
        "device": dev,
        "device_name": torch.cuda.get_device_name() if dev.startswith("cuda") else platform.processor(),
        "size": s, "k": args.k, "radii": radii, "samples_per_sigma": args.samples_per_sigma,
        "torch": torch.__version__, "threads": torch.get_num_threads(),
        "load_avg": os.getloadavg() if hasattr(os, "getloadavg") else None,
        "rows": rows,
        "sobel": sobel,
    }
    _atomic_write_json(Path(args.out), result)
    print(f"wrote {args.out}")
    return result


if __name__ == "__main__":
    main()
