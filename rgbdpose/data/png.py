"""A minimal PNG writer for the renderer's crops: 8-bit RGB, 8-bit grey and 16-bit grey.

:func:`read_plain_png` is the reader's fast path for exactly such files (unfiltered rows, the
three sample formats above): every chunk's CRC and the zlib stream are checked, and anything else,
a real dataset's PNG included, is left to Pillow.

The renderer writes three small PNGs a frame (colour, depth in millimetres, mask; about 90×60
pixels). Pillow spends about 0.4 ms on each, most of it per-call overhead and adaptive row
filtering rather than compression (measured 2026-12-24, docs/benchmarks.md); these images need
neither, and one ``zlib.compress`` of the unfiltered rows does the same job in a fraction of the
time. The files are standard PNGs whose decoded pixels are the arrays given (tested against
Pillow's decoder), though their bytes differ from Pillow's; ``rgbdpose.data.layout`` reads them
with :func:`read_plain_png` and every other PNG with Pillow.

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

__all__ = ["encode_png", "read_plain_png", "write_png"]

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


_FORMATS = {(8, 2): (np.uint8, 3), (8, 0): (np.uint8, 1), (16, 0): (np.dtype(">u2"), 1)}


def read_plain_png(path: str | os.PathLike) -> np.ndarray | None:
    """The image of a PNG file as :func:`encode_png` writes it, or None for any other file.

    "As written here": 8-bit RGB, 8-bit or 16-bit grey, no interlace, every row unfiltered.
    None also for a missing chunk, a CRC or zlib error or a size mismatch, so the caller's general
    decoder (Pillow) reads the file or reports what is wrong with it.

    Returns:
        ``(H, W, 3)`` uint8, ``(H, W)`` uint8 or ``(H, W)`` uint16 (native byte order), or None.
    """
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError:
        return None
    if not data.startswith(_SIGNATURE):
        return None
    pos, header, idat = len(_SIGNATURE), None, []
    while pos + 12 <= len(data):
        (n,) = struct.unpack_from(">I", data, pos)
        kind, body = data[pos + 4 : pos + 8], data[pos + 8 : pos + 8 + n]
        if len(body) != n or pos + 12 + n > len(data):
            return None
        (crc,) = struct.unpack_from(">I", data, pos + 8 + n)
        if zlib.crc32(kind + body) & 0xFFFFFFFF != crc:
            return None
        pos += 12 + n
        if kind == b"IHDR":
            if n != 13:
                return None
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
        elif not kind[:1].islower():  # an unknown critical chunk (PLTE, ...): not ours
            return None
    else:
        return None  # no IEND
    if header is None or not idat:
        return None
    w, h, depth, colour, compression, filtering, interlace = header
    fmt = _FORMATS.get((depth, colour))
    if fmt is None or compression or filtering or interlace or w == 0 or h == 0:
        return None
    dtype, channels = fmt
    stride = w * channels * np.dtype(dtype).itemsize
    # The first row's filter byte first: another writer's file (a real dataset's, Pillow's)
    # filters its rows, and is then refused after one row's inflate instead of the whole image's.
    inflate = zlib.decompressobj()
    try:
        raw = inflate.decompress(b"".join(idat), stride + 1)
        if not raw or raw[0]:
            return None
        raw += inflate.decompress(inflate.unconsumed_tail) + inflate.flush()
    except zlib.error:
        return None
    if not inflate.eof or len(raw) != h * (stride + 1):
        return None
    rows = np.frombuffer(raw, dtype=np.uint8).reshape(h, stride + 1)
    if rows[:, 0].any():  # a filtered row: Pillow's (or any other writer's) file
        return None
    img = np.ascontiguousarray(rows[:, 1:]).view(dtype).reshape((h, w, 3) if channels == 3 else (h, w))
    return img.astype(np.uint16) if depth == 16 else img
