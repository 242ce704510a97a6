"""Which pixel window of the full frame the renderer rasterises, and the crop box inside it (numpy only).

The renderer (:meth:`rgbdpose.data.scene.SceneRenderer.render_window`) draws any window of the
640×480 frame through an off-centre frustum, so a window's pixels are the full frame's pixels
there. :func:`window_for` picks the window of a frame, one of :data:`RENDER_WINDOWS`:

* ``box`` (the default, every set rendered so far): the projection of the object's rotated
  object-frame bounding box (8 corners), padded by 6 px. The crop is cut inside it, so where the
  crop's margin would reach past the window it is cut at the window's edge.
* ``crop``: the crop's own window. The silhouette's bounding box is bounded from the parts'
  geometry (:func:`silhouette_points`: box corners, mesh vertices, and polygons circumscribing
  cylinders and spheres), and widened by the largest margin that box allows, plus
  :data:`CROP_SAFETY_PX`. The crop is then the one the full frame gives, except where the
  rendered mask shows that it was not contained (:func:`crop_fits`); the renderer then renders
  the full frame.
* ``full``: the whole frame, the reference the other two are measured against.

Windows are ``(x0, y0, w, h)``: 1-based top-left pixel in the full frame, width and height.
"""

from __future__ import annotations

import math

import numpy as np

from .camera import Camera
from .objects import Part, _mesh_vertices, _rot

__all__ = ["RENDER_WINDOWS", "CROP_SAFETY_PX", "BOX_PAD_PX", "silhouette_points", "box_window", "crop_window",
           "full_window", "window_for", "crop_box", "crop_fits", "crop_differences"]

#: Values of ``TurntableSettings.render_window``.
RENDER_WINDOWS = ("box", "crop", "full")
#: Pixels the ``box`` window adds around the projected bounding box.
BOX_PAD_PX = 6
#: Pixels the ``crop`` window adds beyond the largest crop its bound allows (sub-pixel
#: rasterisation, and the rounding of the margin).
CROP_SAFETY_PX = 2
#: Sides of the polygons that circumscribe a cylinder's rims and a sphere's parallels.
_SIDES = 64


def _circumscribed(n: int) -> np.ndarray:
    """(n, 2) vertices of a regular n-gon circumscribing the unit circle."""
    a = 2 * np.pi * (np.arange(n) + 0.5) / n
    return np.stack([np.cos(a), np.sin(a)], 1) / math.cos(math.pi / n)


def silhouette_points(part: Part) -> np.ndarray:
    """(N, 3) object-frame points whose convex hull contains the part as rendered.

    Boxes: their corners; meshes: their vertices; cylinders: two circumscribing 64-gons at the
    ends; spheres: circumscribing 64-gons on 33 parallels, each scaled out by the latitudes' step
    too. Tighter than :func:`rgbdpose.data.objects.part_points` (which bounds a round part by its box).
    """
    if part.kind == "mesh":
        local = _mesh_vertices(part.mesh) * np.asarray(part.dims)
    elif part.kind == "box":
        hx, hy, hz = part.dims
        local = np.array([[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    elif part.kind == "cylinder":
        r, half = part.dims[0], part.dims[1] / 2
        ring = _circumscribed(_SIDES) * r
        local = np.concatenate([np.c_[ring, np.full(_SIDES, z)] for z in (-half, half)])
    elif part.kind == "sphere":
        r = part.dims[0] / math.cos(math.pi / (_SIDES // 2))  # the parallels' step, circumscribed
        lat = np.linspace(-np.pi / 2, np.pi / 2, _SIDES // 2 + 1)
        ring = _circumscribed(_SIDES)
        local = np.concatenate([np.c_[ring * r * math.cos(t), np.full(_SIDES, r * math.sin(t))] for t in lat])
    else:
        raise ValueError(f"unknown part kind {part.kind!r}")
    return local @ _rot(part.euler).T + np.asarray(part.pos)


def _yaw(points: np.ndarray, yaw_deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    return points @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T


def _clip(cam: Camera, x0: int, y0: int, x1: int, y1: int) -> tuple[int, int, int, int]:
    x0, y0, x1, y1 = max(1, x0), max(1, y0), min(cam.width, x1), min(cam.height, y1)
    return x0, y0, x1 - x0 + 1, y1 - y0 + 1


def box_window(cam: Camera, corners: np.ndarray, yaw_deg: float) -> tuple[int, int, int, int]:
    """The ``box`` window: the object-frame bounding box ``corners`` (8, 3) turned by ``yaw_deg``,
    projected, padded by :data:`BOX_PAD_PX`."""
    uv = cam.project(_yaw(corners, yaw_deg))
    return _clip(cam, int(math.floor(uv[:, 0].min())) - BOX_PAD_PX, int(math.floor(uv[:, 1].min())) - BOX_PAD_PX,
                 int(math.ceil(uv[:, 0].max())) + BOX_PAD_PX, int(math.ceil(uv[:, 1].max())) + BOX_PAD_PX)


def crop_window(cam: Camera, points: np.ndarray, yaw_deg: float, margin_frac: float,
                margin_px: int) -> tuple[int, int, int, int]:
    """The ``crop`` window: the bound ``points`` (N, 3) of the silhouette turned by ``yaw_deg`` and
    projected, widened by the margin of that bound's box and :data:`CROP_SAFETY_PX`.

    The mask lies in the projected points' box, so its box is no larger and its margin
    (monotone in the box's longer side) no wider: the crop the full frame gives lies inside.
    """
    uv = cam.project(_yaw(points, yaw_deg))
    lo, hi = np.floor(uv.min(0)).astype(int), np.ceil(uv.max(0)).astype(int)
    side = int((hi - lo).max()) + 1
    m = max(margin_px, int(round(margin_frac * side))) + CROP_SAFETY_PX
    return _clip(cam, int(lo[0]) - m, int(lo[1]) - m, int(hi[0]) + m, int(hi[1]) + m)


def full_window(cam: Camera) -> tuple[int, int, int, int]:
    """The whole frame."""
    return 1, 1, cam.width, cam.height


def window_for(kind: str, cam: Camera, corners: np.ndarray, points: np.ndarray, yaw_deg: float,
               margin_frac: float, margin_px: int) -> tuple[int, int, int, int]:
    """The window of one frame for ``kind`` in :data:`RENDER_WINDOWS` (see the module docstring)."""
    if kind == "box":
        return box_window(cam, corners, yaw_deg)
    if kind == "crop":
        return crop_window(cam, points, yaw_deg, margin_frac, margin_px)
    if kind == "full":
        return full_window(cam)
    raise ValueError(f"render_window must be one of {', '.join(RENDER_WINDOWS)}, got {kind!r}")


def crop_box(mask: np.ndarray, margin_frac: float, margin_px: int) -> tuple[int, int, int, int]:
    """The crop around a (H, W) bool mask: its box widened by max(margin_px, margin_frac · longer
    side), unclipped. Returns ``(r0, r1, c0, c1)``, half-open, in the mask's pixels."""
    rows, cols = np.nonzero(mask)
    if rows.size == 0:
        raise ValueError("empty mask")
    bh, bw = rows.max() - rows.min() + 1, cols.max() - cols.min() + 1
    m = max(margin_px, int(round(margin_frac * max(bh, bw))))
    return int(rows.min() - m), int(rows.max() + m + 1), int(cols.min() - m), int(cols.max() + m + 1)


def crop_fits(box: tuple[int, int, int, int], window: tuple[int, int, int, int], cam: Camera) -> bool:
    """Whether the unclipped crop ``box`` (window pixels) lies in ``window``, or is cut only where the
    window meets the frame's edge (where the full frame cuts it too)."""
    r0, r1, c0, c1 = box
    x0, y0, w, h = window
    return ((r0 >= 0 or y0 == 1) and (r1 <= h or y0 + h - 1 == cam.height)
            and (c0 >= 0 or x0 == 1) and (c1 <= w or x0 + w - 1 == cam.width))


def crop_differences(a: dict, b: dict) -> dict:
    """How two renders of one frame (:meth:`SceneRenderer.render_crop` dicts) differ.

    Returns:
        ``same_box`` (the same ``loc`` and crop size; the rest is then measured), ``rgb_max``
        (grey levels), ``depth_max_mm`` and ``depth_px`` (the sensor's depth, mm, and the pixels
        where it differs), ``clean_max_mm`` (the clean depth), ``mask_px`` (mask pixels that
        differ), ``coverage`` (the hidden fraction's difference); ``None`` where the boxes differ.
    """
    same = a["loc"] == b["loc"] and a["rgb"].shape == b["rgb"].shape
    out = dict(same_box=bool(same), rgb_max=None, depth_max_mm=None, depth_px=None, clean_max_mm=None,
               mask_px=None, coverage=None)
    if same:
        dd = np.abs(a["depth"].astype(np.int64) - b["depth"].astype(np.int64))
        out.update(rgb_max=int(np.abs(a["rgb"].astype(np.int64) - b["rgb"].astype(np.int64)).max()),
                   depth_max_mm=int(dd.max()), depth_px=int((dd > 0).sum()),
                   clean_max_mm=float(np.abs(a["depth_clean"] - b["depth_clean"]).max() * 1000.0),
                   mask_px=int((a["mask"] != b["mask"]).sum()), coverage=float(abs(a["coverage"] - b["coverage"])))
    return out
