"""A circle in the base XY plane, and the smallest one enclosing a set of points.

:func:`smallest_enclosing_circle` is the exact minimum enclosing circle of 2D points (Welzl's
randomised incremental algorithm, expected O(N), fixed seed: deterministic). The workspace circle
(:mod:`.workspace`) and the capsule fit of a link's geometry (:mod:`.capsule_fit`) use it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, QhullError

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
