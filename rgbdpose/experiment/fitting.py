"""Fitting one group: its embeddings (cached), its image kernels, every requested method's
regressor and the CNN baseline, and the test predictions of each."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace

import numpy as np
import torch

from rgbdpose.cache import StageCache, cache_key
from rgbdpose.config import Config
from rgbdpose.data import RGBDObjectDataset
from rgbdpose.embedding.category import CategoryEmbedding
from rgbdpose.errors import ExperimentError
from rgbdpose.features.descriptors import FeatureSet
from rgbdpose.kernels.settings import KernelSettings
from rgbdpose.kernels.stage import ImageKernels
from rgbdpose.regression.heldout.fold_kernels import FoldKernels
from rgbdpose.regression.registry import spec
from rgbdpose.regression.heldout.schemes import heldout_scheme
from rgbdpose.regression.pose import PoseRegressor
from rgbdpose.regression.search.sweep import eta_sweep
from rgbdpose.regression.search.searches import LearnedSearch

from .environment import Timer, group_seed
from .inputs import check_finite, cnn_inputs, feature_description, load_features
from .results import GroupResult, Labels, Sweep

__all__ = ["GroupFit", "Caches", "KernelStores", "kernel_settings", "build_regressor",
           "kernel_weights", "fit_kernel_methods", "fit_cnn", "process_group"]


@dataclass
class Caches:
    """The stage caches of a run and how often each was reused (``kernels``: groups whose kernel
    stage, with its folds, made no pass over the feature pairs)."""

    features: StageCache
    embeddings: StageCache
    kernels: StageCache | None = None
    reused: dict = field(default_factory=lambda: {"features": 0, "embeddings": 0, "kernels": 0, "groups": 0})


@dataclass
class GroupFit:
    """One group's fit: the result the reports read, and the models its checkpoint holds.

    Attributes:
        result: the test result.
        embedding: the fitted embedding's state, or None when no kernel method ran.
        kernels: the kernel stage's state (what prediction needs), or None.
        models: config method name -> the method's model state.
    """

    result: GroupResult
    embedding: dict | None = None
    kernels: dict | None = None
    models: dict = field(default_factory=dict)


def kernel_settings(cfg: Config) -> KernelSettings:
    """The kernel stage's settings; the scale grid only matters when methods select on it."""
    return cfg.kernels if cfg.regression.tuning == "grid" else replace(cfg.kernels, scale_grid=())


def build_regressor(method: str, cfg: Config) -> PoseRegressor:
    """An unfitted PoseRegressor of ``method`` with the run's regression settings."""
    return PoseRegressor(method, cfg.regression, seed=cfg.seed)


#: The approximate nearest-neighbour search behind ``embedding.knn=approx`` (faiss HNSW,
#: :mod:`rgbdpose.embedding.knn`): part of the embedding cache key of approximate runs only.
APPROX_KNN_BACKEND = "faiss-hnsw"


#: Embedding settings renamed since caches were keyed by them: new name -> the name in the key.
CACHE_NAMES = {"spatial_weight": "alpha", "spatial_bandwidth": "sigma_x", "feature_bandwidth": "sigma_f"}


def cache_settings(settings: dict) -> dict:
    """Settings that key the embedding cache: a later setting at its neutral default (None) is left
    out, so that caches made before it existed stay valid. An approximate-search embedding also
    names its search backend (the faiss HNSW search replaced an older approximate one, so its
    graphs differ); exact-search embeddings keep their old keys."""
    out = {k: v for k, v in settings.items()
           if not (k == "dhog_pose_prior" and v is None) and not (k == "solver_precision" and v == "double")}
    # keyed by the names the caches were made with, so they stay valid: embedding.spatial_weight
    # was embedding.alpha, spatial_bandwidth and feature_bandwidth were sigma_x and sigma_f
    out = {CACHE_NAMES.get(k, k): v for k, v in out.items()}
    if settings.get("knn") == "approx":
        out["knn_backend"] = APPROX_KNN_BACKEND
    return out


def kernel_weights(reg: PoseRegressor) -> dict | None:
    """A fitted regressor's kernel weights as ``{"rgb": η_rgb, "depth": η_depth}`` (None for MKR)."""
    if reg.weights_ is None:
        return None
    return {"rgb": float(reg.weights_[0]), "depth": float(reg.weights_[1])}


def _embedding_key(cfg: Config, feature_key: str, fold: dict | None) -> dict:
    """What an embedding depends on (its cache key; the kernel cache's key builds on it)."""
    key = {"features": feature_key, "settings": cache_settings(cfg.embedding.to_dict()), "seed": cfg.seed}
    if fold is not None:
        key["fold"] = fold
    return key


def _stage_name(group: str, fold: dict | None) -> str:
    return group if fold is None else f"{group}-fold-{fold['scheme']}-{fold['label']}"


def embed_group(group: str, train: FeatureSet, cfg: Config, cache: StageCache, feature_key: str,
           fold: dict | None = None, blocks=None, local_neighbours=None) -> tuple:
    """The group's embedding (or, with ``fold``, that of a held-out fold's training part), cached.

    ``blocks`` (the held-out fold of each image): a fitted (not cached) embedding keeps its
    nodes' neighbours within each fold (``local_.block_neighbours_``) for :func:`fold_kernels`;
    ``local_neighbours``: a fold's graph neighbours taken from those (no search of its own)."""
    settings = cfg.embedding
    fitted = []

    def compute():
        fitted.append(CategoryEmbedding(settings, seed=cfg.seed).fit(train, blocks=blocks,
                                                                      local_neighbours=local_neighbours))
        return fitted[0].to_state()

    name = _stage_name(group, fold)
    state, reused = cache.get_or_compute(name, _embedding_key(cfg, feature_key, fold), compute)
    embedding = CategoryEmbedding.from_state(state)
    if fitted:  # the state holds no neighbour lists: the fitted estimator's are carried over
        embedding.local_.block_neighbours_ = fitted[0].local_.block_neighbours_
    for t in embedding.train_embeddings():
        check_finite(t, "embedding", name, train.paths)
    return embedding, state, reused


def _kernel_store_key(cfg: Config, feature_key: str, fold: dict | None, test: FeatureSet) -> dict:
    """What a kernel stage's raw visual kernels depend on: the embedding, how the training rows are
    made, and the images of its test rows (not the scales, which the store holds by value, nor
    the normalisation, applied after)."""
    return {"embedding": _embedding_key(cfg, feature_key, fold), "train_rows": cfg.kernels.train_rows,
            "test": cache_key(list(test.paths))}


def searches_visual_scale(cfg: Config) -> bool:
    """Whether a method of the run learns the visual bandwidth on the held-out folds (learned MKL,
    and mkl-ard, which starts from it), by the exact derivative in the scale."""
    learned = any(isinstance(spec(m).search, LearnedSearch) for m in cfg.methods)
    return learned and cfg.regression.learned.learn_bandwidths and cfg.kernels.set_kernel == "exact"


@dataclass
class KernelStores:
    """The kernel cache's entries of one group's kernel stages (the category's and its folds'):
    each stage is seeded from the cache when made, and saved once the fits are done if it made a
    pass over the feature pairs (a search or a learned scale may add scales). ``cache`` None:
    no cache (every stage computes its kernels)."""

    cache: StageCache | None
    entries: list = field(default_factory=list)  # (stage, name, key)

    def stage(self, embedding, train: FeatureSet, test: FeatureSet, cfg: Config, group: str, fold: dict | None,
              feature_key: str) -> ImageKernels:
        """A kernel stage with its test (or held-out) rows at every scale it has, seeded from the
        cache (exact set kernel only: the rff kernel is cheap to recompute)."""
        settings = kernel_settings(cfg)
        cacheable = self.cache is not None and settings.set_kernel == "exact"
        name, key = _stage_name(group, fold), _kernel_store_key(cfg, feature_key, fold, test)
        # a fold's stage keeps the bandwidth slopes of its scales when learned MKL searches the
        # visual scale on the folds (its search starts at the fixed scale, a node of the stage)
        kern = ImageKernels(embedding, train, settings, store=self.cache.load(name, key) if cacheable else None,
                            slopes=fold is not None and searches_visual_scale(cfg))
        kern.test(test)
        if cacheable:
            self.entries.append((kern, name, key))
        return kern

    def save(self) -> bool:
        """Save the stages that made a pass; True if none did (every kernel came from the cache).
        A group without cached stages (the rff visual kernel, remade from its mean maps each run
        at a fraction of a pass's time) reused nothing: False."""
        fresh = bool(self.entries)
        for kern, name, key in self.entries:
            if kern.passes:
                self.cache.save(name, key, kern.store())
                fresh = False
        return fresh


def heldout_scheme_of(train: FeatureSet, cfg: Config):
    """The run's held-out scheme (``regression.heldout``) on the training images of ``train``."""
    r = cfg.regression
    return heldout_scheme(r.heldout, train.videos, r.cv, cfg.seed, train.poses, r.yaw_arcs)


def fold_blocks(train: FeatureSet, cfg: Config):
    """The held-out fold of each training image when :func:`fold_kernels` refits folds, else None:
    the category's embedding then keeps its nodes' neighbours within each fold, which make the
    folds' graphs and held-out neighbours without a search of their own."""
    return heldout_scheme_of(train, cfg).blocks


def fold_kernels(group: str, train: FeatureSet, kernels: ImageKernels, cfg: Config, cache: StageCache,
                 feature_key: str, stores: KernelStores | None = None) -> FoldKernels | None:
    """The held-out folds embedded like the test video: per fold, an embedding and kernel stage
    fitted on the fold's training images only, and the held-out images embedded out of sample.
    None under ``heldout=loo``. (A :class:`PoseRegressor` fitted without them, outside a run,
    slices ``kernels`` instead: ``FoldKernels.shared``.)"""
    r = cfg.regression
    scheme = heldout_scheme_of(train, cfg)
    groups = scheme.blocks

    def fold_of(tr, ho):
        local = kernels.embedding.local_  # a freshly fitted one kept its nodes' neighbours per fold
        label = int(groups[ho[0]])
        fold = {"scheme": r.heldout, "label": label, "cv": r.cv if r.heldout in ("kfold", "yaw-blocks") else None}
        if r.heldout == "yaw-blocks":
            fold["arcs"] = r.yaw_arcs
        part = train.subset(tr)
        rest = sorted(set(groups.tolist()) - {label})  # the blocks of the fold's training part
        with warnings.catch_warnings():
            # "auto" dimensions are capped for the fold's smaller graph too; the category's own
            # warning (about the final model) has been given already
            warnings.filterwarnings("ignore", message="embedding dimensions of category")
            nb = local.part_neighbours(tr, rest)  # None: the fold searches for itself
            try:
                emb, _, _ = embed_group(group, part, cfg, cache, feature_key, fold, local_neighbours=nb)
            except ValueError as err:
                raise ExperimentError(
                    f"the held-out fold {label} of {group} ({r.heldout}: its embedding is fitted on {len(tr)} "
                    f"training images of the {len(train)}): {err}") from err
        held = train.subset(ho)
        # the held-out images' neighbours among the part's nodes (numbered as the fold's fit numbers
        # them: checked by part_neighbours), from the same search
        found = None if nb is None else local.heldout_neighbours(ho, rest, held.valid)
        if found is not None:
            emb.local_.provide_neighbours(held.gb, found)
        kern = (stores or KernelStores(None)).stage(emb, part, held, cfg, group, fold, feature_key)
        return tr.to(kernels.device), ho.to(kernels.device), kern, held

    return scheme.refit_folds(kernels, fold_of)


def _kernels(embedding: CategoryEmbedding, train: FeatureSet, test: FeatureSet, cfg: Config, group: str,
             stores: KernelStores, feature_key: str):
    kernels = stores.stage(embedding, train, test, cfg, group, None, feature_key)
    Kt, Gt = kernels.test(test)
    K, G = kernels.train()
    for name, t in (("K", K), ("G", G), ("K test", Kt), ("G test", Gt)):
        check_finite(t, f"kernels ({name})", group)
    return kernels


def fit_kernel_methods(fit: GroupFit, train: FeatureSet, test: FeatureSet, cfg: Config, embed_cache: StageCache,
                       feature_key: str, timer: Timer, kernel_cache: StageCache | None = None) -> tuple[bool, bool]:
    """Fit every requested kernel method of one group into ``fit``; whether the embedding was
    cached, and whether every visual kernel came from the kernel cache (no pass over the pairs)."""
    res = fit.result
    methods = [m for m in cfg.methods if spec(m).kernels]
    if not methods:
        return False, False
    needs_folds = any(build_regressor(m, cfg).needs_folds() for m in methods)
    with timer("embedding"):
        embedding, fit.embedding, reused = embed_group(res.group, train, cfg, embed_cache, feature_key,
                                                  blocks=fold_blocks(train, cfg) if needs_folds else None)
    with timer("kernels"):
        stores = KernelStores(kernel_cache)
        kernels = _kernels(embedding, train, test, cfg, res.group, stores, feature_key)
        res.kernel_stats = kernels.stats(test)
    folds = None
    if needs_folds:
        with timer("folds"):
            folds = fold_kernels(res.group, train, kernels, cfg, embed_cache, feature_key, stores)
    for m in methods:
        with timer("fit"):
            reg = build_regressor(m, cfg).fit(train, kernels, folds)
        with timer("predict"):
            pred = reg.predict(test, kernels)
        if not np.isfinite(pred).all():
            raise ExperimentError(f"non-finite predictions of {m} in {res.group}")
        key = spec(m).key
        res.predictions[key] = pred
        fit.models[m] = reg.to_state()
        res.hyperparameters[key] = reg.hyperparameters()
        if reg.weights_ is not None:
            res.weights[key] = kernel_weights(reg)
        if reg.history_ is not None:
            res.histories[key] = reg.history_
    n_sweep = cfg.report.weight_sweep_points
    if n_sweep and n_sweep > 1:
        with timer("predict"):
            grid = np.linspace(0.0, 1.0, n_sweep)
            pred, alphas, held = eta_sweep(kernels, train, test, grid, cfg.regression, seed=cfg.seed, folds=folds,
                                           heldout=True)
            res.sweep = Sweep(eta=grid, pred=pred, alpha=alphas, heldout=held)
    fit.kernels = kernels.to_state()  # after the fits: every scale a search or a learned value added
    kernels_reused = stores.save() and kernel_cache is not None
    # Image-level coordinates for the projector: the mean of each image's embedded features.
    Y = embedding.train_embeddings()[0]
    v = train.valid.unsqueeze(-1).to(Y.dtype)
    res.projector = ((Y * v).sum(1) / v.sum(1).clamp_min(1)).cpu()
    return reused, kernels_reused


def fit_cnn(fit: GroupFit, train_ds: RGBDObjectDataset, tr_idx, test_ds: RGBDObjectDataset, te_idx,
            cfg: Config, device) -> None:
    """The CNN-RGBD baseline of one group: an lr sweep across the training videos, then a fit."""
    from rgbdpose.baselines import lr_sweep, predict_cnn, to_state, train_cnn

    c, group, name = cfg.cnn, fit.result.group, "cnn-rgbd"
    x = cnn_inputs(train_ds, tr_idx, cfg)
    poses = np.array([train_ds.records[i].pose for i in tr_idx])
    videos = np.array([train_ds.records[i].video for i in tr_idx])
    settings = c.training(seed=group_seed(cfg.seed, group))
    scores = {}
    if c.lr is not None:
        lr = float(c.lr)
    elif len(np.unique(videos)) >= 2 and len(c.lr_grid) > 1:
        lr, scores = lr_sweep(x, poses, videos, lr_grid=c.lr_grid, settings=settings, device=str(device))
    else:
        lr = float(c.lr_grid[0])
    model, history = train_cnn(x, poses, settings.replace(lr=lr), device=str(device))
    pred = predict_cnn(model, cnn_inputs(test_ds, te_idx, cfg), device=str(device))
    if not np.isfinite(pred).all():
        raise ExperimentError(f"non-finite predictions of {name} in {group}")
    key = spec(name).key
    fit.result.predictions[key] = pred
    fit.models[name] = to_state(model, meta={"lr": lr, "lr_scores": {str(k): float(v) for k, v in scores.items()}})
    fit.result.histories[key] = {"loss": [float(v) for v in history["loss"]]}


def process_group(group: str, split: tuple, train_ds: RGBDObjectDataset, test_ds: RGBDObjectDataset,
                  cfg: Config, caches: Caches, device, timer: Timer) -> GroupFit:
    """Descriptors, embeddings, every method's fit and test prediction, for one group."""
    tr_idx, te_idx = split
    with timer("features"):
        train, r1 = load_features(train_ds, tr_idx, f"{group}-train", cfg, caches.features, device)
        test, r2 = load_features(test_ds, te_idx, f"{group}-test", cfg, caches.features, device)
    caches.reused["features"] += int(r1) + int(r2)
    for fs, split_name in ((train, "train"), (test, "test")):
        check_finite(fs.gb, "features (GB)", f"{group} {split_name}", fs.paths)
        check_finite(fs.dhog, "features (dHOG)", f"{group} {split_name}", fs.paths)
    fit = GroupFit(GroupResult(group, Labels.of(test), train_n=len(train), train_paths=train.paths))
    torch.manual_seed(group_seed(cfg.seed, group))
    fkey = cache_key(feature_description(train_ds, tr_idx, cfg))
    emb_reused, kern_reused = fit_kernel_methods(fit, train, test, cfg, caches.embeddings, fkey, timer, caches.kernels)
    caches.reused["embeddings"] += int(emb_reused)
    caches.reused["kernels"] += int(kern_reused)
    if any(spec(m).regressor.name == "cnn" for m in cfg.methods):
        with timer("cnn"):
            fit_cnn(fit, train_ds, tr_idx, test_ds, te_idx, cfg, device)
    return fit
