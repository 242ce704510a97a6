"""The global embedding: Laplacian eigenmaps over images from one global descriptor each (dHOG,
d = 75 [paper]), with the affinity-weighted-mean out-of-sample extension [recon]."""

from __future__ import annotations

import torch
from torch import Tensor

from rgbdpose.angles import circular_distance
from rgbdpose.profiling import stage

from .eigenmaps import laplacian_eigenmaps
from .estimator_state import EstimatorState, check_n_components
from .graph import resolve_bandwidth
from .settings import PAPER_DIMS

__all__ = ["GlobalEmbedding"]


class GlobalEmbedding(EstimatorState):
    """Laplacian eigenmaps over images from one global descriptor each (dHOG).

    The affinity is ``W_pq = exp(-||x_p - x_q||^2 / 2 sigma^2)`` (p != q), optionally restricted
    to each image's ``n_neighbors`` nearest images (symmetrised by max) and multiplied by the
    pose kernel ``exp(-d(theta_p, theta_q)^2 / 2 sigma_theta^2)``. Out of sample, a test image
    gets the affinity-weighted mean of the training embeddings (RBF against the training
    descriptors, the same ``n_neighbors`` restriction, no pose term); it is computed as a
    softmax of ``-d^2 / 2 sigma^2``, so it never divides by a zero weight sum.

    Args:
        n_components: d; 75 for dHOG [paper].
        sigma: bandwidth, a float or ``"median"`` (median pairwise distance between training
            descriptors; default).
        oos_neighbors: out-of-sample weights over this many most similar training images
            (None: the same restriction as the graph, ``n_neighbors``).
        n_neighbors: None (default) for the dense RBF graph (n_img <= ~1000, so dense eigh is
            cheap), or an int for a kNN graph.
        pose_prior: use the pose kernel when poses are given to ``fit`` (True).
        sigma_theta: its bandwidth in degrees (30).
        solver: eigen-solver (``"auto"``).
        seed: iterative-solver seed.
        solver_precision: ``"double"`` or ``"single"``, the iterative solvers' working precision.

    Attributes (after ``fit``):
        embedding_: ``(n, d)``.
        train_X_: ``(n, D)``.
        sigma_: resolved bandwidth (float).
        eigenvalues_: ``(d,)``.
    """

    _params = ("n_components", "sigma", "n_neighbors", "pose_prior", "sigma_theta", "solver", "seed", "oos_neighbors",
               "solver_precision")
    _fitted = ("embedding_", "train_X_", "sigma_", "eigenvalues_")

    def __init__(
        self,
        n_components: int = PAPER_DIMS["dhog_dim"],
        sigma="median",
        n_neighbors: int | None = None,
        oos_neighbors: int | None = None,
        pose_prior: bool = True,
        sigma_theta: float = 30.0,
        solver: str = "auto",
        seed: int = 0,
        solver_precision: str = "double",
    ) -> None:
        self.n_components = n_components
        self.sigma = sigma
        self.n_neighbors = n_neighbors
        self.oos_neighbors = oos_neighbors
        self.pose_prior = pose_prior
        self.sigma_theta = sigma_theta
        self.solver = solver
        self.seed = seed
        self.solver_precision = solver_precision

    @staticmethod
    def _check_x(x: Tensor, d: int | None = None) -> None:
        if not isinstance(x, Tensor) or x.dim() != 2 or not x.dtype.is_floating_point:
            got = f"{x.dtype} {tuple(x.shape)}" if isinstance(x, Tensor) else type(x).__name__
            raise ValueError(f"expected X as a floating tensor of shape (n, D), got {got}")
        if d is not None and x.shape[1] != d:
            raise ValueError(f"expected X with D = {d} columns (as in fit), got {x.shape[1]}")
        if not torch.isfinite(x).all():
            raise ValueError("expected finite X, got NaN or Inf")

    def _sq_dist(self, a: Tensor, b: Tensor) -> Tensor:
        return torch.cdist(a, b).square()

    @stage("global_embedding")
    def fit(self, x: Tensor, poses: Tensor | None = None):
        """Embed the training images. ``x``: ``(n, D)``; ``poses``: ``(n,)`` degrees or None."""
        self._check_x(x)
        n = x.shape[0]
        check_n_components(self.n_components, n, "training images")
        if poses is not None and (not isinstance(poses, Tensor) or poses.shape != (n,)):
            raise ValueError(f"expected poses of shape ({n},), got {getattr(poses, 'shape', type(poses).__name__)}")
        d2 = self._sq_dist(x, x)
        iu = torch.triu_indices(n, n, offset=1, device=x.device)
        sig = resolve_bandwidth(self.sigma, d2[iu[0], iu[1]].sqrt(), "sigma")
        w = torch.exp(-d2 / (2.0 * sig**2))
        w.fill_diagonal_(0.0)
        if self.n_neighbors is not None:
            if not 1 <= self.n_neighbors < n:
                raise ValueError(f"expected 1 <= n_neighbors < {n} (training images), got {self.n_neighbors}")
            dd = d2.clone()
            dd.fill_diagonal_(float("inf"))
            nbr = dd.topk(self.n_neighbors, dim=1, largest=False).indices
            keep = torch.zeros_like(w, dtype=torch.bool).scatter_(1, nbr, True)
            keep = keep | keep.T  # symmetrise by max (union)
            w = torch.where(keep, w, torch.zeros((), dtype=w.dtype, device=w.device))
        if self.pose_prior and poses is not None:
            th = poses.to(device=x.device, dtype=x.dtype)
            dth = circular_distance(th[:, None] - th[None, :])
            w = w * torch.exp(-dth.square() / (2.0 * float(self.sigma_theta) ** 2))
        w = 0.5 * (w + w.T)
        y, ev = laplacian_eigenmaps(w, self.n_components, solver=self.solver, seed=self.seed, return_eigenvalues=True,
                                   precision=self.solver_precision)
        self.embedding_ = y
        self.train_X_ = x.clone()
        self.sigma_ = float(sig)
        self.eigenvalues_ = ev
        return self

    def transform(self, x: Tensor) -> Tensor:
        """Out-of-sample embedding ``(B, d)``: the affinity-weighted mean of training embeddings."""
        self._check_fitted("transform")
        self._check_x(x, self.train_X_.shape[1])
        logits = -self._sq_dist(x.to(self.train_X_.dtype), self.train_X_) / (2.0 * self.sigma_**2)
        return self._weighted_mean(logits)

    def transform_leave_one_out(self) -> Tensor:
        """The training images embedded out of sample, each with itself left out: ``(n, d)``."""
        self._check_fitted("transform_leave_one_out")
        logits = -self._sq_dist(self.train_X_, self.train_X_) / (2.0 * self.sigma_**2)
        logits.fill_diagonal_(float("-inf"))
        return self._weighted_mean(logits)

    def _weighted_mean(self, logits: Tensor) -> Tensor:
        k = self.oos_neighbors if self.oos_neighbors is not None else self.n_neighbors
        if k is not None:
            # a dense weighted mean over every training image shrinks test points towards the
            # centre of the embedding; the k most similar images keep them on the manifold
            top = logits.topk(min(k, logits.shape[1]), dim=1)
            wts = torch.softmax(top.values, dim=1)
            return (wts[..., None] * self.embedding_[top.indices]).sum(1)
        return torch.softmax(logits, dim=1) @ self.embedding_
