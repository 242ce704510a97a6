"""sklearn-style estimators for the two embeddings of the paper.

* :class:`LocalFeatureEmbedding`: the joint embedding of all training images' local (GB)
  features (Torki & Elgammal 2010; docs/method.md §3), d = 100 [paper].
* :class:`GlobalEmbedding` (:mod:`rgbdpose.embedding.global_embedding`, re-exported here):
  Laplacian eigenmaps over training images from one global descriptor per image (dHOG), d = 75
  [paper], with the affinity-weighted-mean out-of-sample extension [recon].

Hyperparameters are stored as given in ``__init__``; learned state ends in ``_`` and is set
only by ``fit``. ``to_state()`` returns plain types and tensors, so that
``torch.save`` / ``torch.load(weights_only=True)`` round-trips through ``from_state``
(:class:`rgbdpose.embedding.estimator_state.EstimatorState`, the base of both).
"""

from __future__ import annotations

import torch
from torch import Tensor

from rgbdpose.errors import NotFittedError
from rgbdpose.profiling import stage

from .eigenmaps import laplacian_eigenmaps
from .estimator_state import EstimatorState, check_n_components
from .global_embedding import GlobalEmbedding
from .graph import feature_neighbours, local_feature_graph
from .out_of_sample import embed_out_of_sample
from .settings import PAPER_DIMS

__all__ = ["LocalFeatureEmbedding", "GlobalEmbedding", "EstimatorState", "NotFittedError"]


class LocalFeatureEmbedding(EstimatorState):
    """Joint Laplacian embedding of the local features of all training images.

    Args:
        n_components: embedding dimension d; 100 for GB [paper].
        sigma_x: spatial bandwidth in crop-normalised coordinates ([0, 1]). 0.1 (a tenth of
            the crop) links keypoints within roughly a fifth of the crop. [recon]
        sigma_f: feature bandwidth, a float or ``"median"`` (median kNN distance; default).
        n_neighbors: between-image nearest neighbours per node (10).
        alpha: weight of the spatial part (1.0).
        pose_prior: weight the between-image affinities by the pose-manifold kernel when
            poses are given to ``fit`` (True; a first calibration run found +3 points, docs/method.md §6).
        sigma_theta: pose-prior bandwidth in degrees (30, the value of docs/method.md §6).
        solver: eigen-solver, see :func:`laplacian_eigenmaps` (``"auto"``).
        seed: seed of the iterative solver.
        solver_precision: ``"double"`` (default) or ``"single"``: the iterative solver's working
            precision (:func:`laplacian_eigenmaps`' ``precision``).
        symmetrize: ``"max"`` or ``"mean"`` kNN symmetrisation (``"max"``).
        dense_max_nodes: threshold of the ``"auto"`` solver (2000).
        knn: between-image neighbour search, ``"exact"`` or ``"approx"`` (see
            :func:`rgbdpose.embedding.local_feature_graph`).

    Attributes (after ``fit``):
        embedding_: ``(M, d)`` embedding of the M valid training nodes (image-major order).
        train_features_: ``(M, F)`` their descriptors.
        train_embedding_: ``(n_img, K, d)`` the same, scattered back, zeros at invalid slots.
        train_valid_: ``(n_img, K)`` bool.
        sigma_f_: the resolved feature bandwidth (float).
        eigenvalues_: ``(d,)`` the kept generalized eigenvalues.
        block_neighbours_: with ``blocks`` given to ``fit`` (exact search), every node's nearest
            nodes within each block (:class:`rgbdpose.embedding.knn.BlockNeighbours`), for
            :meth:`part_neighbours` and :meth:`heldout_neighbours`; else None. Not part of the
            state (a loaded estimator has None).
    """

    _params = (
        "n_components", "sigma_x", "sigma_f", "n_neighbors", "alpha", "pose_prior",
        "sigma_theta", "solver", "seed", "symmetrize", "dense_max_nodes", "knn", "solver_precision",
    )  # fmt: skip
    _fitted = ("embedding_", "train_features_", "train_embedding_", "train_valid_", "sigma_f_", "eigenvalues_")
    block_neighbours_ = None  # set by a fit with blocks; never saved
    _provided = None  # (features, neighbours) of provide_neighbours

    def __init__(
        self,
        n_components: int = PAPER_DIMS["gb_dim"],
        sigma_x: float = 0.1,
        sigma_f="median",
        n_neighbors: int = 10,
        alpha: float = 1.0,
        pose_prior: bool = True,
        sigma_theta: float = 30.0,
        solver: str = "auto",
        seed: int = 0,
        symmetrize: str = "max",
        dense_max_nodes: int = 2000,
        knn: str = "exact",
        solver_precision: str = "double",
    ) -> None:
        self.n_components = n_components
        self.sigma_x = sigma_x
        self.sigma_f = sigma_f
        self.n_neighbors = n_neighbors
        self.alpha = alpha
        self.pose_prior = pose_prior
        self.sigma_theta = sigma_theta
        self.solver = solver
        self.seed = seed
        self.symmetrize = symmetrize
        self.dense_max_nodes = dense_max_nodes
        self.knn = knn
        self.solver_precision = solver_precision

    def fit(self, features: Tensor, locations: Tensor, valid: Tensor, poses: Tensor | None = None, *,
            blocks: Tensor | None = None, neighbours: tuple[Tensor, Tensor] | None = None):
        """Build the local-feature graph and embed it.

        Args:
            features: ``(n_img, K, F)``.
            locations: ``(n_img, K, 2)`` normalised to [0, 1].
            valid: ``(n_img, K)`` bool.
            poses: ``(n_img,)`` degrees, or None.
            blocks: ``(n_img,)`` a label per image (its held-out fold): the exact search then
                also keeps the nodes' neighbours within each block (``block_neighbours_``).
            neighbours: the graph's feature neighbours if already known (a fold's, from
                :meth:`part_neighbours` of the category's embedding); None searches.

        Returns:
            self.
        """
        if not isinstance(valid, Tensor) or valid.dtype != torch.bool:
            raise TypeError(f"expected valid as a bool tensor, got {getattr(valid, 'dtype', type(valid).__name__)}")
        m = int(valid.sum().item())
        check_n_components(self.n_components, m, "valid training features")
        use_prior = self.pose_prior and poses is not None
        self.block_neighbours_ = None
        with stage("graph"):  # the graph's range holds its neighbour search, wherever that is made
            if neighbours is None and blocks is not None:
                if blocks.shape != valid.shape[:1]:
                    raise ValueError(f"expected blocks of shape ({valid.shape[0]},), got {tuple(blocks.shape)}")
                neighbours, self.block_neighbours_ = feature_neighbours(
                    features, valid, self.n_neighbors, knn=self.knn, seed=self.seed, blocks=blocks)
            a, sig_f = local_feature_graph(
                features, locations, valid, poses if use_prior else None,
                sigma_x=self.sigma_x, sigma_f=self.sigma_f, n_neighbors=self.n_neighbors, alpha=self.alpha,
                sigma_theta=self.sigma_theta if use_prior else None, symmetrize=self.symmetrize, knn=self.knn,
                seed=self.seed, return_sigma_f=True, neighbours=neighbours,
            )  # fmt: skip
        y, ev = laplacian_eigenmaps(
            a, self.n_components, solver=self.solver, dense_max_nodes=self.dense_max_nodes, seed=self.seed,
            return_eigenvalues=True, precision=self.solver_precision,
        )  # fmt: skip
        n_img, k = valid.shape
        full = y.new_zeros(n_img, k, y.shape[1])
        full[valid] = y
        self.embedding_ = y
        self.train_features_ = features[valid].clone()
        self.train_embedding_ = full
        self.train_valid_ = valid.clone()
        self.sigma_f_ = float(sig_f)
        self.eigenvalues_ = ev
        return self

    def transform(self, features: Tensor, locations: Tensor, valid: Tensor) -> Tensor:
        """Out-of-sample embedding of test images, ``(B, K, d)`` with zeros at invalid slots
        (their training neighbours from :meth:`provide_neighbours` when given for ``features``)."""
        self._check_fitted("transform")
        given = self._provided
        return embed_out_of_sample(
            self.train_features_, self.embedding_, features, locations, valid,
            sigma_x=self.sigma_x, sigma_f=self.sigma_f_, n_neighbors=self.n_neighbors, alpha=self.alpha,
            neighbours=given[1] if given is not None and given[0] is features else None,
        )  # fmt: skip

    def provide_neighbours(self, features: Tensor, neighbours: tuple[Tensor, Tensor]) -> None:
        """Let :meth:`transform` of this very ``features`` tensor use ``neighbours`` (``(B*K, n)``
        squared distances and training-node indices per slot, from :meth:`heldout_neighbours` of
        the category's embedding) instead of searching; one tensor at a time."""
        self._check_fitted("provide_neighbours")
        b, k = features.shape[:2]
        if any(t.shape != (b * k, self.n_neighbors) for t in neighbours):
            raise ValueError(f"expected neighbours as two ({b * k}, {self.n_neighbors}) tensors, got "
                             f"{[tuple(t.shape) for t in neighbours]}")
        self._provided = (features, neighbours)

    def _node_ids(self, images: Tensor) -> Tensor:
        """The node indices of ``images``' valid slots, in the order a fit on those images numbers them."""
        ids = torch.full(self.train_valid_.shape, -1, dtype=torch.long, device=self.train_valid_.device)
        ids[self.train_valid_] = torch.arange(int(self.train_valid_.sum()), device=ids.device)
        sub = ids[images.to(ids.device)]
        return sub[sub >= 0]

    def part_neighbours(self, images: Tensor, labels) -> tuple[Tensor, Tensor] | None:
        """The graph neighbours a fit on the training images ``images`` (ascending indices),
        whose blocks are ``labels``, would search for: its ``fit(..., neighbours=...)``, or None
        when ``fit`` kept no block neighbours or they cannot serve (``images`` not exactly those
        blocks' images in order, a block too small)."""
        bn = self.block_neighbours_
        if bn is None:
            return None
        rows = self._node_ids(images)
        cols = torch.nonzero(torch.isin(bn.blocks, torch.tensor(sorted(labels), dtype=bn.blocks.dtype,
                                                   device=bn.blocks.device))).flatten()
        if not torch.equal(rows.cpu(), cols.cpu()):
            return None
        return bn.among(rows, labels, self.n_neighbors)

    def heldout_neighbours(self, images: Tensor, labels, valid: Tensor) -> tuple[Tensor, Tensor] | None:
        """The out-of-sample neighbours of the training images ``images`` (validity ``valid``,
        ``(B, K)``) among the nodes of the blocks ``labels`` (a fold's training part): for
        :meth:`provide_neighbours` of that fold's embedding, ``(B*K, n)`` per slot, zeros at
        invalid ones; None as in :meth:`part_neighbours`."""
        bn = self.block_neighbours_
        if bn is None or not torch.equal(valid.cpu(), self.train_valid_[images.to(self.train_valid_.device)].cpu()):
            return None
        found = bn.among(self._node_ids(images), labels, self.n_neighbors)
        if found is None:
            return None
        flat = valid.reshape(-1).to(found[0].device)
        d2 = found[0].new_zeros(flat.numel(), self.n_neighbors)
        idx = found[1].new_zeros(flat.numel(), self.n_neighbors)
        d2[flat], idx[flat] = found
        return d2, idx

    def transform_leave_one_out(self, features: Tensor, locations: Tensor, valid: Tensor) -> Tensor:
        """The training images (as given to ``fit``) embedded out of sample, each without its own nodes.

        A training image's in-sample coordinates come from the eigenproblem (and from its pose
        through the prior); these are built the way a test image's are, for a like-for-like
        comparison of training and test rows. Returns ``(n_img, K, d)``.
        """
        self._check_fitted("transform_leave_one_out")
        if valid.shape != self.train_valid_.shape or not torch.equal(valid.cpu(), self.train_valid_.cpu()):
            raise ValueError("transform_leave_one_out expects the training images given to fit (their validity differs)")
        n_img, k = valid.shape
        ids = torch.arange(n_img, device=valid.device)
        node_img = ids[:, None].expand(n_img, k)[valid]
        return embed_out_of_sample(
            self.train_features_, self.embedding_, features, locations, valid,
            sigma_x=self.sigma_x, sigma_f=self.sigma_f_, n_neighbors=self.n_neighbors, alpha=self.alpha,
            exclude=(ids, node_img),
        )  # fmt: skip

