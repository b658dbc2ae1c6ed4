"""A small analytic depth camera for the perception tests: floor, people as upright cylinders,
the robot as spheres strung along its capsules (inside the capsules, so self-filtered).

Rays of a pinhole camera (optical frame: z forward, x right, y down) are intersected exactly
with each primitive; the nearest hit per pixel is the returned point, in the sensor frame.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from numpy.typing import NDArray

from svcctl.core.robot.body import Capsules

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Camera:
    width: int = 512
    height: int = 424
    fov_h_deg: float = 70.6
    fov_v_deg: float = 60.0
    position: tuple[float, float, float] = (2.4, 0.3, 1.4)
    target: tuple[float, float, float] = (0.3, 0.0, 0.5)

    def base_T_sensor(self) -> FloatArray:
        p = np.array(self.position)
        f = np.array(self.target) - p
        f /= np.linalg.norm(f)
        right = np.cross(f, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        down = np.cross(f, right)
        T = np.eye(4)
        T[:3, :3] = np.stack([right, down, f], axis=1)
        T[:3, 3] = p
        return T

    def rays(self) -> FloatArray:
        """Unit ray directions in the sensor frame, (H, W, 3)."""
        fx = (self.width / 2) / math.tan(math.radians(self.fov_h_deg) / 2)
        fy = (self.height / 2) / math.tan(math.radians(self.fov_v_deg) / 2)
        u, v = np.meshgrid(np.arange(self.width) + 0.5, np.arange(self.height) + 0.5)
        d = np.stack([(u - self.width / 2) / fx, (v - self.height / 2) / fy, np.ones_like(u)], -1)
        out: FloatArray = d / np.linalg.norm(d, axis=-1, keepdims=True)
        return out


def _hit_floor(o: FloatArray, d: FloatArray, z: float) -> FloatArray:
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (z - o[2]) / d[..., 2]
    return np.where(t > 0, t, np.inf)


def _hit_cylinder(
    o: FloatArray, d: FloatArray, c: FloatArray, r: float, z0: float, z1: float
) -> FloatArray:
    """Upright cylinder (side only), axis through c (x, y), z in [z0, z1]."""
    ox, oy = o[0] - c[0], o[1] - c[1]
    a = d[..., 0] ** 2 + d[..., 1] ** 2
    b = 2 * (ox * d[..., 0] + oy * d[..., 1])
    cc = ox * ox + oy * oy - r * r
    disc = b * b - 4 * a * cc
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(disc)) / (2 * a)
    z = o[2] + t * d[..., 2]
    ok = (disc >= 0) & (t > 0) & (z >= z0) & (z <= z1)
    return np.where(ok, t, np.inf)


def _hit_sphere(o: FloatArray, d: FloatArray, c: FloatArray, r: float) -> FloatArray:
    oc = o - c
    b = d @ oc
    cc = oc @ oc - r * r
    disc = b * b - cc
    with np.errstate(invalid="ignore"):
        t = -b - np.sqrt(disc)
    return np.where((disc >= 0) & (t > 0), t, np.inf)


Cylinder = tuple[tuple[float, float], float, float, float]  # (x, y), radius, z0, z1 [m]


def person(x: float, y: float) -> list[Cylinder]:
    """A standing person, 1.75 m, as upright cylinders: legs, torso, arms, head [m]."""
    return [
        ((x - 0.05, y - 0.1), 0.07, 0.0, 0.85),
        ((x + 0.05, y + 0.1), 0.07, 0.0, 0.85),
        ((x, y), 0.17, 0.85, 1.5),
        ((x + 0.02, y - 0.24), 0.05, 0.8, 1.45),
        ((x - 0.02, y + 0.24), 0.05, 0.8, 1.45),
        ((x, y), 0.1, 1.5, 1.75),
    ]


def render(
    cam: Camera,
    cylinders: list[Cylinder],
    capsules: Capsules | None,
    floor_z: float = 0.0,
    nan_fraction: float = 0.0,
    noise_std_m: float = 0.0,
    seed: int = 0,
) -> FloatArray:
    """Organized cloud (H, W, 3) float64 in the sensor frame; misses are NaN.

    cylinders: upright cylinders in the base frame (see :func:`person`); depth noise is
    Gaussian along the ray [m]; a random ``nan_fraction`` of the pixels is dropped (NaN).
    """
    T = cam.base_T_sensor()
    R, o = T[:3, :3], T[:3, 3]
    d_s = cam.rays()
    d = d_s @ R.T  # base-frame directions
    t = _hit_floor(o, d, floor_z)
    for (x, y), r, z0, z1 in cylinders:
        t = np.minimum(t, _hit_cylinder(o, d, np.array([x, y]), r, z0, z1))
    if capsules is not None:
        for a, b, r in zip(capsules.a, capsules.b, capsules.radius, strict=True):
            n = max(2, math.ceil(np.linalg.norm(b - a) / (0.3 * r)) + 1)
            for s in np.linspace(0.0, 1.0, n):
                t = np.minimum(t, _hit_sphere(o, d, a + s * (b - a), 0.98 * r))
    rng = np.random.default_rng(seed)
    if noise_std_m > 0:
        t = t + rng.normal(0.0, noise_std_m, size=t.shape)
    pts = d_s * t[..., None]
    pts[~np.isfinite(t)] = np.nan
    if nan_fraction > 0:
        pts[rng.random(t.shape) < nan_fraction] = np.nan
    return pts


@pytest.fixture(scope="session")
def renderer() -> Callable[..., FloatArray]:
    return render


@pytest.fixture(scope="session")
def make_person() -> Callable[[float, float], list[Cylinder]]:
    return person


@pytest.fixture(scope="session")
def camera() -> Camera:
    """A Kinect-v2-like camera 4 m from the robot, looking down at it."""
    return Camera(position=(4.0, 0.8, 1.7), target=(0.5, -0.2, 0.6))
