"""What choosing hyperparameters on the training videos costs, on one category of the embedded set.

Measured in one process, so the ratios hold on a loaded machine too:

1. The λ path: held-out predictions for the whole λ grid from one eigendecomposition per fold
   (``ridge_path_predictions``) against one Cholesky solve per grid point
   (``grouped_heldout_residuals`` in a loop); the two must agree.
2. The kernel stage at the scale grid (five bandwidths in one pass) against one bandwidth.
3. Each method's fit with ``select="grid"`` against ``select="fixed"`` (shared folds).
4. The run's selection: the kernel stage as ``train.py`` runs it (the training kernel at the grid,
   then the test images' rows, their out-of-sample embedding included), the fold stage (the
   held-out folds embedded like the test) and every default method's
   grid search on them, in the run's order. Two ratios: the fit stage over the training kernel
   alone (the stricter one this benchmark first reported), and the fold and fit stages together
   over the whole kernel stage: what issue 21 measured as the fit stage over the kernel stage in
   ``metrics.json`` at ``d671f3d``, when the fit stage still made the folds and the kernel stage
   already made the test rows. Issue 21's target: at most 3x at a protocol-sized (600-image)
   category, e.g.
   ``--data-root data_cache/turntable-d5942f720e68/rgbd-dataset --category coffee_mug`` after
   ``python train.py regression.tuning=grid data.turntable.instances_per_category=6
   "data.turntable.categories=[coffee_mug]"`` has rendered and cached it.

Usage::

    python benchmarks/selection.py [--category cup] [--cache-dir data_cache] [--out benchmarks/results/selection.json]
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rgbdpose.atomic import write_json  # noqa: E402
from rgbdpose.cache import StageCache, cache_key  # noqa: E402
from rgbdpose.config import load_config  # noqa: E402
from rgbdpose.experiment.artifacts import EMBEDDING_VERSION, FEATURES_VERSION  # noqa: E402
from rgbdpose.experiment.environment import Timer  # noqa: E402
from rgbdpose.experiment.fitting import embed_group, fold_kernels, kernel_settings  # noqa: E402
from rgbdpose.experiment.inputs import feature_description, load_features, open_datasets, resolve_data_root, split_groups  # noqa: E402
from rgbdpose.kernels.stage import ImageKernels  # noqa: E402
from rgbdpose.regression.registry import names  # noqa: E402
from rgbdpose.regression import angles_to_targets, grouped_heldout_residuals  # noqa: E402
from rgbdpose.regression.heldout.paths import ridge_path_predictions  # noqa: E402
from rgbdpose.regression.pose import PoseRegressor  # noqa: E402
from rgbdpose.regression.settings import DEFAULT_ALPHA_GRID, LearnedSettings, RegressionSettings  # noqa: E402

METHODS = tuple(names(default=True, kernels=True))  # the default run's kernel methods
#: ``--quick``: the overrides that make a run on a tiny set take seconds (a smoke test, not a measurement).
QUICK_OVERRIDES = ["embedding.gb_dim=8", "embedding.dhog_dim=4", "embedding.n_neighbors=5", "embedding.solver=eigh",
                   "features.n_keypoints=20", "regression.learned.steps=10"]


def timed(fn, repeat: int = 1):
    best, out = float("inf"), None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return out, best


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--category", default="cup")
    ap.add_argument("--cache-dir", default="data_cache")
    ap.add_argument("--data-root", default=None, help="a dataset root (default: the embedded set)")
    ap.add_argument("--quick", action="store_true", help="small embeddings, short learned runs (a smoke test)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "selection.json"))
    args = ap.parse_args(argv)
    # select=grid: the kernel stage at the scale grid and every method's per-method search
    # (under the default select=fixed the stage computes one scale only)
    overrides = [f"data.cache_dir={args.cache_dir}", f"data.categories=[{args.category}]", "regression.tuning=grid"]
    overrides += [f"data.root={args.data_root}"] if args.data_root else []
    cfg = load_config(ROOT / "configs" / "default.yaml", overrides + (QUICK_OVERRIDES if args.quick else []))
    timer = Timer()
    root = resolve_data_root(cfg, timer, False)
    train_ds, test_ds = open_datasets(cfg, root)
    tr, te = split_groups(train_ds, test_ds, "category")[args.category]
    cpu = torch.device("cpu")
    fcache = StageCache(cfg.data.cache_dir, "features", FEATURES_VERSION)
    train, _ = load_features(train_ds, tr, f"{args.category}-train", cfg, fcache, cpu)
    test, _ = load_features(test_ds, te, f"{args.category}-test", cfg, fcache, cpu)
    ecache = StageCache(cfg.data.cache_dir, "embeddings", EMBEDDING_VERSION)
    fkey = cache_key(feature_description(train_ds, tr, cfg))
    emb, _, _ = embed_group(args.category, train, cfg, ecache, fkey)

    grid_settings = kernel_settings(cfg)
    one = type(grid_settings)(**{**grid_settings.to_dict(), "scale_grid": ()})
    kern, t_grid = timed(lambda: ImageKernels(emb, train, grid_settings))
    _, t_one = timed(lambda: ImageKernels(emb, train, one))
    rows = {"kernels": {"grid_s": t_grid, "one_s": t_one, "nodes": len(kern.rgb_nodes)}}

    K, _ = kern.train()
    V = angles_to_targets(train.poses)
    alphas = list(DEFAULT_ALPHA_GRID)
    path, t_path = timed(lambda: ridge_path_predictions(K, V, alphas, train.videos), repeat=5)
    loop, t_loop = timed(lambda: torch.stack([V - grouped_heldout_residuals(K, V, a, train.videos) for a in alphas]), repeat=5)
    rows["lambda_path"] = {"eig_s": t_path, "solve_loop_s": t_loop, "n_alpha": len(alphas),
                           "max_abs_diff": float((path - loop).abs().max())}

    fits = {}
    for m in METHODS:
        _, tg = timed(lambda: PoseRegressor(m, RegressionSettings(tuning="grid")).fit(train, kern))
        _, tf = timed(lambda: PoseRegressor(m, RegressionSettings(tuning="fixed", learned=LearnedSettings(learn_alpha=False))).fit(train, kern))
        fits[m] = {"grid_s": tg, "fixed_s": tf}
    rows["fit"] = fits

    # the run's own fit stage: every default method's search on folds embedded like the test
    # (embedded like the test; their embeddings come from the cache after a first run),
    # on a fresh kernel stage: the shared-fold searches above widened `kern`'s scale axis, and a
    # later search starts from the scales the kernel stage holds
    run_kern, t_run_kern = timed(lambda: ImageKernels(emb, train, grid_settings))
    _, t_test_rows = timed(lambda: run_kern.test(test))  # the run's kernel stage makes them before the fits
    folds, t_folds = timed(lambda: fold_kernels(args.category, train, run_kern, cfg, ecache, fkey))
    refit = {}
    for m in METHODS:
        _, refit[m] = timed(lambda: PoseRegressor(m, cfg.regression).fit(train, run_kern, folds))
    t_fit = sum(refit.values())
    t_stage = t_run_kern + t_test_rows
    rows["run_fit"] = {"folds_s": t_folds, "fit_s": t_fit, "per_method_s": refit, "kernels_s": t_run_kern,
                       "test_rows_s": t_test_rows, "kernel_stage_s": t_stage,
                       "fit_over_kernels": t_fit / t_run_kern,
                       "folds_and_fit_over_kernel_stage": (t_folds + t_fit) / t_stage,
                       "n_train": len(train), "n_test": len(test)}

    print(f"selection cost on {args.category} ({len(train)} train images), {platform.node()}, torch {torch.__version__},"
          f" {torch.get_num_threads()} threads")
    print(f"{'stage':<28}{'selection':>12}{'reference':>12}{'ratio':>8}")
    print(f"{'kernels (5 scales vs 1)':<28}{t_grid:>12.3f}{t_one:>12.3f}{t_grid / t_one:>8.2f}")
    lp = rows["lambda_path"]
    print(f"{'lambda path (eig vs solves)':<28}{lp['eig_s']:>12.4f}{lp['solve_loop_s']:>12.4f}"
          f"{lp['eig_s'] / lp['solve_loop_s']:>8.2f}   max diff {lp['max_abs_diff']:.1e}")
    for m, f in fits.items():
        print(f"{'fit ' + m + ' (grid vs fixed)':<28}{f['grid_s']:>12.3f}{f['fixed_s']:>12.3f}{f['grid_s'] / f['fixed_s']:>8.2f}")
    rf = rows["run_fit"]
    print(f"{'fit vs training kernel':<28}{rf['fit_s']:>12.3f}{rf['kernels_s']:>12.3f}{rf['fit_over_kernels']:>8.2f}")
    print(f"{'folds + fit vs kernel stage':<28}{rf['folds_s'] + rf['fit_s']:>12.3f}{rf['kernel_stage_s']:>12.3f}"
          f"{rf['folds_and_fit_over_kernel_stage']:>8.2f}   (kernel stage: training kernel {rf['kernels_s']:.1f} s"
          f" + test rows {rf['test_rows_s']:.1f} s; folds {rf['folds_s']:.1f} s)")
    rows["machine"] = {"node": platform.node(), "processor": platform.processor(), "threads": torch.get_num_threads(),
                       "torch": torch.__version__, "date": time.strftime("%Y-%m-%d")}
    write_json(Path(args.out), rows)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
