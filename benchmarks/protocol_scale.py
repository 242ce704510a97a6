"""Protocol-sized benchmark: one category end to end, and a sweep over training-set size.

One real RGB-D Object category has about 600 training images (videos 1 and 4 after the
every-5th-frame subsampling) and 300 test images (video 2). This script renders (once, into
``--cache-dir``) a turntable set of that size, ``coffee_mug`` x 6 instances x 50 views per
video, and times every stage of the pipeline as the library runs it:

    load      read PNGs + collate to 128x128 (batches of 64)
    features  GB + keypoints + dHOG (``compute_features``)
    embedding (total)  ``CategoryEmbedding.fit``, which holds the package's ranges
      graph             local-feature kNN graph (``local_feature_graph``), which holds
      knn               its neighbour search
      eigensolver       the Laplacian-eigenmap eigensolvers (``laplacian_eigenmaps``: the
                        local graph's and the dHOG one's)
      global_embedding  the dHOG eigenmap (``GlobalEmbedding.fit``)
    kernels   training set kernel K and RBF G (``ImageKernels``)
    test_kernels  out-of-sample embedding of the test images + test-vs-train kernels
    fit:<m>, predict:<m>  ``PoseRegressor(m)`` for each method, on the shared kernels

The inner stages are the package's own named ranges (``rgbdpose.profiling.stage``), read by
a ``StageClock``: no package function is replaced, and a range that moves with its code
keeps its name.

Peak memory per stage: on CPU the process's peak resident set (``VmHWM`` of
``/proc/self/status``), reset before each stage by writing ``5`` to ``/proc/self/clear_refs``
(Linux >= 4.0), reported as the peak and as the peak minus the resident set at the stage's
start. On CUDA also ``torch.cuda.max_memory_allocated`` (reset per stage).

The sweep subsamples the training set to N images (evenly spaced over the sorted training
list, so every instance and both videos stay in) with the test set fixed at all 300 test
images, and fits the log-log slope of time (and of peak-memory delta) against N per stage
over N >= 200.

``--knn approx`` and ``--set-kernel rff`` (both: ``--scalable``) time the sub-quadratic paths:
the approximate neighbour search of the graph and the random-Fourier set kernel.

Usage::

    python benchmarks/protocol_scale.py [--device cpu|cuda] [--sizes 50 100 200 400 600]
        [--out benchmarks/results/protocol_scale.json] [--cache-dir /work/cache]
        [--knn exact|approx] [--set-kernel exact|rff] [--scalable]

Writes the JSON atomically and a log-log plot beside it (``.png``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rgbdpose.data import RGBDObjectDataset, TurntableSettings, collate, ensure_turntable  # noqa: E402
from rgbdpose.embedding.category import CategoryEmbedding  # noqa: E402
from rgbdpose.embedding.settings import PAPER_DIMS, EmbeddingSettings  # noqa: E402
from rgbdpose.evaluation.metrics import angular_error  # noqa: E402
from rgbdpose.features.descriptors import FeatureSet, compute_features  # noqa: E402
from rgbdpose.features.settings import FeatureSettings  # noqa: E402
from rgbdpose.kernels.settings import KernelSettings  # noqa: E402
from rgbdpose.kernels.stage import ImageKernels  # noqa: E402
from rgbdpose.regression.registry import names  # noqa: E402
from rgbdpose.profiling import StageClock  # noqa: E402
from rgbdpose.regression.pose import PoseRegressor  # noqa: E402
from rgbdpose.regression.settings import LearnedSettings, RegressionSettings  # noqa: E402

METHODS = tuple(names(default=True, kernels=True))  # the default run's kernel methods
CATEGORY = "coffee_mug"
#: The scale targets that the sweep is judged against (seconds, and the log-log slope of time in N).
TARGET_CPU_S = 300.0
TARGET_GPU_S = 20.0
TARGET_SLOPE = 1.3
#: ``--quick``: short learned-MKL runs (a smoke test, not a measurement).
QUICK_REGRESSION = RegressionSettings(learned=LearnedSettings(steps=10, scale_evaluations=2))


# ----------------------------------------------------------------------------- memory
def _status_kb(field: str) -> float:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return float(line.split()[1])
    except OSError:
        pass
    return float("nan")


def _reset_peak() -> bool:
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


#: The package's named ranges (:mod:`rgbdpose.profiling`) that the tables report.
PACKAGE_RANGES = ("graph", "knn", "eigensolver", "global_embedding")


class Recorder(StageClock):
    """Wall time and peak memory per named range (accumulated when a range repeats).

    A :class:`rgbdpose.profiling.StageClock` that records the ranges it opens itself
    (``with rec("kernels"):``) and, inside them, the package's own ``ranges``; nothing of the
    package is replaced to time it. Ranges may nest: a range's peak is the highest resident
    set seen while it was open, inner ranges included (each inner range resets the kernel's
    peak counter, so the open ones take the counter's value first).
    """

    def __init__(self, device: str, ranges=PACKAGE_RANGES):
        super().__init__(cuda_sync=device.startswith("cuda"))
        self.device = device
        self.ranges = set(ranges)
        self.rows: dict[str, dict] = {}
        self.can_reset = _reset_peak()
        self._frames: list[dict] = []  # the recorded ranges open now, outermost first
        self._cuda = device.startswith("cuda")

    @contextmanager
    def __call__(self, name: str):
        self.ranges.add(name)
        with super().__call__(name):
            yield

    def wants(self, name: str) -> bool:
        return name in self.ranges

    def _fold(self) -> None:
        """Carry the peak counters into every open range before they are reset."""
        hwm = _status_kb("VmHWM")
        cuda = torch.cuda.max_memory_allocated() if self._cuda else 0
        for f in self._frames:
            f["hwm"] = max(f["hwm"], hwm)
            f["cuda"] = max(f["cuda"], cuda)

    def on_enter(self, name: str) -> None:
        self._fold()
        _reset_peak()
        if self._cuda:
            torch.cuda.reset_peak_memory_stats()
        rss0 = _status_kb("VmRSS")
        cuda0 = torch.cuda.memory_allocated() if self._cuda else 0
        self._frames.append({"rss0": rss0, "hwm": rss0, "cuda0": cuda0, "cuda": cuda0})

    def on_exit(self, name: str, seconds: float) -> None:
        self._fold()
        f = self._frames.pop()
        r = self.rows.setdefault(name, {"seconds": 0.0, "peak_rss_mb": 0.0, "peak_rss_delta_mb": 0.0})
        r["seconds"] += seconds
        r["peak_rss_mb"] = max(r["peak_rss_mb"], f["hwm"] / 1024)
        r["peak_rss_delta_mb"] = max(r["peak_rss_delta_mb"], (f["hwm"] - f["rss0"]) / 1024)
        if self._cuda:
            r["cuda_peak_mb"] = max(r.get("cuda_peak_mb", 0.0), f["cuda"] / 2**20)
            r["cuda_peak_delta_mb"] = max(r.get("cuda_peak_delta_mb", 0.0), (f["cuda"] - f["cuda0"]) / 2**20)


# ----------------------------------------------------------------------------- stages
def load_features(ds, idx, device, rec: Recorder, suffix="", batch=64, size=128) -> FeatureSet:
    settings = FeatureSettings()
    parts = []
    for i in range(0, len(idx), batch):
        with rec("load" + suffix):
            b = collate([ds[j] for j in idx[i : i + batch]], size=(size, size))
            for k in ("rgb", "depth", "mask"):
                b[k] = b[k].to(device)
        with rec("features" + suffix):
            parts.append(compute_features(b, settings))
    return FeatureSet.cat(parts)


def run_category(train: FeatureSet, test: FeatureSet, device: str, rec: Recorder, seed: int = 0,
                 knn: str = "exact", set_kernel: str = "exact", quick: bool = False) -> dict:
    """Embedding, kernels, and every method's fit/predict on one category; returns accuracy."""
    n = len(train)
    dhog_dim = min(PAPER_DIMS["dhog_dim"], n - 2)  # CategoryEmbedding needs dhog_dim < n (only bites at N = 50)
    emb = CategoryEmbedding(EmbeddingSettings(dhog_dim=dhog_dim, knn=knn), seed=seed)
    with rec("embedding (total)"):  # holds the package's graph, knn, eigensolver, global_embedding
        emb.fit(train)
    with rec("kernels"):
        kernels = ImageKernels(emb, train, KernelSettings(set_kernel=set_kernel, seed=seed))
    with rec("test_kernels"):
        kernels.test(test)
    acc = {}
    truth = test.poses.cpu().numpy()
    for m in METHODS:
        with rec(f"fit:{m}"):
            reg = PoseRegressor(m, QUICK_REGRESSION if quick else RegressionSettings(), seed=seed).fit(train, kernels)
        with rec(f"predict:{m}"):
            pred = reg.predict(test, kernels)
        err = angular_error(pred, truth)
        acc[m] = {"median_error_deg": float(np.median(err)), "acc_at_45deg": float((err <= 45).mean())}
    return {"dhog_dim": dhog_dim, "accuracy": acc}


def sweep_row(train_ds, test: FeatureSet, n: int, dev: str, seed: int, paths: dict) -> dict:
    """One sweep size: load + features of N training images, then every later stage."""
    idx = subsample(len(train_ds), n)
    rec_n = Recorder(dev)
    sub = load_features(train_ds, idx, dev, rec_n)  # load + features of the N training images
    info_n = run_category(sub, test, dev, rec_n, seed=seed, **paths)
    return {"n_train": len(idx), "stages": rec_n.rows, "accuracy": info_n["accuracy"], "dhog_dim": info_n["dhog_dim"],
            "note": "load/features time the N training images; the 300 test features are computed before"}


def subsample(n_total: int, n: int) -> list[int]:
    """Evenly spaced indices (covers every instance and both videos of the sorted list)."""
    if n >= n_total:
        return list(range(n_total))
    return sorted(set(np.linspace(0, n_total - 1, n).round().astype(int).tolist()))


# ----------------------------------------------------------------------------- output
def atomic_write_json(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(data, f, indent=2)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def loglog_slope(ns, ys) -> float | None:
    pts = [(n, y) for n, y in zip(ns, ys) if n >= 200 and y is not None and y > 0]
    if len(pts) < 2:
        return None
    x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(x, y, 1)[0])


def uptime() -> str:
    try:
        with open("/proc/loadavg") as f:
            return f.read().strip()
    except OSError:
        return "unknown"


#: Stages whose time at the largest N is below this are timing noise; not judged for slope.
MIN_JUDGED_S = 1.0
CHEAP = "fit+predict (5 other methods)"


def add_cheap_total(stages: dict) -> dict:
    """Sum of fit and predict of every method except mkl-learned (each well under a second)."""
    keys = [k for k in stages if (k.startswith("fit:") or k.startswith("predict:")) and "mkl-learned" not in k]
    if keys:
        stages[CHEAP] = {"seconds": sum(stages[k]["seconds"] for k in keys),
                         "peak_rss_delta_mb": max(stages[k].get("peak_rss_delta_mb", 0.0) for k in keys)}
    return stages


PLOT_STAGES = ("load", "features", "graph", "eigensolver", "kernels", "test_kernels", "fit:mkl-learned", CHEAP)


def plot(sweep: list[dict], stages: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    ns = np.array([r["n_train"] for r in sweep], dtype=float)
    for s in [s for s in PLOT_STAGES if s in stages]:
        ts = [r["stages"].get(s, {}).get("seconds") for r in sweep]
        if all(t is not None and t > 0 for t in ts):
            axes[0].loglog(ns, ts, marker="o", label=s)
        ms = [r["stages"].get(s, {}).get("peak_rss_delta_mb") for r in sweep]
        if all(m is not None and m > 0 for m in ms):
            axes[1].loglog(ns, ms, marker="o", label=s)
    for ax, lab in ((axes[0], "seconds"), (axes[1], "peak RSS growth within the stage (MB)")):
        if ax.lines:
            y0 = float(np.exp(np.mean(np.log(ax.lines[0].get_ydata()))))
            ax.loglog(ns, y0 * ns / ns.mean(), "k--", lw=0.8, label="∝ N")
            ax.loglog(ns, y0 * (ns / ns.mean()) ** 2, "k:", lw=0.8, label="∝ N²")
        ax.set_xlabel("training images N (test fixed at 300)")
        ax.set_ylabel(lab)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_title("time per stage")
    axes[1].set_title("peak memory per stage")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report(full: dict, sweep: list[dict], dev: str):
    """Print the tables; return the time and memory slopes and the pass/fail per stage."""
    n_total, test = full["n_train"], range(full["n_test"])
    full_s = full["end_to_end_s"]
    stages = list(full["stages"].keys())
    ns = [r["n_train"] for r in sweep]
    slopes, mem_slopes = {}, {}
    for s in stages:
        slopes[s] = loglog_slope(ns, [r["stages"].get(s, {}).get("seconds") for r in sweep])
        mem_slopes[s] = loglog_slope(ns, [r["stages"].get(s, {}).get("peak_rss_delta_mb") for r in sweep])
    mem_key = "cuda_peak_mb" if dev == "cuda" else "peak_rss_mb"
    print()
    print(f"full category ({n_total} train / {len(test)} test), device {dev}")
    print(f"{'stage':<20}{'seconds':>9}{'peak MB':>9}{'ΔMB':>8}")
    for s, r in full["stages"].items():
        print(f"{s:<20}{r['seconds']:>9.2f}{r.get(mem_key, float('nan')):>9.0f}{r.get('peak_rss_delta_mb', float('nan')):>8.0f}")
    print(f"{'end to end':<20}{full_s:>9.2f}")
    print()
    head = f"{'stage':<20}" + "".join(f"{'N=' + str(n):>9}" for n in ns) + f"{'slope t':>9}{'slope m':>9}  <= N^{TARGET_SLOPE}"
    print("sweep: seconds per stage (test set fixed at 300 images); slopes fitted over N >= 200")
    print(head)
    verdict = {}
    for s in stages:
        vals = "".join(f"{r['stages'].get(s, {}).get('seconds', float('nan')):>9.2f}" for r in sweep)
        sl, ms = slopes[s], mem_slopes[s]
        big = (sweep[-1]["stages"].get(s, {}).get("seconds") or 0.0) >= MIN_JUDGED_S
        ok = None if sl is None or not big else bool(sl <= TARGET_SLOPE)
        verdict[s] = ok
        print(f"{s:<20}{vals}{'' if sl is None else f'{sl:>9.2f}'}{'' if ms is None else f'{ms:>9.2f}'}"
              f"  {'- (too small to judge)' if ok is None and sl is not None else '-' if ok is None else ('PASS' if ok else 'FAIL')}")
    print()
    print("sweep: peak RSS growth within the stage (MB)")
    for s in stages:
        vals = "".join(f"{r['stages'].get(s, {}).get('peak_rss_delta_mb', float('nan')):>9.0f}" for r in sweep)
        print(f"{s:<20}{vals}")
    print()
    print(f"accuracy (median error deg / acc@45) at N = {n_total}: " + ", ".join(
        f"{m} {a['median_error_deg']:.1f}/{a['acc_at_45deg']:.2f}" for m, a in full["accuracy"].items()))

    k = full["stages"].get("kernels", {}).get("seconds")
    if k:
        print("set kernel cost per training-kernel entry (µs): " + ", ".join(
            f"N={r['n_train']}: {1e6 * r['stages']['kernels']['seconds'] / r['n_train'] ** 2:.0f}" for r in sweep))
    return slopes, mem_slopes, verdict


# ----------------------------------------------------------------------------- main
def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    ap.add_argument("--sizes", type=int, nargs="+", default=[50, 100, 200, 400, 600])
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "protocol_scale.json")
    ap.add_argument("--cache-dir", default="/work/cache")
    ap.add_argument("--instances", type=int, default=6)
    ap.add_argument("--views", type=int, default=50)
    ap.add_argument("--workers", type=int, default=2, help="render workers (only if the set is not cached)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--knn", default="exact", choices=["exact", "approx"], help="local-graph neighbour search")
    ap.add_argument("--set-kernel", default="exact", choices=["exact", "rff"], help="visual set kernel")
    ap.add_argument("--scalable", action="store_true", help="shorthand for --knn approx --set-kernel rff")
    ap.add_argument("--isolate", action=argparse.BooleanOptionalAction, default=True,
                    help="run each sweep size in a fresh process, so per-stage memory growth is comparable across N")
    ap.add_argument("--child-size", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--child-out", type=Path, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--replot", action="store_true", help="re-print the tables and re-draw the plot from --out")
    ap.add_argument("--quick", action="store_true",
                    help="a tiny set (1 instance x 10 views), one sweep size, no warm-up (a smoke test: seconds)")
    args = ap.parse_args(argv)
    if args.quick:
        args.instances, args.views, args.sizes, args.isolate = 1, 10, [10], False
    if args.scalable:
        args.knn, args.set_kernel = "approx", "rff"
    paths = dict(knn=args.knn, set_kernel=args.set_kernel, quick=args.quick)
    if args.replot:
        res = json.loads(args.out.read_text())
        for r in res["sweep"]:
            add_cheap_total(r["stages"])
        add_cheap_total(res["full"]["stages"])
        res["slopes_time"], res["slopes_memory"], res["slope_pass"] = report(res["full"], res["sweep"], res["meta"]["device"])
        atomic_write_json(args.out, res)
        plot(res["sweep"], list(res["full"]["stages"]), args.out.with_suffix(".png"))
        return res
    if args.device == "cuda" and not torch.cuda.is_available():
        ap.error("--device cuda requested but torch.cuda.is_available() is False")
    if any(n < 10 for n in args.sizes):
        ap.error(f"--sizes must all be >= 10 training images, got {args.sizes}")
    dev = args.device
    load_before = uptime()
    t_start = time.perf_counter()

    settings = TurntableSettings(categories=(CATEGORY,), instances_per_category=args.instances,
                                 views_per_video=args.views)
    t0 = time.perf_counter()
    root = ensure_turntable(args.cache_dir, settings, workers=args.workers, progress=False)
    render_s = time.perf_counter() - t0
    train_ds = RGBDObjectDataset(root, categories=[CATEGORY], videos=(1, 4))
    test_ds = RGBDObjectDataset(root, categories=[CATEGORY], videos=(2,))
    n_total = len(train_ds)
    print(f"{root}: {n_total} train / {len(test_ds)} test images; device {dev}, torch {torch.__version__}, "
          f"threads {torch.get_num_threads()}; loadavg {load_before}", flush=True)

    # Warm-up (not recorded): first-call costs (lazy imports, BLAS/LAPACK and CUDA context
    # start-up) would otherwise land in whichever stage runs first.
    t0 = time.perf_counter()
    if not args.quick:
        wi = subsample(n_total, 20)
        run_category(load_features(train_ds, wi, dev, Recorder(dev)), load_features(test_ds, list(range(10)), dev,
                     Recorder(dev)), dev, Recorder(dev), seed=args.seed, **paths)
    warmup_s = time.perf_counter() - t0
    print(f"warm-up (20 train / 10 test images, not counted): {warmup_s:.1f} s", flush=True)

    if args.child_size is not None:  # one sweep size in this (fresh) process; see --isolate
        test = load_features(test_ds, list(range(len(test_ds))), dev, Recorder(dev))
        atomic_write_json(args.child_out, sweep_row(train_ds, test, args.child_size, dev, args.seed, paths))
        return {}

    # Full category end to end (features included), on fresh data.
    rec = Recorder(dev)
    t_full = time.perf_counter()
    train_full = load_features(train_ds, list(range(n_total)), dev, rec)
    test = load_features(test_ds, list(range(len(test_ds))), dev, rec, suffix=" (test)")
    info = run_category(train_full, test, dev, rec, seed=args.seed, **paths)
    full_s = time.perf_counter() - t_full
    full = {"n_train": n_total, "n_test": len(test), "end_to_end_s": full_s, "stages": rec.rows, **info,
            "valid_features": int(train_full.valid.sum())}
    target = TARGET_GPU_S if dev == "cuda" else TARGET_CPU_S
    print(f"full category: {full_s:.1f} s end to end (target < {target:.0f} s: "
          f"{'PASS' if full_s < target else 'FAIL'}); {full['valid_features']} local features", flush=True)

    # Sweep: subsample the (already computed) training descriptors for the later stages; the
    # per-image stages (load, features) are re-timed on the subset's own images.
    sweep = []
    for n in args.sizes:
        # Every size is run afresh, the full size too: the full run above is the first pass
        # over the images (cold page cache, fresh allocator) and was up to 2x slower per
        # image in load/features than the same work repeated, which bent the fitted slopes.
        # With --isolate (default) each size runs in its own process: otherwise memory that
        # the allocator kept from the full run hides every later stage's growth.
        if args.isolate:
            with tempfile.TemporaryDirectory() as tmp:
                out = Path(tmp) / "row.json"
                cmd = [sys.executable, str(Path(__file__).resolve()), "--child-size", str(n), "--child-out", str(out),
                       "--device", dev, "--cache-dir", str(args.cache_dir), "--instances", str(args.instances),
                       "--views", str(args.views), "--seed", str(args.seed), "--knn", args.knn,
                       "--set-kernel", args.set_kernel, *(["--quick"] if args.quick else [])]
                proc = subprocess.run(cmd, capture_output=True, text=True)
                if proc.returncode != 0:
                    raise RuntimeError(f"sweep size {n} failed (rc {proc.returncode}):\n{proc.stderr[-3000:]}")
                row = json.loads(out.read_text())
        else:
            row = sweep_row(train_ds, test, n, dev, args.seed, paths)
        sweep.append(row)
        print(f"  N = {row['n_train']:4d} done", flush=True)

    for r in sweep:
        add_cheap_total(r["stages"])
    add_cheap_total(full["stages"])
    slopes, mem_slopes, verdict = report(full, sweep, dev)
    n_total = full["n_train"]

    result = {
        "meta": {
            "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "device": dev,
            "device_name": torch.cuda.get_device_name(0) if dev == "cuda" else platform.processor() or platform.machine(),
            "torch": torch.__version__, "threads": torch.get_num_threads(), "cpu_count": os.cpu_count(),
            "python": platform.python_version(), "dataset": str(root), "render_s": render_s, "warmup_s": warmup_s,
            "loadavg_before": load_before, "loadavg_after": uptime(), "peak_reset_supported": rec.can_reset,
            "total_script_s": time.perf_counter() - t_start, "methods": list(METHODS), **paths,
            "sweep_isolated": bool(args.isolate),
            "targets": {"end_to_end_s": target, "max_slope_beyond_200": TARGET_SLOPE},
        },
        "full": full,
        "sweep": sweep,
        "slopes_time": slopes,
        "slopes_memory": mem_slopes,
        "slope_pass": verdict,
        "end_to_end_pass": bool(full_s < target),
    }
    atomic_write_json(args.out, result)
    if len(sweep) >= 2:
        plot(sweep, list(full["stages"]), args.out.with_suffix(".png"))
    print(f"wrote {args.out}" + (f" and {args.out.with_suffix('.png')}" if len(sweep) >= 2 else ""))
    return result


if __name__ == "__main__":
    main()
