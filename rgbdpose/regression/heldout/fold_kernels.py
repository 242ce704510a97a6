"""The kernels of the held-out folds a method's selection, MKL-M's weights and learned MKL read.

:class:`FoldKernels` holds, per fold of the training videos, the fold's training and held-out
indices and the kernels to score it with: for ``refit`` folds (the default) the fold's own
:class:`rgbdpose.kernels.stage.ImageKernels`, built on an embedding fitted to the fold's training
images, with its held-out images embedded out of sample like the test; for ``shared`` folds,
slices of the whole training set's kernels. It sits with the held-out code (``heldout.py``) that
makes the folds and scores them.
"""

from __future__ import annotations

import torch
from torch import Tensor

from rgbdpose.kernels.stage import ImageKernels

from rgbdpose.regression.heldout.paths import heldout_folds
from rgbdpose.regression.heldout.pairs import FoldPairs, fold_fused_mean_diag, fold_learning_residuals, fold_mixed_residuals

__all__ = ["FoldKernels"]


class FoldKernels:
    """The kernels of a grouped held-out scheme, one entry per fold.

    A held-out error is only an estimate of the test error if a held-out image reaches the
    kernels the way a test image does. With ``refit`` folds (the default) each fold has its
    own embedding, fitted on the fold's training images alone, its own kernel stage (bandwidths
    from the median heuristic of those images), and its held-out images embedded out of sample
    like the test video: no held-out label reaches its kernel rows (the local graph's
    pose prior uses the fold's training poses only). ``shared`` folds slice the kernels of the
    whole training set instead: the earlier behaviour, kept as an ablation; the held-out rows
    then come from an embedding that saw their images and, with the pose prior, their poses.

    Args:
        folds: per fold ``(train index, held-out index, kernels, held-out features)``, where
            ``kernels`` is the fold's :class:`ImageKernels` and ``held-out features`` the
            fold's held-out :class:`rgbdpose.features.descriptors.FeatureSet` (None for shared folds).
        full: the :class:`ImageKernels` of the whole training set (shared folds slice it;
            ``refit`` folds use it only to be extended in step).
    """

    whole_kernels = False  # the marginal likelihood is of whole training kernels, not of folds

    def __init__(self, folds: list, full: ImageKernels, mode: str):
        self.folds = folds
        self.full = full
        self.mode = mode

    def at(self, rgb_scale, depth_scale) -> FoldPairs:
        """The folds' kernels at one scale pair, with the whole set's (a relative λ's scale)."""
        K, G = self.full.train(rgb_scale, depth_scale)
        return FoldPairs(self.pairs(rgb_scale, depth_scale), K, G)

    def built(self, rgb_scale, depth_scale):
        """The kernels learned values are scored on: the folds' pairs."""
        return self.pairs(rgb_scale, depth_scale)

    def mixed_residuals(self, built_rgb, built_depth, w: Tensor, V: Tensor, alpha) -> Tensor:
        """Held-out residuals of the ridge on each fold's visual kernel of ``built_rgb`` and depth kernel of
        ``built_depth``, ``w``-weighted (differentiable)."""
        return fold_mixed_residuals(built_rgb, built_depth, w, V, alpha)

    def mixed_kernel(self, built_rgb, built_depth, w):
        raise ValueError("the marginal likelihood is of the whole training kernel, not of held-out folds")

    def builder(self, rgb_scale):
        """``depth_scale -> the folds' pairs`` at ``rgb_scale`` (learned MKL's inner run)."""
        return self.pairs_at(rgb_scale)

    def require_folds(self, what: str) -> None:
        """Folds are what a search that learns on them needs."""

    def residuals(self, built: list, combine, V: Tensor, alpha) -> Tensor:
        """Held-out residuals of the ridge on each fold's ``combine``-fused kernels (differentiable)."""
        return fold_learning_residuals(built, combine, V, alpha)

    def fused_mean_diag(self, built: list, combine) -> Tensor:
        """The mean over the folds of their fused training kernels' mean diagonals."""
        return fold_fused_mean_diag(built, combine)

    @classmethod
    def shared(cls, kernels: ImageKernels, groups: Tensor) -> "FoldKernels":
        return cls([(tr, ho, None, None) for tr, ho in heldout_folds(groups)], kernels, "shared")

    def add_rgb_scales(self, scales) -> None:
        """The folds' kernels at new visual scales, in one pass each. Shared folds are slices of
        the whole set's kernels, which are extended; refit folds have their own, and the whole
        set's kernel at a scale is made only when a method is refitted there (``full.train``
        computes it on demand): a widened grid axis costs no pass over the whole set's pairs."""
        if self.mode == "shared":
            self.full.add_rgb_scales(scales)
        for _, _, kern, feats in self.folds:
            if kern is not None:
                kern.add_rgb_scales(scales)
                kern.extend_test_rows(feats, scales)

    def pairs_at(self, rgb_scale):
        """``depth_scale -> self.pairs(rgb_scale, depth_scale)`` for a search that varies the depth
        scale at one visual scale (learned MKL's inner run): the visual kernels and the depth
        distances are looked up once, each call only exponentiates (the same values, to the bit)."""
        if self.mode == "shared" or self.full.settings.normalize == "center" or isinstance(rgb_scale, Tensor):
            return lambda depth_scale: self.pairs(rgb_scale, depth_scale)
        fixed = []
        for tr, ho, kern, feats in self.folds:
            K, Kt = kern.train(rgb_scale, None)[0], kern.test(feats, rgb_scale, None)[0]
            fixed.append((tr, ho, kern, K, Kt, kern.sq_dist_Z, kern.test_memo(feats)[1]))

        def at(depth_scale):
            out = []
            for tr, ho, kern, K, Kt, D, Dt in fixed:
                g = kern.depth_gamma(depth_scale)
                # as ImageKernels.train and .test build G (their depth normalisation is the identity
                # outside "center")
                out.append((tr, ho, [K, torch.exp(-D * g)], [Kt, torch.exp(-Dt * g.to(Dt.device))]))
            return out

        return at

    def pairs(self, rgb_scale, depth_scale) -> list[tuple[Tensor, Tensor, list[Tensor], list[Tensor]]]:
        """Per fold ``(train index, held-out index, [K_tr, G_tr], [K_ho, G_ho])`` at the scales."""
        out = []
        if self.mode == "shared":
            K, G = self.full.train(rgb_scale, depth_scale)
            for tr, ho, _, _ in self.folds:
                tr, ho = tr.to(K.device), ho.to(K.device)
                out.append((tr, ho, [K[tr][:, tr], G[tr][:, tr]], [K[ho][:, tr], G[ho][:, tr]]))
            return out
        for tr, ho, kern, feats in self.folds:
            out.append((tr, ho, list(kern.train(rgb_scale, depth_scale)), list(kern.test(feats, rgb_scale, depth_scale))))
        return out
