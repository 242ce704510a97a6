"""The ridge estimators on precomputed kernels: kernel ridge (paper eq. 1) and MKR (eq. 2-3).

Both follow the sklearn estimator contract: the hyperparameters are stored as given, ``fit``
returns ``self``, learned state ends in ``_``. Both save to a plain dict of tensors and floats
(``to_state``), so a checkpoint loads with ``torch.load(weights_only=True)``.

MKR fits one coefficient block per kernel jointly, by ridge on the stacked design
``M = [K_1 | ... | K_P]`` (n × Pn). The primal problem ``min_w ‖M w − V‖² + λ‖w‖²`` has the
dual solution ``w = Mᵀ (M Mᵀ + λI)⁻¹ V``, so only an n × n system is solved whatever P is
(docs/method.md §4, docs/regression.md "MKR").
"""

from __future__ import annotations

from typing import Any, Sequence

import torch
from torch import Tensor

from rgbdpose.errors import NotFittedError
from rgbdpose.regression.ridge.solve import solve_regularised
from rgbdpose.regression.settings import RegressionSettings
from rgbdpose.regression.validation import as_columns, check_alpha, check_kernels, check_matrix, check_targets, working_dtype

__all__ = ["KernelRidge", "MultiKernelRidge", "mean_diag", "mkr_effective", "mkr_mean_diag"]

_STATE_KEYS = {"alpha", "dtype", "dual_coef_", "squeeze"}


class _DualRidge:
    """What both estimators share: hyperparameters, target handling and the state dict.

    A subclass stores its coefficients as ``dual_coef_`` and says how they go into and come
    out of the state dict (:meth:`_coef_state`, :meth:`_load_coef`).
    """

    def __init__(self, alpha: float | Tensor = RegressionSettings.alpha, dtype: torch.dtype | None = None) -> None:
        self.alpha = alpha
        self.dtype = dtype

    def _fit_targets(self, V: Any, ref: Tensor) -> tuple[Tensor, torch.dtype, bool]:
        """Targets as ``(n, t)`` in the working dtype, that dtype, and whether V was 1-D."""
        V, squeeze = as_columns(V)
        V = check_targets(V, ref.shape[0])
        dt = working_dtype(ref, self.dtype)
        return V.to(dt), dt, squeeze

    def _check_fitted(self, before: str = "predict") -> None:
        if not hasattr(self, "dual_coef_"):
            raise NotFittedError(f"{type(self).__name__} is not fitted yet: call fit before {before}")

    def _check_test_columns(self, K: Tensor, name: str) -> None:
        if K.shape[1] != self.n_train_:
            raise ValueError(f"expected {name} of shape (m, {self.n_train_}), got {tuple(K.shape)}")

    def _output(self, out: Tensor) -> Tensor:
        # targets fitted as (n,) are predicted as (m,)
        return out.squeeze(-1) if self._squeeze_ else out

    def _coef_state(self) -> Any:
        raise NotImplementedError

    def _load_coef(self, coef: Any) -> None:
        raise NotImplementedError

    def to_state(self) -> dict:
        """Plain-type state (``torch.load(weights_only=True)`` safe)."""
        self._check_fitted("to_state")
        alpha = float(self.alpha.detach()) if isinstance(self.alpha, Tensor) else float(self.alpha)
        return {
            "alpha": alpha,
            "dtype": None if self.dtype is None else str(self.dtype).replace("torch.", ""),
            "dual_coef_": self._coef_state(),
            "squeeze": bool(self._squeeze_),
        }

    @classmethod
    def from_state(cls, state: dict) -> Any:
        """Rebuilds a fitted model from :meth:`to_state` output (strict keys)."""
        if not isinstance(state, dict) or set(state) != _STATE_KEYS:
            got = sorted(state) if isinstance(state, dict) else type(state).__name__
            raise ValueError(f"expected a state dict with keys {sorted(_STATE_KEYS)}, got {got}")
        dtype = None if state["dtype"] is None else getattr(torch, state["dtype"])
        model = cls(alpha=state["alpha"], dtype=dtype)
        model._load_coef(state["dual_coef_"])
        model._squeeze_ = bool(state["squeeze"])
        return model

    def __repr__(self) -> str:
        return f"{type(self).__name__}(alpha={self.alpha!r}, dtype={self.dtype!r})"


class KernelRidge(_DualRidge):
    """Kernel ridge regression on a precomputed kernel (paper eq. 1), ``B = (K + λI)⁻¹ V``.

    Matches ``sklearn.kernel_ridge.KernelRidge(kernel="precomputed", alpha=alpha)``.

    Args:
        alpha: ridge λ >= 0 (float or scalar tensor).
        dtype: working dtype; ``None`` means float64 on CPU and the input's dtype elsewhere.
            Inputs are cast to it and stay on their device.

    Attributes:
        dual_coef_: `(n, t)` dual coefficients B.
        n_train_: number of training samples n.

    Example:
        >>> from rgbdpose.regression import angles_to_targets, targets_to_angles
        >>> K = torch.eye(4, dtype=torch.float64)
        >>> V = angles_to_targets(torch.tensor([0.0, 90.0, 180.0, 270.0]))
        >>> targets_to_angles(KernelRidge(alpha=1e-3).fit(K, V).predict(K)).round()
        tensor([  0.,  90., 180., 270.], dtype=torch.float64)
    """

    def fit(self, K: Tensor, V: Tensor) -> "KernelRidge":
        """Fits ``B = (K + λI)⁻¹ V``.

        Args:
            K: training kernel `(n, n)`.
            V: targets `(n, t)` (or `(n,)`, then ``predict`` returns `(m,)`).

        Returns:
            self.
        """
        K = check_matrix(K, "K")
        V, dt, squeeze = self._fit_targets(V, K)
        K = K.to(dt)
        self.dual_coef_ = solve_regularised(K, V, check_alpha(self.alpha, K))
        self.n_train_ = K.shape[0]
        self._squeeze_ = squeeze
        return self

    def predict(self, K_test_train: Tensor) -> Tensor:
        """Predicts ``v̂ = K_test_train B``.

        Args:
            K_test_train: kernel between test and training samples, shape `(m, n)`.

        Returns:
            Predicted targets `(m, t)`, in the working dtype, on ``K_test_train``'s device.
        """
        self._check_fitted()
        Kt = check_matrix(K_test_train, "K_test_train", square=False)
        self._check_test_columns(Kt, "K_test_train")
        B = self.dual_coef_.to(Kt.device)
        return self._output(Kt.to(B.dtype) @ B)

    def _coef_state(self) -> Tensor:
        return self.dual_coef_.detach().clone()

    def _load_coef(self, B: Any) -> None:
        if not isinstance(B, Tensor) or B.ndim != 2:
            raise ValueError(f"expected dual_coef_ as an (n, t) tensor, got {type(B).__name__}")
        self.dual_coef_ = B
        self.n_train_ = B.shape[0]


class MultiKernelRidge(_DualRidge):
    """Multi-kernel regression, MKR (paper eq. 2-3): ``v̂ = [K | G] [b; c]``, fitted jointly.

    Args:
        alpha: ridge λ >= 0.
        dtype: working dtype (see :class:`KernelRidge`).

    Attributes:
        dual_coef_: tuple of P tensors `(n, t)`, the per-kernel coefficients (b, c, ...).
        n_train_, n_kernels_.

    Example:
        >>> K = torch.eye(3, dtype=torch.float64); G = torch.ones(3, 3, dtype=torch.float64)
        >>> V = torch.randn(3, 2, dtype=torch.float64)
        >>> mkr = MultiKernelRidge(alpha=1e-2).fit([K, G], V)
        >>> mkr.predict([K, G]).shape
        torch.Size([3, 2])
    """

    def fit(self, kernels: Sequence[Tensor], V: Tensor) -> "MultiKernelRidge":
        """Fits the joint coefficients ``w = Mᵀ (M Mᵀ + λI)⁻¹ V``.

        Args:
            kernels: P training kernels, each `(n, n)`, or a `(P, n, n)` tensor.
            V: targets `(n, t)` (or `(n,)`).

        Returns:
            self.
        """
        ks = check_kernels(kernels, "kernels")
        V, dt, squeeze = self._fit_targets(V, ks[0])
        M = torch.cat([k.to(dt) for k in ks], dim=1)  # (n, Pn)
        A = solve_regularised(M @ M.transpose(0, 1), V, check_alpha(self.alpha, M))  # (n, t)
        W = M.transpose(0, 1) @ A  # (Pn, t)
        self.dual_coef_ = tuple(W.split(ks[0].shape[0], dim=0))
        self.n_train_ = ks[0].shape[0]
        self.n_kernels_ = len(ks)
        self._squeeze_ = squeeze
        return self

    def predict(self, kernels_test_train: Sequence[Tensor]) -> Tensor:
        """Predicts ``v̂ = Σ_p K_p(test, train) b_p``.

        Args:
            kernels_test_train: P kernels, each `(m, n)`, in the order used in ``fit``.

        Returns:
            `(m, t)` predicted targets.
        """
        self._check_fitted()
        ks = check_kernels(kernels_test_train, "kernels_test_train", square=False)
        if len(ks) != self.n_kernels_:
            raise ValueError(f"expected {self.n_kernels_} test kernels (as in fit), got {len(ks)}")
        self._check_test_columns(ks[0], "test kernels")
        dev = ks[0].device
        return self._output(sum(k.to(b.dtype) @ b.to(dev) for k, b in zip(ks, self.dual_coef_)))

    def _coef_state(self) -> list[Tensor]:
        return [b.detach().clone() for b in self.dual_coef_]

    def _load_coef(self, coef: Any) -> None:
        coefs = tuple(coef)
        if not coefs or any(not isinstance(b, Tensor) or b.shape != coefs[0].shape for b in coefs):
            raise ValueError("expected dual_coef_ as a non-empty list of equal-shape (n, t) tensors")
        self.dual_coef_ = coefs
        self.n_train_ = coefs[0].shape[0]
        self.n_kernels_ = len(coefs)


def mkr_effective(K, G) -> torch.Tensor:
    """MKR's effective kernel M Mᵀ with M = [K | G] (paper eq. 3 in its dual form)."""
    M = torch.cat([K, G], 1)
    return M @ M.T


def mean_diag(K) -> float:
    """The mean diagonal of a kernel, floored at 1e-12: the scale a relative λ multiplies."""
    return float(torch.diagonal(K).mean().clamp_min(1e-12))


def mkr_mean_diag(K, G) -> float:
    """The mean diagonal of MKR's effective kernel, ``mean_i ‖[K | G]_i‖²``, without forming it (the
    λ scale of MKR's search and of its refit: an (n, 2n) x (2n, n) product saved per candidate)."""
    return float((K.square().sum(1) + G.square().sum(1)).mean().clamp_min(1e-12))
