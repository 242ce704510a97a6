"""The turntable scene in pybullet's CPU TinyRenderer: table, turntable, object, and crop rendering.

Everything here is numpy + pybullet (no torch), so that worker processes start fast.

Conventions:
    * World frame: z up, turntable centre at the origin, turntable top at z = 0.
    * Object frame (:mod:`rgbdpose.data.objects`): z up, base at z = 0, centred in x/y. The
      object's world yaw is ``ref_yaw + pose`` (degrees, about z), where ``ref_yaw`` is a fixed,
      arbitrary per-instance reference; ``pose`` is what ``pose.txt`` records.
    * Camera (:mod:`rgbdpose.data.camera`): a virtual Kinect (640×480, f = 570.3 px, centre
      (320, 240)) on the +x side at a given elevation, looking at a fixed target above the
      turntable centre. Pixel (u, v) (1-based) of the full frame is crop pixel
      (u − x_loc + 1, v − y_loc + 1).
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Callable, Sequence

import numpy as np

from .camera import Camera, camera_for
from .objects import CATEGORY_SYMMETRY, DEFAULT_CATEGORIES, ObjectSpec, Part, make_instance
from .occluders import Occluders, occluder_candidates
from .sensor import SensorNoise, apply_sensor_model, linearize_depth_buffer
from .window import crop_box, crop_fits, full_window, silhouette_points, window_for

# The scene description (objects, camera, occluders) is re-exported with the renderer.
__all__ = [
    "Part",
    "ObjectSpec",
    "Camera",
    "CATEGORY_SYMMETRY",
    "DEFAULT_CATEGORIES",
    "make_instance",
    "Occluders",
    "occluder_candidates",
    "camera_for",
    "SceneRenderer",
    "render_plane_depth",
]


def block_mean_rgb(b: np.ndarray) -> np.ndarray:
    """``b.mean(axis=(1, 3))`` of a ``(h, s, w, s, 3)`` block view, to the bit, in a fifth of the time.

    NumPy's reduction over the two strided axes of this layout adds the sub-samples in row-major
    order (sub-row, then sub-column); so do these slice additions, and the division by s² is the
    same. ``tests/test_data_scene_blocks.py`` checks the identity against NumPy on rendered frames.
    """
    s = b.shape[1]
    acc = b[:, 0, :, 0] + b[:, 0, :, 1] if s > 1 else b[:, 0, :, 0].copy()
    for i in range(s):
        for j in range(s):
            if i == 0 and j < 2:
                continue
            acc += b[:, i, :, j]
    return acc / (s * s)


def block_sum(b: np.ndarray) -> np.ndarray:
    """``b.sum(axis=(1, 3))`` of a ``(h, s, w, s)`` block view, to the bit, in a ninth of the time.

    NumPy sums this layout's contiguous last axis first (each sub-row), then adds the sub-row sums
    in order; so do these slice additions (checked as :func:`block_mean_rgb`).
    """
    s = b.shape[1]
    total = None
    for i in range(s):
        row = b[:, i, :, 0].copy()
        for j in range(1, s):
            row += b[:, i, :, j]
        total = row if total is None else total + row
    return total


def _on_bodies(body: np.ndarray, ids: Sequence[int]) -> np.ndarray:
    """``np.isin(body, ids)`` for the segmentation's body ids (small non-negative ints, -1's low 24
    bits for the background), by one table lookup instead of a comparison per id."""
    ids = [int(i) for i in ids]
    if not ids or min(ids) < 0:
        return np.isin(body, ids)
    table = np.zeros(max(ids) + 2, dtype=bool)  # the last entry: every id above the largest
    table[ids] = True
    return table[np.minimum(body, max(ids) + 1)]


def resolve_samples(rgba, zbuf, seg, h: int, w: int, ss: int, object_ids: Sequence[int], near: float, far: float):
    """One output pixel from each ``ss × ss`` block of TinyRenderer's sub-samples.

    Args:
        rgba, zbuf, seg: ``getCameraImage``'s colour (uint8), depth-buffer and segmentation
            buffers of a ``(h·ss, w·ss)`` window.
        object_ids: the object's body ids (the mask's segments).
        near, far: the camera's clip planes (for the depth buffer's linearisation).

    Returns:
        rgb float64 (h, w, 3) in [0, 1] (the sub-samples' mean), z float64 (h, w) metres along
        the camera axis (0 where nothing was drawn), obj bool (h, w) object mask (at least half of
        the sub-samples on the object).
    """
    # the division casts the 8-bit samples to float64 as astype would, in one pass instead of two
    rgb3 = np.divide(np.asarray(rgba).reshape(h * ss, w * ss, 4)[..., :3], 255.0, dtype=np.float64)
    zbuf = np.asarray(zbuf, dtype=np.float64).reshape(h * ss, w * ss)
    seg = np.asarray(seg).reshape(h * ss, w * ss)
    z = linearize_depth_buffer(zbuf, near, far)
    drawn = zbuf < 1.0 - 1e-7
    obj = _on_bodies(seg & ((1 << 24) - 1), object_ids)
    obj &= drawn
    if ss == 1:
        # One sample a pixel (the default set): what the block reduction below computes, without
        # its copies. The mean of one sample is the sample (x / 1), the mask is the object's, and
        # every drawn pixel's samples are its own one: z = 1 / (1 / z), as the count over the sum
        # of inverses gives it (tests/test_data_scene_blocks.py checks the bits on rendered frames).
        inv = np.where(drawn, 1.0 / z, 0.0)
        return rgb3, np.where(drawn, 1.0 / np.where(inv > 0, inv, 1.0), 0.0), obj

    def blocks(a):
        return a.reshape(h, ss, w, ss, *a.shape[2:])

    rgb = block_mean_rgb(blocks(rgb3))
    fg = blocks(obj.astype(np.float64))
    mask = block_sum(fg) / (ss * ss) >= 0.5  # counts of 0/1: exact in any order
    # Depth per output pixel from the sub-samples of its winning segment; 1/z is
    # affine in screen space on a plane, so the mean of 1/z is exact there.
    inv = np.where(drawn, 1.0 / z, 0.0)
    bg = blocks((drawn & ~obj).astype(np.float64))
    sel = np.where(mask[:, None, :, None], fg, bg)
    cnt = block_sum(sel)
    s_inv = block_sum(blocks(inv) * sel)
    zc = np.where(cnt > 0, cnt / np.where(s_inv > 0, s_inv, 1.0), 0.0)
    return rgb, zc, mask


def _wood_texture(path: str, size: int = 256) -> None:
    """A deterministic wood-grain texture for the table (PNG at ``path``)."""
    from PIL import Image
    from scipy import ndimage

    rng = np.random.default_rng(12345)
    yy, xx = np.mgrid[0:size, 0:size] / size
    warp = ndimage.gaussian_filter(rng.standard_normal((size, size)), 12, mode="wrap") * 40
    grain = 0.5 + 0.5 * np.sin(2 * np.pi * (xx * 14 + warp))
    fine = ndimage.gaussian_filter(rng.standard_normal((size, size)), (0.6, 6), mode="wrap")
    t = np.clip(0.65 * grain + 0.15 * fine / (np.abs(fine).max() + 1e-9) + 0.2, 0, 1)
    light, dark = np.array([0.78, 0.58, 0.38]), np.array([0.48, 0.30, 0.16])
    img = (dark + (light - dark) * t[..., None]) * 255
    Image.fromarray(np.clip(img, 0, 255).astype(np.uint8)).save(path)


def _plain_texture(path: str, size: int = 4) -> None:
    """A plain white texture (PNG at ``path``): a part then shows its ``rgba`` alone."""
    from PIL import Image

    Image.fromarray(np.full((size, size, 3), 255, np.uint8)).save(path)


class SceneRenderer:
    """One pybullet DIRECT connection that renders crops of a turntable scene.

    Args:
        supersample: render at this factor and box-filter RGB down (anti-aliasing).
        shadows: let TinyRenderer cast shadows.
    """

    def __init__(self, supersample: int = 2, shadows: bool = True) -> None:
        import pybullet as p

        if supersample < 1:
            raise ValueError(f"supersample must be >= 1, got {supersample}")
        self.p = p
        self.ss = int(supersample)
        self.shadows = bool(shadows)
        self.cid = p.connect(p.DIRECT)
        self._tmp = tempfile.mkdtemp(prefix="rgbdpose-tex-")
        self._wood = os.path.join(self._tmp, "wood.png")
        _wood_texture(self._wood)
        self._white = os.path.join(self._tmp, "white.png")  # replaces a mesh texture (Part.texture = False)
        _plain_texture(self._white)
        self.object_ids: list[int] = []
        self.spec: ObjectSpec | None = None
        self._silhouette = np.zeros((0, 3))  # the loaded object's silhouette bound (window.silhouette_points)

    def close(self) -> None:
        try:
            self.p.disconnect(physicsClientId=self.cid)
        except Exception:  # already gone
            pass
        import shutil

        shutil.rmtree(self._tmp, ignore_errors=True)

    # -- scene building ---------------------------------------------------------
    def _reset(self) -> None:
        self.p.resetSimulation(physicsClientId=self.cid)
        self.object_ids = []
        self.spec = None

    def _body(self, part: Part) -> int:
        p, cid = self.p, self.cid
        kw = dict(rgbaColor=list(part.rgba), specularColor=[0.3, 0.3, 0.3], physicsClientId=cid)
        if part.kind == "box":
            vs = p.createVisualShape(p.GEOM_BOX, halfExtents=list(part.dims), **kw)
        elif part.kind == "cylinder":
            vs = p.createVisualShape(p.GEOM_CYLINDER, radius=part.dims[0], length=part.dims[1], **kw)
        elif part.kind == "sphere":
            vs = p.createVisualShape(p.GEOM_SPHERE, radius=part.dims[0], **kw)
        elif part.kind == "mesh":
            import pybullet_data

            fn = os.path.join(pybullet_data.getDataPath(), part.mesh)
            vs = p.createVisualShape(p.GEOM_MESH, fileName=fn, meshScale=list(part.dims), **kw)
        else:
            raise ValueError(f"unknown part kind {part.kind!r}")
        bid = p.createMultiBody(baseMass=0, baseVisualShapeIndex=vs, physicsClientId=cid)
        if not part.texture:
            tex = p.loadTexture(self._white, physicsClientId=cid)
            p.changeVisualShape(bid, -1, textureUniqueId=tex, physicsClientId=cid)
        return bid

    def load_table(self) -> None:
        """Reset the scene to a wood-textured table and a grey turntable disk."""
        p, cid = self.p, self.cid
        self._reset()
        # Single quads (pybullet_data's plane.obj, UVs tiled 15×) rather than boxes:
        # TinyRenderer rasterises every face, and a box's hidden faces double the cost.
        import pybullet_data

        plane = os.path.join(pybullet_data.getDataPath(), "plane.obj")
        s = 2.0 / 15.0  # 4 m × 4 m table, one texture tile every 0.27 m
        vs = p.createVisualShape(p.GEOM_MESH, fileName=plane, meshScale=[s, s, 1], rgbaColor=[1, 1, 1, 1],
                                 specularColor=[0.1, 0.1, 0.1], physicsClientId=cid)
        table = p.createMultiBody(0, -1, vs, [0, 0, -0.008], physicsClientId=cid)
        tex = p.loadTexture(self._wood, physicsClientId=cid)
        p.changeVisualShape(table, -1, textureUniqueId=tex, physicsClientId=cid)
        # A pale back wall, so no ray leaves the scene at low elevations.
        vs = p.createVisualShape(p.GEOM_MESH, fileName=plane, meshScale=[0.1, 0.1, 1], rgbaColor=[0.82, 0.83, 0.80, 1],
                                 specularColor=[0, 0, 0], physicsClientId=cid)
        p.createMultiBody(0, -1, vs, [-1.6, 0, 1.0], p.getQuaternionFromEuler([0, math.pi / 2, 0]), physicsClientId=cid)
        vs = p.createVisualShape(p.GEOM_CYLINDER, radius=0.16, length=0.008, rgbaColor=[0.3, 0.3, 0.32, 1], physicsClientId=cid)
        p.createMultiBody(0, -1, vs, [0, 0, -0.004], physicsClientId=cid)

    def load_object(self, spec: ObjectSpec) -> None:
        """Table + turntable + the object's parts."""
        self.load_table()
        self.object_ids = [self._body(part) for part in spec.parts]
        self.spec = spec
        self._silhouette = np.concatenate([silhouette_points(part) for part in spec.parts])

    def add_part(self, part: Part) -> int:
        """Add a world-frame part (an occluder) to the scene; returns its body id."""
        p, cid = self.p, self.cid
        bid = self._body(part)
        p.resetBasePositionAndOrientation(bid, list(part.pos), p.getQuaternionFromEuler(part.euler), physicsClientId=cid)
        return bid

    def remove_body(self, bid: int) -> None:
        self.p.removeBody(bid, physicsClientId=self.cid)

    def set_yaw(self, yaw_deg: float) -> None:
        """Turn the object to world yaw ``yaw_deg`` about the turntable axis."""
        p, cid = self.p, self.cid
        q = p.getQuaternionFromEuler([0, 0, math.radians(yaw_deg)])
        for bid, part in zip(self.object_ids, self.spec.parts):
            pos, orn = p.multiplyTransforms([0, 0, 0], q, part.pos, p.getQuaternionFromEuler(part.euler))
            p.resetBasePositionAndOrientation(bid, pos, orn, physicsClientId=cid)

    # -- rendering ---------------------------------------------------------------
    def render_window(self, cam: Camera, x0: int, y0: int, w: int, h: int, light: dict | None = None):
        """Render the full-frame pixel window [x0, x0+w) × [y0, y0+h) (1-based) of ``cam``.

        Uses an off-centre frustum so only the window is rasterised.

        Returns:
            rgb float64 (h, w, 3) in [0, 1], z float64 (h, w) metres along the
            camera axis (0 where nothing was drawn), obj bool (h, w) object mask.
        """
        p, cid, ss = self.p, self.cid, self.ss
        n = cam.near
        # Crop pixel edges in continuous 1-based coordinates: [x0 - 0.5, x0 + w - 0.5).
        left = n * (x0 - 0.5 - cam.cx) / cam.f
        right = n * (x0 + w - 0.5 - cam.cx) / cam.f
        top = -n * (y0 - 0.5 - cam.cy) / cam.f
        bottom = -n * (y0 + h - 0.5 - cam.cy) / cam.f
        proj = p.computeProjectionMatrix(left, right, bottom, top, cam.near, cam.far, physicsClientId=cid)
        view = p.computeViewMatrix(list(cam.eye), list(cam.target), list(cam.up), physicsClientId=cid)
        light = light or {}
        _, _, rgba, zbuf, seg = p.getCameraImage(
            w * ss, h * ss, view, proj, renderer=p.ER_TINY_RENDERER, shadow=int(self.shadows),
            physicsClientId=cid, **light,
        )
        return resolve_samples(rgba, zbuf, seg, h, w, ss, self.object_ids, cam.near, cam.far)

    def render_crop(self, cam: Camera, yaw_world_deg: float, rng: np.random.Generator, *,
                    noise: SensorNoise, margin_frac: float = 0.08, margin_px: int = 4,
                    rgb_noise: float = 2.0, light_jitter: bool = True, flat: bool = False, occluders: Sequence[Part] = (),
                    coverage: tuple[float, float] = (0.0, 1.0),
                    rgb_model: Callable[[np.ndarray, tuple[int, int]], np.ndarray] | None = None,
                    window: str = "box") -> dict:
        """Render the loaded object at a world yaw and crop around its mask.

        The crop is always taken around the unoccluded object, so an occluder changes the
        pixels and the mask but never the crop or ``loc``. Each of ``occluders`` is tried
        in turn (rendered in the same window and light); the first that hides a fraction
        of the object's silhouette within ``coverage`` is kept, and if none does the frame
        stays unoccluded.

        Args:
            rgb_noise: std of the Gaussian noise added to the 8-bit colours (clean set).
            flat: ambient light alone (no diffuse, no specular term, no jitter): every surface
                shows its own colour, whatever its normal.
            occluders: candidate world-frame occluder parts, tried in order.
            coverage: (lo, hi) accepted hidden fraction.
            rgb_model: ``f(rgb float (H, W, 3) in [0, 1], loc) -> uint8 (H, W, 3)``, the
                colour camera; None = add ``rgb_noise`` and round (the clean set).
            window: the window rasterised, one of :data:`rgbdpose.data.window.RENDER_WINDOWS`
                (box: the projected bounding box, padded; crop: the crop's own window; full:
                the whole frame).

        Returns:
            dict with ``rgb`` uint8 (H, W, 3), ``depth`` uint16 (H, W) mm,
            ``mask`` uint8 (H, W) (255 = visible object), ``loc`` (x, y) 1-based top-left
            in the full frame, ``depth_clean`` float64 metres, ``coverage`` (the hidden
            fraction; 0 without an occluder).
        """
        if self.spec is None:
            raise RuntimeError("load_object() first")
        self.set_yaw(yaw_world_deg)
        light = _frame_light(rng, flat, light_jitter)
        win = window_for(window, cam, self.spec.corners, self._silhouette, yaw_world_deg, margin_frac, margin_px)
        rgb, z, mask = self.render_window(cam, *win, light)
        if not mask.any():
            raise RuntimeError(f"object {self.spec.category}_{self.spec.instance} is not visible")
        box = crop_box(mask, margin_frac, margin_px)
        if window == "crop" and not crop_fits(box, win, cam):  # the bound missed: the full frame is exact
            win = full_window(cam)
            rgb, z, mask = self.render_window(cam, *win, light)
            box = crop_box(mask, margin_frac, margin_px)
        r0, r1, c0, c1 = max(0, box[0]), min(mask.shape[0], box[1]), max(0, box[2]), min(mask.shape[1], box[3])
        x0, y0 = win[0], win[1]
        hidden = 0.0
        for part in occluders:
            bid = self.add_part(part)
            try:
                rgb_o, z_o, mask_o = self.render_window(cam, *win, light)
            finally:
                self.remove_body(bid)
            frac = 1.0 - mask_o[r0:r1, c0:c1].sum() / mask[r0:r1, c0:c1].sum()
            if coverage[0] <= frac <= coverage[1]:
                rgb, z, mask, hidden = rgb_o, z_o, mask_o, float(frac)
                break
        rgb, z, mask = rgb[r0:r1, c0:c1], z[r0:r1, c0:c1], mask[r0:r1, c0:c1]
        loc = (int(x0 + c0), int(y0 + r0))
        depth = apply_sensor_model(z, noise, rng)
        if rgb_model is None:
            rgb8 = rgb * 255.0 + rgb_noise * rng.standard_normal(rgb.shape)
            rgb8 = np.clip(np.round(rgb8), 0, 255).astype(np.uint8)
        else:
            rgb8 = rgb_model(rgb, loc)
        return dict(rgb=rgb8, depth=depth, mask=(mask * 255).astype(np.uint8), loc=loc, depth_clean=z,
                    coverage=hidden)


def _frame_light(rng: np.random.Generator, flat: bool, jitter: bool) -> dict:
    """A frame's light: ambient alone (``flat``), or from the camera's side with direction and
    intensity drawn from ``rng`` (``jitter``), or fixed."""
    if flat:
        return dict(lightDirection=[0.0, 0.0, 1.0], lightColor=[1, 1, 1], lightDistance=2.0,
                    lightAmbientCoeff=1.0, lightDiffuseCoeff=0.0, lightSpecularCoeff=0.0)
    if jitter:
        az = math.radians(rng.uniform(-70, 70))
        el = math.radians(rng.uniform(30, 75))
        gain = rng.uniform(0.8, 1.1)
        return dict(
            lightDirection=[math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)],
            lightColor=[gain, gain, gain * rng.uniform(0.9, 1.0)],
            lightDistance=2.0,
            lightAmbientCoeff=float(rng.uniform(0.35, 0.55)),
            lightDiffuseCoeff=float(rng.uniform(0.45, 0.65)),
            lightSpecularCoeff=float(rng.uniform(0.02, 0.12)),
        )
    return dict(lightDirection=[0.6, 0.3, 0.75], lightColor=[1, 1, 1], lightDistance=2.0,
                lightAmbientCoeff=0.45, lightDiffuseCoeff=0.55, lightSpecularCoeff=0.05)


def render_plane_depth(distance_m: float, size: tuple[int, int] = (64, 64), noise: SensorNoise = SensorNoise(),
                       seed: int = 0, supersample: int = 2, renderer: SceneRenderer | None = None):
    """Render a fronto-parallel plane at ``distance_m`` through the full sensor model.

    The camera looks straight down at the table top from ``distance_m`` above it,
    so the true depth along the camera axis is ``distance_m`` at every pixel (the
    ray length is not: it grows off-centre). The window is centred on the
    principal point.

    Args:
        distance_m: plane distance in metres.
        size: (H, W) of the window.
        noise: sensor parameters.
        seed: noise seed.
        supersample: render supersampling factor.
        renderer: an existing renderer to reuse (it is reset to the table scene).

    Returns:
        (depth_mm uint16 (H, W), depth_clean float64 (H, W) metres).
    """
    own = renderer is None
    r = renderer or SceneRenderer(supersample=supersample, shadows=False)
    try:
        r.load_table()
        h, w = size
        # Table top is at z = -0.008 (under the turntable disk, which is off-window
        # only for narrow views), so aim at a table region away from the disk.
        plane_z = -0.008
        centre = (0.9, 0.9)
        cam = Camera(eye=(centre[0], centre[1], plane_z + distance_m), target=(centre[0], centre[1], plane_z),
                     up=(0.0, 1.0, 0.0), near=0.05, far=max(4.0, 2 * distance_m))
        x0 = int(round(cam.cx - w / 2 + 0.5))
        y0 = int(round(cam.cy - h / 2 + 0.5))
        _, z, _ = r.render_window(cam, x0, y0, w, h)
        depth = apply_sensor_model(z, noise, np.random.default_rng(seed))
        return depth, z
    finally:
        if own:
            r.close()
