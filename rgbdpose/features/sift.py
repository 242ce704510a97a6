"""SIFT descriptors at the Geometric Blur keypoints, through ``kornia.feature`` (no weights).

The alternative local descriptor of ``features.local=sift``: the same keypoints as Geometric
Blur (:func:`rgbdpose.features.select_keypoints`), each described by upright SIFT (Lowe, IJCV
2004) on a square grey patch centred at the point. kornia does both steps: the patches are
cut by ``extract_patches_simple`` from local affine frames of one scale and orientation 0
(``laf_from_center_scale_ori``), and described by ``SIFTDescriptor`` (4 x 4 cells x 8
orientations = 128 dims, RootSIFT by default, so each descriptor has unit L2 norm like GB's).

Upright, because the pose is what the descriptor must tell apart: an orientation-normalised
descriptor would make a rotated view look like the unrotated one. Grey is BT.601 luma
(:func:`rgbdpose.features.edges.to_grey`), as for the edge channels.
"""

from __future__ import annotations

from typing import Optional

import torch

from .edges import check_image, to_grey
from .geometric_blur import check_keypoints

__all__ = ["SIFT_DIM", "sift_descriptors"]

#: Length of one descriptor (4 x 4 spatial cells x 8 orientation bins).
SIFT_DIM = 128


def sift_descriptors(
    image: torch.Tensor,
    keypoints: torch.Tensor,
    valid: Optional[torch.Tensor] = None,
    patch_size: int = 32,
    rootsift: bool = True,
) -> torch.Tensor:
    """Upright SIFT of the ``patch_size`` x ``patch_size`` patch around every keypoint.

    Args:
        image: (B, C, H, W) float, C in {1, 3}.
        keypoints: (B, K, 2) float (x, y) pixel coordinates (pixel centres at integers).
        valid: optional bool (B, K); invalid rows may hold anything and give zero rows.
        patch_size: side of the patch in pixels (even, >= 8); it is sampled at the image's
            own resolution (one sample per pixel). Pixels outside the image read as 0.
        rootsift: RootSIFT (L1 normalise, then square root: unit L2 norm) as kornia's
            default; False gives kornia's clipped, L2-normalised SIFT.

    Returns:
        (B, K, 128) descriptors in the image's dtype and device; zero rows where invalid.

    Example:
        >>> img = torch.rand(2, 3, 64, 64)
        >>> kp = torch.tensor([[[20.0, 30.0], [40.0, 32.0]]]).expand(2, 2, 2)
        >>> sift_descriptors(img, kp).shape
        torch.Size([2, 2, 128])
    """
    from kornia.feature import SIFTDescriptor, extract_patches_simple, laf_from_center_scale_ori

    check_image(image)
    valid = check_keypoints(keypoints, valid, image)
    if not isinstance(patch_size, int) or isinstance(patch_size, bool) or patch_size < 8 or patch_size % 2:
        raise ValueError(f"expected patch_size to be an even int >= 8, got {patch_size!r}")
    b, k = keypoints.shape[:2]
    if k == 0:
        return image.new_zeros(b, 0, SIFT_DIM)
    grey = to_grey(image)
    kp = torch.where(valid.to(image.device)[..., None], keypoints.to(image), 0.0)  # invalid rows: harmless
    # A local affine frame of scale s covers the square [c - s, c + s]: a side of 2 s pixels.
    scale = torch.full((b, k, 1, 1), patch_size / 2.0, dtype=image.dtype, device=image.device)
    lafs = laf_from_center_scale_ori(kp, scale, torch.zeros(b, k, 1, dtype=image.dtype, device=image.device))
    patches = extract_patches_simple(grey, lafs, PS=patch_size)  # (B, K, 1, P, P)
    sift = SIFTDescriptor(patch_size, rootsift=rootsift).to(device=image.device, dtype=image.dtype)
    desc = sift(patches.reshape(b * k, 1, patch_size, patch_size)).reshape(b, k, SIFT_DIM)
    return torch.where(valid.to(image.device)[..., None], desc, 0.0)
