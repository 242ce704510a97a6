"""The held-out data of a fit as one type: leave-one-out on the whole training kernels, or folds.

A method reads held-out predictions in two ways, and both are methods of one object, so no caller
asks which scheme it has (as scikit-learn's ``LeaveOneOut`` and ``KFold`` share ``split``):

* the held-out data of a fit (:class:`LeaveOneOut` here, or
  :class:`rgbdpose.regression.heldout.fold_kernels.FoldKernels`): ``at(rgb_scale, depth_scale)``
  gives the kernels at one scale pair, ``residuals`` the differentiable held-out residuals of
  learned values;
* the kernels at one scale pair (:class:`LeaveOneOutKernels`, :class:`FoldPairs`): the held-out
  ridge predictions of a whole λ grid on a weighted sum, on one kernel, or on MKR's effective kernel.

:class:`LeaveGroupsOut` is the grouped scheme on whole training kernels (learned weights of fixed
kernels, :func:`rgbdpose.regression.weighting.learned.learned_weights`).

:func:`heldout_scheme` turns the setting ``regression.heldout`` into one of the two scheme types
once; past it, the scheme's methods make every choice between leave-one-out and folds (the held-out
data of a fit, the residuals of a kernel, the blocks of a fold embedding).
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import torch
from torch import Tensor

from rgbdpose.regression.heldout.fold_kernels import FoldKernels
from rgbdpose.regression.heldout.pairs import FoldPairs, LeaveOneOutKernels, corner  # re-exported: the views of a scheme
from rgbdpose.regression.heldout.paths import heldout_folds, heldout_groups
from rgbdpose.regression.kernel_sum import weighted_sum
from rgbdpose.regression.ridge.solve import grouped_heldout_residuals, loo_residuals

__all__ = ["LeaveOneOut", "LeaveGroupsOut", "heldout_scheme", "LeaveOneOutKernels", "FoldPairs", "corner"]


class LeaveOneOut:
    """Exact leave-one-out on the whole training kernels of a kernel stage.

    Args:
        kernels: the category's :class:`rgbdpose.kernels.stage.ImageKernels` (None where only
            :meth:`residuals` or :meth:`kernel_residuals` is used, on kernels a caller builds).
    """

    whole_kernels = True  # learned values may also be scored by the marginal likelihood
    #: The held-out block of each training image that a fold embedding keeps its neighbours
    #: within: none, every image is its own block.
    blocks = None

    def __init__(self, kernels: Any = None):
        self.kernels = kernels

    def data(self, kernels, folds=None) -> "LeaveOneOut":
        """The held-out data of a fit on ``kernels``: their whole training kernels (``folds`` unused)."""
        return LeaveOneOut(kernels)

    def refit_folds(self, kernels, fold_of: Callable) -> None:
        """No folds to embed on their own: leave-one-out reads the whole training kernels."""
        return None

    def kernel_residuals(self, K: Tensor, V: Tensor, alpha) -> Tensor:
        """Held-out residuals ``v_i − v̂_{-i}`` of the ridge on ``K`` (differentiable in ``K``, ``V``
        and a tensor ``alpha``)."""
        return loo_residuals(K, V, alpha)

    def at(self, rgb_scale, depth_scale) -> LeaveOneOutKernels:
        return LeaveOneOutKernels(*self.kernels.train(rgb_scale, depth_scale))

    def built(self, rgb_scale, depth_scale):
        """The kernels learned values are scored on: the whole training kernels ``[K, G]``."""
        return self.kernels.train(rgb_scale, depth_scale)

    def builder(self, rgb_scale) -> Callable:
        """``depth_scale -> self.built(rgb_scale, depth_scale)`` (learned MKL's inner run)."""
        return lambda depth_scale: self.kernels.train(rgb_scale, depth_scale)

    def mixed_kernel(self, built_rgb, built_depth, w: Tensor) -> Tensor:
        """``w[0]`` times the visual kernel of ``built_rgb`` plus ``w[1]`` times the depth kernel of ``built_depth``."""
        return weighted_sum([built_rgb[0], built_depth[1]], w)

    def mixed_residuals(self, built_rgb, built_depth, w: Tensor, V: Tensor, alpha) -> Tensor:
        """Leave-one-out residuals of the ridge on :meth:`mixed_kernel` (differentiable)."""
        return loo_residuals(self.mixed_kernel(built_rgb, built_depth, w), V, alpha)

    def add_rgb_scales(self, scales) -> None:
        self.kernels.add_rgb_scales(scales)

    def require_folds(self, what: str) -> None:
        raise ValueError(f"the {what!r} search learns on held-out folds: regression.heldout must be "
                         "cross-elevation or kfold, not loo")

    def residuals(self, built: Sequence[Tensor], combine: Callable, V: Tensor, alpha) -> Tensor:
        """Held-out residuals of the ridge on ``combine(built)``, the fused kernels (differentiable)."""
        return self.kernel_residuals(combine(built), V, alpha)

    def fused_mean_diag(self, built: Sequence[Tensor], combine: Callable) -> Tensor:
        """The mean diagonal of the fused training kernel (the scale of a bounded λ)."""
        return combine(built).diagonal().mean()


class LeaveGroupsOut(LeaveOneOut):
    """Whole groups of images left out of the whole training kernels (``groups``: ``(n,)`` labels)."""

    def __init__(self, groups, kernels: Any = None):
        super().__init__(kernels)
        self.groups = groups

    @property
    def blocks(self):
        """The group of each training image."""
        return self.groups

    def data(self, kernels, folds=None):
        """The held-out data of a fit on ``kernels``: ``folds`` (each embedded on its own training part),
        or where none are given the shared folds, slices of the whole training kernels."""

        if folds is not None:
            return folds
        return FoldKernels.shared(kernels, torch.as_tensor(self.groups).to(kernels.device))

    def refit_folds(self, kernels, fold_of: Callable):
        """:class:`rgbdpose.regression.heldout.fold_kernels.FoldKernels` of the refit folds, one
        ``fold_of(train index, held-out index)`` per group, beside the whole set's ``kernels``."""

        return FoldKernels([fold_of(tr, ho) for tr, ho in heldout_folds(self.groups)], kernels, "refit")

    def kernel_residuals(self, K, V, alpha):
        return grouped_heldout_residuals(K, V, alpha, self.groups)


def heldout_scheme(name: str, videos: Tensor, cv: int = 5, seed: int = 0, poses: Tensor | None = None,
                   arcs: int | None = None) -> LeaveOneOut:
    """The held-out scheme ``regression.heldout=name`` of training images from ``videos``.

    Args:
        name: ``"loo"`` (:class:`LeaveOneOut`), ``"cross-elevation"``, ``"kfold"`` or ``"yaw-blocks"``
            (:class:`LeaveGroupsOut` on :func:`rgbdpose.regression.heldout.paths.heldout_groups`).
        videos: ``(n,)`` video id of each training image.
        cv, seed: the folds of ``"kfold"`` and the seed of their permutation (``cv``: also the folds
            of ``"yaw-blocks"``).
        poses, arcs: the training yaw (degrees) and the arcs per video of ``"yaw-blocks"``.

    Example:
        >>> type(heldout_scheme("loo", torch.tensor([1, 4]))).__name__
        'LeaveOneOut'
        >>> heldout_scheme("cross-elevation", torch.tensor([1, 1, 4])).groups.tolist()
        [1, 1, 4]
    """
    if name == "loo":
        return LeaveOneOut()
    return LeaveGroupsOut(heldout_groups(name, videos, cv, seed, poses, arcs))
