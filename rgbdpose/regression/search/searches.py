"""The behaviour of a pose method, as three small objects its registry row carries.

A row of :data:`rgbdpose.regression.registry.REGISTRY` names its method and holds

* a **weighting** (how the (rgb, depth) kernel weights η are obtained;
  :mod:`rgbdpose.regression.weighting.weightings`);
* a **search** (how the hyperparameters are chosen): :class:`GridSearch` (λ and the scales on
  held-out training data under ``regression.tuning=grid``, else the configured values),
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
predictions behind every search come from the held-out data it is handed
(:mod:`rgbdpose.regression.heldout.schemes`): exact leave-one-out on the whole kernels, or the folds
of a grouped scheme, through one interface. A search returns a frozen
:class:`rgbdpose.regression.search.result.SearchResult` and writes nothing on the regressor.

This module imports nothing from the kernel stage (:mod:`rgbdpose.kernels.stage`, which it is
handed) or :mod:`rgbdpose.regression.registry`; the two end-to-end searches reach the kernel functions
through :mod:`rgbdpose.regression.weighting.ard` and :mod:`rgbdpose.regression.weighting.depth_branch`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import ClassVar

import torch

from rgbdpose.regression.weighting.ard import ARDSettings, ARDStart, ard_kernels, coordinates_of, fold_coordinates_of, learn_ard, query_coordinates_of
from rgbdpose.regression.weighting.depth_branch import DepthBranchSettings, DepthBranchStart, DepthFold, depth_branch_kernels, learn_depth_branch
from rgbdpose.regression.search.grid import grid_search
from rgbdpose.regression.search.learned_search import learn
from rgbdpose.regression.search.result import SearchResult, SearchTask
from rgbdpose.regression.weighting.early_stopping import monitor_mask

__all__ = [
    "Search", "GridSearch", "LearnedSearch", "ConfiguredSearch", "ARDSearch", "DepthBranchSearch",
]


# ------------------------------------------------------------------ searches
class Search:
    """How a method's hyperparameters (λ, the two bandwidth scales, η) are chosen.

    ``run(task, kernels, heldout)`` returns the frozen :class:`SearchResult` (λ or its relative value,
    η, the scales, and how they were chosen); it writes nothing on the regressor, which assigns the
    result once in ``fit``. The training kernels of the fit and the test kernels of a prediction come
    from :meth:`train_kernels` and :meth:`test_kernels`, which read the fitted regressor.
    """

    name: ClassVar[str] = ""

    def reads_heldout(self, settings) -> bool:
        """Whether, under these regression settings, the search scores held-out predictions."""
        return False

    def run(self, task: SearchTask, kernels, heldout) -> SearchResult:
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


def _configured(task: SearchTask, kernels, heldout) -> SearchResult:
    """The configured λ and scales; the weighting's weights at that λ."""
    s = kernels.settings
    w = task.weighting.weights(heldout.at(None, None), task.V, task.settings.alpha, task.settings)
    return SearchResult(weights=None if w is None else w.double().cpu(), alpha=task.settings.alpha, alpha_rel=None,
                        rgb_scale=float(s.rgb_bandwidth_scale), depth_scale=float(s.depth_bandwidth_scale))


@dataclass(frozen=True)
class ConfiguredSearch(Search):
    """No search: the configured λ and scales (the nearest-pose baselines)."""

    name: ClassVar[str] = "configured"

    def run(self, task, kernels, heldout):
        return _configured(task, kernels, heldout)


@dataclass(frozen=True)
class GridSearch(Search):
    """``regression.tuning=grid``: λ and the scales of the kernels the method reads, on held-out
    training data over a grid that brackets its optimum (:func:`rgbdpose.regression.search.grid.grid_search`);
    ``tuning=fixed``: the configured values."""

    name: ClassVar[str] = "grid"

    def reads_heldout(self, settings):
        return settings.tuning == "grid"

    def run(self, task, kernels, heldout):
        if task.settings.tuning != "grid":
            return _configured(task, kernels, heldout)
        return grid_search(task, kernels, heldout)


@dataclass(frozen=True)
class LearnedSearch(Search):
    """η, λ and (with ``regression.learned.learn_bandwidths``) both scales by gradient descent on the
    held-out loss (:func:`rgbdpose.regression.search.learned_search.learn`), under either
    ``regression.tuning`` (which governs how the other methods search)."""

    name: ClassVar[str] = "learned"

    def reads_heldout(self, settings):
        # leave-one-out and the marginal likelihood read the full training kernels, not folds
        return settings.learned.objective == "heldout"

    def run(self, task, kernels, heldout):
        learned, s = task.settings.learned, kernels.settings
        # the scales start at the fixed ones; the rff visual kernel has one bandwidth only
        fixed = [float(s.rgb_bandwidth_scale), float(s.depth_bandwidth_scale)]
        return learn(task, kernels, heldout, fixed if (learned.learn_bandwidths and s.set_kernel != "rff") else [])


def _stop_summary(history: dict) -> dict:
    """Steps taken and the early-stopping choice of a guarded descent's history."""
    return {"steps_taken": max(len(history["objective"]) - 1, 0), "best_step": int(history["best_step"]),
            "stopped_step": int(history["stopped_step"]),
            "objective_start": history["objective"][0], "objective_best": history["objective"][history["best_step"]],
            "monitor_start": history["monitor"][0], "monitor_best": history["monitor"][history["best_step"]]}


@dataclass(frozen=True)
class ARDSearch(LearnedSearch):
    """``mkl-ard``: learned MKL's search first, then η, λ and one bandwidth per embedding dimension of
    K and G (:func:`rgbdpose.regression.weighting.ard.learn_ard`) from its solution, on the same held-out folds
    (embedded like the test in a run), guarded by the monitor split
    (``regression.ard``). Step 0 evaluates learned MKL's kernels, so zero steps reproduce it."""

    name: ClassVar[str] = "ard"

    def reads_heldout(self, settings):
        return True  # its per-dimension bandwidths are learned on the folds' coordinates

    def run(self, task, kernels, heldout):
        heldout.require_folds("ard")
        ks = kernels.settings
        if ks.set_kernel == "rff" or ks.normalize not in ("none", "cosine"):
            # the ARD kernels are exact set kernels, normalised per pair at most: elsewhere step 0
            # would not be mkl-learned's kernels
            raise ValueError(f"the 'ard' search needs kernels.set_kernel exact and kernels.normalize none or cosine, "
                             f"got {ks.set_kernel!r} and {ks.normalize!r}")
        first = super().run(task, kernels, heldout)  # mkl-learned, internally: the start
        start = ARDStart.from_result(first)
        settings = ARDSettings(guard=task.settings.ard, learn_alpha=task.settings.learned.learn_alpha,
                               normalize=kernels.settings.normalize)
        res = learn_ard(fold_coordinates_of(heldout), task.V, start=start, settings=settings,
                        monitor=monitor_mask(task.poses, settings.guard))
        # A fold's embedding may hold fewer dimensions than the whole set's (embedding.*_dim=auto
        # caps a dimension at the graph's images - 1: a 50-image fold of a 100-image instance):
        # the dimensions no fold has keep the start's scale (the per-dimension scales carry over
        # by eigenvector index, docs/learning.md).
        full = coordinates_of(kernels)
        rgb_u, depth_u = (pad_log_scales(u, d, math.log(x)) for u, d, x in (
            (res.rgb_log_scales, full.y.shape[-1], start.rgb_scale), (res.depth_log_scales, full.z.shape[-1], start.depth_scale)))
        res = replace(res, rgb_log_scales=rgb_u, depth_log_scales=depth_u)
        # the scalar scales reported: geometric means of the per-dimension ones
        rgb_scale, depth_scale = (float(x.mean().exp()) for x in (res.rgb_log_scales, res.depth_log_scales))
        learned = {"rgb_log_scales": res.rgb_log_scales.double(), "depth_log_scales": res.depth_log_scales.double(),
                   "start": {"weights": list(start.weights), "alpha": start.alpha, "rgb_scale": start.rgb_scale,
                             "depth_scale": start.depth_scale},
                   **_stop_summary(res.history)}
        return SearchResult(weights=res.weights.double(), alpha=float(res.alpha), alpha_rel=None, rgb_scale=rgb_scale,
                            depth_scale=depth_scale, history=dict(res.history, start=first.history),  # mkl-learned's
                            learned=learned)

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


def pad_log_scales(u: torch.Tensor, dims: int, start: float) -> torch.Tensor:
    """``u`` learned on the folds' ``len(u)`` dimensions, for an embedding of ``dims``: the first
    ``min`` as learned, any further ones at the start's log-scale."""
    if len(u) >= dims:
        return u[:dims]
    return torch.cat([u, torch.full((dims - len(u),), start, dtype=u.dtype, device=u.device)])


def branch_settings(settings, kernels) -> DepthBranchSettings:
    """The depth branch mirroring the category's dHOG embedding (dimension, pose prior,
    out-of-sample neighbours), with ``regression.depth_e2e``'s optimiser."""
    e = kernels.embedding
    s = e.settings
    return DepthBranchSettings(guard=settings.depth_e2e, n_components=int(e.dhog_dim_),
                               pose_prior=s.depth_pose_prior, sigma_theta=s.sigma_theta,
                               oos_neighbors=s.dhog_oos_neighbors, learn_alpha=settings.learned.learn_alpha)


@dataclass(frozen=True)
class DepthBranchSearch(Search):
    """``mkl-depth-e2e``: the depth branch learned end to end from the dHOG descriptors (graph
    bandwidth, G's bandwidth, λ and η; :func:`rgbdpose.regression.weighting.depth_branch.learn_depth_branch`),
    fused with the kernel stage's visual K at its configured scale, which stays fixed. It starts at
    the median heuristics (the configured depth scale), the configured λ and η = (½, ½)."""

    name: ClassVar[str] = "depth-branch"

    def reads_heldout(self, settings):
        return True

    def run(self, task, kernels, heldout):
        heldout.require_folds("depth-branch")
        settings = branch_settings(task.settings, kernels)
        ks = kernels.settings
        rgb_scale, depth_scale = float(ks.rgb_bandwidth_scale), float(ks.depth_bandwidth_scale)
        x = task.dhog.double()
        poses = task.poses.double()
        pairs = heldout.pairs(rgb_scale, None)
        depth_folds = [DepthFold(tr, ho, x[tr], x[ho], poses[tr]) for tr, ho, _, _ in pairs]
        visual = [(ktr[0].detach(), kho[0].detach()) for _, _, ktr, kho in pairs]
        start = DepthBranchStart(graph_scale=1.0, kernel_scale=depth_scale, alpha=task.settings.alpha)
        res = learn_depth_branch(depth_folds, task.V, start=start, settings=settings, visual=visual,
                                 monitor=monitor_mask(poses, settings.guard))
        learned = {"graph_scale": float(res.graph_scale), "kernel_scale": float(res.kernel_scale),
                   "x_train": x.cpu(), "poses": poses.cpu(), "n_components": settings.n_components,
                   "pose_prior": settings.pose_prior, "sigma_theta": settings.sigma_theta,
                   "oos_neighbors": settings.oos_neighbors, **_stop_summary(res.history)}
        # the depth scale: G's bandwidth relative to its median heuristic
        return SearchResult(weights=res.weights.double(), alpha=float(res.alpha), alpha_rel=None, rgb_scale=rgb_scale,
                            depth_scale=float(res.kernel_scale), history=res.history, learned=learned)

    def _depth(self, reg, x_rows, device):
        L = reg.learned_
        with torch.no_grad():
            return depth_branch_kernels(L["x_train"].to(device), x_rows, L["graph_scale"], L["kernel_scale"],
                                        L["n_components"], poses=L["poses"].to(device) if L["pose_prior"] else None,
                                        sigma_theta=L["sigma_theta"], oos_neighbors=L["oos_neighbors"])

    def train_kernels(self, reg, kernels):
        K, _ = kernels.train(reg.rgb_scale_, None)
        return K, self._depth(reg, None, K.device)[0]

    def test_kernels(self, reg, features, kernels):
        Kt, _ = kernels.test(features, reg.rgb_scale_, None)
        return Kt, self._depth(reg, features.dhog.double().to(Kt.device), Kt.device)[1]

    def summary(self, reg):
        return {k: v for k, v in reg.learned_.items() if not isinstance(v, torch.Tensor)}
