r"""A capsule that contains every vertex of a link's collision geometry (meshes, boxes, convexes).

The self-filter, the workspace circle and the monitor's truth use the robot's body as capsules
(:class:`svcctl.core.robot.body.Capsules`). A URDF's meshes (STL, DAE), boxes and convex shapes
are turned into one capsule each by :func:`fit_capsule`:

1. candidate axes: the three principal axes of the vertices (PCA of the convex hull's vertices)
   and the geometry's own x, y and z axes (URDF shapes are mostly axis-aligned);
2. for an axis :math:`u`, the radius :math:`r` and the axis line are the smallest circle
   enclosing the vertices projected on the plane normal to :math:`u` (exact, Welzl:
   :func:`svcctl.core.robot.circle.smallest_enclosing_circle`);
3. with :math:`t_i` a vertex's coordinate along the axis and :math:`\rho_i \le r` its distance
   to it, the vertex lies in the capsule of segment :math:`[t_a, t_b]` iff
   :math:`t_a - s_i \le t_i \le t_b + s_i`, :math:`s_i = \sqrt{r^2 - \rho_i^2}` (inside the
   cylinder or one of the two end spheres), so the shortest segment is
   :math:`t_a = \min_i (t_i + s_i)`, :math:`t_b = \max_i (t_i - s_i)`; when
   :math:`t_a > t_b` one point of :math:`[t_b, t_a]` (the middle) serves, a sphere;
4. the candidate of least volume :math:`\pi r^2 L + \tfrac43 \pi r^3` is kept, and its radius is
   finally raised to the largest vertex-to-segment distance, so every vertex is inside up to
   floating-point rounding (a test checks this on every bundled robot).

A capsule contains the convex hull of the points it contains (it is convex), so a mesh's
triangles are inside too, not only its vertices. Cylinders, spheres and capsules are converted
exactly (:mod:`svcctl.core.robot.body`), without fitting.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, QhullError

from .circle import smallest_enclosing_circle

FloatArray = NDArray[np.float64]


def _hull_points(points: FloatArray) -> FloatArray:
    """The convex hull's vertices (the capsule only depends on them); all points if flat."""
    if points.shape[0] <= 4:
        return points
    try:
        hull: FloatArray = points[ConvexHull(points).vertices]
        return hull
    except QhullError:  # flat or degenerate: keep every point
        return points


def _orthonormal(u: FloatArray) -> tuple[FloatArray, FloatArray]:
    a = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(u, a)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    return e1, e2


def _fit_along(points: FloatArray, u: FloatArray) -> tuple[FloatArray, FloatArray, float]:
    """Steps 2-3 of the module doc for one axis ``u`` (unit, (3,)): endpoints a, b, radius."""
    e1, e2 = _orthonormal(u)
    xy = np.stack([points @ e1, points @ e2], axis=1)
    circle = smallest_enclosing_circle(xy)
    r = circle.radius_m
    cx, cy = circle.center_xy
    rho2 = (xy[:, 0] - cx) ** 2 + (xy[:, 1] - cy) ** 2
    s = np.sqrt(np.maximum(r * r - rho2, 0.0))
    t = points @ u
    t_a = float(np.min(t + s))
    t_b = float(np.max(t - s))
    if t_a > t_b:
        t_a = t_b = 0.5 * (t_a + t_b)
    base = cx * e1 + cy * e2
    return base + t_a * u, base + t_b * u, r


def _segment_distance(points: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    ab = b - a
    L2 = float(ab @ ab)
    ap = points - a
    t = np.clip(ap @ ab / L2, 0.0, 1.0) if L2 > 0.0 else np.zeros(points.shape[0])
    d: FloatArray = np.linalg.norm(ap - t[:, None] * ab, axis=1)
    return d


def fit_capsule(points: FloatArray) -> tuple[FloatArray, FloatArray, float]:
    """The capsule (a (3,), b (3,), radius) [m] of the module doc containing every point (N, 3).

    Raises ValueError for no points or non-finite ones.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if p.shape[0] == 0:
        raise ValueError("no vertices to fit a capsule to")
    if not np.all(np.isfinite(p)):
        raise ValueError("the vertices are not all finite")
    hull = _hull_points(p)
    centered = hull - hull.mean(axis=0)
    axes = [np.eye(3)[k] for k in range(3)]
    if hull.shape[0] >= 2:
        _, _, Vt = np.linalg.svd(centered, full_matrices=False)
        axes = [Vt[k] / np.linalg.norm(Vt[k]) for k in range(Vt.shape[0])] + axes
    best: tuple[float, FloatArray, FloatArray, float] | None = None
    for u in axes:
        a, b, r = _fit_along(hull, u)
        L = float(np.linalg.norm(b - a))
        volume = math.pi * r * r * L + 4.0 / 3.0 * math.pi * r**3
        if best is None or volume < best[0]:
            best = (volume, a, b, r)
    assert best is not None
    _, a, b, r = best
    r = max(r, float(np.max(_segment_distance(p, a, b))))
    return a, b, r
