"""The objects of the turntable set: their parts, categories and seeded per-instance shapes.

An object is a handful of rigid parts (boxes, cylinders, spheres, pybullet_data meshes) posed in
the object frame: z up, base at z = 0, centred in x/y. :func:`make_instance` draws the shape,
colours and reference yaw of one instance from (seed, category, instance), so the same seed
always gives the same object. Numpy only; the renderer is :mod:`rgbdpose.data.scene`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import zlib
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Part", "ObjectSpec", "CATEGORY_SYMMETRY", "DEFAULT_CATEGORIES", "STRIPED_CATEGORIES", "PALETTE", "make_instance", "to_rgba",
           "make_textureless"]

# Category -> n-fold rotational symmetry about the vertical axis (1 none, 0 continuous).
CATEGORY_SYMMETRY: dict[str, int] = {
    "ball": 0,
    "food_box": 2,
    "coffee_mug": 1,
    "cup": 1,
    "duck": 1,
    "teddy_bear": 1,
    "bunny": 1,
    "flashlight": 1,
    "toy_truck": 1,
    "stapler": 1,
    "water_bottle": 1,
    # The texture-only control set (data.turntable.variant=texture-only): solids of revolution whose
    # yaw only their painted stripes tell (symmetry 1: the stripes break the shape's symmetry).
    "striped_bottle": 1,
    "striped_can": 1,
    "striped_drum": 1,
    "striped_tower": 1,
}
#: The embedded set's categories (the striped control objects are rendered only by their variant).
DEFAULT_CATEGORIES: tuple[str, ...] = ("ball", "bunny", "coffee_mug", "cup", "duck", "flashlight", "food_box",
                                       "stapler", "teddy_bear", "toy_truck", "water_bottle")
#: The texture-only control set's categories.
STRIPED_CATEGORIES: tuple[str, ...] = ("striped_bottle", "striped_can", "striped_drum", "striped_tower")

#: Colours of objects and occluders; each instance draws its own order of them.
PALETTE = np.array(
    [
        (0.85, 0.15, 0.12), (0.12, 0.45, 0.85), (0.15, 0.70, 0.25), (0.95, 0.75, 0.10),
        (0.60, 0.20, 0.70), (0.95, 0.45, 0.10), (0.10, 0.70, 0.70), (0.90, 0.35, 0.60),
        (0.35, 0.25, 0.15), (0.92, 0.92, 0.88), (0.15, 0.15, 0.18), (0.55, 0.75, 0.20),
    ]
)


@dataclass(frozen=True)
class Part:
    """One rigid visual piece of an object, posed in the object frame.

    Attributes:
        kind: "box" | "cylinder" | "sphere" | "mesh".
        dims: box half-extents (3,), cylinder (radius, length) along its local z,
            sphere (radius,), mesh: the scale (3,).
        pos: position in the object frame (m).
        euler: roll, pitch, yaw (rad) of the part in the object frame.
        rgba: colour (multiplies the mesh texture, if any).
        mesh: mesh path relative to ``pybullet_data.getDataPath()``.
        texture: False = a mesh's own texture (the duck's) is replaced by plain white, so
            the part has the uniform colour ``rgba`` (the "hard" set's textureless objects).
    """

    kind: str
    dims: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    euler: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rgba: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    mesh: str | None = None
    texture: bool = True


@dataclass(frozen=True)
class ObjectSpec:
    """One object instance: its parts, symmetry and reference yaw."""

    category: str
    instance: int
    parts: tuple[Part, ...]
    symmetry: int
    ref_yaw_deg: float
    corners: np.ndarray = field(repr=False, compare=False)  # (8, 3) object-frame AABB


def _rot(euler) -> np.ndarray:
    """Rotation matrix of pybullet's euler convention (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    r, p_, y = euler
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p_), math.sin(p_), math.cos(y), math.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


_MESH_CACHE: dict[str, np.ndarray] = {}


def _mesh_vertices(rel: str) -> np.ndarray:
    if rel not in _MESH_CACHE:
        import pybullet_data

        path = os.path.join(pybullet_data.getDataPath(), rel)
        with open(path) as fh:
            v = [list(map(float, ln.split()[1:4])) for ln in fh if ln.startswith("v ")]
        _MESH_CACHE[rel] = np.asarray(v, dtype=np.float64)
    return _MESH_CACHE[rel]


def part_points(part: Part) -> np.ndarray:
    """Points whose hull bounds the part, in the object frame."""
    if part.kind == "mesh":
        local = _mesh_vertices(part.mesh) * np.asarray(part.dims)
    else:
        if part.kind == "box":
            hx, hy, hz = part.dims
        elif part.kind == "cylinder":
            hx = hy = part.dims[0]
            hz = part.dims[1] / 2
        elif part.kind == "sphere":
            hx = hy = hz = part.dims[0]
        else:
            raise ValueError(f"unknown part kind {part.kind!r}")
        local = np.array([[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return local @ _rot(part.euler).T + np.asarray(part.pos)


def _mesh_part(rel: str, euler, height: float, aspect: float, rgba) -> Part:
    """A mesh scaled to ``height`` (m), stretched by ``aspect`` in object x, base at z=0."""
    v = _mesh_vertices(rel)
    rv = v @ _rot(euler).T
    s = height / (rv[:, 2].max() - rv[:, 2].min())
    # Scale is applied in the mesh frame before rotation: find which mesh axis maps to object x.
    scale = np.full(3, s)
    xaxis = int(np.argmax(np.abs(_rot(euler)[0])))
    scale[xaxis] *= aspect
    pts = (v * scale) @ _rot(euler).T
    lo, hi = pts.min(0), pts.max(0)
    pos = (-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2])
    return Part("mesh", tuple(scale), pos, tuple(euler), tuple(rgba), rel)


def to_rgba(rgb, a: float = 1.0) -> tuple[float, float, float, float]:
    """An (r, g, b) colour as a pybullet rgba tuple of floats."""
    return (float(rgb[0]), float(rgb[1]), float(rgb[2]), a)


# -- one builder per category: (rng, three palette colours) -> parts --------------------
# Each draws its dimensions from ``rng`` after :func:`_build` has drawn the palette order.
_HALF = math.pi / 2
Colour = np.ndarray  # an (r, g, b) row of PALETTE


def _ball(rng: np.random.Generator, a: Colour, b: Colour, c: Colour) -> list[Part]:
    r = rng.uniform(0.045, 0.075)
    return [Part("sphere", (r,), (0, 0, r), rgba=to_rgba(a))]


def _food_box(rng: np.random.Generator, a: Colour, b: Colour, c: Colour) -> list[Part]:
    u = rng.uniform
    lx = u(0.10, 0.18)
    ly = lx * u(0.35, 0.6)
    lz = u(0.12, 0.22)
    t = 0.002  # equal labels on the two large faces keep the 2-fold symmetry
    return [
        Part("box", (lx / 2, ly / 2, lz / 2), (0, 0, lz / 2), rgba=to_rgba(a)),
        Part("box", (lx * 0.35, t, lz * 0.3), (0, ly / 2 + t, lz * 0.55), rgba=to_rgba(b)),
        Part("box", (lx * 0.35, t, lz * 0.3), (0, -ly / 2 - t, lz * 0.55), rgba=to_rgba(b)),
    ]


def _coffee_mug(rng: np.random.Generator, a: Colour, b: Colour, c: Colour) -> list[Part]:
    u, half = rng.uniform, _HALF
    r, h = u(0.035, 0.05), u(0.08, 0.11)
    hw = 0.006
    reach = u(0.022, 0.032)
    dark = a * 0.7
    return [
        Part("cylinder", (r, h), (0, 0, h / 2), rgba=to_rgba(a)),
        Part("cylinder", (r * 0.85, 0.004), (0, 0, h + 0.0005), rgba=to_rgba(a * 0.35)),  # coffee inside
        Part("box", (reach / 2, hw, hw), (r + reach / 2 - 0.003, 0, h * 0.8), rgba=to_rgba(dark)),
        Part("box", (reach / 2, hw, hw), (r + reach / 2 - 0.003, 0, h * 0.25), rgba=to_rgba(dark)),
        Part("box", (hw, hw, h * 0.3), (r + reach - hw, 0, h * 0.525), rgba=to_rgba(dark)),
        Part("box", (0.002, r * 0.5, h * 0.22), (0, r, h * 0.55), (0, 0, half), rgba=to_rgba(b)),  # logo at +y
    ]


def _cup(rng: np.random.Generator, a: Colour, b: Colour, c: Colour) -> list[Part]:
    u = rng.uniform
    return [_mesh_part("objects/mug.obj", (0, 0, 0), u(0.09, 0.13), u(0.85, 1.15), to_rgba(a))]


def _duck(rng: np.random.Generator, a: Colour, b: Colour, c: Colour) -> list[Part]:
    u = rng.uniform
    tint = [(1, 1, 1), (1.0, 0.75, 0.55), (0.7, 1.0, 0.7), (0.75, 0.85, 1.0)][int(rng.integers(4))]
    return [_mesh_part("duck.obj", (_HALF, 0, 0), u(0.10, 0.15), u(0.85, 1.2), to_rgba(tint))]


def _teddy_bear(rng: np.random.Generator, a: Colour, b: Colour, c: Colour) -> list[Part]:
    u = rng.uniform
    tint = [(0.6, 0.4, 0.2), (0.85, 0.7, 0.5), (0.9, 0.9, 0.9), (0.95, 0.6, 0.7)][int(rng.integers(4))]
    return [_mesh_part("teddy2_VHACD_CHs.obj", (_HALF, 0, 0), u(0.12, 0.18), u(0.85, 1.15), to_rgba(tint))]


def _bunny(rng: np.random.Generator, a: Colour, b: Colour, c: Colour) -> list[Part]:
    u = rng.uniform
    return [_mesh_part("bunny.obj", (_HALF, 0, 0), u(0.09, 0.14), u(0.85, 1.15), to_rgba(a))]


def _flashlight(rng: np.random.Generator, a: Colour, b: Colour, c: Colour) -> list[Part]:
    u, half = rng.uniform, _HALF
    r, ln = u(0.017, 0.024), u(0.13, 0.19)
    hl = 0.035
    return [
        Part("cylinder", (r, ln), (-hl / 2, 0, r * 1.5), (0, half, 0), rgba=to_rgba(a)),
        Part("cylinder", (r * 1.5, hl), (ln / 2, 0, r * 1.5), (0, half, 0), rgba=to_rgba(b)),
        Part("cylinder", (r * 1.2, 0.003), (ln / 2 + hl / 2 + 0.001, 0, r * 1.5), (0, half, 0), rgba=(1, 1, 0.8, 1)),
        Part("box", (0.008, 0.005, 0.004), (ln * 0.2, 0, r * 2.5 + 0.003), rgba=to_rgba(c)),
    ]


def _toy_truck(rng: np.random.Generator, a: Colour, b: Colour, c: Colour) -> list[Part]:
    u, half = rng.uniform, _HALF
    ln = u(0.12, 0.18)
    w, hb = ln * u(0.4, 0.55), ln * u(0.28, 0.4)
    wr = ln * 0.12
    parts = [
        Part("box", (ln * 0.33, w / 2, hb / 2), (-ln * 0.17, 0, wr + hb / 2), rgba=to_rgba(a)),
        Part("box", (ln * 0.15, w / 2, hb * 0.75), (ln * 0.33, 0, wr + hb * 0.75), rgba=to_rgba(b)),
        Part("box", (0.002, w * 0.4, hb * 0.25), (ln * 0.48 + 0.002, 0, wr + hb * 1.1), rgba=(0.7, 0.85, 1, 1)),
    ]
    for x in (-ln * 0.3, ln * 0.3):
        for y in (-w / 2, w / 2):
            parts.append(Part("cylinder", (wr, 0.015), (x, y, wr), (half, 0, 0), rgba=(0.08, 0.08, 0.08, 1)))
    return parts


def _stapler(rng: np.random.Generator, a: Colour, b: Colour, c: Colour) -> list[Part]:
    u, half = rng.uniform, _HALF
    ln = u(0.12, 0.17)
    w = ln * u(0.22, 0.3)
    hb, ha = ln * 0.08, ln * u(0.1, 0.14)
    return [
        Part("box", (ln / 2, w / 2, hb / 2), (0, 0, hb / 2), rgba=(0.12, 0.12, 0.14, 1)),
        Part("box", (ln * 0.44, w * 0.45, ha / 2), (-ln * 0.06, 0, hb + ha / 2 + 0.004), rgba=to_rgba(a)),
        Part("cylinder", (ha * 0.7, w), (-ln / 2, 0, hb + ha * 0.5), (half, 0, 0), rgba=to_rgba(b)),
        Part("box", (ln * 0.05, w * 0.46, ha * 0.3), (ln * 0.35, 0, hb + ha + 0.004), rgba=(0.75, 0.75, 0.78, 1)),
    ]


def _water_bottle(rng: np.random.Generator, a: Colour, b: Colour, c: Colour) -> list[Part]:
    u, half = rng.uniform, _HALF
    r, h = u(0.028, 0.038), u(0.16, 0.22)
    return [
        Part("cylinder", (r, h), (0, 0, h / 2), rgba=to_rgba(a * 0.6 + 0.4)),
        Part("cylinder", (r * 0.45, 0.03), (0, 0, h + 0.015), rgba=to_rgba(a * 0.6 + 0.4)),
        Part("cylinder", (r * 0.5, 0.018), (0, 0, h + 0.039), rgba=to_rgba(b)),
        Part("box", (0.002, r * 0.75, h * 0.22), (r, 0, h * 0.45), rgba=to_rgba(c)),  # label at +x
        Part("box", (0.002, r * 0.3, h * 0.08), (0, -r, h * 0.7), (0, 0, half), rgba=to_rgba(b)),  # sticker at -y
    ]


# -- the texture-only control objects: coaxial cylinders with thin vertical stripes ------------
#: Radial half-thickness of a stripe (m). With its half-width of at most 8 mm on a radius of at
#: least 2.8 cm, a stripe stands at most 2·0.2 + 8²/(2·28) = 1.5 mm off the surface: under one
#: disparity step of the depth sensor at 0.9 m (z²/(f·b)/8 ≈ 2.4 mm), so depth hardly sees it.
STRIPE_HALF_THICKNESS = 0.0002


def _stripes(rng: np.random.Generator, r: float, z0: float, h: float, colours) -> list[Part]:
    """Three vertical stripes on a cylinder of radius ``r`` spanning z in [z0, z0 + h], at
    azimuths 0°, U(80°, 140°) and U(190°, 260°), each its own colour, width and height: an
    arrangement with no rotational symmetry, so the colour image tells the yaw."""
    t = STRIPE_HALF_THICKNESS
    az = (0.0, rng.uniform(80, 140), rng.uniform(190, 260))
    parts = []
    for a, col in zip(az, colours):
        w, frac = rng.uniform(0.005, 0.008), rng.uniform(0.45, 0.9)
        phi = math.radians(a)
        zc = z0 + h * rng.uniform(frac / 2, 1 - frac / 2)
        parts.append(Part("box", (t, w, h * frac / 2), ((r + t) * math.cos(phi), (r + t) * math.sin(phi), zc),
                          (0, 0, phi), rgba=to_rgba(col)))
    return parts


def _striped_can(rng: np.random.Generator, a: Colour, b: Colour, c: Colour) -> list[Part]:
    r, h = rng.uniform(0.035, 0.05), rng.uniform(0.09, 0.13)
    return [Part("cylinder", (r, h), (0, 0, h / 2), rgba=to_rgba(a)), *_stripes(rng, r, 0.0, h, (b, c, 1 - a))]


def _striped_drum(rng: np.random.Generator, a: Colour, b: Colour, c: Colour) -> list[Part]:
    r, h = rng.uniform(0.055, 0.075), rng.uniform(0.05, 0.08)
    return [Part("cylinder", (r, h), (0, 0, h / 2), rgba=to_rgba(a)), *_stripes(rng, r, 0.0, h, (b, c, 1 - a))]


def _striped_bottle(rng: np.random.Generator, a: Colour, b: Colour, c: Colour) -> list[Part]:
    r, h = rng.uniform(0.028, 0.038), rng.uniform(0.14, 0.2)
    neck = rng.uniform(0.03, 0.05)
    return [Part("cylinder", (r, h), (0, 0, h / 2), rgba=to_rgba(a)),
            Part("cylinder", (r * 0.45, neck), (0, 0, h + neck / 2), rgba=to_rgba(a)),
            *_stripes(rng, r, 0.0, h, (b, c, 1 - a))]


def _striped_tower(rng: np.random.Generator, a: Colour, b: Colour, c: Colour) -> list[Part]:
    r0, h0 = rng.uniform(0.045, 0.06), rng.uniform(0.05, 0.07)
    r1, h1 = r0 * rng.uniform(0.55, 0.75), rng.uniform(0.05, 0.08)
    return [Part("cylinder", (r0, h0), (0, 0, h0 / 2), rgba=to_rgba(a)),
            Part("cylinder", (r1, h1), (0, 0, h0 + h1 / 2), rgba=to_rgba(b)),
            *_stripes(rng, r0, 0.0, h0, (b, c, 1 - a))]


_BUILDERS = {
    "ball": _ball, "food_box": _food_box, "coffee_mug": _coffee_mug, "cup": _cup, "duck": _duck,
    "teddy_bear": _teddy_bear, "bunny": _bunny, "flashlight": _flashlight, "toy_truck": _toy_truck,
    "stapler": _stapler, "water_bottle": _water_bottle,
    "striped_bottle": _striped_bottle, "striped_can": _striped_can, "striped_drum": _striped_drum,
    "striped_tower": _striped_tower,
}


def _build(category: str, rng: np.random.Generator) -> list[Part]:
    """The parts of one instance: a palette order, then the category's own draws."""
    cols = PALETTE[rng.permutation(len(PALETTE))]
    builder = _BUILDERS.get(category)
    if builder is None:
        raise ValueError(f"unknown category {category!r}; expected one of {sorted(CATEGORY_SYMMETRY)}")
    return builder(rng, cols[0], cols[1], cols[2])


def _key(name: str) -> int:
    return zlib.crc32(name.encode("utf8"))


def make_textureless(spec: ObjectSpec) -> ObjectSpec:
    """The same object in one uniform colour: every part takes the colour of the part with the
    largest bounding box (the body), and mesh textures are switched off. Shapes, symmetry and
    reference yaw are unchanged, so the textureless set has the same instances and labels.

    Labels, logos, stickers, wheels and handles in a second colour disappear with it: the
    yaw of such an object is then told by its geometry (and shading) alone.
    """
    vol = [float(np.prod(np.ptp(part_points(p_), axis=0))) for p_ in spec.parts]
    rgba = spec.parts[int(np.argmax(vol))].rgba
    parts = tuple(dataclasses.replace(p_, rgba=rgba, texture=False) for p_ in spec.parts)
    return dataclasses.replace(spec, parts=parts)


def make_instance(category: str, instance: int, seed: int, textureless: bool = False) -> ObjectSpec:
    """The deterministic description of instance ``instance`` (1-based) of ``category``.

    ``textureless``: the same instance in one uniform colour (:func:`make_textureless`).
    """
    if category not in CATEGORY_SYMMETRY:
        raise ValueError(f"unknown category {category!r}; expected one of {sorted(CATEGORY_SYMMETRY)}")
    rng = np.random.default_rng([seed, _key(category), instance])
    parts = tuple(_build(category, rng))
    ref = float(rng.uniform(0, 360))
    pts = np.concatenate([part_points(p_) for p_ in parts])
    lo, hi = pts.min(0), pts.max(0)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    spec = ObjectSpec(category, instance, parts, CATEGORY_SYMMETRY[category], ref, corners)
    return make_textureless(spec) if textureless else spec
