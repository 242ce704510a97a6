"""Augmentation of the CNN's training batches that leaves the yaw unchanged."""

from __future__ import annotations

import torch
from torch import nn

from .inputs import DEPTH_PLANE, HOLE_PLANE, RGBD_CHANNELS

__all__ = ["RGBDAugmentation"]


class RGBDAugmentation(nn.Module):
    """Yaw-preserving augmentation of a :func:`prepare_rgbd` batch, as ``kornia.augmentation`` ops.

    No horizontal flips: a mirror image of a turntable view shows the yaw −θ, not θ. No
    in-plane rotations: rolling the camera changes the apparent yaw of the object. What is
    applied leaves the yaw as it was:

    1. ``shift``: a random integer translation of up to ``max_shift`` px, the same for every
       plane of a sample (``RandomCrop`` of the replicate-padded crop; slicing, no resampling,
       so the hole and mask planes stay binary).
    2. ``colour``: brightness × [1 − b, 1 + b] and contrast about the grey mean × [1 − c, 1 + c]
       on the RGB planes (``ColorJitter``), clipped to [0, 1].
    3. ``depth_noise``: Gaussian noise of std ``depth_noise`` (0.1 units: 1 cm at the default
       ``depth_scale``) on the depth plane, only where depth exists (``RandomGaussianNoise``).
    4. ``erase``: in a fraction ``erase_p`` of the samples, one random rectangle of the depth
       becomes a hole (``RandomErasing`` on the depth and validity planes together): depth 0,
       hole plane 1.

    Inputs with other than 5 or 6 planes get the shift only. Random draws come from torch's
    global generator (seeded by :func:`train_cnn`); the ops run on the batch's device.

    Args:
        size: ``(H, W)`` of the batches.
        channels: planes per sample (6 for :func:`prepare_rgbd`'s default output).
        max_shift: largest shift in pixels (0 = none).
        brightness, contrast: the jitter ranges ``b`` and ``c``.
        depth_noise: std of the depth noise, in depth-plane units.
        erase_p: probability of the extra depth hole per sample.
        erase_scale: area of that hole, as a fraction of the crop.

    Shape:
        x: (B, C, H, W). Output: the same.

    Example:
        >>> aug = RGBDAugmentation((32, 32))
        >>> aug(torch.rand(4, 6, 32, 32)).shape
        torch.Size([4, 6, 32, 32])
    """

    def __init__(
        self,
        size: tuple[int, int],
        channels: int = len(RGBD_CHANNELS),
        max_shift: int = 4,
        brightness: float = 0.1,
        contrast: float = 0.2,
        depth_noise: float = 0.1,
        erase_p: float = 0.5,
        erase_scale: tuple[float, float] = (0.02, 0.25),
    ) -> None:
        super().__init__()
        import kornia.augmentation as KA

        if not isinstance(max_shift, int) or max_shift < 0:
            raise ValueError(f"expected max_shift to be an int >= 0, got {max_shift!r}")
        for name, v in (("brightness", brightness), ("contrast", contrast)):
            if not 0.0 <= v < 1.0:
                raise ValueError(f"expected {name} in [0, 1), got {v}")
        self.size = (int(size[0]), int(size[1]))
        self.channels = int(channels)
        self.max_shift = max_shift
        self.photometric = self.channels in (5, 6)  # the prepare_rgbd layout
        self.shift = (KA.RandomCrop(self.size, padding=max_shift, padding_mode="replicate", cropping_mode="slice", p=1.0)
                      if max_shift > 0 else None)
        self.colour = KA.ColorJitter(brightness=(1.0 - brightness, 1.0 + brightness),
                                     contrast=(1.0 - contrast, 1.0 + contrast), p=1.0)
        self.depth_noise = KA.RandomGaussianNoise(mean=0.0, std=float(depth_noise), p=1.0)
        self.erase = KA.RandomErasing(scale=erase_scale, ratio=(0.3, 3.3), value=0.0, p=float(erase_p))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 4 or x.shape[1] != self.channels or tuple(x.shape[-2:]) != self.size:
            raise ValueError(f"expected x of shape (B, {self.channels}, {self.size[0]}, {self.size[1]}), "
                             f"got {tuple(x.shape)}")
        x = self.shift(x) if self.shift is not None else x.clone()
        if not self.photometric:
            return x
        rgb = self.colour(x[:, :3])
        depth, hole = x[:, DEPTH_PLANE : DEPTH_PLANE + 1], x[:, HOLE_PLANE : HOLE_PLANE + 1] > 0.5
        depth = torch.where(hole, depth, self.depth_noise(depth))
        # Erase depth and validity together: the erased box reads as depth 0 and as a hole.
        erased = self.erase(torch.cat([depth, (~hole).to(depth.dtype)], dim=1))
        hole = erased[:, 1:2] < 0.5
        depth = torch.where(hole, torch.zeros_like(depth), erased[:, :1])
        return torch.cat([rgb, depth, hole.to(x.dtype), x[:, HOLE_PLANE + 1 :]], dim=1)
