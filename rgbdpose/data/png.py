"""A minimal PNG writer for the renderer's crops: 8-bit RGB, 8-bit grey and 16-bit grey.

The renderer writes three small PNGs a frame (colour, depth in millimetres, mask; about 90×60
pixels). Pillow spends about 0.4 ms on each, most of it per-call overhead and adaptive row
filtering rather than compression (measured 2026-12-24, docs/benchmarks.md); these images need
neither, and one ``zlib.compress`` of the unfiltered rows does the same job in a fraction of the
time. Pillow still reads every PNG (``rgbdpose.data.layout``): the files are standard PNGs
whose decoded pixels are the arrays given (tested against Pillow's decoder), though their bytes
differ from Pillow's.

Format: the PNG specification (W3C Recommendation, "Portable Network Graphics (PNG)
Specification", 2nd ed., 2003): the signature, an IHDR chunk (width, height, bit depth, colour
type 2 = RGB or 0 = grey, compression 0, filter method 0, no interlace), one IDAT chunk holding
the zlib stream of the rows, each preceded by its filter-type byte (0: none), samples big-endian,
and IEND. Each chunk is its length, type, data and the CRC-32 of type and data.
"""

from __future__ import annotations

import os
import struct
import zlib

import numpy as np

__all__ = ["encode_png", "write_png"]

_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def encode_png(arr: np.ndarray, level: int = 1) -> bytes:
    """The PNG bytes of ``arr``: ``(H, W, 3)`` uint8 (RGB), ``(H, W)`` uint8 or ``(H, W)`` uint16 (grey).

    Args:
        arr: the image.
        level: zlib's compression level (1: fast, as the renderer's Pillow call used).

    Raises:
        ValueError: another shape or dtype.
    """
    arr = np.asarray(arr)
    if arr.dtype == np.uint8 and arr.ndim == 3 and arr.shape[2] == 3:
        depth, colour = 8, 2
    elif arr.dtype == np.uint8 and arr.ndim == 2:
        depth, colour = 8, 0
    elif arr.dtype == np.uint16 and arr.ndim == 2:
        depth, colour = 16, 0
        arr = arr.astype(">u2")  # PNG samples are big-endian
    else:
        raise ValueError(f"expected an (H, W, 3) uint8, (H, W) uint8 or (H, W) uint16 image, got {arr.dtype} "
                         f"of shape {arr.shape}")
    h, w = arr.shape[:2]
    if h == 0 or w == 0:
        raise ValueError(f"expected a non-empty image, got shape {arr.shape}")
    rows = np.ascontiguousarray(arr).reshape(h, -1).view(np.uint8)
    raw = np.zeros((h, rows.shape[1] + 1), dtype=np.uint8)  # column 0: filter type 0 (none)
    raw[:, 1:] = rows
    header = struct.pack(">IIBBBBB", w, h, depth, colour, 0, 0, 0)
    return (_SIGNATURE + _chunk(b"IHDR", header) + _chunk(b"IDAT", zlib.compress(raw.tobytes(), level))
            + _chunk(b"IEND", b""))


def write_png(arr: np.ndarray, path: str | os.PathLike, level: int = 1) -> None:
    """Write ``arr`` as a PNG file at ``path`` (see :func:`encode_png`)."""
    with open(path, "wb") as f:
        f.write(encode_png(arr, level))
