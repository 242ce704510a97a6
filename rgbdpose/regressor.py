"""One category's pose regressor on the kernel stage: hyperparameters chosen per method, then one ridge fit.

``PoseRegressor`` follows the scikit-learn estimator contract: hyperparameters in ``__init__``
stored as given, ``fit`` returns ``self``, fitted state ends in ``_``. It takes the category's
:class:`rgbdpose.image_kernels.ImageKernels` (shared by every method) and never builds an
embedding or a kernel itself.

Per method, with ``select="grid"`` (the default), λ and the bandwidth scales of the kernels
the method uses are chosen on held-out *training* data (the cross-elevation scheme: fit on one
training elevation, score the other), never on the test video: the score is the mean angular
error of the held-out predictions. λ is searched relative to the mean diagonal of the kernel
being regularised, because MKR's effective kernel K Kᵀ + G Gᵀ is on another scale than a
normalised kernel (for cosine-normalised kernels the two coincide). Each (scales) candidate
costs one eigendecomposition per held-out fit; every λ then follows from it
(:func:`rgbdpose.regression.heldout.ridge_path_predictions`). ``select="fixed"`` keeps the
configured λ and scales (the ablation row of the fixed-λ protocol).

``"mkl-learned"`` learns η (on the simplex) and, with ``learn_alpha`` / ``learn_bandwidths``,
λ and both bandwidth scales by gradient descent on the same held-out objective, through the
kernel construction and the ridge solve.
"""

from __future__ import annotations

import itertools
from typing import Sequence

import numpy as np
import torch

from rgbdpose.errors import NotFittedError
from rgbdpose.methods import FIXED_WEIGHTS, KERNEL_METHODS, spec
from rgbdpose.regression import KernelRidge, MultiKernelRidge, NearestPose, angles_to_targets, targets_to_angles
from rgbdpose.regression.heldout import heldout_groups, path_angular_error, ridge_path_predictions
from rgbdpose.regression.learned import learn_hyperparameters
from rgbdpose.regression.mkl import CLOSED_FORM_WEIGHTS, combine_kernels, m_measure_from_mse
from rgbdpose.regression.settings import RegressionSettings
from rgbdpose.settings import from_config

__all__ = ["PoseRegressor", "KERNEL_METHODS", "NotFittedError", "RegressionSettings", "eta_sweep"]


def _closed_form_weights(method: str, K, G, V, alpha: float, groups) -> torch.Tensor:
    """The (rgb, depth) weights of a method whose weighting is fixed or closed-form
    (``rgbdpose.regression.mkl.CLOSED_FORM_WEIGHTS``; groups None = exact leave-one-out)."""
    weighting = spec(method).weighting
    if weighting == "fixed":
        return torch.tensor(FIXED_WEIGHTS[method], dtype=torch.float64)
    if weighting not in CLOSED_FORM_WEIGHTS:
        raise ValueError(f"{method!r} has no closed-form weights (its weighting is {weighting!r})")
    return CLOSED_FORM_WEIGHTS[weighting]([K, G], V, alpha, groups, 0)


def _mkr_effective(K, G) -> torch.Tensor:
    """MKR's effective kernel M Mᵀ with M = [K | G] (paper eq. 3 in its dual form)."""
    M = torch.cat([K, G], 1)
    return M @ M.T


def _mkr_fold(K, G):
    """MKR's effective kernel on a held-out fit: M Mᵀ with M = [K | G] on the fold's training columns."""

    def fold(tr, ho):
        M_tr = torch.cat([K[tr][:, tr], G[tr][:, tr]], 1)
        M_ho = torch.cat([K[ho][:, tr], G[ho][:, tr]], 1)
        return M_tr @ M_tr.T, M_ho @ M_tr.T

    return fold


def _mean_diag(K) -> float:
    return float(torch.diagonal(K).mean().clamp_min(1e-12))


class PoseRegressor:
    """Pose regression of one category on precomputed image kernels.

    Args:
        method: one of ``KERNEL_METHODS``: ``"dhog"`` (G only), ``"gsgb"`` (K only), ``"mkr"``
            (joint [K | G] ridge, paper eq. 3), ``"mkl-f"``, ``"mkl-m"`` (F- and M-measure
            weights, paper eq. 4), ``"mkl-learned"``, ``"mkl-avg"`` (equal weights),
            ``"mkl-ca"`` (centred alignment), and the nearest-pose baselines.
        settings: :class:`rgbdpose.regression.settings.RegressionSettings`: the selection mode
            (``select="grid"``: λ and scales chosen on held-out training data; ``"fixed"``),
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

    def get_params(self) -> dict:
        return {"method": self.method, "settings": self.settings.to_dict(), "seed": self.seed}

    def _validate(self) -> None:
        if self.method not in KERNEL_METHODS:  # the registry's methods on image kernels
            raise ValueError(f"unknown method {self.method!r}; choose from {', '.join(KERNEL_METHODS)}")

    # ------------------------------------------------------------------ hyperparameters
    def _candidates(self, kernels):
        s = kernels.settings
        uses = spec(self.method).kernels
        r_nodes = [float(x) for x in kernels.rgb_nodes] if "rgb" in uses else [s.rgb_bandwidth_scale]
        d_nodes = [float(x) for x in kernels.depth_nodes] if "depth" in uses else [s.depth_bandwidth_scale]
        return list(itertools.product(r_nodes, d_nodes))

    def _grid_search(self, kernels, V, groups) -> dict:
        """Every (scales, λ) candidate's held-out error; the best one."""
        rel = torch.tensor(self.settings.alpha_grid, dtype=torch.float64)
        rows, best = [], None
        for r, d in self._candidates(kernels):
            K, G = kernels.train(r, d)
            if spec(self.method).weighting == "joint":
                eff = _mkr_effective(K, G)
                kernel = _mkr_fold(K, G) if groups is not None else eff  # leave-one-out needs a matrix
                err = path_angular_error(ridge_path_predictions(kernel, V, rel * _mean_diag(eff), groups), V)
                weights = [None] * len(rel)
            elif spec(self.method).weighting == "m-measure":
                # M-measure weights at every λ from the two single-kernel paths (Qiu & Lane 2009:
                # η_m ∝ Σ_h M_h − M_m), then the combined kernel's held-out error at that λ
                mse = torch.stack([(ridge_path_predictions(k, V, rel * _mean_diag(k), groups) - V).pow(2).sum(-1).mean(-1)
                                   for k in (K, G)], 1)  # (L, 2)
                w_all = m_measure_from_mse(mse)
                err, weights = [], []
                for j, a in enumerate(rel.tolist()):
                    Kc = combine_kernels([K, G], w_all[j].to(K.dtype))
                    err.append(path_angular_error(ridge_path_predictions(Kc, V, [a * _mean_diag(Kc)], groups), V)[0])
                    weights.append(w_all[j])
                err = torch.stack(err)
            else:
                w = _closed_form_weights(self.method, K, G, V, self.settings.alpha, groups)
                Kc = combine_kernels([K, G], w.to(K.dtype))
                scale = _mean_diag(Kc)
                err = path_angular_error(ridge_path_predictions(Kc, V, rel * scale, groups), V)
                weights = [w] * len(rel)
            for j, a in enumerate(rel.tolist()):
                rows.append({"rgb_scale": r, "depth_scale": d, "alpha_rel": a, "heldout_error_deg": float(err[j])})
                if best is None or float(err[j]) < best["heldout_error_deg"] - 1e-12:
                    best = dict(rows[-1], weights=weights[j])
        return {"best": best, "table": rows}

    def _learn(self, kernels, V, groups, init_scales) -> None:
        s, learned = kernels.settings, self.settings.learned
        r_lo, r_hi = float(kernels.rgb_nodes.min()), float(kernels.rgb_nodes.max())
        d_lo, d_hi = float(kernels.depth_nodes.min()), float(kernels.depth_nodes.max())

        def build(scales):
            return kernels.train(scales[0], scales[1]) if scales else kernels.train()

        res = learn_hyperparameters(
            build, V, groups, n_kernels=2, alpha=self.settings.alpha, scales=init_scales,
            scale_bounds=[(r_lo, r_hi), (d_lo, d_hi)][: len(init_scales)], learn_alpha=learned.learn_alpha,
            learn_scales=learned.learn_bandwidths and bool(init_scales), steps=learned.steps, lr=learned.lr,
        )  # fmt: skip
        self.weights_ = res.weights.cpu()
        self.alpha_ = res.alpha
        self.rgb_scale_, self.depth_scale_ = res.scales if res.scales else (s.rgb_bandwidth_scale, s.depth_bandwidth_scale)
        self.history_ = res.history

    # ------------------------------------------------------------------ fit / predict
    def fit(self, train, kernels) -> "PoseRegressor":
        """Choose the hyperparameters on held-out training data, then fit on all training images.

        Args:
            train: the category's training :class:`rgbdpose.pipeline.FeatureSet` (poses, videos).
            kernels: its :class:`rgbdpose.image_kernels.ImageKernels`.
        """
        self._validate()
        s, r = kernels.settings, self.settings
        V = angles_to_targets(train.poses.double()).to(kernels.raw_K.device)
        m = self.method
        sp = spec(m)
        nearest = sp.regressor == "nearest-pose"
        needs_groups = sp.weighting in ("m-measure", "learned") or (r.select == "grid" and not nearest)
        groups = heldout_groups(r.heldout, train.videos, r.cv, self.seed) if needs_groups else None
        if groups is not None:
            groups = groups.to(V.device)
        self.history_ = None
        self.selection_ = None
        self.rgb_scale_, self.depth_scale_ = float(s.rgb_bandwidth_scale), float(s.depth_bandwidth_scale)
        if sp.weighting == "learned":
            init = [self.rgb_scale_, self.depth_scale_] if (r.learned.learn_bandwidths and s.set_kernel != "rff") else []
            if r.select == "fixed":
                init = []
            self._learn(kernels, V, groups, init)
            self.alpha_ = float(self.alpha_)
            self.alpha_rel_ = None
        elif r.select == "grid" and not nearest:
            search = self._grid_search(kernels, V, groups)
            best = search["best"]
            self.selection_ = search["table"]
            self.rgb_scale_, self.depth_scale_ = best["rgb_scale"], best["depth_scale"]
            self.alpha_rel_ = best["alpha_rel"]
            self.weights_ = None if best["weights"] is None else best["weights"].detach().double().cpu()
        else:
            K, G = kernels.train()
            self.alpha_rel_ = None
            joint = sp.weighting == "joint"
            self.weights_ = None if joint else _closed_form_weights(m, K, G, V, r.alpha, groups).double().cpu()
            self.alpha_ = r.alpha
        K, G = kernels.train(self.rgb_scale_, self.depth_scale_)
        K, G = K.detach(), G.detach()
        if sp.regressor == "multi-kernel-ridge":
            if self.alpha_rel_ is not None:
                self.alpha_ = self.alpha_rel_ * _mean_diag(_mkr_effective(K, G))
            self.regressor_ = MultiKernelRidge(alpha=self.alpha_).fit([K, G], V)
        elif nearest:
            self.regressor_ = NearestPose().fit(combine_kernels([K, G], self.weights_.to(K.device)), V)
        else:
            Kc = combine_kernels([K, G], self.weights_.to(K))
            if self.alpha_rel_ is not None:
                self.alpha_ = self.alpha_rel_ * _mean_diag(Kc)
            self.regressor_ = KernelRidge(alpha=self.alpha_).fit(Kc, V)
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
        }

    def test_kernels(self, features, kernels):
        self._check()
        Kt, Gt = kernels.test(features, self.rgb_scale_, self.depth_scale_)
        return Kt.detach(), Gt.detach()

    def decision_function(self, features, kernels) -> torch.Tensor:
        """The regressed unit-circle vectors (n, 2), before the atan2 decoding."""
        Kt, Gt = self.test_kernels(features, kernels)
        if spec(self.method).regressor == "multi-kernel-ridge":
            return self.regressor_.predict([Kt, Gt])
        return self.regressor_.predict(combine_kernels([Kt, Gt], self.weights_.to(Kt)))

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
        }

    @classmethod
    def from_state(cls, state: dict) -> "PoseRegressor":
        params = state["params"]
        settings = params["settings"] if "settings" in params else _flat_params(params)
        obj = cls(params["method"], from_config(RegressionSettings, settings), seed=params.get("seed", 0))
        h = state["hyperparameters"]
        obj.alpha_, obj.rgb_scale_, obj.depth_scale_ = h["alpha"], h["rgb_scale"], h["depth_scale"]
        obj.weights_ = None if h["weights"] is None else torch.tensor(h["weights"], dtype=torch.float64)
        obj.alpha_rel_ = state.get("alpha_rel")
        obj.history_ = state.get("history")
        obj.selection_ = None
        reg_cls = {"multi-kernel-ridge": MultiKernelRidge, "nearest-pose": NearestPose}.get(spec(obj.method).regressor, KernelRidge)
        obj.regressor_ = reg_cls.from_state(state["regressor"])
        return obj


def _flat_params(p: dict) -> dict:
    """The settings of a checkpoint written when PoseRegressor took loose keyword arguments."""
    learned = {"steps": p["learned_steps"], "lr": p["learned_lr"], "learn_alpha": p.get("learn_alpha", True),
               "learn_bandwidths": p.get("learn_bandwidths", True)}
    return {"select": p.get("select", "fixed"), "alpha_grid": p.get("alpha_grid", RegressionSettings().alpha_grid),
            "alpha": p["alpha"], "heldout": p["heldout"], "cv": p["cv"], "learned": learned}


def eta_sweep(kernels, train, test, eta_grid: Sequence[float], settings: RegressionSettings = RegressionSettings(),
              *, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Test predictions for fixed weights η = (η_rgb, 1 − η_rgb) over a grid, at the fixed scales.

    For each η, λ is chosen on held-out training data (``settings.select="grid"``) or fixed;
    only the *reader* of the result may look at test accuracy (the oracle of the weight-sweep
    figure).

    Returns:
        ``(len(eta_grid), m)`` predicted degrees, and the ``(len(eta_grid),)`` λ used.
    """
    select = settings.select
    V = angles_to_targets(train.poses.double()).to(kernels.raw_K.device)
    K, G = kernels.train()
    Kt, Gt = kernels.test(test)
    groups = heldout_groups(settings.heldout, train.videos, settings.cv, seed) if select == "grid" else None
    if groups is not None:  # None under "loo": closed-form leave-one-out
        groups = groups.to(V.device)
    rel = torch.tensor(settings.alpha_grid, dtype=torch.float64)
    preds, alphas = [], []
    for e in eta_grid:
        w = torch.tensor([e, 1.0 - e], dtype=torch.float64, device=K.device)
        Kc = combine_kernels([K, G], w)
        if select == "grid":
            err = path_angular_error(ridge_path_predictions(Kc, V, rel * _mean_diag(Kc), groups), V)
            a = float(rel[int(torch.argmin(err))]) * _mean_diag(Kc)
        else:
            a = settings.alpha
        reg = KernelRidge(alpha=a).fit(Kc, V)
        preds.append(targets_to_angles(reg.predict(combine_kernels([Kt, Gt], w))).cpu().numpy())
        alphas.append(a)
    return np.stack(preds), np.asarray(alphas)
