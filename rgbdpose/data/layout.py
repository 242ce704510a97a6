"""The Washington RGB-D Object dataset's file layout (Lai, Bo, Ren & Fox, ICRA 2011) and its readers.

Layout (also written by :mod:`rgbdpose.data.turntable`)::

    root/<category>/<category>_<instance>/<category>_<instance>_<video>_<frame>_<kind>

with kinds ``crop.png`` (8-bit RGB), ``depthcrop.png`` (16-bit PNG, mm, 0 =
missing), ``maskcrop.png`` (> 0 = object; sometimes absent), ``loc.txt`` (the
crop's top-left "x,y" in the 640×480 frame, 1-based as in Bo's
``depthtocloud.m``) and ``pose.txt`` (first number: yaw in degrees). Category
names may contain underscores (``coffee_mug``), so names are parsed from the right.

This module reads single files and frames (numpy, no torch); the indexed torch
dataset is :class:`rgbdpose.data.dataset.RGBDObjectDataset`.
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["KINDS", "STEM", "FrameRecord", "DatasetError", "DatasetWarning", "load_symmetry", "load_frame", "read_pose",
           "read_loc"]

KINDS = ("crop.png", "depthcrop.png", "maskcrop.png", "loc.txt", "pose.txt")
# <category>_<instance>_<video>_<frame>; the category is greedy so underscores stay in it.
STEM = re.compile(r"^(?P<category>.+)_(?P<instance>\d+)_(?P<video>\d+)_(?P<frame>\d+)$")


class DatasetError(ValueError):
    """A dataset file is missing, malformed or undecodable. The message names the file."""


class DatasetWarning(UserWarning):
    """A dataset problem that was worked around (skipped frame, missing mask)."""


@dataclass(frozen=True)
class FrameRecord:
    """Metadata of one frame (no pixels).

    Attributes:
        category: e.g. "coffee_mug".
        instance: e.g. "coffee_mug_1".
        video: video number (1, 2 or 4 in the real data).
        frame: frame number within the video.
        pose: yaw in degrees, in [0, 360).
        loc: (x, y) 1-based top-left of the crop in the full frame.
        path: file stem (directory + "<instance>_<video>_<frame>"), append "_crop.png" etc.
        has_mask: whether ``maskcrop.png`` exists.
    """

    category: str
    instance: str
    video: int
    frame: int
    pose: float
    loc: tuple[int, int]
    path: str
    has_mask: bool = True

    def file(self, kind: str) -> str:
        return f"{self.path}_{kind}"


def load_symmetry(root: str | os.PathLike) -> dict[str, int]:
    """Read ``root/symmetry.json`` (category -> n-fold symmetry; 1 none, 2 two-fold, 0 continuous).

    Returns:
        The table, or ``{}`` if the file is absent.

    Raises:
        DatasetError: if the file exists but is not a JSON object of non-negative integers.
    """
    path = Path(root) / "symmetry.json"
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise DatasetError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(data, dict) or not all(
        isinstance(k, str) and isinstance(v, int) and not isinstance(v, bool) and v >= 0 for k, v in data.items()
    ):
        raise DatasetError(f"{path}: expected a JSON object mapping category -> integer n >= 0, got {data!r:.200}")
    return dict(data)


def _read_text(path: str, what: str) -> str:
    """The file's text; a missing, unreadable or non-UTF-8 file is a DatasetError naming it."""
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as e:
        raise DatasetError(f"{path}: cannot read {what} file ({e})") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise DatasetError(f"{path}: expected a text {what} file, got undecodable bytes {data[:20]!r}") from None


def read_pose(path: str) -> float:
    """The yaw (degrees, in [0, 360)) on the first line of a ``pose.txt``; DatasetError if malformed."""
    text = _read_text(path, "pose")
    tokens = text.replace(",", " ").split()
    try:
        pose = float(tokens[0])
    except (IndexError, ValueError):
        raise DatasetError(f"{path}: expected a yaw angle in degrees on the first line, got {text[:60]!r}") from None
    if not math.isfinite(pose):
        raise DatasetError(f"{path}: expected a finite yaw angle in degrees, got {pose}")
    return pose % 360.0


def read_loc(path: str) -> tuple[int, int]:
    """The crop's 1-based top-left (x, y) from a ``loc.txt``; DatasetError if malformed."""
    text = _read_text(path, "loc")
    parts = text.strip().replace(" ", ",").replace("\t", ",").split(",")
    parts = [p for p in parts if p]
    try:
        if len(parts) < 2:
            raise ValueError
        xf, yf = float(parts[0]), float(parts[1])
        if not (xf.is_integer() and yf.is_integer()):
            raise ValueError
    except ValueError:
        raise DatasetError(f"{path}: expected the crop's top-left as 'x,y' integers, got {text[:60]!r}") from None
    return int(xf), int(yf)


def _decode_png(path: str):
    from PIL import Image

    try:
        with Image.open(path) as im:
            im.load()
            if im.format != "PNG":
                raise DatasetError(f"{path}: expected a PNG file, got {im.format}")
            return im.copy()
    except DatasetError:
        raise
    except FileNotFoundError:
        raise DatasetError(f"{path}: file is missing") from None
    except Exception as e:  # PIL raises OSError, SyntaxError, ValueError, zlib errors...
        raise DatasetError(f"{path}: cannot decode PNG, the file is corrupt or truncated ({type(e).__name__}: {e})") from None


def _load_plain_frame(crop: str, dcrop: str, mcrop: str | None) -> dict | None:
    """The frame when its PNGs are the embedded renderer's plain ones (:mod:`rgbdpose.data.png`:
    unfiltered rows, RGB, 16-bit and 8-bit grey) and their sizes agree; None for anything else,
    which :func:`load_frame` then decodes with Pillow and checks as ever."""
    from rgbdpose.data.png import read_plain_png

    rgb = read_plain_png(crop)
    if rgb is None or rgb.ndim != 3:
        return None
    depth = read_plain_png(dcrop)
    if depth is None or depth.dtype != np.uint16 or depth.shape != rgb.shape[:2]:
        return None
    if mcrop is None:
        return {"rgb": rgb, "depth": depth, "mask": depth > 0}
    mask = read_plain_png(mcrop)
    if mask is None or mask.ndim != 2 or mask.shape != depth.shape:
        return None
    return {"rgb": rgb, "depth": depth, "mask": mask > 0}


def load_frame(rec: FrameRecord) -> dict:
    """Decode one frame's images and check them against each other.

    Returns:
        dict of numpy arrays: rgb uint8 (H, W, 3), depth uint16 (H, W) mm, mask bool (H, W).

    Raises:
        DatasetError: naming the file, for undecodable PNGs, a depth that is not
            16-bit, or images of different sizes.
    """
    crop, dcrop, mcrop = rec.file("crop.png"), rec.file("depthcrop.png"), rec.file("maskcrop.png")
    fast = _load_plain_frame(crop, dcrop, mcrop if rec.has_mask else None)
    if fast is not None:
        return fast
    im = _decode_png(crop)
    if im.mode not in ("RGB", "RGBA", "L", "P", "LA"):
        raise DatasetError(f"{crop}: expected an 8-bit RGB PNG, got mode {im.mode}")
    rgb = np.asarray(im.convert("RGB"))
    dm = _decode_png(dcrop)
    if dm.mode in ("I;16", "I;16B", "I;16L", "I;16N"):
        depth = np.asarray(dm).astype(np.uint16)
    elif dm.mode == "I":
        d = np.asarray(dm)
        if d.min() < 0 or d.max() > 65535:
            raise DatasetError(f"{dcrop}: expected 16-bit depth in millimetres, got values in [{d.min()}, {d.max()}]")
        depth = d.astype(np.uint16)
    else:
        raise DatasetError(f"{dcrop}: expected a 16-bit grayscale PNG (depth in millimetres), got mode {dm.mode} "
                           f"({'8-bit' if dm.mode in ('L', 'P', 'RGB', 'RGBA', 'LA', '1') else 'other'})")
    if rgb.shape[:2] != depth.shape:
        raise DatasetError(f"{dcrop}: depth size {depth.shape[1]}x{depth.shape[0]} (WxH) does not match "
                           f"{os.path.basename(crop)} size {rgb.shape[1]}x{rgb.shape[0]}")
    if rec.has_mask:
        mm = _decode_png(mcrop)
        mask = np.asarray(mm.convert("L") if mm.mode not in ("L", "1", "I;16", "I") else mm) > 0
        if mask.ndim != 2 or mask.shape != depth.shape:
            raise DatasetError(f"{mcrop}: mask size {mask.shape[::-1]} (WxH) does not match "
                               f"{os.path.basename(crop)} size {rgb.shape[1]}x{rgb.shape[0]}")
    else:
        mask = depth > 0
    return {"rgb": rgb, "depth": depth, "mask": mask}
