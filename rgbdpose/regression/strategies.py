"""The behaviour of a pose method, as three small objects its registry row carries.

A row of :data:`rgbdpose.regression.registry.REGISTRY` names its method and holds

* a **weighting** (how the (rgb, depth) kernel weights η are obtained): its weights at the
  configured λ (:meth:`Weighting.weights`) and, for a grid search, the held-out error of every
  relative λ at one pair of bandwidth scales (:meth:`Weighting.candidate_errors`);
* a **search** (how the hyperparameters are chosen): :class:`GridSearch` (λ and the scales on
  held-out training data under ``regression.select=grid``, else the configured values),
  :class:`LearnedSearch` (η, λ and the scales by gradient descent), :class:`ARDSearch` (after
  it, one bandwidth per embedding dimension), :class:`DepthBranchSearch` (the depth branch from
  the dHOG descriptor on) or :class:`ConfiguredSearch` (the configured values; the nearest-pose
  baselines). A search also builds the kernels its regressor is fitted on and predicts from
  (:meth:`Search.train_kernels`, :meth:`Search.test_kernels`: the kernel stage's at the chosen
  scales, unless it learned kernels of its own) and says what it learned beyond λ, the scales
  and η (``reg.learned_``, plain types, saved with the model);
* a **regressor** (which model is fitted on the chosen kernels): :class:`KernelRidgeFit` on the
  weighted sum (paper eq. 1 and 4), :class:`MultiKernelRidgeFit` (MKR, eq. 3) or
  :class:`NearestPoseFit`.

:class:`rgbdpose.regression.pose.PoseRegressor` calls these objects and never tests a method's
name, so a new weighting is one row and one function (a subclass here). The held-out
predictions behind every search come from :func:`heldout_path`: exact leave-one-out on the full
kernel, or the folds of a grouped scheme (:mod:`rgbdpose.regression.heldout`).

This module imports nothing from the kernel stage (:mod:`rgbdpose.kernels.stage`, which it is
handed) or :mod:`rgbdpose.regression.registry`; the two end-to-end searches reach the kernel functions
through :mod:`.ard` and :mod:`.depth_branch`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import ClassVar

import torch

from .ard import ARDSettings, ARDStart, ard_kernels, coordinates_of, fold_coordinates_of, learn_ard, query_coordinates_of
from .depth_branch import DepthBranchSettings, DepthBranchStart, DepthFold, depth_branch_kernels, learn_depth_branch
from .early_stopping import monitor_mask
from .estimators import KernelRidge, MultiKernelRidge
from .heldout import fold_path_predictions, path_angular_error, ridge_path_predictions
from .mkl import CLOSED_FORM_WEIGHTS, combine_kernels, m_measure_from_mse, weighted_sum
from .nearest import NearestPose

__all__ = [
    "Weighting", "FixedWeighting", "ClosedFormWeighting", "MMeasureWeighting", "JointWeighting",
    "LearnedWeighting", "NoWeighting",
    "Search", "GridSearch", "LearnedSearch", "ConfiguredSearch", "ARDSearch", "DepthBranchSearch",
    "RegressorFit", "KernelRidgeFit", "MultiKernelRidgeFit", "NearestPoseFit", "CNNFit",
    "heldout_path", "fold_combine", "mean_diag", "mkr_effective", "mkr_mean_diag",
]


# ------------------------------------------------------------------ held-out helpers
def fold_combine(pairs, weights) -> list:
    """Per-fold ``(tr, ho, K_tr, K_ho)`` of the weighted kernel sum."""
    w = weights.to(torch.float64)
    return [(tr, ho, weighted_sum(ktr, w.to(ktr[0])), weighted_sum(kho, w.to(kho[0]))) for tr, ho, ktr, kho in pairs]


def _fold_single(pairs, m: int) -> list:
    return [(tr, ho, ktr[m], kho[m]) for tr, ho, ktr, kho in pairs]


def _fold_mkr(pairs) -> list:
    """MKR's effective kernel on each fold: M Mᵀ with M = [K | G] on the fold's training columns."""
    out = []
    for tr, ho, ktr, kho in pairs:
        M_tr, M_ho = torch.cat(ktr, 1), torch.cat(kho, 1)
        out.append((tr, ho, M_tr @ M_tr.T, M_ho @ M_tr.T))
    return out


def heldout_path(full, folds, V, alphas) -> torch.Tensor:
    """Held-out predictions ``(L, n, t)``: exact leave-one-out on ``full`` when ``folds`` is None."""
    if folds is None:
        return ridge_path_predictions(full, V, alphas, None)
    return fold_path_predictions(folds, V, alphas)


def mkr_effective(K, G) -> torch.Tensor:
    """MKR's effective kernel M Mᵀ with M = [K | G] (paper eq. 3 in its dual form)."""
    M = torch.cat([K, G], 1)
    return M @ M.T


def mean_diag(K) -> float:
    return float(torch.diagonal(K).mean().clamp_min(1e-12))


def mkr_mean_diag(K, G) -> float:
    """The mean diagonal of MKR's effective kernel, ``mean_i ‖[K | G]_i‖²``, without forming it (the
    λ scale of MKR's search and of its refit: an (n, 2n) x (2n, n) product saved per candidate)."""
    return float((K.square().sum(1) + G.square().sum(1)).mean().clamp_min(1e-12))


def _combined_mean_diag(K, G, w) -> float:
    """``mean_diag(weighted_sum([K, G], w))`` from the two diagonals alone (the same values: the sum
    is elementwise)."""
    return float(weighted_sum([torch.diagonal(K), torch.diagonal(G)], w.to(K.dtype)).mean().clamp_min(1e-12))


def _m_measure(K, G, pairs, V, alphas_of, memo=None) -> tuple[torch.Tensor, torch.Tensor]:
    """M-measure weights ``(L, 2)`` at every λ of the grid (Qiu & Lane 2009: η_m ∝ Σ_h M_h − M_m, with
    M_m the held-out MSE of kernel m alone), and the MSEs.

    ``memo``: ``(key of K, key of G, store)``: kernel m's MSE path is kept in ``store`` under its
    key (a grid search keys K by its visual scale and G by its depth scale, so a 5 x 5 grid makes
    10 single-kernel paths, not 50)."""
    mse = []
    for m, k in enumerate((K, G)):
        key = None if memo is None else (m, memo[m])
        if key is not None and key in memo[2]:
            mse.append(memo[2][key])
            continue
        pred = heldout_path(k, None if pairs is None else _fold_single(pairs, m), V, alphas_of(k))
        mse.append((pred - V).pow(2).sum(-1).mean(-1))
        if key is not None:
            memo[2][key] = mse[-1]
    mse = torch.stack(mse, 1)
    return m_measure_from_mse(mse), mse


def _combined_errors(K, G, pairs, V, rel, w) -> tuple[list, list]:
    """Held-out errors of the kernel ridge on ``w``-weighted kernels at every relative λ of ``rel``."""
    if pairs is None:  # leave-one-out reads the whole combined kernel
        Kc = weighted_sum([K, G], w.to(K.dtype))
        err = path_angular_error(heldout_path(Kc, None, V, rel * mean_diag(Kc)), V)
    else:  # the folds' kernels, λ relative to the whole kernel's mean diagonal
        err = path_angular_error(heldout_path(None, fold_combine(pairs, w), V, rel * _combined_mean_diag(K, G, w)), V)
    return err.tolist(), [w] * len(rel)


# ------------------------------------------------------------------ weightings
class Weighting:
    """How a method's (rgb, depth) kernel weights are obtained.

    Attributes:
        name: the weighting's name in the registry and the docs (``"f-measure"``, ...).
        heldout: the weights read held-out errors, so the fit needs the held-out folds.
        combines: the weights combine the kernels into one (a point η_rgb on the (rgb, depth) line).
    """

    name: ClassVar[str] = ""
    heldout: ClassVar[bool] = False
    combines: ClassVar[bool] = True

    def weights(self, K, G, V, alpha: float, pairs, videos=None) -> torch.Tensor | None:
        """The ``(2,)`` weights at the configured λ (``pairs``: the folds' kernels, None for
        leave-one-out; ``videos``: the training images' video ids, for a weighting that holds out
        whole videos), or None when the method combines no kernels."""
        raise NotImplementedError(f"the {self.name!r} weighting has no weights at a fixed λ")

    def candidate_errors(self, K, G, V, pairs, rel: torch.Tensor, alpha: float, videos=None,
                         memo=None) -> tuple[list, list]:
        """Held-out errors (degrees) and weights at every relative λ of ``rel`` for one scale pair.

        The default: the weights at the configured ``alpha``, then the combined kernel's path.
        ``memo``: ``(visual scale, depth scale, dict)`` of a grid search, where a weighting may keep
        what one kernel alone determines across the candidates (the same dict for the whole search).
        """
        return _combined_errors(K, G, pairs, V, rel, self.weights(K, G, V, alpha, pairs, videos))


@dataclass(frozen=True)
class FixedWeighting(Weighting):
    """Constant weights (the single-kernel and nearest-pose methods)."""

    values: tuple[float, float]
    name: ClassVar[str] = "fixed"
    combines: ClassVar[bool] = False

    def weights(self, K, G, V, alpha, pairs, videos=None):
        return torch.tensor(self.values, dtype=torch.float64)


@dataclass(frozen=True)
class ClosedFormWeighting(Weighting):
    """Weights from the kernels and targets alone, by name in
    :data:`rgbdpose.regression.mkl.CLOSED_FORM_WEIGHTS` (F-measure, average, centred alignment)."""

    name: str

    def weights(self, K, G, V, alpha, pairs, videos=None):
        return CLOSED_FORM_WEIGHTS[self.name]([K, G], V, alpha, None, 0)


@dataclass(frozen=True)
class MMeasureWeighting(Weighting):
    """The M-measure (Qiu & Lane 2009): each kernel's held-out ridge MSE; in a grid search the
    weights are recomputed at every λ from the two single-kernel paths."""

    name: ClassVar[str] = "m-measure"
    heldout: ClassVar[bool] = True

    def weights(self, K, G, V, alpha, pairs, videos=None):
        return _m_measure(K, G, pairs, V, lambda k: [alpha])[0][0]

    def candidate_errors(self, K, G, V, pairs, rel, alpha, videos=None, memo=None):
        # the weights at every λ from the two single-kernel paths (each kept for the other
        # candidates at its scale), then the combined kernel's held-out error at that λ
        lam = tuple(rel.tolist())
        keys = None if memo is None else ((memo[0], lam), (memo[1], lam), memo[2])
        w_all, _ = _m_measure(K, G, pairs, V, lambda k: rel * mean_diag(k), keys)
        err = []
        for j, a in enumerate(rel.tolist()):
            if pairs is None:
                Kc = weighted_sum([K, G], w_all[j].to(K.dtype))
                path = heldout_path(Kc, None, V, [a * mean_diag(Kc)])
            else:
                path = heldout_path(None, fold_combine(pairs, w_all[j]), V, [a * _combined_mean_diag(K, G, w_all[j])])
            err.append(float(path_angular_error(path, V)[0]))
        return err, list(w_all)


@dataclass(frozen=True)
class JointWeighting(Weighting):
    """No weights: MKR's joint ridge on [K | G] (paper eq. 3); held out on its effective kernel."""

    name: ClassVar[str] = "joint"
    combines: ClassVar[bool] = False

    def weights(self, K, G, V, alpha, pairs, videos=None):
        return None

    def candidate_errors(self, K, G, V, pairs, rel, alpha, videos=None, memo=None):
        if pairs is None:
            eff = mkr_effective(K, G)
            err = path_angular_error(heldout_path(eff, None, V, rel * mkr_mean_diag(K, G)), V)
        else:
            err = path_angular_error(heldout_path(None, _fold_mkr(pairs), V, rel * mkr_mean_diag(K, G)), V)
        return err.tolist(), [None] * len(rel)


@dataclass(frozen=True)
class LearnedWeighting(Weighting):
    """η on the simplex by gradient descent on a held-out ridge loss (with :class:`LearnedSearch`)."""

    name: ClassVar[str] = "learned"
    heldout: ClassVar[bool] = True


@dataclass(frozen=True)
class NoWeighting(Weighting):
    """No kernels at all (the CNN)."""

    name: ClassVar[str] = "none"
    combines: ClassVar[bool] = False


# ------------------------------------------------------------------ searches
class Search:
    """How a method's hyperparameters (λ, the two bandwidth scales, η) are chosen.

    ``run(reg, kernels, V, folds)`` sets the fitted regressor's ``alpha_``, ``alpha_rel_`` (λ relative
    to the final kernel's mean diagonal, or None for an absolute λ), ``weights_``, ``rgb_scale_`` and
    ``depth_scale_`` (the fixed scales are set before it runs), and may set ``selection_``,
    ``edges_``, ``search_grid_`` and ``history_``.
    """

    name: ClassVar[str] = ""

    def reads_heldout(self, settings) -> bool:
        """Whether, under these regression settings, the search scores held-out predictions."""
        return False

    def run(self, reg, kernels, V, folds) -> None:
        raise NotImplementedError

    def train_kernels(self, reg, kernels) -> tuple[torch.Tensor, torch.Tensor]:
        """The training kernels ``(K, G)`` the regressor is fitted on, at the chosen hyperparameters."""
        return kernels.train(reg.rgb_scale_, reg.depth_scale_)

    def test_kernels(self, reg, features, kernels) -> tuple[torch.Tensor, torch.Tensor]:
        """The test-vs-training kernels ``(Kt, Gt)`` of ``features`` it predicts from."""
        return kernels.test(features, reg.rgb_scale_, reg.depth_scale_)

    def summary(self, reg) -> dict:
        """What it learned beyond λ, the scales and η, as a few plain numbers (for the results)."""
        return {}


def _configured(reg, kernels, V, folds) -> None:
    """The configured λ and scales; the weighting's weights at that λ."""
    K, G = kernels.train()
    pairs = None if folds is None else folds.pairs(None, None)
    w = reg.spec.weights.weights(K, G, V, reg.settings.alpha, pairs, reg.train_videos_)
    reg.weights_ = None if w is None else w.double().cpu()
    reg.alpha_, reg.alpha_rel_ = reg.settings.alpha, None


@dataclass(frozen=True)
class ConfiguredSearch(Search):
    """No search: the configured λ and scales (the nearest-pose baselines)."""

    name: ClassVar[str] = "configured"

    def run(self, reg, kernels, V, folds):
        _configured(reg, kernels, V, folds)


@dataclass(frozen=True)
class GridSearch(Search):
    """``regression.select=grid``: λ and the scales of the kernels the method reads, on held-out
    training data over a grid that brackets its optimum; ``select=fixed``: the configured values."""

    name: ClassVar[str] = "grid"

    def reads_heldout(self, settings):
        return settings.select == "grid"

    def run(self, reg, kernels, V, folds):
        if reg.settings.select != "grid":
            return _configured(reg, kernels, V, folds)
        search = reg._grid_search(kernels, V, folds)
        best = search["best"]
        reg.selection_, reg.edges_, reg.search_grid_ = search["table"], search["edges"], search["grid"]
        reg.rgb_scale_, reg.depth_scale_ = best["rgb_scale"], best["depth_scale"]
        reg.alpha_rel_, reg.alpha_ = best["alpha_rel"], None  # the regressor makes λ absolute on its kernel
        reg.weights_ = None if best["weights"] is None else best["weights"].detach().double().cpu()


@dataclass(frozen=True)
class LearnedSearch(Search):
    """η, λ and (with ``regression.learned.learn_bandwidths``) both scales by gradient descent on the
    held-out loss, under either ``select`` (which governs how the other methods choose)."""

    name: ClassVar[str] = "learned"

    def reads_heldout(self, settings):
        return True

    def run(self, reg, kernels, V, folds):
        learned, s = reg.settings.learned, kernels.settings
        # the scales start at the fixed ones; the rff visual kernel has one bandwidth only
        init = [reg.rgb_scale_, reg.depth_scale_] if (learned.learn_bandwidths and s.set_kernel != "rff") else []
        reg._learn(kernels, V, folds, init)
        reg.alpha_, reg.alpha_rel_ = float(reg.alpha_), None


def _need_folds(name: str, folds) -> None:
    if folds is None:
        raise ValueError(f"the {name!r} search learns on held-out folds: regression.heldout must be "
                         "cross-elevation or kfold, not loo")


def _stop_summary(history: dict) -> dict:
    """Steps taken and the early-stopping choice of a guarded descent's history."""
    return {"steps_taken": max(len(history["objective"]) - 1, 0), "best_step": int(history["best_step"]),
            "stopped_step": int(history["stopped_step"]),
            "objective_start": history["objective"][0], "objective_best": history["objective"][history["best_step"]],
            "monitor_start": history["monitor"][0], "monitor_best": history["monitor"][history["best_step"]]}


@dataclass(frozen=True)
class ARDSearch(LearnedSearch):
    """``mkl-ard``: learned MKL's search first, then η, λ and one bandwidth per embedding dimension of
    K and G (:func:`rgbdpose.regression.ard.learn_ard`) from its solution, on the same held-out folds
    (embedded like the test in a run), guarded by the monitor split
    (``regression.ard``). Step 0 evaluates learned MKL's kernels, so zero steps reproduce it."""

    name: ClassVar[str] = "ard"

    def run(self, reg, kernels, V, folds):
        _need_folds("ard", folds)
        ks = kernels.settings
        if ks.set_kernel == "rff" or ks.normalize not in ("none", "cosine"):
            # the ARD kernels are exact set kernels, normalised per pair at most: elsewhere step 0
            # would not be mkl-learned's kernels
            raise ValueError(f"the 'ard' search needs kernels.set_kernel exact and kernels.normalize none or cosine, "
                             f"got {ks.set_kernel!r} and {ks.normalize!r}")
        super().run(reg, kernels, V, folds)  # mkl-learned, internally: the start
        start = ARDStart.from_regressor(reg)
        settings = ARDSettings(guard=reg.settings.ard, learn_alpha=reg.settings.learned.learn_alpha,
                               normalize=kernels.settings.normalize)
        res = learn_ard(fold_coordinates_of(folds), V, start=start, settings=settings,
                        monitor=monitor_mask(reg.train_poses_, settings.guard))
        reg.history_ = dict(res.history, start=reg.history_)  # the mkl-learned run under "start"
        reg.weights_, reg.alpha_ = res.weights.double(), float(res.alpha)
        # A fold's embedding may hold fewer dimensions than the whole set's (embedding.*_dim=auto
        # caps a dimension at the graph's images - 1: a 50-image fold of a 100-image instance):
        # the dimensions no fold has keep the start's scale (the per-dimension scales carry over
        # by eigenvector index, docs/learning.md).
        full = coordinates_of(kernels)
        rgb_u, depth_u = (_pad_log_scales(u, d, math.log(x)) for u, d, x in (
            (res.rgb_log_scales, full.y.shape[-1], start.rgb_scale), (res.depth_log_scales, full.z.shape[-1], start.depth_scale)))
        res = replace(res, rgb_log_scales=rgb_u, depth_log_scales=depth_u)
        # the scalar scales reported: geometric means of the per-dimension ones
        reg.rgb_scale_, reg.depth_scale_ = (float(x.mean().exp()) for x in (res.rgb_log_scales, res.depth_log_scales))
        reg.edges_ = None
        reg.learned_ = {"rgb_log_scales": res.rgb_log_scales.double(), "depth_log_scales": res.depth_log_scales.double(),
                        "start": {"weights": list(start.weights), "alpha": start.alpha, "rgb_scale": start.rgb_scale,
                                  "depth_scale": start.depth_scale},
                        **_stop_summary(res.history)}

    def _kernels(self, reg, kernels, rows):
        L = reg.learned_
        dev = kernels.device
        return ard_kernels(coordinates_of(kernels), L["rgb_log_scales"].to(dev), L["depth_log_scales"].to(dev), rows,
                           kernels.settings.normalize)

    def train_kernels(self, reg, kernels):
        return self._kernels(reg, kernels, None)

    def test_kernels(self, reg, features, kernels):
        return self._kernels(reg, kernels, query_coordinates_of(kernels, features))

    def summary(self, reg):
        L = reg.learned_
        out = {k: v for k, v in L.items() if not isinstance(v, torch.Tensor)}
        for branch in ("rgb", "depth"):
            u = L[f"{branch}_log_scales"]
            out[f"{branch}_log_scale"] = {"mean": float(u.mean()), "min": float(u.min()), "max": float(u.max()),
                                          "std": float(u.std()) if u.numel() > 1 else 0.0}
        return out


def _pad_log_scales(u: torch.Tensor, dims: int, start: float) -> torch.Tensor:
    """``u`` learned on the folds' ``len(u)`` dimensions, for an embedding of ``dims``: the first
    ``min`` as learned, any further ones at the start's log-scale."""
    if len(u) >= dims:
        return u[:dims]
    return torch.cat([u, torch.full((dims - len(u),), start, dtype=u.dtype, device=u.device)])


def _branch_settings(reg, kernels) -> DepthBranchSettings:
    """The depth branch mirroring the category's dHOG embedding (dimension, pose prior,
    out-of-sample neighbours), with ``regression.depth_e2e``'s optimiser."""
    e = kernels.embedding
    s = e.settings
    return DepthBranchSettings(guard=reg.settings.depth_e2e, n_components=int(e.dhog_dim_),
                               pose_prior=s.depth_pose_prior, sigma_theta=s.sigma_theta,
                               oos_neighbors=s.dhog_oos_neighbors, learn_alpha=reg.settings.learned.learn_alpha)


@dataclass(frozen=True)
class DepthBranchSearch(Search):
    """``mkl-depth-e2e``: the depth branch learned end to end from the dHOG descriptors (graph
    bandwidth, G's bandwidth, λ and η; :func:`rgbdpose.regression.depth_branch.learn_depth_branch`),
    fused with the kernel stage's visual K at its configured scale, which stays fixed. It starts at
    the median heuristics (the configured depth scale), the configured λ and η = (½, ½)."""

    name: ClassVar[str] = "depth-branch"

    def reads_heldout(self, settings):
        return True

    def run(self, reg, kernels, V, folds):
        _need_folds("depth-branch", folds)
        settings = _branch_settings(reg, kernels)
        x = reg.train_dhog_.double()
        poses = reg.train_poses_.double()
        pairs = folds.pairs(reg.rgb_scale_, None)
        depth_folds = [DepthFold(tr, ho, x[tr], x[ho], poses[tr]) for tr, ho, _, _ in pairs]
        visual = [(ktr[0].detach(), kho[0].detach()) for _, _, ktr, kho in pairs]
        start = DepthBranchStart(graph_scale=1.0, kernel_scale=reg.depth_scale_, alpha=reg.settings.alpha)
        res = learn_depth_branch(depth_folds, V, start=start, settings=settings, visual=visual,
                                 monitor=monitor_mask(poses, settings.guard))
        reg.history_ = res.history
        reg.weights_, reg.alpha_, reg.alpha_rel_ = res.weights.double(), float(res.alpha), None
        reg.depth_scale_ = float(res.kernel_scale)  # G's bandwidth relative to its median heuristic
        reg.learned_ = {"graph_scale": float(res.graph_scale), "kernel_scale": float(res.kernel_scale),
                        "x_train": x.cpu(), "poses": poses.cpu(), "n_components": settings.n_components,
                        "pose_prior": settings.pose_prior, "sigma_theta": settings.sigma_theta,
                        "oos_neighbors": settings.oos_neighbors, **_stop_summary(res.history)}

    def _depth(self, reg, x_rows, device):
        L = reg.learned_
        with torch.no_grad():
            return depth_branch_kernels(L["x_train"].to(device), x_rows, L["graph_scale"], L["kernel_scale"],
                                        L["n_components"], poses=L["poses"].to(device) if L["pose_prior"] else None,
                                        sigma_theta=L["sigma_theta"], neighbors=L["oos_neighbors"])

    def train_kernels(self, reg, kernels):
        K, _ = kernels.train(reg.rgb_scale_, None)
        return K, self._depth(reg, None, K.device)[0]

    def test_kernels(self, reg, features, kernels):
        Kt, _ = kernels.test(features, reg.rgb_scale_, None)
        return Kt, self._depth(reg, features.dhog.double().to(Kt.device), Kt.device)[1]

    def summary(self, reg):
        return {k: v for k, v in reg.learned_.items() if not isinstance(v, torch.Tensor)}


# ------------------------------------------------------------------ regressors
class RegressorFit:
    """Which model is fitted on the chosen kernels, and how it predicts.

    Attributes:
        name: the regressor's name in the registry (``"kernel-ridge"``, ...).
        model: the estimator class (its ``from_state`` loads a checkpoint).
    """

    name: ClassVar[str] = ""
    model: ClassVar[type | None] = None

    def fit(self, K, G, V, weights, alpha: float, alpha_rel: float | None):
        """The fitted model and the absolute λ it used (``alpha_rel`` times the mean diagonal of the
        kernel it regularises, when given)."""
        raise NotImplementedError

    def predict(self, model, Kt, Gt, weights) -> torch.Tensor:
        return model.predict(combine_kernels([Kt, Gt], weights.to(Kt)))


@dataclass(frozen=True)
class KernelRidgeFit(RegressorFit):
    """Kernel ridge on the weighted kernel sum (paper eq. 1 and 4)."""

    name: ClassVar[str] = "kernel-ridge"
    model: ClassVar[type] = KernelRidge

    def fit(self, K, G, V, weights, alpha, alpha_rel):
        Kc = combine_kernels([K, G], weights.to(K))
        if alpha_rel is not None:
            alpha = alpha_rel * mean_diag(Kc)
        return KernelRidge(alpha=alpha).fit(Kc, V), alpha


@dataclass(frozen=True)
class MultiKernelRidgeFit(RegressorFit):
    """MKR: one ridge on the concatenated kernels [K | G] (paper eq. 3)."""

    name: ClassVar[str] = "multi-kernel-ridge"
    model: ClassVar[type] = MultiKernelRidge

    def fit(self, K, G, V, weights, alpha, alpha_rel):
        if alpha_rel is not None:
            alpha = alpha_rel * mkr_mean_diag(K, G)
        return MultiKernelRidge(alpha=alpha).fit([K, G], V), alpha

    def predict(self, model, Kt, Gt, weights):
        return model.predict([Kt, Gt])


@dataclass(frozen=True)
class NearestPoseFit(RegressorFit):
    """The pose of the most similar training image under the weighted kernel (a baseline; no λ)."""

    name: ClassVar[str] = "nearest-pose"
    model: ClassVar[type] = NearestPose

    def fit(self, K, G, V, weights, alpha, alpha_rel):
        return NearestPose().fit(combine_kernels([K, G], weights.to(K.device)), V), alpha


@dataclass(frozen=True)
class CNNFit(RegressorFit):
    """The CNN-RGBD baseline: trained on the crops by :mod:`rgbdpose.baselines`, not on kernels."""

    name: ClassVar[str] = "cnn"
