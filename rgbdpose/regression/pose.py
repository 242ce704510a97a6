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

import numpy as np
import torch

from rgbdpose.errors import NotFittedError
from rgbdpose.regression import angles_to_targets, targets_to_angles
from rgbdpose.regression.heldout.schemes import LeaveOneOut, heldout_scheme
from rgbdpose.regression.search.result import SearchTask
from rgbdpose.regression.settings import RegressionSettings
from rgbdpose.settings import drop_retired, from_config

from rgbdpose.regression.heldout.fold_kernels import FoldKernels
from rgbdpose.regression.registry import KERNEL_METHODS, MethodSpec, spec
from rgbdpose.regression.search.grid import SEARCH_LIMITS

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

    # ------------------------------------------------------------------ fit / predict
    def heldout_for(self, train, kernels, folds: FoldKernels | None = None):
        """This method's held-out data: exact leave-one-out on ``kernels`` for a method that reads none,
        else what its scheme (:meth:`heldout_scheme`) makes of ``kernels`` and ``folds``: the whole
        kernels under ``heldout="loo"``, else ``folds``, or the shared (in-sample) folds of the scheme."""
        if not self.needs_folds():
            return LeaveOneOut(kernels)
        return self.heldout_scheme(train).data(kernels, folds)

    def heldout_scheme(self, train):
        """The held-out scheme of ``regression.heldout`` on the training images of ``train``."""
        r = self.settings
        return heldout_scheme(r.heldout, train.videos, r.cv, self.seed, train.poses, r.yaw_arcs)

    def needs_folds(self) -> bool:
        """Whether the fit reads held-out errors (a grid search, the M-measure or learned weights)."""
        sp = self.spec
        return sp.weighting.reads_heldout(self.settings) or sp.search.reads_heldout(self.settings)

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
        sp = self.spec
        V = angles_to_targets(train.poses.double()).to(kernels.device)
        task = SearchTask(weighting=sp.weighting, uses=sp.kernels, settings=self.settings, V=V,
                          poses=train.poses.double().to(kernels.device), dhog=train.dhog)
        res = sp.search.run(task, kernels, self.heldout_for(train, kernels, folds))
        self.search_ = res
        self.weights_, self.alpha_rel_ = res.weights, res.alpha_rel
        self.rgb_scale_, self.depth_scale_ = res.rgb_scale, res.depth_scale
        self.edges_, self.history_, self.learned_ = res.edges, res.history, res.learned
        K, G = sp.search.train_kernels(self, kernels)
        self.regressor_, self.alpha_ = sp.regressor.fit(K.detach(), G.detach(), V, self.weights_, res.alpha,
                                                        res.alpha_rel)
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
        obj.search_ = None  # the search's table and curves are not saved with the model
        obj.regressor_ = obj.spec.regressor.model.from_state(state["regressor"])
        return obj


def _flat_params(p: dict) -> dict:
    """The settings of a checkpoint written when PoseRegressor took loose keyword arguments."""
    learned = {"steps": p["learned_steps"], "learn_alpha": p.get("learn_alpha", True),
               "learn_bandwidths": p.get("learn_bandwidths", True)}
    return {"tuning": p.get("select", "fixed"), "alpha_grid": p.get("alpha_grid", RegressionSettings().alpha_grid),
            "alpha": p["alpha"], "heldout": p["heldout"], "cv": p["cv"], "learned": learned}
