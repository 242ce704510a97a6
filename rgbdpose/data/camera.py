"""The turntable camera: a pinhole model with the virtual Kinect's intrinsics, and its placement.

Pixel coordinates are 1-based as in Bo's ``depthtocloud.m``: a point (X, Y, Z) in the camera
frame (x right, y down, z forward) lands on u = f·X/Z + cx, v = f·Y/Z + cy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

__all__ = ["Camera", "camera_for"]




@dataclass(frozen=True)
class Camera:
    """A pinhole camera: eye and target in world coordinates, intrinsics in pixels.

    ``R`` (3, 3) and ``t`` (3,) map world to camera (x right, y down, z forward):
    X_cam = R @ X_world + t.
    """

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    #: The virtual Kinect's intrinsics (640x480, f = 570.3 px): the one place they are written;
    #: the depth sensor model and the turntable settings take their defaults from here.
    f: float = 570.3
    cx: float = 320.0
    cy: float = 240.0
    width: int = 640
    height: int = 480
    near: float = 0.1
    far: float = 4.0

    # R and t are computed once per camera (a frame projects through them several times) and
    # handed out read-only, since every caller shares the one array.
    @cached_property
    def R(self) -> np.ndarray:
        fwd = np.subtract(self.target, self.eye).astype(np.float64)
        fwd /= np.linalg.norm(fwd)
        right = np.cross(fwd, self.up)
        right /= np.linalg.norm(right)
        down = np.cross(fwd, right)
        r = np.stack([right, down, fwd])
        r.setflags(write=False)
        return r

    @cached_property
    def t(self) -> np.ndarray:
        t = -self.R @ np.asarray(self.eye, dtype=np.float64)
        t.setflags(write=False)
        return t

    def project(self, pts: np.ndarray) -> np.ndarray:
        """(N, 3) world points -> (N, 2) 1-based full-frame pixel coordinates (u, v)."""
        pc = pts @ self.R.T + self.t
        return np.stack([self.f * pc[:, 0] / pc[:, 2] + self.cx, self.f * pc[:, 1] / pc[:, 2] + self.cy], 1)


def camera_for(elevation_deg: float, distance_m: float, target_z: float = 0.06, **intrinsics) -> Camera:
    """The turntable camera at ``elevation_deg`` and ``distance_m`` from the target, on the +x side."""
    e = math.radians(elevation_deg)
    eye = (distance_m * math.cos(e), 0.0, target_z + distance_m * math.sin(e))
    return Camera(eye=eye, target=(0.0, 0.0, target_z), **intrinsics)
