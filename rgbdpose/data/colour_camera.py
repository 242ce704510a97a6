"""The Kinect v1 colour camera model of the degraded ("kinect") turntable set (numpy only).

:func:`degrade_rgb` turns the renderer's clean colour crop into what a Kinect v1 colour camera
of the RGB-D Object dataset's kind delivers: blur, exposure, Bayer sampling, shot and read noise,
demosaicing, white balance and 8-bit sRGB. Each constant is a field of :class:`KinectRGB`, with
its source there. The depth sensor is :mod:`rgbdpose.data.sensor`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

__all__ = [
    "KinectRGB",
    "srgb_to_linear",
    "linear_to_srgb",
    "blur_rgb",
    "bayer_mosaic",
    "demosaic_bilinear",
    "shot_read_noise",
    "recording_gains",
    "degrade_rgb",
]



@dataclass(frozen=True)
class KinectRGB:
    """Parameters of the Kinect v1 colour camera model (:func:`degrade_rgb`).

    The chain follows the physical order: optics and motion blur the scene radiance, the
    exposure scales it, the colour filter array samples one channel per pixel, shot and read
    noise are added to those raw samples, the camera demosaics, applies its (imperfect) white
    balance and encodes sRGB in 8 bits. Linear radiance is taken as the sRGB decoding of the
    renderer's colours; the Kinect SDK documents its colour stream as sRGB ("Color Stream",
    Kinect for Windows 1.5-1.8 docs), so that is also the output encoding.

    Attributes:
        defocus_sigma_px: std of the Gaussian lens blur, pixels of the 640×480 frame. [recon]
            The Kinect v1 colour camera has a fixed-focus lens and its 640×480 stream is
            resampled from a 1280×1024 sensor (Smisek, Jancosek & Pajdla, "3D with Kinect",
            ICCV-W 2011), so edges spread over about two pixels; 0.8 px is our reading of
            that, not a measurement.
        motion_blur_px: length of the horizontal box blur of the turntable's motion during
            one exposure. Derived: the RGB-D Object set holds ~250,000 frames of 300 objects
            in 3 videos each, at 30 Hz (Lai, Bo, Ren & Fox, ICRA 2011), so about 280 frames
            or 9.3 s per turn (ω ≈ 0.68 rad/s); a surface point 6 cm from the axis, seen from
            0.9 m with f = 570 px, moves 0.06·0.68·(1/30)·570/0.9 ≈ 0.9 px in a 1/30 s
            indoor exposure. We use 1.0 px.
        exposure_ev: half-range of the per-recording exposure offset, in EV (log2 units,
            uniform in ±exposure_ev). [recon] Auto-exposure meters the whole frame, whose
            share of pale wall and wood table changes with the camera elevation, so each
            video settles at its own exposure; 1/3 EV is one exposure-compensation step of a
            consumer camera.
        exposure_flicker: std of the per-frame log exposure (auto-exposure hunting between
            frames of one video). [recon] 2 %.
        wb_sigma: std of the per-recording log gains of R and B relative to G (white-balance
            error). 0.08 gives a median angular error of the illuminant estimate of about
            3-4°, the median error of good automatic white balance on real photographs
            (Gijsenij, Gevers & van de Weijer, "Computational Color Constancy: Survey and
            Experiments", IEEE TIP 20(9), 2011).
        shot_noise: ``a`` of the signal-dependent noise variance ``a·x + b`` of a raw sample
            with linear value x in [0, 1] (the Poissonian-Gaussian model of Foi, Trimeche,
            Katkovnik & Egiazarian, IEEE TIP 17(10), 2008). a = 2e-3 is a sensor that
            collects ~500 electrons at full scale at the gain it runs indoors, a small-pixel
            (2.8 µm) VGA webcam sensor in room light; it puts the noise at about 4.5 grey
            levels in the mid-tones of the output, against the clean set's 2.
        read_noise: std ``√b`` of the signal-independent (read + quantisation) noise of a raw
            sample, linear units: 3e-3 ≈ 0.8 of an 8-bit raw step. [recon]
        bayer: sample the scene through a 2×2 RGGB colour filter array and demosaic it
            bilinearly (colour fringes and softness at edges, as libfreenect's and the
            SDK's "raw Bayer" streams give); False = noise on all three channels.
    """

    defocus_sigma_px: float = 0.8
    motion_blur_px: float = 1.0
    exposure_ev: float = 1.0 / 3.0
    exposure_flicker: float = 0.02
    wb_sigma: float = 0.08
    shot_noise: float = 2e-3
    read_noise: float = 3e-3
    bayer: bool = True

    def __post_init__(self) -> None:
        for name in ("defocus_sigma_px", "motion_blur_px", "exposure_ev", "exposure_flicker", "wb_sigma",
                     "shot_noise", "read_noise"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")


def srgb_to_linear(v: np.ndarray) -> np.ndarray:
    """Decode sRGB values in [0, 1] to linear light (IEC 61966-2-1)."""
    v = np.asarray(v, dtype=np.float64)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """Encode linear light in [0, 1] as sRGB (IEC 61966-2-1); values are clipped to [0, 1] first."""
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def _tri_cdf(x: np.ndarray) -> np.ndarray:
    """∫_{-∞}^{x} max(0, 1 − |u|) du."""
    x = np.clip(x, -1.0, 1.0)
    return np.where(x < 0, (x + 1.0) ** 2 / 2.0, 1.0 - (1.0 - x) ** 2 / 2.0)


def _motion_kernel(length: float) -> np.ndarray:
    """Discrete kernel of a uniform shift over [−L/2, L/2] px of a linearly interpolated image.

    The pixel value during a shift s is the linear interpolation of the sampled image at
    s, so tap i weighs (1/L)∫_{−L/2}^{L/2} tri(i − s) ds (tri = the interpolation hat).
    L = 1 gives [1/8, 3/4, 1/8], L = 2 gives [1/4, 1/2, 1/4].
    """
    n = int(np.ceil(length / 2.0 + 1.0))
    i = np.arange(-n, n + 1, dtype=np.float64)
    w = (_tri_cdf(i + length / 2.0) - _tri_cdf(i - length / 2.0)) / length
    w = w[w > 1e-15]  # zero taps come in symmetric pairs, so the kernel stays centred
    return w / w.sum()


def blur_rgb(img: np.ndarray, defocus_sigma: float, motion_px: float) -> np.ndarray:
    """Gaussian (defocus) then horizontal box (turntable motion) blur of an (H, W, C) image.

    Args:
        img: (H, W, C) float image.
        defocus_sigma: Gaussian std in pixels (0 = none).
        motion_px: length in pixels of the horizontal motion during the exposure (0 = none).

    Returns:
        (H, W, C) float64; borders reflect.
    """
    out = np.asarray(img, dtype=np.float64)
    if out.ndim != 3:
        raise ValueError(f"expected an image of shape (H, W, C), got {out.shape}")
    if defocus_sigma > 0:
        out = ndimage.gaussian_filter(out, sigma=(defocus_sigma, defocus_sigma, 0), mode="reflect")
    if motion_px > 0:
        out = ndimage.convolve1d(out, _motion_kernel(motion_px), axis=1, mode="reflect")
    return out


def _cfa_channel(shape: tuple[int, int], phase: tuple[int, int]) -> np.ndarray:
    """(H, W) channel index (0 R, 1 G, 2 B) of an RGGB array whose (0, 0) site is offset by ``phase`` = (dx, dy)."""
    h, w = shape
    y = (np.arange(h)[:, None] + phase[1]) % 2
    x = (np.arange(w)[None, :] + phase[0]) % 2
    return np.where((y == 0) & (x == 0), 0, np.where((y == 1) & (x == 1), 2, 1))


def bayer_mosaic(img: np.ndarray, phase: tuple[int, int] = (0, 0)) -> np.ndarray:
    """Sample an (H, W, 3) image through an RGGB colour filter array.

    Args:
        img: (H, W, 3) image.
        phase: (dx, dy) offset of the image's top-left pixel in the sensor's 2×2 pattern
            (the crop's full-frame position), so crops of one frame share one pattern.

    Returns:
        (H, W) raw samples.
    """
    img = np.asarray(img, dtype=np.float64)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"expected an image of shape (H, W, 3), got {img.shape}")
    ch = _cfa_channel(img.shape[:2], phase)
    return np.take_along_axis(img, ch[..., None], axis=2)[..., 0]


def demosaic_bilinear(raw: np.ndarray, phase: tuple[int, int] = (0, 0)) -> np.ndarray:
    """Bilinear demosaicing of an RGGB mosaic (the inverse sampling of :func:`bayer_mosaic`).

    Each missing sample is the mean of its nearest samples of that channel (4-neighbours for G,
    the 2 or 4 nearest for R and B), computed as a normalised convolution so that a constant
    image is returned exactly, borders included; measured samples are kept.

    Returns:
        (H, W, 3) float64.
    """
    raw = np.asarray(raw, dtype=np.float64)
    if raw.ndim != 2:
        raise ValueError(f"expected a mosaic of shape (H, W), got {raw.shape}")
    ch = _cfa_channel(raw.shape, phase)
    k_g = np.array([[0.0, 1.0, 0.0], [1.0, 4.0, 1.0], [0.0, 1.0, 0.0]])
    k_rb = np.array([[1.0, 2.0, 1.0], [2.0, 4.0, 2.0], [1.0, 2.0, 1.0]])
    out = np.empty(raw.shape + (3,))
    for c, k in ((0, k_rb), (1, k_g), (2, k_rb)):
        m = (ch == c).astype(np.float64)
        num = ndimage.convolve(raw * m, k, mode="mirror")
        den = ndimage.convolve(m, k, mode="mirror")
        out[..., c] = np.where(m > 0, raw, num / den)
    return out


def shot_read_noise(raw: np.ndarray, shot: float, read: float, rng: np.random.Generator) -> np.ndarray:
    """Add Poissonian-Gaussian noise, variance ``shot·x + read²`` (Foi et al. 2008, Gaussian approximation).

    Args:
        raw: linear samples in [0, 1], any shape.
        shot: ``a``, variance per unit signal.
        read: std of the signal-independent part.
        rng: numpy generator.

    Returns:
        float64 array, same shape, not clipped.
    """
    raw = np.asarray(raw, dtype=np.float64)
    sd = np.sqrt(shot * np.clip(raw, 0.0, None) + read**2)
    return raw + sd * rng.standard_normal(raw.shape)


def recording_gains(model: KinectRGB, rng: np.random.Generator) -> tuple[float, np.ndarray]:
    """The exposure factor and white-balance gains (R, G, B) of one recording (one video).

    Returns:
        ``(exposure, wb)``: exposure = 2**U(−ev, ev); wb = (e^{σ·n_R}, 1, e^{σ·n_B}) with n ~ N(0, 1).
    """
    ev = rng.uniform(-model.exposure_ev, model.exposure_ev)
    n = rng.standard_normal(2)
    return float(2.0**ev), np.array([np.exp(model.wb_sigma * n[0]), 1.0, np.exp(model.wb_sigma * n[1])])


def degrade_rgb(rgb: np.ndarray, model: KinectRGB, rng: np.random.Generator, *, exposure: float = 1.0,
                wb: np.ndarray | tuple = (1.0, 1.0, 1.0), phase: tuple[int, int] = (0, 0)) -> np.ndarray:
    """The Kinect colour camera applied to a clean (H, W, 3) sRGB crop in [0, 1].

    Order: sRGB → linear; defocus and motion blur; × exposure; CFA sampling (if ``bayer``);
    shot + read noise; clip to the sensor's range [0, 1]; bilinear demosaic; × white-balance
    gains; clip; sRGB encoding; rounding to 8 bits.

    Args:
        rgb: (H, W, 3) clean colours in [0, 1] (the renderer's output).
        model: the camera parameters.
        rng: the only source of randomness (noise).
        exposure: this frame's exposure factor (recording × per-frame flicker).
        wb: (3,) white-balance gains of this recording.
        phase: CFA phase of the crop, (x, y) of its top-left pixel mod 2.

    Returns:
        uint8 (H, W, 3).
    """
    rgb = np.asarray(rgb, dtype=np.float64)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected rgb of shape (H, W, 3), got {rgb.shape}")
    wb = np.asarray(wb, dtype=np.float64).reshape(3)
    x = blur_rgb(srgb_to_linear(rgb), model.defocus_sigma_px, model.motion_blur_px) * exposure
    if model.bayer:
        raw = np.clip(shot_read_noise(bayer_mosaic(x, phase), model.shot_noise, model.read_noise, rng), 0.0, 1.0)
        x = demosaic_bilinear(raw, phase)
    else:
        x = np.clip(shot_read_noise(x, model.shot_noise, model.read_noise, rng), 0.0, 1.0)
    out = linear_to_srgb(x * wb) * 255.0
    return np.clip(np.round(out), 0, 255).astype(np.uint8)
