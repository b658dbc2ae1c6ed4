"""Minimum-area enclosing ellipse and exact distances, against independent oracles."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray
from scipy.optimize import minimize, minimize_scalar

from svcctl.core.perception import (
    Circle,
    Ellipse,
    closest_point_on_ellipse,
    ellipse_circle_distance,
    min_area_enclosing_ellipse,
    point_ellipse_distance,
)

FloatArray = NDArray[np.float64]

coords = st.floats(-5.0, 5.0, allow_nan=False, allow_infinity=False)
point_sets = st.lists(st.tuples(coords, coords), min_size=1, max_size=40).map(
    lambda pts: np.array(pts, dtype=np.float64)
)


def oracle_area(p: FloatArray) -> float:
    """Independent optimum: min -log det L s.t. |L x_i + b| <= 1 (convex in L, b), SLSQP from
    the circle around the bounding box; the result is scaled to contain every point exactly."""
    lo, hi = p.min(axis=0), p.max(axis=0)
    c0 = 0.5 * (lo + hi)
    R = 0.5 * float(np.linalg.norm(hi - lo)) * 1.01
    z0 = np.array([1 / R, 0.0, 1 / R, -c0[0] / R, -c0[1] / R])

    def parts(z: FloatArray) -> tuple[FloatArray, FloatArray]:
        return np.array([[z[0], z[1]], [z[1], z[2]]]), z[3:]

    def objective(z: FloatArray) -> float:
        d = z[0] * z[2] - z[1] ** 2
        return -math.log(d) if d > 0 and z[0] > 0 else 1e6

    def constraint(z: FloatArray) -> FloatArray:
        L, b = parts(z)
        r = p @ L.T + b
        out: FloatArray = 1.0 - np.einsum("ij,ij->i", r, r)
        return out

    res = minimize(
        objective,
        z0,
        method="SLSQP",
        constraints=[{"type": "ineq", "fun": constraint}],
        options={"ftol": 1e-15, "maxiter": 3000},
    )
    L, b = parts(res.x)
    r = p @ L.T + b
    s = float(np.max(np.einsum("ij,ij->i", r, r)))
    return math.pi * s / float(np.linalg.det(L))


@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(point_sets)
def test_every_point_is_inside(p: FloatArray) -> None:
    ell = min_area_enclosing_ellipse(p)
    assert np.all(ell.level(p) <= 1.0 + 1e-9)
    assert np.all(ell.contains(p))
    assert ell.semi_axes[0] >= ell.semi_axes[1] >= 1e-3 * (1 - 1e-12)


@settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(coords, coords), min_size=3, max_size=25, unique=True))
def test_area_matches_an_independent_optimum(pts: list[tuple[float, float]]) -> None:
    p = np.array(pts)
    d = p - p.mean(axis=0)
    s = np.linalg.svd(d, compute_uv=False)
    assume(s[0] > 1e-2 and s[1] > 0.05 * s[0])  # well-conditioned: the semi-axis floor is idle
    ell = min_area_enclosing_ellipse(p, min_semi_axis_m=1e-9)
    ref = oracle_area(p)
    assert ell.area_m2 <= ref * (1 + 5e-3)
    assert ell.area_m2 >= ref * (1 - 5e-3)  # the oracle is feasible: we cannot beat it by much


def test_regular_polygon_on_an_ellipse_gives_that_ellipse() -> None:
    a, b, angle, c = 1.3, 0.4, 0.7, np.array([2.0, -1.0])
    t = np.linspace(0, 2 * math.pi, 9, endpoint=False) + 0.1
    R = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    p = (np.stack([a * np.cos(t), b * np.sin(t)], axis=1) @ R.T) + c
    ell = min_area_enclosing_ellipse(p)
    assert ell.area_m2 == pytest.approx(math.pi * a * b, rel=1e-8)
    np.testing.assert_allclose(ell.semi_axes, [a, b], rtol=1e-7)
    np.testing.assert_allclose(ell.center, c, atol=1e-8)
    assert ell.angle_rad == pytest.approx(angle, abs=1e-7)


@pytest.mark.parametrize(("w", "h"), [(1.0, 1.0), (2.0, 0.5), (0.3, 1.7)])
def test_rectangle_corners(w: float, h: float) -> None:
    # the square's MEE is its circumcircle, area pi s^2 / 2; affinely, pi w h / 2
    p = np.array([[0, 0], [w, 0], [w, h], [0, h]], dtype=float) + np.array([3.0, 4.0])
    ell = min_area_enclosing_ellipse(p)
    assert ell.area_m2 == pytest.approx(math.pi * w * h / 2, rel=1e-8)
    np.testing.assert_allclose(ell.center, [3 + w / 2, 4 + h / 2], atol=1e-9)
    np.testing.assert_allclose(ell.level(p), 1.0, atol=1e-8)


def test_triangle_is_its_steiner_circumellipse() -> None:
    p = np.array([[0.0, 0.0], [2.0, 0.0], [0.5, 1.5]])
    ell = min_area_enclosing_ellipse(p)
    tri_area = 0.5 * abs(2.0 * 1.5)
    assert ell.area_m2 == pytest.approx(4 * math.pi / (3 * math.sqrt(3)) * tri_area, rel=1e-8)
    np.testing.assert_allclose(ell.center, p.mean(axis=0), atol=1e-9)


def test_degenerate_inputs() -> None:
    one = min_area_enclosing_ellipse(np.array([[1.0, 2.0]]), min_semi_axis_m=0.01)
    np.testing.assert_allclose(one.semi_axes, [0.01, 0.01])
    np.testing.assert_allclose(one.center, [1.0, 2.0])
    same = min_area_enclosing_ellipse(np.array([[1.0, 2.0]] * 5), min_semi_axis_m=0.01)
    np.testing.assert_allclose(same.semi_axes, [0.01, 0.01])
    two = min_area_enclosing_ellipse(np.array([[0.0, 0.0], [3.0, 4.0]]), min_semi_axis_m=0.01)
    np.testing.assert_allclose(two.semi_axes, [2.5, 0.01], rtol=1e-9)
    assert two.angle_rad == pytest.approx(math.atan2(4, 3))
    line = np.stack([np.linspace(-1, 2, 7), 0.5 * np.linspace(-1, 2, 7)], axis=1)
    thin = min_area_enclosing_ellipse(line, min_semi_axis_m=0.002)
    assert np.all(thin.level(line) <= 1.0)
    assert thin.semi_axes[1] == pytest.approx(0.002)
    assert thin.semi_axes[0] == pytest.approx(0.5 * 3 * math.hypot(1, 0.5), rel=1e-9)


def test_a_long_dense_arc_is_handled() -> None:
    t = np.linspace(0, math.pi, 3000)
    p = np.stack([0.2 * np.cos(t), 0.2 * np.sin(t)], axis=1)  # every point is a hull vertex
    ell = min_area_enclosing_ellipse(p)
    assert np.all(ell.level(p) <= 1.0)
    assert ell.area_m2 == pytest.approx(oracle_area(p[np.r_[0:3000:30, 2999]]), rel=5e-3)


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (np.zeros((0, 2)), r"shape \(N, 2\) with N >= 1"),
        (np.zeros((3, 3)), r"shape \(N, 2\)"),
        (np.array([[0.0, np.nan]]), "must be finite"),
    ],
)
def test_bad_points_raise(bad: FloatArray, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        min_area_enclosing_ellipse(bad)


def test_bad_options_raise() -> None:
    with pytest.raises(ValueError, match="min_semi_axis_m must be > 0"):
        min_area_enclosing_ellipse(np.zeros((1, 2)), min_semi_axis_m=0.0)
    with pytest.raises(ValueError, match="semi-axes must be positive"):
        Ellipse.from_axes(np.zeros(2), np.array([1.0, 0.0]), 0.0)
    with pytest.raises(ValueError, match="symmetric positive definite"):
        Ellipse.from_shape(np.zeros(2), np.diag([1.0, -1.0]))


def test_record_fields_agree() -> None:
    e = Ellipse.from_axes(np.array([1.0, 2.0]), np.array([0.5, 2.0]), 0.3)
    assert e.semi_axes[0] == 2.0  # axes are sorted; the angle turns with them
    f = Ellipse.from_shape(e.center, e.shape)
    np.testing.assert_allclose(f.semi_axes, e.semi_axes)
    assert f.angle_rad == pytest.approx(e.angle_rad)
    assert e.area_m2 == pytest.approx(math.pi)


def oracle_closest(e: Ellipse, p: FloatArray) -> float:
    """Dense parametric sampling of the boundary, then a bounded local refinement."""
    a, b = e.semi_axes
    c, s = math.cos(e.angle_rad), math.sin(e.angle_rad)

    def dist2(t: float) -> float:  # squared: smooth even where the distance is 0
        x = e.center[0] + c * a * math.cos(t) - s * b * math.sin(t)
        y = e.center[1] + s * a * math.cos(t) + c * b * math.sin(t)
        return (x - p[0]) ** 2 + (y - p[1]) ** 2

    ts = np.linspace(0, 2 * math.pi, 20001)
    x = e.center[0] + c * a * np.cos(ts) - s * b * np.sin(ts)
    y = e.center[1] + s * a * np.cos(ts) + c * b * np.sin(ts)
    d = np.hypot(x - p[0], y - p[1])
    best = math.inf
    for k in np.argsort(d)[:4]:  # a few local candidates (points near the evolute)
        h = 2 * math.pi / 20000
        r = minimize_scalar(
            dist2,
            bounds=(ts[k] - h, ts[k] + h),
            method="bounded",
            options={"xatol": 1e-14, "maxiter": 500},
        )
        best = min(best, math.sqrt(max(float(r.fun), 0.0)), float(d[k]))
    return best


ellipses = st.builds(
    lambda cx, cy, a, b, ang: Ellipse.from_axes(np.array([cx, cy]), np.array([a, b]), ang),
    st.floats(-2, 2),
    st.floats(-2, 2),
    st.floats(0.05, 2.0),
    st.floats(0.05, 2.0),
    st.floats(-math.pi, math.pi),
)


@settings(max_examples=300, deadline=None)
@given(ellipses, st.floats(-5, 5), st.floats(-5, 5))
def test_point_distance_matches_dense_sampling(e: Ellipse, px: float, py: float) -> None:
    p = np.array([px, py])
    cp = closest_point_on_ellipse(e, p)
    assert cp.distance_m == pytest.approx(oracle_closest(e, p), abs=1e-9)
    assert e.level(cp.point[None, :])[0] == pytest.approx(1.0, abs=1e-9)  # on the curve
    assert math.hypot(*(cp.point - p)) == pytest.approx(cp.distance_m, abs=1e-12)
    level = e.level(p[None, :])[0]
    if abs(level - 1.0) > 1e-12:  # on the boundary itself either answer is right
        assert cp.inside == bool(level <= 1.0)
    region = point_ellipse_distance(e, p)
    assert region == (0.0 if cp.inside else cp.distance_m)


def test_point_distance_on_the_axes_and_center() -> None:
    e = Ellipse.from_axes(np.zeros(2), np.array([2.0, 1.0]), 0.0)
    assert closest_point_on_ellipse(e, np.array([5.0, 0.0])).distance_m == pytest.approx(3.0)
    assert closest_point_on_ellipse(e, np.array([0.0, -4.0])).distance_m == pytest.approx(3.0)
    assert closest_point_on_ellipse(e, np.zeros(2)).distance_m == pytest.approx(1.0)
    # inside, on the major axis, beyond the evolute's cusp: the nearest point is off-axis
    cp = closest_point_on_ellipse(e, np.array([1.0, 0.0]))
    assert cp.inside
    assert cp.distance_m == pytest.approx(oracle_closest(e, np.array([1.0, 0.0])), abs=1e-9)
    with pytest.raises(ValueError, match="point must be finite"):
        closest_point_on_ellipse(e, np.array([np.inf, 0.0]))


@settings(max_examples=200, deadline=None)
@given(ellipses, st.floats(-5, 5), st.floats(-5, 5), st.floats(0.0, 2.0))
def test_ellipse_circle_distance(e: Ellipse, cx: float, cy: float, r: float) -> None:
    circle = Circle((cx, cy), r)
    res = ellipse_circle_distance(e, circle)
    c = np.array([cx, cy])
    if e.level(c[None, :])[0] <= 1.0:
        assert res.distance_m == 0.0
        np.testing.assert_array_equal(res.closest_point_xy, c)
        return
    d_center = oracle_closest(e, c)
    assert res.distance_m == pytest.approx(max(0.0, d_center - r), abs=1e-9)
    assert math.hypot(*(res.closest_point_xy - c)) == pytest.approx(d_center, abs=1e-9)


def test_overlap_is_zero() -> None:
    e = Ellipse.from_axes(np.zeros(2), np.array([1.0, 0.5]), 0.0)
    assert ellipse_circle_distance(e, Circle((2.0, 0.0), 1.5)).distance_m == 0.0
    assert ellipse_circle_distance(e, Circle((2.0, 0.0), 0.5)).distance_m == pytest.approx(0.5)
    assert ellipse_circle_distance(e, Circle((0.1, 0.1), 0.0)).distance_m == 0.0


def footprint_families(rng: np.random.Generator, n: int) -> list[FloatArray]:
    """Large point sets like those perception fits: a torso's arc seen from one side, a filled
    blob, a quantized (depth-image-like) set with many collinear points, and duplicates."""
    t = rng.uniform(-1.2, 1.2, n)
    r = 0.2 + rng.uniform(0.0, 0.05, n)
    arc = np.stack([2.0 + r * np.cos(t), 0.4 + r * np.sin(t)], axis=1)
    blob = rng.normal(size=(n, 2)) * rng.uniform(0.05, 0.5, 2) + rng.uniform(-3, 3, 2)
    grid = np.round(rng.uniform(-0.3, 0.3, (n, 2)) / 0.01) * 0.01
    dup = np.repeat(rng.uniform(-1, 1, (n // 4, 2)), 4, axis=0)
    return [arc, blob, grid, dup]


@pytest.mark.parametrize("n", [200, 1500, 9000])
def test_hull_prefilter_gives_qhulls_vertices(n: int) -> None:
    from scipy.spatial import ConvexHull

    from svcctl.core.perception.ellipse import _hull_vertices

    rng = np.random.default_rng(n)
    for _ in range(10):
        for p in footprint_families(rng, n):
            x = p - p.mean(axis=0)
            got = x[_hull_vertices(x)]
            want = x[ConvexHull(x).vertices]
            assert {tuple(v) for v in got} == {tuple(v) for v in want}
            # counter-clockwise, as the dual active set expects of qhull's order
            area2 = np.sum(got[:, 0] * np.roll(got[:, 1], -1) - np.roll(got[:, 0], -1) * got[:, 1])
            assert area2 > 0.0


def test_large_footprints_are_fitted_to_the_optimum() -> None:
    from scipy.spatial import ConvexHull

    rng = np.random.default_rng(8)
    for p in footprint_families(rng, 4000):
        ell = min_area_enclosing_ellipse(p, tol=1e-8, min_semi_axis_m=1e-3)
        assert np.all(ell.level(p) <= 1.0)
        v = p[ConvexHull(p).vertices]  # the optimum of the hull is that of every point
        assert ell.area_m2 == pytest.approx(oracle_area(v), rel=5e-3)


def test_nearly_collinear_sets_are_contained_exactly() -> None:
    # points on y = 2x with one nudged by 1 mm: a thin ellipse whose level rounds by ~1e-10
    rng = np.random.default_rng(1)
    for _ in range(200):
        t = rng.uniform(0.0, 1.0, int(rng.integers(5, 4000)))
        p = np.c_[t, 2.0 * t]
        p[0] += [0.0, 1e-3]
        ell = min_area_enclosing_ellipse(p)
        assert float(np.max(ell.level(p))) <= 1.0
