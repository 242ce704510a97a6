"""What the two sub-quadratic paths cost in quality and save in time, on one protocol-sized category.

1. Neighbour search of the local graph: ``knn_search`` (exact) against faiss HNSW
   (``approximate_knn``) in a few settings, on
   the 27 000 GB features of the 600 training images: wall and CPU seconds (median of
   ``--repeats`` runs), peak memory growth (one call in a fresh process), recall of the exact
   10 nearest other-image neighbours, and mean kNN distance relative to exact.
2. Visual kernel: the exact mean-map set kernel against the random-Fourier one at several
   frequency counts, on the same (exact) embedding: seconds for the training kernel, mean and
   max error of the normalised K, and each method's test accuracy.

Uses the set that ``protocol_scale.py`` renders (``coffee_mug`` x 6 instances, 600 train / 300
test images), rendered into ``--cache-dir`` if it is not there yet.

Usage::

    python benchmarks/approximations.py [--cache-dir /work/cache] [--out benchmarks/results/approximations.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from protocol_scale import CATEGORY, Recorder, atomic_write_json, load_features, uptime  # noqa: E402

from rgbdpose.data import RGBDObjectDataset, TurntableSettings, ensure_turntable  # noqa: E402
from rgbdpose.embedding.category import CategoryEmbedding  # noqa: E402
from rgbdpose.embedding.settings import EmbeddingSettings  # noqa: E402
from rgbdpose.embedding.knn import approximate_knn, knn_recall, knn_search  # noqa: E402
from rgbdpose.evaluation.metrics import angular_error, pose_accuracy  # noqa: E402
from rgbdpose.kernels.settings import KernelSettings  # noqa: E402
from rgbdpose.kernels.stage import ImageKernels  # noqa: E402
from rgbdpose.regression.registry import names, spec  # noqa: E402
from rgbdpose.regression.pose import PoseRegressor  # noqa: E402

#: (label, settings of approximate_knn) of every search compared with the exact one. The
#: random-projection trees this replaced were measured against faiss at commit c5c8ce0
#: (benchmarks/results/approximations_knn_trees_vs_faiss.json, docs/embedding.md).
KNN_SETTINGS = [
    ("faiss hnsw M=16 efC=40 efS=64 (default)", {}),
    ("faiss hnsw M=8 efC=40 efS=55", {"hnsw_m": 8, "ef_search": 55}),
    ("faiss hnsw M=32 efC=40 efS=64", {"hnsw_m": 32}),
    ("faiss hnsw M=16 efC=80 efS=128", {"ef_construction": 80, "ef_search": 128}),
]
RFF_SIZES = [256, 512, 1024, 2048]
#: ``--quick``: an embedding small enough for the tiny set.
QUICK_EMBEDDING = {"gb_dim": 8, "dhog_dim": 4, "n_neighbors": 5, "solver": "eigh"}
#: The default methods that read the visual kernel and choose on the grid (not learned MKL: slow).
METHODS = [m for m in names(default=True) if "rgb" in spec(m).kernels and spec(m).search.name == "grid"]


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def measured(fn, repeats: int) -> tuple:
    """``fn()``'s result and the median wall and CPU seconds of ``repeats`` calls."""
    walls, cpus = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        out = fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return out, {"seconds": float(np.median(walls)), "cpu_seconds": float(np.median(cpus)), "seconds_all": walls}


def _searches():
    """Every search of the table, as ``(label, function, settings)``, exact first."""
    return [("exact", knn_search, None)] + [(label, approximate_knn, kw) for label, kw in KNN_SETTINGS]


def _call(fn, kw, x, img):
    return fn(x, x, 10, img, img) if kw is None else fn(x, 10, img, **kw)


def peak_memory_mb(features: Path, i: int) -> float:
    """Peak RSS growth (MB) of search ``i`` of :func:`_searches`, in a fresh process.

    In this process the allocator keeps what earlier searches freed, so a later search's
    growth would read as 0; a child process starts with only the features loaded (and a
    warm-up call on 2000 rows for lazy imports).
    """
    cmd = [sys.executable, str(Path(__file__).resolve()), "--memory-child", str(i), "--features", str(features)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"memory child {i} failed:\n{proc.stderr[-2000:]}")
    return float(proc.stdout.strip().splitlines()[-1])


def _memory_child(features: Path, i: int) -> None:
    d = torch.load(features, weights_only=True)
    x, img = d["x"], d["img"]
    _, fn, kw = _searches()[i]
    _call(fn, kw, x[:2000], img[:2000])
    rec = Recorder("cpu")
    with rec("call"):
        _call(fn, kw, x, img)
    print(rec.rows["call"]["peak_rss_delta_mb"])


def accuracy(pred, truth) -> dict:
    return {"median_error_deg": float(np.median(angular_error(pred, truth))),
            "mean_accuracy_pct": float(np.mean(pose_accuracy(pred, truth)))}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache-dir", default="/work/cache")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "approximations.json")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3, help="timed runs of every search (the median is reported)")
    ap.add_argument("--skip-kernels", action="store_true",
                    help="only the neighbour-search part (the kernel rows already in --out are kept)")
    ap.add_argument("--memory-child", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--features", type=Path, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--quick", action="store_true", help="a tiny set (1 instance x 10 views), one run per search, "
                    "one faiss setting and one rff size, no memory runs (a smoke test: seconds)")
    args = ap.parse_args(argv)
    instances, views, searches, rff_sizes = 6, 50, _searches(), RFF_SIZES
    if args.quick:
        instances, views, args.repeats, searches, rff_sizes = 1, 10, 1, _searches()[:2], [64]
    if args.memory_child is not None:
        return _memory_child(args.features, args.memory_child)
    load_before = uptime()
    root = ensure_turntable(args.cache_dir, TurntableSettings(categories=(CATEGORY,), instances_per_category=instances,
                                                              views_per_video=views), workers=args.workers, progress=False)
    train_ds = RGBDObjectDataset(root, categories=[CATEGORY], videos=(1, 4))
    test_ds = RGBDObjectDataset(root, categories=[CATEGORY], videos=(2,))
    with torch.no_grad():
        train = load_features(train_ds, list(range(len(train_ds))), "cpu", Recorder("cpu"))
        test = load_features(test_ds, list(range(len(test_ds))), "cpu", Recorder("cpu"))

    # 1. neighbour search
    img, kp = train.valid.nonzero(as_tuple=True)
    x = train.gb[img, kp].double()
    for _, fn, kw in searches:  # warm-up: first-call costs (lazy imports, BLAS start-up)
        _call(fn, kw, x[:2000], img[:2000])
    knn_rows, exact = [], None
    with tempfile.TemporaryDirectory() as tmp:
        feats = Path(tmp) / "features.pt"
        torch.save({"x": x, "img": img}, feats)
        for i, (label, fn, kw) in enumerate(searches):
            (d2, idx), m = measured(lambda: _call(fn, kw, x, img), args.repeats)
            if exact is None:
                exact = (d2, idx)
            knn_rows.append({"search": label, "function": fn.__name__, "settings": kw, **m,
                             "peak_rss_delta_mb": None if args.quick else peak_memory_mb(feats, i), "recall": knn_recall(idx, exact[1]),
                             "distance_ratio": float((d2.sum(1) / exact[0].sum(1)).mean())})
    print(f"neighbour search: {x.shape[0]} GB features (F = {x.shape[1]}), k = 10, other images only; "
          f"median of {args.repeats} runs, {torch.get_num_threads()} threads; peak memory in a fresh process")
    print(f"{'search':<42}{'wall s':>8}{'CPU s':>8}{'peak ΔMB':>10}{'recall':>9}{'dist/exact':>12}")
    for r in knn_rows:
        print(f"{r['search']:<42}{r['seconds']:>8.2f}{r['cpu_seconds']:>8.2f}{r['peak_rss_delta_mb'] or float('nan'):>10.0f}"
              f"{r['recall']:>9.4f}{r['distance_ratio']:>12.4f}")

    # 2. visual kernel
    kernel_note = None
    if args.skip_kernels:  # keep the kernel rows of the last full run in --out, marked as such
        old = json.loads(args.out.read_text()) if args.out.is_file() else {}
        kernel_rows = old.get("set_kernel", [])
        if kernel_rows:
            kernel_note = f"set_kernel rows kept from the run of {old.get('meta', {}).get('date', '?')} (--skip-kernels)"
            print(kernel_note)
    else:
        kernel_rows = kernel_table(train, test, rff_sizes, EmbeddingSettings(**QUICK_EMBEDDING) if args.quick else None)
    result = {
        "meta": {"date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "torch": torch.__version__,
                 "threads": torch.get_num_threads(), "machine": platform.processor() or platform.machine(),
                 "loadavg_before": load_before, "loadavg_after": uptime(), "dataset": str(root),
                 "n_train": len(train), "n_test": len(test), "n_features": int(x.shape[0]), "repeats": args.repeats,
                 "set_kernel_note": kernel_note},
        "knn": knn_rows,
        "set_kernel": kernel_rows,
    }
    atomic_write_json(args.out, result)
    print(f"wrote {args.out}")
    return result


def kernel_table(train, test, rff_sizes=RFF_SIZES, embedding: EmbeddingSettings | None = None) -> list[dict]:
    """Exact against random-Fourier set kernels on one exact embedding: time, K error, accuracy."""
    emb = CategoryEmbedding(embedding or EmbeddingSettings()).fit(train)
    truth = test.poses.numpy()
    kernel_rows = []
    exact_k = None
    for set_kernel, d in [("exact", None)] + [("rff", n) for n in rff_sizes]:
        settings = KernelSettings(set_kernel=set_kernel, rff_frequencies=d or 1024)
        kern, t = timed(lambda: ImageKernels(emb, train, settings))
        row = {"set_kernel": set_kernel, "rff_frequencies": d, "train_kernel_s": t}
        if exact_k is None:
            exact_k = kern.K
        else:
            diff = (kern.K - exact_k).abs()
            row.update(k_error_mean=float(diff.mean()), k_error_max=float(diff.max()))
        for m in METHODS:
            reg = PoseRegressor(m).fit(train, kern)
            row[m] = accuracy(reg.predict(test, kern), truth)
        kernel_rows.append(row)
    print()
    print("visual kernel (exact embedding; K errors against the exact normalised K)")
    print(f"{'kernel':<14}{'train K s':>10}{'err mean':>10}{'err max':>9}" + "".join(f"{m:>16}" for m in METHODS))
    for r in kernel_rows:
        name = "exact" if r["set_kernel"] == "exact" else f"rff D'={r['rff_frequencies']}"
        err = f"{r.get('k_error_mean', float('nan')):>10.4f}{r.get('k_error_max', float('nan')):>9.3f}"
        accs = "".join(f"{r[m]['median_error_deg']:>8.1f}°/{r[m]['mean_accuracy_pct']:>5.1f}" for m in METHODS)
        print(f"{name:<14}{r['train_kernel_s']:>10.2f}{err}{accs}")
    return kernel_rows


if __name__ == "__main__":
    main()
