"""One category's stages: features -> embeddings -> kernels -> weighting -> ridge.

This module holds the first two stages and re-exports the other two, which take and return
tensors:

1. :func:`compute_features`: 45 Geometric Blur (or, with ``local="sift"``, SIFT)
   descriptors per RGB crop (with their keypoint locations) and one global dHOG per depth crop.
2. :class:`CategoryEmbedding`: the Laplacian-eigenmap embedding of all training local
   features of the category (intra-image spatial + inter-image feature affinity, with the
   pose-manifold prior), and the eigenmap embedding of the training dHOGs.
3. :class:`rgbdpose.image_kernels.ImageKernels`: the visual set kernel K and the depth RBF
   G on the embedded features, at a grid of bandwidths, cosine-normalised by default
   (set-kernel values are far smaller than RBF values, and ridge is sensitive to that).
4. :class:`rgbdpose.regressor.PoseRegressor`: per-method hyperparameters chosen on held-out
   training data, kernel weighting (F-measure, M-measure, learned, ...) and kernel ridge, or
   the joint MKR fit, on the unit-circle pose targets.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Sequence

import torch

from rgbdpose.embedding import GlobalEmbedding, LocalFeatureEmbedding
from rgbdpose.embedding.settings import PAPER_DIMS, EmbeddingSettings
from rgbdpose.errors import NotFittedError
from rgbdpose.features import dhog, geometric_blur, scale_radii, select_keypoints, sift_descriptors
from rgbdpose.features.settings import FeatureSettings
from rgbdpose.profiling import stage

__all__ = [
    "FeatureSettings",
    "EmbeddingSettings",
    "FeatureSet",
    "compute_features",
    "CategoryEmbedding",
    "ImageKernels",
    "KernelSettings",
    "PoseRegressor",
    "KERNEL_METHODS",
    "NotFittedError",
    "eta_sweep",
]

GB_RADII = (0, 4, 8, 16, 32, 50)
GB_POINTS = (1, 8, 8, 10, 12, 12)


# --------------------------------------------------------------------------------------
# Stage 1: features
# --------------------------------------------------------------------------------------


@dataclass
class FeatureSet:
    """Descriptors of a set of images, as tensors, plus their labels.

    Attributes:
        keypoints: (n, K, 2) keypoint (x, y) normalised to [0, 1] by the crop size.
        valid: (n, K) bool, False for padded keypoints.
        gb: (n, K, F) local descriptors, zero rows where invalid: Geometric Blur (F = 204) or,
            with ``FeatureSettings(local="sift")``, SIFT (F = 128).
        dhog: (n, D) global depth HOG.
        poses: (n,) float64 yaw in degrees.
        videos: (n,) int64 video ids (1, 2, 4 are the 30°, 45°, 60° elevations).
        categories, instances, paths: per-image strings.
    """

    keypoints: torch.Tensor
    valid: torch.Tensor
    gb: torch.Tensor
    dhog: torch.Tensor
    poses: torch.Tensor
    videos: torch.Tensor
    categories: list = field(default_factory=list)
    instances: list = field(default_factory=list)
    paths: list = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.gb.shape[0])

    _TENSORS = ("keypoints", "valid", "gb", "dhog", "poses", "videos")
    _LISTS = ("categories", "instances", "paths")

    def subset(self, index) -> "FeatureSet":
        idx = torch.as_tensor(index, dtype=torch.long).reshape(-1)
        il = idx.tolist()
        return FeatureSet(
            **{k: getattr(self, k)[idx.to(getattr(self, k).device)] for k in self._TENSORS},
            **{k: [getattr(self, k)[i] for i in il] for k in self._LISTS},
        )

    def to(self, device) -> "FeatureSet":
        return FeatureSet(
            **{k: getattr(self, k).to(device) for k in self._TENSORS},
            **{k: list(getattr(self, k)) for k in self._LISTS},
        )

    @staticmethod
    def cat(sets: Sequence["FeatureSet"]) -> "FeatureSet":
        if not sets:
            raise ValueError("FeatureSet.cat needs at least one set")
        return FeatureSet(
            **{k: torch.cat([getattr(s, k) for s in sets]) for k in FeatureSet._TENSORS},
            **{k: [x for s in sets for x in getattr(s, k)] for k in FeatureSet._LISTS},
        )

    def to_state(self) -> dict:
        out = {k: getattr(self, k).cpu() for k in self._TENSORS}
        out.update({k: list(getattr(self, k)) for k in self._LISTS})
        return out

    @classmethod
    def from_state(cls, state: dict) -> "FeatureSet":
        return cls(**{k: state[k] for k in cls._TENSORS + cls._LISTS})


@torch.no_grad()
def compute_features(batch: dict, settings: FeatureSettings = FeatureSettings()) -> FeatureSet:
    """Descriptors of a collated batch (see :func:`rgbdpose.data.collate`).

    Args:
        batch: dict with ``rgb`` (B, 3, H, W), ``depth`` (B, 1, H, W) in metres,
            ``mask`` (B, 1, H, W) bool, ``pose`` (B,), ``video`` (B,), and the string lists
            ``category``, ``instance``, ``path``.
        settings: the descriptor settings.

    Returns:
        A :class:`FeatureSet` on the batch's device.
    """
    rgb, depth, mask = batch["rgb"], batch["depth"], batch["mask"]
    if rgb.ndim != 4 or rgb.shape[1] != 3:
        raise ValueError(f"expected rgb of shape (B, 3, H, W), got {tuple(rgb.shape)}")
    B, _, H, W = rgb.shape
    s = settings
    radii = scale_radii(GB_RADII, min(H, W), reference=s.gb_reference_size)
    # an even patch side, scaled with the crop as the GB radii are
    sift_side = 2 * max(4, round(scale_radii((s.sift_patch,), min(H, W), reference=s.gb_reference_size)[0] / 2))
    kp, valid, gb, hog_ = [], [], [], []
    for i in range(0, B, s.batch_size):
        sl = slice(i, i + s.batch_size)
        with stage("keypoints"):
            k, v = select_keypoints(rgb[sl], mask=mask[sl], k=s.n_keypoints, min_distance=s.min_distance)
        with stage("local_descriptor"):
            if s.local == "sift":
                d = sift_descriptors(rgb[sl], k, v, patch_size=sift_side)
            else:
                d = geometric_blur(rgb[sl], k, v, alpha=s.gb_alpha, beta=s.gb_beta, radii=radii, points=GB_POINTS)
        with stage("dhog"):
            h = dhog(
                depth[sl],
                mask=depth[sl] > 0,
                cells=(s.dhog_cells, s.dhog_cells),
                orientations=s.dhog_orientations,
                block_norm=s.dhog_block_norm,
            )
        kp.append(k), valid.append(v), gb.append(d), hog_.append(h)
    scale = torch.tensor([W, H], dtype=rgb.dtype, device=rgb.device)
    return FeatureSet(
        keypoints=torch.cat(kp) / scale,
        valid=torch.cat(valid),
        gb=torch.cat(gb),
        dhog=torch.cat(hog_),
        poses=torch.as_tensor(batch["pose"], dtype=torch.float64),
        videos=torch.as_tensor(batch["video"], dtype=torch.long),
        categories=list(batch["category"]),
        instances=list(batch["instance"]),
        paths=list(batch["path"]),
    )


# --------------------------------------------------------------------------------------
# Stage 2: embeddings
# --------------------------------------------------------------------------------------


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

    def fit(self, train: FeatureSet) -> "CategoryEmbedding":
        n = len(train)
        if n < 3:
            raise ValueError(f"a category needs at least 3 training images, got {n}")
        self.gb_dim_, self.dhog_dim_ = self._resolve_dims(train)
        s = self.settings
        poses = train.poses if s.pose_prior else None
        self.local_ = LocalFeatureEmbedding(
            n_components=self.gb_dim_,
            sigma_x=s.sigma_x,
            sigma_f=s.sigma_f,
            n_neighbors=s.n_neighbors,
            alpha=s.alpha,
            pose_prior=s.pose_prior,
            sigma_theta=s.sigma_theta,
            solver=s.solver,
            knn=s.knn,
            seed=self.seed,
        ).fit(train.gb, train.keypoints, train.valid, poses)
        depth_prior = s.depth_pose_prior
        self.global_ = GlobalEmbedding(
            n_components=self.dhog_dim_,
            sigma=s.dhog_sigma,
            oos_neighbors=s.dhog_oos_neighbors,
            pose_prior=depth_prior,
            sigma_theta=s.sigma_theta,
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
        # added later than the state takes its default
        params.setdefault("dhog_pose_prior", None)
        obj = cls(EmbeddingSettings(**params), seed=seed)
        obj.local_ = LocalFeatureEmbedding.from_state(state["local"])
        obj.global_ = GlobalEmbedding.from_state(state["global"])
        obj.gb_dim_, obj.dhog_dim_ = obj.local_.n_components, obj.global_.n_components
        return obj


# --------------------------------------------------------------------------------------
# Stages 3-4 live in their own modules; re-exported here for one import path.
# --------------------------------------------------------------------------------------

from rgbdpose.image_kernels import ImageKernels, KernelSettings  # noqa: E402
from rgbdpose.regressor import KERNEL_METHODS, PoseRegressor, eta_sweep  # noqa: E402
