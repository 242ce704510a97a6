"""One category's pose regressor on the kernel stage: hyperparameters chosen per method, then one ridge fit.

``PoseRegressor`` follows the scikit-learn estimator contract: hyperparameters in ``__init__``
stored as given, ``fit`` returns ``self``, fitted state ends in ``_``. It takes the category's
:class:`rgbdpose.kernels.stage.ImageKernels` (shared by every method) and never builds an
embedding or a kernel itself.

Per method, with ``tuning="grid"`` (an option; the default is ``"fixed"``), λ and the bandwidth scales of the kernels
the method uses are chosen on held-out *training* data (the cross-elevation scheme: fit on one
training elevation, score the other), never on the test video: the score is the mean angular
error of the held-out predictions. λ is searched relative to the mean diagonal of the kernel
being regularised, because MKR's effective kernel K Kᵀ + G Gᵀ is on another scale than a
normalised kernel (for cosine-normalised kernels the two coincide). Each (scales) candidate
costs one eigendecomposition per held-out fit; every λ then follows from it
(:func:`rgbdpose.regression.heldout.paths.ridge_path_predictions`). ``tuning="fixed"`` keeps the
configured λ and scales (the ablation row of the fixed-λ protocol).

``"mkl-learned"`` learns η (on the simplex) and, with ``learn_alpha`` / ``learn_bandwidths``,
λ and both bandwidth scales by gradient descent on the same held-out objective, through the
kernel construction and the ridge solve. ``"mkl-ard"`` continues from its solution with one
bandwidth per embedding dimension, ``"mkl-depth-e2e"`` learns the depth branch from the dHOG
descriptors on (docs/learning.md); their searches build the kernels they fit and predict on.
"""

from __future__ import annotations

import itertools

import numpy as np
import torch

from rgbdpose.errors import NotFittedError
from rgbdpose.regression import angles_to_targets, targets_to_angles
from rgbdpose.regression.heldout.paths import heldout_groups
from rgbdpose.regression.weighting.learned import learn_hyperparameters
from rgbdpose.regression.weighting.closed_form import CLOSED_FORM_WEIGHTS
from rgbdpose.regression.weighting.objectives import LEARNED_RANGES
from rgbdpose.regression.settings import RegressionSettings
from rgbdpose.settings import drop_retired, from_config

from rgbdpose.regression.heldout.fold_kernels import FoldKernels
from rgbdpose.regression.registry import KERNEL_METHODS, MethodSpec, spec
from rgbdpose.regression.search.grid import SEARCH_LIMITS, learn_rgb_scale, on_edge, widen_axis

__all__ = ["PoseRegressor", "KERNEL_METHODS", "NotFittedError", "RegressionSettings", "SEARCH_LIMITS"]


class PoseRegressor:
    """Pose regression of one category on precomputed image kernels.

    Args:
        method: one of ``KERNEL_METHODS``: ``"dhog"`` (G only), ``"gsgb"`` (K only), ``"mkr"``
            (joint [K | G] ridge, paper eq. 3), ``"mkl-f"``, ``"mkl-m"`` (F- and M-measure
            weights, paper eq. 4), ``"mkl-learned"``, ``"mkl-avg"`` (equal weights),
            ``"mkl-ca"`` (centred alignment), and the nearest-pose baselines.
        settings: :class:`rgbdpose.regression.settings.RegressionSettings`: the selection mode
            (``tuning="grid"``: λ and scales chosen on held-out training data; ``"fixed"``),
            the relative λ grid, the fixed λ (also learned MKL's start), the held-out scheme
            and the learned-MKL optimiser.
        seed: seeds the k-fold split.

    Example:
        >>> reg = PoseRegressor("mkl-f").fit(train_features, kernels)   # doctest: +SKIP
        >>> degrees = reg.predict(test_features, kernels)                # doctest: +SKIP
    """

    def __init__(self, method: str = "mkl-f", settings: RegressionSettings = RegressionSettings(), *, seed: int = 0):
        if not isinstance(settings, RegressionSettings):
            raise TypeError(f"settings must be a RegressionSettings, got {type(settings).__name__}")
        self.method = method
        self.settings = settings
        self.seed = seed

    @property
    def spec(self) -> MethodSpec:
        """The method's registry row: its weighting, search and regressor."""
        return spec(self.method)

    def get_params(self) -> dict:
        return {"method": self.method, "settings": self.settings.to_dict(), "seed": self.seed}

    def _validate(self) -> None:
        if self.method not in KERNEL_METHODS:  # the registry's methods on image kernels
            raise ValueError(f"unknown method {self.method!r}; choose from {', '.join(KERNEL_METHODS)}")

    # ------------------------------------------------------------------ hyperparameters
    def _candidate_errors(self, kernels, folds, V, r, d, rel, memo: dict) -> tuple[list, list]:
        """Held-out errors (degrees) and weights of one scale pair at every relative λ of ``rel``."""
        rel = torch.tensor(rel, dtype=torch.float64)
        K, G = kernels.train(r, d)
        pairs = None if folds is None else folds.pairs(r, d)
        return self.spec.weights.candidate_errors(K, G, V, pairs, rel, self.settings.alpha, self.train_videos_,
                                                  memo=(r, d, memo), settings=self.settings)

    def grid_search(self, kernels, V, folds) -> dict:
        """Every (scales, λ) candidate's held-out error and the best one (the ``grid`` search); an axis
        whose best value is on its edge is widened (``SEARCH_LIMITS``) until the best is interior or
        the limit holds. Returns the result; the search decides what the regressor keeps."""
        s, uses = kernels.settings, self.spec.kernels
        rel = list(self.settings.alpha_grid)
        # the configured grid, not every scale the kernel stage holds: another method's search
        # (or a learned scale) may have added some, and one method's choice must not depend on
        # which methods ran before it
        r_axis = [float(x) for x in s.nodes("rgb")] if "rgb" in uses else [float(s.rgb_bandwidth_scale)]
        d_axis = [float(x) for x in s.nodes("depth")] if "depth" in uses else [float(s.depth_bandwidth_scale)]
        (a_lo, a_hi), (s_lo, s_hi) = SEARCH_LIMITS["alpha_rel"], SEARCH_LIMITS["scale"]
        step = (rel[-1] / rel[0]) ** (1.0 / (len(rel) - 1)) if len(rel) > 1 else 10.0
        seen: dict = {}  # (r, d, alpha_rel) -> (error, weights)
        memo: dict = {}  # what a weighting keeps across the candidates (MKL-M: single-kernel paths)
        for _ in range(64):
            for r, d in itertools.product(r_axis, d_axis):
                todo = [a for a in rel if (r, d, a) not in seen]
                if todo:
                    err, ws = self._candidate_errors(kernels, folds, V, r, d, todo, memo)
                    seen.update({(r, d, a): (e, w) for a, e, w in zip(todo, err, ws)})
            cands = [(r, d, a) for r, d in itertools.product(r_axis, d_axis) for a in rel]
            best = min(cands, key=lambda c: seen[c][0])  # the first of equals, in grid order
            if not self.settings.widen_at_edges:
                break
            grown = False
            wider = widen_axis(rel, best[2], a_lo, a_hi, step, 3)
            if wider is not None:
                rel, grown = wider, True
            if "rgb" in uses and s.set_kernel != "rff":
                wider = widen_axis(r_axis, best[0], s_lo, s_hi, 2.0, 1)
                if wider is not None:
                    (folds or kernels).add_rgb_scales(wider)
                    r_axis, grown = wider, True
            if "depth" in uses:
                wider = widen_axis(d_axis, best[1], s_lo, s_hi, 2.0, 1)
                if wider is not None:  # G is a closed form at any scale: nothing to precompute
                    d_axis, grown = wider, True
            if not grown:
                break
        rows = [{"rgb_scale": r, "depth_scale": d, "alpha_rel": a, "heldout_error_deg": seen[(r, d, a)][0]}
                for r, d in itertools.product(r_axis, d_axis) for a in rel]
        edges = {"alpha": on_edge(rel, best[2]), "rgb_scale": "rgb" in uses and on_edge(r_axis, best[0]),
                 "depth_scale": "depth" in uses and on_edge(d_axis, best[1])}
        out = {"rgb_scale": best[0], "depth_scale": best[1], "alpha_rel": best[2],
               "heldout_error_deg": seen[best][0], "weights": seen[best][1]}
        return {"best": out, "table": rows, "edges": edges,
                "grid": {"alpha_rel": rel, "rgb_scale": r_axis, "depth_scale": d_axis}}

    def learn(self, kernels, V, folds, init_scales) -> None:
        """Learned MKL (the ``learned`` search): η, and with ``learn_alpha`` λ and the depth scale, by
        L-BFGS on ``regression.learned.objective``; with ``learn_bandwidths`` the visual scale by a
        bracketing secant search on the exact derivative of that objective (see
        :func:`rgbdpose.regression.search.grid.learn_rgb_scale`). Sets the fitted values on ``self``."""
        s, learned = kernels.settings, self.settings.learned

        def kernels_at(r, d):
            return kernels.train(r, d) if folds is None else folds.pairs(r, d)

        prior, start = None, None
        if learned.prior_strength > 0:  # η₀ of the training kernels at the configured scales and λ
            eta0 = CLOSED_FORM_WEIGHTS[learned.prior](list(kernels.train()), V, self.settings.alpha, None, 0)
            prior, start = (eta0.to(torch.float64), learned.prior_strength), eta0.to(torch.float64)
        if learned.objective != "heldout":
            folds = None  # leave-one-out and the marginal likelihood read every training image
        bounds = LEARNED_RANGES if learned.bounded else None

        def inner(r, d0, alpha0, weights0, steps):
            at = (lambda d: kernels.train(r, d)) if folds is None else folds.pairs_at(r)
            return learn_hyperparameters(
                lambda sc: at(sc[0] if sc else d0), V, None, n_kernels=2, alpha=alpha0,
                scales=[d0] if init_scales else [], learn_alpha=learned.learn_alpha, learn_scales=bool(init_scales),
                steps=steps, folds=folds is not None, init_weights=weights0, loss=learned.loss,
                optimizer="lbfgs", bounds=bounds, prior=prior,
                objective="marginal-likelihood" if learned.objective == "marginal-likelihood" else "heldout",
            )  # fmt: skip

        if not init_scales:
            res = inner(None, s.depth_bandwidth_scale, self.settings.alpha, start, learned.steps)
            self.weights_, self.alpha_, self.history_ = res.weights.cpu(), res.alpha, res.history
            self.rgb_scale_, self.depth_scale_ = float(s.rgb_bandwidth_scale), float(s.depth_bandwidth_scale)
            ends = res.history.get("on_edge") or {"alpha": False}
            self.edges_ = {"alpha": bool(ends["alpha"]), "rgb_scale": False, "depth_scale": False}
            return
        best, history = learn_rgb_scale(kernels_at, inner, V, folds is not None, init_scales, self.settings.alpha,
                                         learned)
        self.weights_ = best["result"].weights.cpu()
        self.alpha_ = best["result"].alpha
        self.rgb_scale_, self.depth_scale_ = best["rgb_scale"], best["result"].scales[0]
        self.history_ = history
        ends = best["result"].history.get("on_edge") or {"alpha": False, "scales": [False]}
        self.edges_ = {"alpha": bool(ends["alpha"]), "rgb_scale": best["on_limit"] or best["unbracketed"],
                       "depth_scale": bool(ends["scales"][0])}

    # ------------------------------------------------------------------ fit / predict
    def folds_for(self, train, kernels) -> FoldKernels | None:
        """The shared (in-sample) folds of this method's held-out scheme, or None for leave-one-out."""
        r = self.settings
        groups = heldout_groups(r.heldout, train.videos, r.cv, self.seed)
        return None if groups is None else FoldKernels.shared(kernels, groups.to(kernels.device))

    def needs_folds(self) -> bool:
        """Whether the fit reads held-out errors (a grid search, the M-measure or learned weights)."""
        sp = self.spec
        return sp.weights.reads_heldout(self.settings) or sp.search.reads_heldout(self.settings)

    def fit(self, train, kernels, folds: FoldKernels | None = None) -> "PoseRegressor":
        """Choose the hyperparameters on held-out training data, then fit on all training images.

        The method's registry row says how: its search chooses λ, the scales and the weights (with
        its weighting), its regressor fits the model (:mod:`rgbdpose.regression.search.searches`).

        Args:
            train: the category's training :class:`rgbdpose.features.descriptors.FeatureSet` (poses, videos).
            kernels: its :class:`rgbdpose.kernels.stage.ImageKernels`.
            folds: the held-out folds' kernels (:class:`rgbdpose.regression.heldout.fold_kernels.FoldKernels`,
                each fold embedded on its own training part); None slices ``kernels`` instead
                (``shared`` folds). Unused under ``heldout="loo"`` (exact leave-one-out).
        """
        self._validate()
        s, r, sp = kernels.settings, self.settings, self.spec
        V = angles_to_targets(train.poses.double()).to(kernels.device)
        if not self.needs_folds() or r.heldout == "loo":
            folds = None
        elif folds is None:
            folds = self.folds_for(train, kernels)
        self.history_ = None
        self.selection_ = None
        self.edges_ = None
        self.train_videos_ = train.videos.to(kernels.device)  # for weightings that hold out whole videos
        self.train_poses_ = train.poses.double().to(kernels.device)  # for the searches' monitor split
        self.train_dhog_ = train.dhog  # for a search that learns from the descriptors; not kept
        self.learned_ = None
        self.rgb_scale_, self.depth_scale_ = float(s.rgb_bandwidth_scale), float(s.depth_bandwidth_scale)
        sp.search.run(self, kernels, V, folds)
        del self.train_dhog_
        K, G = sp.search.train_kernels(self, kernels)
        self.regressor_, self.alpha_ = sp.regressor.fit(K.detach(), G.detach(), V, self.weights_, self.alpha_,
                                                        self.alpha_rel_)
        return self

    def _check(self) -> None:
        if not hasattr(self, "regressor_"):
            raise NotFittedError(f"this PoseRegressor({self.method!r}) is not fitted: call fit() before predict()")

    def hyperparameters(self) -> dict:
        """The values the fit used: λ (absolute), the two scales, η."""
        self._check()
        return {
            "alpha": float(self.alpha_),
            "rgb_scale": float(self.rgb_scale_),
            "depth_scale": float(self.depth_scale_),
            "weights": None if self.weights_ is None else [float(w) for w in self.weights_],
            "on_edge": getattr(self, "edges_", None),
            # what an end-to-end search learned beyond these (ARD scales, the depth branch's)
            **({"learned": self.spec.search.summary(self)} if getattr(self, "learned_", None) else {}),
        }

    def test_kernels(self, features, kernels):
        self._check()
        Kt, Gt = self.spec.search.test_kernels(self, features, kernels)
        return Kt.detach(), Gt.detach()

    def decision_function(self, features, kernels) -> torch.Tensor:
        """The regressed unit-circle vectors (n, 2), before the atan2 decoding."""
        Kt, Gt = self.test_kernels(features, kernels)
        return self.spec.regressor.predict(self.regressor_, Kt, Gt, self.weights_)

    def predict(self, features, kernels) -> np.ndarray:
        """Predicted yaw angles in degrees, in [0, 360)."""
        return targets_to_angles(self.decision_function(features, kernels)).detach().cpu().numpy().astype(np.float64)

    # ------------------------------------------------------------------ checkpoints
    def to_state(self) -> dict:
        """Plain-type state loadable with ``weights_only=True`` (the kernel stage saves its own)."""
        self._check()
        return {
            "params": self.get_params(),
            "hyperparameters": self.hyperparameters(),
            "alpha_rel": self.alpha_rel_,
            "regressor": self.regressor_.to_state(),
            "history": self.history_,
            "learned": self.learned_,
        }

    @classmethod
    def from_state(cls, state: dict) -> "PoseRegressor":
        params = state["params"]
        settings = params["settings"] if "settings" in params else _flat_params(params)
        settings = drop_retired(settings, "in a saved model", "regression.")
        if isinstance(settings.get("learned"), dict) and "bounded" not in settings["learned"]:
            # saved before learned values had bounds (2026-12-22): it was learned unbounded
            settings = dict(settings, learned=dict(settings["learned"], bounded=False))
        obj = cls(params["method"], from_config(RegressionSettings, settings), seed=params.get("seed", 0))
        h = state["hyperparameters"]
        obj.alpha_, obj.rgb_scale_, obj.depth_scale_ = h["alpha"], h["rgb_scale"], h["depth_scale"]
        obj.weights_ = None if h["weights"] is None else torch.tensor(h["weights"], dtype=torch.float64)
        obj.edges_ = h.get("on_edge")
        obj.alpha_rel_ = state.get("alpha_rel")
        obj.history_ = state.get("history")
        obj.learned_ = state.get("learned")
        obj.selection_ = None
        obj.regressor_ = obj.spec.regressor.model.from_state(state["regressor"])
        return obj


def _flat_params(p: dict) -> dict:
    """The settings of a checkpoint written when PoseRegressor took loose keyword arguments."""
    learned = {"steps": p["learned_steps"], "learn_alpha": p.get("learn_alpha", True),
               "learn_bandwidths": p.get("learn_bandwidths", True)}
    return {"tuning": p.get("select", "fixed"), "alpha_grid": p.get("alpha_grid", RegressionSettings().alpha_grid),
            "alpha": p["alpha"], "heldout": p["heldout"], "cv": p["cv"], "learned": learned}
