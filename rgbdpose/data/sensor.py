"""The Kinect-style depth sensor model of the rendered turntable set (numpy only).

The renderer gives a clean depth buffer; these functions turn it into what a
structured-light sensor of the Kinect v1 kind delivers: depth along the camera
axis in integer millimetres, with noise that grows with z², disparity
quantisation, dropouts along depth discontinuities and random missing blobs.

Sources for the model (constants are settings, not hidden):
    * depth-buffer linearisation: z = far·near / (far − (far − near)·zbuf), the
      inverse of the OpenGL perspective depth mapping (pybullet docs).
    * axial noise σ_z ∝ z²: Khoshelham & Elberink, "Accuracy and resolution of
      Kinect depth data", Sensors 2012 (σ ≈ 1.4e-3·z² m at z in metres), and
      Nguyen, Izadi & Lovell, 3DIMPVT 2012.
    * disparity quantisation: z = b·f / d with d in 1/8 px steps
      (Khoshelham & Elberink 2012), so the depth step is z² / (8·b·f).

The colour camera model lives in :mod:`rgbdpose.data.colour_camera`; its public names are
re-exported here, so ``rgbdpose.data.sensor`` names both sensors of the Kinect.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from .camera import Camera
from .colour_camera import (KinectRGB, bayer_mosaic, blur_rgb, degrade_rgb, demosaic_bilinear, linear_to_srgb,
                            recording_gains, shot_read_noise, srgb_to_linear)

__all__ = ["SensorNoise", "linearize_depth_buffer", "blob_hole_mask", "discontinuity_mask", "apply_sensor_model",
           # the colour camera's names
           "KinectRGB", "srgb_to_linear", "linear_to_srgb", "blur_rgb", "bayer_mosaic", "demosaic_bilinear",
           "shot_read_noise", "recording_gains", "degrade_rgb"]


@dataclass(frozen=True)
class SensorNoise:
    """Parameters of the depth sensor model.

    Attributes:
        noise_coef: axial noise std per squared metre, σ_z = noise_coef · z² (m⁻¹).
        disparity_subpixel: disparity steps per pixel (8 for Kinect v1); 0 turns
            disparity quantisation off (depth is still rounded to whole mm).
        baseline_m: projector–camera baseline in metres (Kinect v1: 0.075).
        focal_px: focal length in pixels used for the disparity model.
        edge_threshold_m: a pixel whose 3×3 neighbourhood spans more depth than
            this is on a discontinuity.
        edge_dropout: probability that a discontinuity pixel loses its depth.
        hole_rate: fraction of pixels removed by random blobs (exact up to ties).
        hole_sigma_px: smoothness (blob size) of the random-blob field, in pixels.
        max_range_m: depth beyond this is reported missing.
    """

    noise_coef: float = 1.5e-3
    disparity_subpixel: int = 8
    baseline_m: float = 0.075
    focal_px: float = Camera.f
    edge_threshold_m: float = 0.02
    edge_dropout: float = 0.5
    hole_rate: float = 0.03
    hole_sigma_px: float = 2.5
    max_range_m: float = 3.5

    def __post_init__(self) -> None:
        if not 0.0 <= self.hole_rate < 1.0:
            raise ValueError(f"hole_rate must be in [0, 1), got {self.hole_rate}")
        if not 0.0 <= self.edge_dropout <= 1.0:
            raise ValueError(f"edge_dropout must be in [0, 1], got {self.edge_dropout}")
        if self.noise_coef < 0:
            raise ValueError(f"noise_coef must be >= 0, got {self.noise_coef}")
        if self.disparity_subpixel < 0:
            raise ValueError(f"disparity_subpixel must be >= 0, got {self.disparity_subpixel}")


def linearize_depth_buffer(zbuf: np.ndarray, near: float, far: float) -> np.ndarray:
    """Depth along the camera axis (metres) from a [0, 1] perspective depth buffer.

    z = far·near / (far − (far − near)·zbuf); zbuf = 1 (nothing drawn) maps to far.

    Args:
        zbuf: depth-buffer values in [0, 1], any shape.
        near: near clipping distance (m), > 0.
        far: far clipping distance (m), > near.

    Returns:
        float64 array of the same shape, in metres.
    """
    if not 0 < near < far:
        raise ValueError(f"expected 0 < near < far, got near={near}, far={far}")
    zbuf = np.asarray(zbuf, dtype=np.float64)
    return far * near / (far - (far - near) * zbuf)


def blob_hole_mask(shape: tuple[int, int], rate: float, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """Random missing blobs covering a fraction ``rate`` of the pixels.

    Smoothed white noise is thresholded at its (1 − rate) quantile, so the
    hole fraction equals ``rate`` up to ties, and holes come as blobs of a size
    set by ``sigma``.

    Args:
        shape: (H, W).
        rate: fraction of pixels to remove, in [0, 1).
        sigma: Gaussian smoothing of the noise field, in pixels.
        rng: numpy random generator.

    Returns:
        bool array (H, W), True = hole.
    """
    h, w = shape
    if rate <= 0 or h * w == 0:
        return np.zeros(shape, dtype=bool)
    field = ndimage.gaussian_filter(rng.standard_normal((h, w)), sigma=sigma, mode="reflect")
    k = int(round(rate * h * w))
    if k == 0:
        return np.zeros(shape, dtype=bool)
    thresh = np.partition(field.ravel(), h * w - k)[h * w - k]
    return field >= thresh


def discontinuity_mask(z: np.ndarray, threshold: float) -> np.ndarray:
    """Pixels whose 3×3 neighbourhood spans more than ``threshold`` in depth.

    Args:
        z: (H, W) depth in metres (0 = missing, ignored).
        threshold: depth span in metres.

    Returns:
        bool array (H, W).
    """
    valid = z > 0
    hi = _window3(np.where(valid, z, -np.inf), np.maximum)
    lo = _window3(np.where(valid, z, np.inf), np.minimum)
    return valid & np.isfinite(hi) & np.isfinite(lo) & (hi - lo > threshold)


def _window3(a: np.ndarray, op) -> np.ndarray:
    """``ndimage.maximum_filter`` (``op=np.maximum``) or ``minimum_filter`` (``np.minimum``) of
    ``a`` with ``size=3, mode="nearest"``, as two passes of three shifted slices of the
    edge-padded array: the same values (an extremum is exact in any order), without scipy's
    per-call cost on these small crops (0.1 ms of a frame's 1 ms sensor model)."""
    p = np.pad(a, 1, mode="edge")
    rows = op(op(p[:, :-2], p[:, 1:-1]), p[:, 2:])
    return op(op(rows[:-2], rows[1:-1]), rows[2:])


def apply_sensor_model(z: np.ndarray, noise: SensorNoise, rng: np.random.Generator) -> np.ndarray:
    """Turn clean depth (m) into a Kinect-style uint16 depth map in millimetres.

    Order: out-of-range → missing; Gaussian axial noise σ = noise_coef·z²;
    disparity quantisation; rounding to mm; dropouts at discontinuities (found
    on the clean depth); random blobs.

    Args:
        z: (H, W) clean depth along the camera axis in metres; values <= 0 are missing.
        noise: sensor parameters.
        rng: numpy random generator (the only source of randomness).

    Returns:
        uint16 array (H, W), millimetres, 0 = missing.
    """
    z = np.asarray(z, dtype=np.float64)
    if z.ndim != 2:
        raise ValueError(f"expected depth of shape (H, W), got {z.shape}")
    valid = (z > 0) & (z <= noise.max_range_m) & np.isfinite(z)
    zc = np.where(valid, z, 0.0)
    # Draw every random field unconditionally so the stream does not depend on the data.
    eps = rng.standard_normal(z.shape)
    drop_u = rng.random(z.shape)
    zn = zc + noise.noise_coef * zc**2 * eps
    if noise.disparity_subpixel > 0:
        bf = noise.baseline_m * noise.focal_px * noise.disparity_subpixel
        with np.errstate(divide="ignore"):
            q = np.round(bf / np.where(zn > 0, zn, np.inf))
        zn = np.where(q > 0, bf / np.maximum(q, 1), 0.0)
    mm = np.round(zn * 1000.0)
    mm = np.where(valid & (mm > 0), np.clip(mm, 0, 65535), 0)
    edges = discontinuity_mask(zc, noise.edge_threshold_m)
    mm[edges & (drop_u < noise.edge_dropout)] = 0
    mm[blob_hole_mask(z.shape, noise.hole_rate, noise.hole_sigma_px, rng)] = 0
    return mm.astype(np.uint16)
