"""What the two sub-quadratic paths cost in quality and save in time, on one protocol-sized category.

1. Neighbour search of the local graph: ``knn_search`` (exact) against ``approximate_knn`` in a
   few settings, on the 27 000 GB features of the 600 training images: seconds, recall of
   the exact 10 nearest other-image neighbours, and mean kNN distance relative to exact.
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
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from protocol_scale import CATEGORY, Recorder, atomic_write_json, load_features, uptime  # noqa: E402

from rgbdpose.data import RGBDObjectDataset, TurntableSettings, ensure_turntable  # noqa: E402
from rgbdpose.embedding.knn import approximate_knn, knn_recall, knn_search  # noqa: E402
from rgbdpose.metrics import angular_error, pose_accuracy  # noqa: E402
from rgbdpose.pipeline import CategoryEmbedding, ImageKernels, PoseRegressor  # noqa: E402

KNN_SETTINGS = [
    {"n_trees": 8, "tree_dims": 32, "refine": 1, "expand": None},  # the default
    {"n_trees": 8, "tree_dims": None, "refine": 1, "expand": None},
    {"n_trees": 10, "tree_dims": 32, "refine": 1, "expand": None},
    {"n_trees": 8, "tree_dims": 32, "refine": 1, "expand": 10},
    {"n_trees": 8, "tree_dims": 32, "refine": 0, "expand": None},
    {"n_trees": 4, "tree_dims": 32, "refine": 1, "expand": None},
]
RFF_SIZES = [256, 512, 1024, 2048]
METHODS = ["gsgb", "mkr", "mkl-f", "mkl-m"]


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def accuracy(pred, truth) -> dict:
    return {"median_error_deg": float(np.median(angular_error(pred, truth))),
            "mean_accuracy_pct": float(np.mean(pose_accuracy(pred, truth)))}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache-dir", default="/work/cache")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "approximations.json")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    load_before = uptime()
    root = ensure_turntable(args.cache_dir, TurntableSettings(categories=(CATEGORY,), instances_per_category=6,
                                                              views_per_video=50), workers=args.workers, progress=False)
    train_ds = RGBDObjectDataset(root, categories=[CATEGORY], videos=(1, 4))
    test_ds = RGBDObjectDataset(root, categories=[CATEGORY], videos=(2,))
    with torch.no_grad():
        train = load_features(train_ds, list(range(len(train_ds))), "cpu", Recorder("cpu"))
        test = load_features(test_ds, list(range(len(test_ds))), "cpu", Recorder("cpu"))

    # 1. neighbour search
    img, kp = train.valid.nonzero(as_tuple=True)
    x = train.gb[img, kp].double()
    approximate_knn(x[:2000], 10, img[:2000])  # warm-up
    (de, ie), t_exact = timed(lambda: knn_search(x, x, 10, img, img))
    knn_rows = [{"search": "exact", "seconds": t_exact, "recall": 1.0, "distance_ratio": 1.0}]
    for s in KNN_SETTINGS:
        (da, ia), t = timed(lambda: approximate_knn(x, 10, img, **s))
        knn_rows.append({"search": "approx", **s, "seconds": t, "recall": knn_recall(ia, ie),
                         "distance_ratio": float((da.sum(1) / de.sum(1)).mean())})
    print(f"neighbour search: {x.shape[0]} GB features (F = {x.shape[1]}), k = 10, other images only")
    print(f"{'search':<48}{'seconds':>9}{'recall':>9}{'dist/exact':>12}")
    for r in knn_rows:
        name = r["search"] if r["search"] == "exact" else (
            f"approx trees={r['n_trees']} dims={r['tree_dims']} refine={r['refine']} expand={r['expand']}")
        print(f"{name:<48}{r['seconds']:>9.2f}{r['recall']:>9.4f}{r['distance_ratio']:>12.4f}")

    # 2. visual kernel
    emb = CategoryEmbedding().fit(train)
    truth = test.poses.numpy()
    kernel_rows = []
    exact_k = None
    for set_kernel, d in [("exact", None)] + [("rff", n) for n in RFF_SIZES]:
        kern, t = timed(lambda: ImageKernels(emb, train.valid, set_kernel=set_kernel, rff_frequencies=d or 1024))
        row = {"set_kernel": set_kernel, "rff_frequencies": d, "train_kernel_s": t}
        if exact_k is None:
            exact_k = kern.K
        else:
            diff = (kern.K - exact_k).abs()
            row.update(k_error_mean=float(diff.mean()), k_error_max=float(diff.max()))
        for m in METHODS:
            reg = PoseRegressor(m, set_kernel=set_kernel, rff_frequencies=d or 1024).fit(train, emb, kern)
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

    result = {
        "meta": {"date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "torch": torch.__version__,
                 "threads": torch.get_num_threads(), "machine": platform.processor() or platform.machine(),
                 "loadavg_before": load_before, "loadavg_after": uptime(), "dataset": str(root),
                 "n_train": len(train), "n_test": len(test), "n_features": int(x.shape[0])},
        "knn": knn_rows,
        "set_kernel": kernel_rows,
    }
    atomic_write_json(args.out, result)
    print(f"wrote {args.out}")
    return result


if __name__ == "__main__":
    main()
