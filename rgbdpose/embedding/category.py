"""The embedding stage of one category: its local-feature and dHOG eigenmaps, as one object.

:class:`CategoryEmbedding` fits the Laplacian-eigenmap embedding of all training local features
of the category (intra-image spatial + inter-image feature affinity, with the pose-manifold
prior) and the eigenmap embedding of the training dHOGs (docs/method.md §3), on the
:class:`rgbdpose.features.descriptors.FeatureSet` of the descriptor stage. The next stage is
:class:`rgbdpose.kernels.stage.ImageKernels`.
"""

from __future__ import annotations

import warnings

import torch

from rgbdpose.embedding.estimators import GlobalEmbedding, LocalFeatureEmbedding
from rgbdpose.embedding.settings import PAPER_DIMS, EmbeddingSettings
from rgbdpose.errors import NotFittedError
from rgbdpose.features.descriptors import FeatureSet
from rgbdpose.settings import drop_retired, from_config

__all__ = ["CategoryEmbedding"]


def _resolve_dim(name: str, value, count: int, limit: int, what: str, category: str) -> int:
    """An embedding dimension: ``value``, or for ``"auto"`` the paper's capped at ``limit``.

    ``limit`` is the largest dimension that a graph on ``count`` nodes (``what``) supports;
    an explicit value above it is an error, because the user asked for that exact number.
    """
    if value == "auto":
        return min(PAPER_DIMS[name], limit)
    if value > limit:
        raise ValueError(
            f"embedding.{name}={value} must be smaller than the number of {what} ({count}) of category "
            f"{category}; embedding.{name}=auto fits the dimension to the data"
        )
    return value


class CategoryEmbedding:
    """The two embeddings of one category: local GB features and global dHOG.

    Args:
        settings: :class:`rgbdpose.embedding.settings.EmbeddingSettings`. With ``gb_dim`` or
            ``dhog_dim`` ``"auto"``, the paper's value is capped by what the category supports
            (``dhog_dim`` < the number of training images, ``gb_dim`` < the number of valid
            local features - 1), with one warning line when the cap bites. The dimensions used
            are ``gb_dim_`` and ``dhog_dim_`` after ``fit``.
        seed: seeds the iterative eigensolver and the approximate neighbour search.

    Example:
        >>> emb = CategoryEmbedding(EmbeddingSettings(gb_dim="auto", dhog_dim="auto"))
        >>> emb.settings.dhog_dim
        'auto'
    """

    def __init__(self, settings: EmbeddingSettings = EmbeddingSettings(), *, seed: int = 0):
        if not isinstance(settings, EmbeddingSettings):
            raise TypeError(f"settings must be an EmbeddingSettings, got {type(settings).__name__}")
        self.settings = settings
        self.seed = seed

    def _resolve_dims(self, train: FeatureSet) -> tuple[int, int]:
        n, n_nodes = len(train), int(train.valid.sum())
        category = train.categories[0] if train.categories else "?"
        # the local eigenmap needs gb_dim < n_nodes - 1, the dHOG one dhog_dim < n
        s = self.settings
        gb = _resolve_dim("gb_dim", s.gb_dim, n_nodes, n_nodes - 2, "valid local features", category)
        dh = _resolve_dim("dhog_dim", s.dhog_dim, n, n - 1, "training images", category)
        capped = [f"{k}={v} (not the paper's {PAPER_DIMS[k]})" for k, v, given in
                  (("gb_dim", gb, s.gb_dim), ("dhog_dim", dh, s.dhog_dim)) if given == "auto" and v < PAPER_DIMS[k]]
        if capped:
            warnings.warn(
                f"embedding dimensions of category {category} ({n} training images, {n_nodes} local features): "
                f"auto uses {' and '.join(capped)}", stacklevel=3,
            )
        return gb, dh

    def fit(self, train: FeatureSet, *, blocks=None, local_neighbours=None) -> "CategoryEmbedding":
        """Fit both embeddings on the training images; ``blocks`` and ``local_neighbours`` go to
        :meth:`LocalFeatureEmbedding.fit` (the held-out folds' shared neighbour search)."""
        n = len(train)
        if n < 3:
            raise ValueError(f"a category needs at least 3 training images, got {n}")
        self.gb_dim_, self.dhog_dim_ = self._resolve_dims(train)
        s = self.settings
        poses = train.poses if s.pose_prior else None
        self.local_ = LocalFeatureEmbedding(
            n_components=self.gb_dim_,
            sigma_x=s.spatial_bandwidth,
            sigma_f=s.feature_bandwidth,
            n_neighbors=s.n_neighbors,
            alpha=s.spatial_weight,
            pose_prior=s.pose_prior,
            sigma_theta=s.sigma_theta,
            solver=s.solver,
            solver_precision=s.solver_precision,
            knn=s.knn,
            seed=self.seed,
        ).fit(train.gb, train.keypoints, train.valid, poses, blocks=blocks, neighbours=local_neighbours)
        depth_prior = s.depth_pose_prior
        self.global_ = GlobalEmbedding(
            n_components=self.dhog_dim_,
            sigma=s.dhog_sigma,
            oos_neighbors=s.dhog_oos_neighbors,
            pose_prior=depth_prior,
            sigma_theta=s.sigma_theta,
            solver=s.solver,
            solver_precision=s.solver_precision,
            seed=self.seed,
        ).fit(train.dhog, train.poses if depth_prior else None)
        return self

    def _check(self):
        if not hasattr(self, "local_"):
            raise NotFittedError("CategoryEmbedding is not fitted: call fit(train_features) first")

    def transform(self, features: FeatureSet) -> tuple[torch.Tensor, torch.Tensor]:
        """Out-of-sample embeddings: local (n, K, gb_dim) and global (n, dhog_dim)."""
        self._check()
        return (
            self.local_.transform(features.gb, features.keypoints, features.valid),
            self.global_.transform(features.dhog),
        )

    def transform_leave_one_out(self, train: FeatureSet) -> tuple[torch.Tensor, torch.Tensor]:
        """The training images embedded like test images, each with itself left out."""
        self._check()
        return (
            self.local_.transform_leave_one_out(train.gb, train.keypoints, train.valid),
            self.global_.transform_leave_one_out(),
        )

    def train_embeddings(self) -> tuple[torch.Tensor, torch.Tensor]:
        """In-sample embeddings of the training images: (n, K, gb_dim) and (n, dhog_dim)."""
        self._check()
        return self.local_.train_embedding_, self.global_.embedding_

    def to_state(self) -> dict:
        self._check()
        return {"params": {**self.settings.to_dict(), "seed": self.seed}, "local": self.local_.to_state(),
                "global": self.global_.to_state()}

    @classmethod
    def from_state(cls, state: dict) -> "CategoryEmbedding":
        params = dict(state["params"])
        seed = params.pop("seed", 0)
        # states written before dhog_pose_prior existed followed pose_prior (None); a setting
        # added later than the state takes its default; spatial_weight was called alpha
        params.setdefault("dhog_pose_prior", None)
        if "alpha" in params:
            params["spatial_weight"] = params.pop("alpha")
        params = drop_retired(params, "in a saved embedding", "embedding.")  # sigma_x, sigma_f: renamed
        obj = cls(from_config(EmbeddingSettings, params), seed=seed)
        obj.local_ = LocalFeatureEmbedding.from_state(state["local"])
        obj.global_ = GlobalEmbedding.from_state(state["global"])
        obj.gb_dim_, obj.dhog_dim_ = obj.local_.n_components, obj.global_.n_components
        return obj
