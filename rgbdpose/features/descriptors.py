"""The descriptor stage: the local and global descriptors of a set of images, as one :class:`FeatureSet`.

:func:`compute_features` gives 45 Geometric Blur (or, with ``local="sift"``, SIFT) descriptors
per RGB crop, with their keypoint locations, and one global dHOG per depth crop. The next stage
is :class:`rgbdpose.embedding.category.CategoryEmbedding`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import torch

from rgbdpose.features import dhog, geometric_blur, scale_radii, select_keypoints, sift_descriptors
from rgbdpose.features.geometric_blur import DEFAULT_POINTS, DEFAULT_RADII
from rgbdpose.features.settings import FeatureSettings
from rgbdpose.profiling import stage

__all__ = ["FeatureSet", "compute_features"]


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
    radii = scale_radii(DEFAULT_RADII, min(H, W), reference=s.gb_reference_size)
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
                d = geometric_blur(rgb[sl], k, v, alpha=s.gb_blur_slope, beta=s.gb_blur_base, radii=radii, points=DEFAULT_POINTS)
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
