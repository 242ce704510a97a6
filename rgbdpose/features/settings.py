"""Settings of the descriptor stage: keypoints, the local descriptor (GB or SIFT) and the dHOG.

The only definition of these fields: ``features:`` in the run configuration is built from this
class (:mod:`rgbdpose.settings`), and the feature cache is keyed by its values.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from rgbdpose.settings import positive_int, setting, to_dict, validate

__all__ = ["FeatureSettings"]


@dataclass(frozen=True)
class FeatureSettings:
    """How the descriptors of one image are computed (they key the feature cache)."""

    #: Keypoints per RGB crop (the paper's 45), at least ``min_distance`` px apart.
    n_keypoints: int = setting(45, check=positive_int)
    #: Smallest distance (px, in the crop_size frame) between two keypoints.
    min_distance: int = 5
    #: Geometric Blur's blur growth with the distance r from the centre: the α of Berg & Malik's
    #: (2001) σ = α r + β.
    gb_blur_slope: float = 0.5
    #: Geometric Blur's base blur (px): the β of σ = α r + β.
    gb_blur_base: float = 1.0
    #: Crop size at which Berg's radii (0, 4, 8, 16, 32, 50) px apply; scaled for crop_size.
    gb_reference_size: int = 96
    #: The dHOG grid (cells x cells) and its orientation bins (the paper's 9 x 9).
    dhog_cells: int = setting(9, check=positive_int)
    #: Unsigned orientation bins of the dHOG (the paper's 9).
    dhog_orientations: int = setting(9, check=positive_int)
    #: Block normalisation of the dHOG (skimage.feature.hog's names; L2-Hys clips at 0.2).
    dhog_block_norm: Literal["L1", "L1-sqrt", "L2", "L2-Hys"] = "L2-Hys"
    #: Images per descriptor batch (memory, not results).
    batch_size: int = setting(64, check=positive_int)
    #: Local descriptor at the keypoints: gb (Geometric Blur, 204-d, the paper's) or sift
    #: (kornia's upright SIFT on patches at the same keypoints, 128-d; docs/features.md).
    local: Literal["gb", "sift"] = "gb"
    #: SIFT patch side in pixels at gb_reference_size (40 -> 32 px on 128 px crops).
    sift_patch: int = setting(40, check=positive_int)

    def __post_init__(self) -> None:
        validate(self, "features")

    def to_dict(self) -> dict:
        return to_dict(self)
