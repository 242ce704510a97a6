"""Contact sheets of a rendered set: RGB, colourised depth and mask tiles, one row per category."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

__all__ = ["write_contact_sheet", "write_comparison_sheet"]


def _colourise_depth(depth_mm: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """uint16 mm -> uint8 RGB (matplotlib 'viridis'); missing = black.

    The colour range is set by the object (mask) depths, so the object's own
    relief is visible; the table behind saturates.
    """
    from matplotlib import colormaps

    d = depth_mm.astype(np.float64)
    valid = d > 0
    out = np.zeros(d.shape + (3,), np.uint8)
    sel = valid & mask if mask is not None and (valid & mask).sum() > 10 else valid
    if valid.any():
        lo, hi = np.percentile(d[sel], [1, 99])
        if sel is not valid:
            lo, hi = lo - 10.0, hi + 40.0
        t = np.clip((d - lo) / max(hi - lo, 1.0), 0, 1)
        rgb = (colormaps["viridis"](t)[..., :3] * 255).astype(np.uint8)
        out[valid] = rgb[valid]
    return out


def _fit(img: np.ndarray, tile: int) -> np.ndarray:
    from PIL import Image

    h, w = img.shape[:2]
    s = tile / max(h, w)
    im = Image.fromarray(img).resize((max(1, round(w * s)), max(1, round(h * s))), Image.NEAREST)
    canvas = np.full((tile, tile, 3), 40, np.uint8)
    a = np.asarray(im)
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, 2)
    y, x = (tile - a.shape[0]) // 2, (tile - a.shape[1]) // 2
    canvas[y:y + a.shape[0], x:x + a.shape[1]] = a
    return canvas


def _frame_tiles(inst: Path, stem: str, tile: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RGB, colourised depth and mask tiles of one frame."""
    from PIL import Image

    rgb = np.asarray(Image.open(inst / f"{stem}_crop.png").convert("RGB"))
    dep = np.asarray(Image.open(inst / f"{stem}_depthcrop.png")).astype(np.uint16)
    mpath = inst / f"{stem}_maskcrop.png"
    mask = np.asarray(Image.open(mpath).convert("L")) if mpath.exists() else (dep > 0).astype(np.uint8) * 255
    return _fit(rgb, tile), _fit(_colourise_depth(dep, mask > 0), tile), _fit(((mask > 0) * 255).astype(np.uint8), tile)


def _stems_by_video(inst: Path) -> dict[str, list[str]]:
    stems = sorted({f.name[: -len("_crop.png")] for f in inst.glob("*_crop.png")},
                   key=lambda s: tuple(int(x) for x in s.rsplit("_", 2)[1:]))
    by_video: dict[str, list[str]] = {}
    for s in stems:
        by_video.setdefault(s.rsplit("_", 2)[1], []).append(s)
    return by_video


def _sheet(rows: list[tuple[str, list[np.ndarray]]], tile: int, path: str | os.PathLike) -> Path:
    """Stack labelled rows of tiles into one PNG."""
    from PIL import Image, ImageDraw

    label_w = 110
    out = []
    for label, tiles in rows:
        lab = Image.new("RGB", (label_w, tile), (20, 20, 20))
        ImageDraw.Draw(lab).text((4, tile // 2 - 6), label, fill=(255, 255, 255))
        out.append(np.concatenate([np.asarray(lab)] + tiles, 1))
    width = max(r.shape[1] for r in out)
    out = [np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0))) for r in out]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.concatenate(out, 0)).save(path)
    return path


def _first_instances(root: Path) -> list[Path]:
    cats = sorted(d.name for d in root.iterdir() if d.is_dir())
    if not cats:
        raise ValueError(f"no category folders under {root}")
    return [sorted(d for d in (root / c).iterdir() if d.is_dir())[0] for c in cats]


def write_contact_sheet(root: str | os.PathLike, path: str | os.PathLike, tile: int = 112,
                        frames_per_row: int = 2) -> Path:
    """Write a PNG with RGB, colourised depth and mask for every category.

    One row per category (its first instance), ``frames_per_row`` frames taken
    from different videos, each as an RGB | depth | mask triple.

    Returns:
        ``path`` as a Path.
    """
    rows = []
    for inst in _first_instances(Path(root)):
        picks = [v[len(v) // 3] for v in _stems_by_video(inst).values()][:frames_per_row]
        rows.append((inst.name, [t for s in picks for t in _frame_tiles(inst, s, tile)]))
    return _sheet(rows, tile, path)


def write_comparison_sheet(clean_root: str | os.PathLike, degraded_root: str | os.PathLike,
                           path: str | os.PathLike, tile: int = 112) -> Path:
    """Write a PNG comparing the clean and the degraded ("kinect") renders of the same frames.

    One row per category (its first instance): an occluded frame when there is one (from
    ``occluders.json``), and a frame of another video; each as clean RGB | degraded RGB |
    clean depth | degraded depth.

    Returns:
        ``path`` as a Path.
    """
    clean_root, degraded_root = Path(clean_root), Path(degraded_root)
    occ_file = degraded_root / "occluders.json"
    hidden = json.loads(occ_file.read_text()) if occ_file.is_file() else {}
    rows = []
    for inst in _first_instances(degraded_root):
        by_video = _stems_by_video(inst)
        occluded = [s for v in by_video.values() for s in v if s in hidden]
        first = occluded[0] if occluded else next(iter(by_video.values()))[0]
        video = first.rsplit("_", 2)[1]
        other = [v for k, v in by_video.items() if k != video] or [by_video[video]]
        picks = [first, other[0][len(other[0]) // 2]]
        tiles = []
        for s in picks:
            cr, cd, _ = _frame_tiles(clean_root / inst.parent.name / inst.name, s, tile)
            kr, kd, _ = _frame_tiles(inst, s, tile)
            tiles += [cr, kr, cd, kd]
        rows.append((inst.name, tiles))
    return _sheet(rows, tile, path)
