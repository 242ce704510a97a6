"""The regressor of a method's registry row: which model is fitted on the chosen kernels, and how it predicts.

:class:`KernelRidgeFit` fits kernel ridge on the weighted kernel sum (paper eq. 1 and 4),
:class:`MultiKernelRidgeFit` MKR's joint ridge on [K | G] (eq. 3), :class:`NearestPoseFit` the
nearest-pose baseline; :class:`CNNFit` marks the CNN baseline, trained by :mod:`rgbdpose.baselines`.
A relative λ is made absolute on the kernel the model regularises (its mean diagonal).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch

from rgbdpose.regression.kernel_sum import combine_kernels
from rgbdpose.regression.ridge.estimators import KernelRidge, MultiKernelRidge, mean_diag, mkr_mean_diag
from rgbdpose.regression.ridge.nearest import NearestPose

__all__ = ["RegressorFit", "KernelRidgeFit", "MultiKernelRidgeFit", "NearestPoseFit", "CNNFit"]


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
