"""Partial occluders of the degraded ("kinect") set: their settings and per-frame candidates.

An occluder is a box or an upright cylinder standing on the table between the camera and the
object, sized from the object so that it hides part of it; the renderer
(:meth:`rgbdpose.data.scene.SceneRenderer.render_crop`) keeps the first candidate whose hidden
fraction is within bounds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .camera import Camera
from .objects import PALETTE, ObjectSpec, Part, to_rgba

__all__ = ["Occluders", "occluder_candidates"]


@dataclass(frozen=True)
class Occluders:
    """Partial occluders: boxes and upright cylinders standing between the camera and the object.

    They are scene geometry, so they appear in the colour image and in the depth map alike
    (and are not part of the object mask). [recon] The RGB-D Object set itself has none; they
    stand in for the clutter of a real table top (its RGB-D Scenes recordings), sized from the
    object so that they hide part of it, never all of it.

    Attributes:
        prob: fraction of frames that get an occluder.
        coverage_min, coverage_max: bounds on the hidden fraction of the object's silhouette
            in the crop; a candidate outside them is rejected and the next one tried.
        tries: candidates per frame; if none fits, the frame stays unoccluded.
        cover_frac: (lo, hi) the occluder is just tall enough to hide the object's axis up to
            this fraction of the object's height, seen from the camera (so a higher camera
            gets a taller occluder).
        width_frac: (lo, hi) occluder width as a fraction of the object's bounding diameter.
        gap_m: (lo, hi) gap between the object's bounding circle and the occluder (m).
        lateral_frac: the occluder's centre is offset sideways by up to this fraction of the
            object's bounding radius.
        depth_m: (lo, hi) half-depth of a box along the line of sight (m); a cylinder's is its radius.
        cylinder_prob: fraction of candidates that are upright cylinders (the rest are boxes).
        yaw_jitter_deg: a box faces the camera up to this many degrees off.
    """

    prob: float = 0.3
    coverage_min: float = 0.1
    coverage_max: float = 0.4
    tries: int = 4
    cover_frac: tuple[float, float] = (0.3, 0.8)
    width_frac: tuple[float, float] = (0.3, 0.8)
    gap_m: tuple[float, float] = (0.01, 0.05)
    lateral_frac: float = 0.8
    depth_m: tuple[float, float] = (0.01, 0.03)
    cylinder_prob: float = 0.5
    yaw_jitter_deg: float = 30.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.prob <= 1.0:
            raise ValueError(f"occluders.prob must be in [0, 1], got {self.prob}")
        if not 0.0 <= self.coverage_min <= self.coverage_max < 1.0:
            raise ValueError(f"occluders need 0 <= coverage_min <= coverage_max < 1, got "
                             f"{self.coverage_min}, {self.coverage_max}")
        if self.tries < 1:
            raise ValueError(f"occluders.tries must be >= 1, got {self.tries}")
        if not 0.0 <= self.cylinder_prob <= 1.0:
            raise ValueError(f"occluders.cylinder_prob must be in [0, 1], got {self.cylinder_prob}")
        for name in ("cover_frac", "width_frac", "gap_m", "depth_m"):
            lo, hi = getattr(self, name)
            if not 0.0 <= lo <= hi:
                raise ValueError(f"occluders.{name} must be (lo, hi) with 0 <= lo <= hi, got {(lo, hi)}")


def occluder_candidates(spec: ObjectSpec, cam: Camera, occ: Occluders, rng: np.random.Generator) -> list[Part]:
    """Up to ``occ.tries`` occluders (world-frame parts) for one frame, or none (probability 1 − prob).

    Each stands on the table in front of the object's bounding circle, on the camera's side,
    from below the turntable top (z = −8 mm) to its height, so it never floats. Its height
    puts its top edge on the line of sight from the camera to the object's axis at
    ``cover_frac`` of the object's height.
    """
    if rng.random() >= occ.prob:
        return []
    radius = float(np.linalg.norm(spec.corners[:, :2], axis=1).max())
    height = float(spec.corners[:, 2].max())
    to_cam = np.array([cam.eye[0] - cam.target[0], cam.eye[1] - cam.target[1]])
    eye_dist = float(np.linalg.norm(to_cam))
    to_cam /= eye_dist
    side = np.array([-to_cam[1], to_cam[0]])
    base = -0.008
    parts = []
    for _ in range(occ.tries):
        t = height * rng.uniform(*occ.cover_frac)
        half_w = radius * rng.uniform(*occ.width_frac)
        half_d = rng.uniform(*occ.depth_m)
        cylinder = rng.random() < occ.cylinder_prob
        if cylinder:
            half_d = half_w
        dist = radius + rng.uniform(*occ.gap_m) + half_d
        # the near face (dist − half_d from the axis) carries the line of sight over the top
        h = t + (dist - half_d) * (cam.eye[2] - t) / eye_dist
        xy = dist * to_cam + radius * occ.lateral_frac * rng.uniform(-1, 1) * side
        rgba = to_rgba(PALETTE[int(rng.integers(len(PALETTE)))])
        zc = (base + h) / 2
        if cylinder:
            parts.append(Part("cylinder", (half_w, h - base), (float(xy[0]), float(xy[1]), zc), rgba=rgba))
        else:
            yaw = math.atan2(to_cam[1], to_cam[0]) + math.radians(rng.uniform(-occ.yaw_jitter_deg, occ.yaw_jitter_deg))
            parts.append(Part("box", (half_d, half_w, (h - base) / 2), (float(xy[0]), float(xy[1]), zc),
                              (0.0, 0.0, yaw), rgba=rgba))
    return parts
