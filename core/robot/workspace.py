"""The robot side of the separation: the circle circumscribing the projected workspace.

The paper (Sec. IV) projects the robot's workspace onto the base XY plane and fits a
circumscribed circle; the separation ``d_s`` is measured from the person's ellipse to it.
:func:`workspace_circle_auto` builds that circle from the robot's capsules over sampled
configurations; :func:`smallest_enclosing_circle` is the exact minimum enclosing circle of 2D
points (Welzl's randomised incremental algorithm, expected O(N), fixed seed: deterministic).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, QhullError

if TYPE_CHECKING:
    from .body import RobotBody

FloatArray = NDArray[np.float64]

_SEED = 20200101
_REL_EPS = 1e-12


@dataclass(frozen=True)
class Circle:
    """The disc ``|y - center_xy| <= radius_m`` in the base XY plane (center [m], radius [m])."""

    center_xy: tuple[float, float]
    radius_m: float

    def __post_init__(self) -> None:
        cx, cy = self.center_xy
        if not (math.isfinite(cx) and math.isfinite(cy)):
            raise ValueError(f"circle center must be finite, got {self.center_xy}")
        if not (math.isfinite(self.radius_m) and self.radius_m >= 0.0):
            raise ValueError(f"circle radius_m must be finite and >= 0, got {self.radius_m}")

    @property
    def center(self) -> FloatArray:
        """The center as an array (2,) [m]."""
        return np.array(self.center_xy, dtype=np.float64)

    def contains(self, points: FloatArray, tol: float = 1e-9) -> NDArray[np.bool_]:
        """Mask (N,) of the points (N, 2) with ``|p - c| <= r + tol``."""
        d = np.asarray(points, dtype=np.float64).reshape(-1, 2) - self.center
        out: NDArray[np.bool_] = np.hypot(d[:, 0], d[:, 1]) <= self.radius_m + tol
        return out


def _circle_two(a: FloatArray, b: FloatArray) -> tuple[float, float, float]:
    cx, cy = 0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])
    return cx, cy, 0.5 * math.hypot(a[0] - b[0], a[1] - b[1])


def _circle_three(a: FloatArray, b: FloatArray, c: FloatArray) -> tuple[float, float, float] | None:
    """Circumcircle of a triangle; None when (nearly) collinear."""
    bx, by = b[0] - a[0], b[1] - a[1]
    cx, cy = c[0] - a[0], c[1] - a[1]
    d = 2.0 * (bx * cy - by * cx)
    if abs(d) <= 1e-300:
        return None
    b2 = bx * bx + by * by
    c2 = cx * cx + cy * cy
    ux = (cy * b2 - by * c2) / d
    uy = (bx * c2 - cx * b2) / d
    return a[0] + ux, a[1] + uy, math.hypot(ux, uy)


def _inside(circle: tuple[float, float, float], p: FloatArray, eps: float) -> bool:
    return math.hypot(p[0] - circle[0], p[1] - circle[1]) <= circle[2] + eps


def smallest_enclosing_circle(points_xy: FloatArray) -> Circle:
    """The minimum enclosing circle of points (N, 2) [m], exact up to rounding.

    Welzl / Badoiu-style incremental algorithm (the three nested loops of de Berg et al.,
    "Computational Geometry", Sec. 4.7) on a seeded random permutation of the convex hull's
    vertices (the hull does not change the answer and keeps N small). The radius is finally
    raised to the largest distance from the center, so every input point is inside.
    """
    p = np.asarray(points_xy, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] == 0:
        raise ValueError(f"points_xy must have shape (N, 2) with N >= 1, got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("points_xy must be finite")
    pts = p
    if p.shape[0] > 3:
        try:
            pts = p[ConvexHull(p).vertices]
        except QhullError:  # collinear or repeated: the extremes along the main axis suffice
            d = p - p.mean(axis=0)
            _, _, Vt = np.linalg.svd(d, full_matrices=False)
            t = d @ Vt[0]
            pts = p[[int(np.argmin(t)), int(np.argmax(t))]]
    order = np.random.default_rng(_SEED).permutation(pts.shape[0])
    q = pts[order]
    eps = _REL_EPS * max(1.0, float(np.max(np.abs(q))))
    circle = (float(q[0, 0]), float(q[0, 1]), 0.0)
    for i in range(1, q.shape[0]):
        if _inside(circle, q[i], eps):
            continue
        circle = (float(q[i, 0]), float(q[i, 1]), 0.0)
        for j in range(i):
            if _inside(circle, q[j], eps):
                continue
            circle = _circle_two(q[i], q[j])
            for k in range(j):
                if _inside(circle, q[k], eps):
                    continue
                c3 = _circle_three(q[i], q[j], q[k])
                if c3 is None:  # collinear: the two farthest of the three span the circle
                    trio = [q[i], q[j], q[k]]
                    c3 = max(
                        (_circle_two(trio[m], trio[n]) for m, n in ((0, 1), (0, 2), (1, 2))),
                        key=lambda c: c[2],
                    )
                circle = c3
    cx, cy = float(circle[0]), float(circle[1])
    r = float(np.max(np.hypot(p[:, 0] - cx, p[:, 1] - cy)))
    return Circle((cx, cy), r)


def workspace_circle_auto(
    body: RobotBody, q_samples: FloatArray, *, polygon_sides: int = 64
) -> Circle:
    """The smallest circle enclosing the XY projection of the robot's body over q_samples.

    q_samples (M, n) [rad] in the profile's joint order. Each capsule (segment a-b, radius r)
    projects onto XY as the stadium ``conv(disc(a_xy, r) U disc(b_xy, r))``, so a circle encloses
    it iff it encloses both endpoint discs. Each disc is replaced by the vertices of its
    circumscribed regular ``polygon_sides``-gon (radius ``r / cos(pi / sides)``), which contains
    it: the result encloses every stadium and exceeds the exact smallest such circle by at most
    ``r_max (1 / cos(pi / sides) - 1)`` [m] (0.11 mm for the Panda's 9 cm capsules, 64 sides).
    """
    q = np.asarray(q_samples, dtype=np.float64)
    if q.ndim == 1:
        q = q[None, :]
    if q.ndim != 2 or q.shape[0] == 0:
        raise ValueError(f"q_samples must have shape (M, n) with M >= 1, got {q.shape}")
    if polygon_sides < 3:
        raise ValueError(f"polygon_sides must be >= 3, got {polygon_sides}")
    theta = 2.0 * math.pi * np.arange(polygon_sides) / polygon_sides
    ring = np.stack([np.cos(theta), np.sin(theta)], axis=1) / math.cos(math.pi / polygon_sides)
    centers: list[FloatArray] = []
    radii: list[FloatArray] = []
    for qi in q:
        caps = body.capsules(qi)
        centers.append(caps.a[:, :2])
        centers.append(caps.b[:, :2])
        radii.append(caps.radius)
        radii.append(caps.radius)
    c = np.concatenate(centers)  # (2 M K, 2)
    r = np.concatenate(radii)  # (2 M K,)
    pts = (c[:, None, :] + r[:, None, None] * ring[None, :, :]).reshape(-1, 2)
    return smallest_enclosing_circle(pts)
