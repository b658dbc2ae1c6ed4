"""Ray-capsule intersection against a brute-force oracle, and the capsule record."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from svcctl.core.sensing.capsules import CapsuleSet, ray_capsule_distance

STEP = 1e-4  # oracle sampling step along the ray [m]
T_MAX = 8.0


def segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w = b - a
    s = np.clip((p - a) @ w / max(float(w @ w), 1e-300), 0.0, 1.0)
    return np.linalg.norm(p - a - s[:, None] * w, axis=1)


def oracle(o: np.ndarray, d: np.ndarray, a: np.ndarray, b: np.ndarray, r: float):
    """(first t with the ray point inside the capsule or inf, min clearance) by sampling."""
    t = np.arange(0.0, T_MAX, STEP)
    dist = segment_distance(o + t[:, None] * d, a, b)
    inside = np.flatnonzero(dist <= r)
    return (t[inside[0]] if inside.size else np.inf), float(np.min(dist) - r)


coord = st.floats(-1.0, 1.0)
point = st.tuples(coord, coord, coord).map(np.array)


@settings(max_examples=150, deadline=None, database=None)
@given(
    a=point,
    b=point,
    r=st.floats(0.02, 0.4),
    origin=st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3)).map(np.array),
    aim=point,
)
def test_first_hit_matches_a_finely_sampled_ray(
    a: np.ndarray, b: np.ndarray, r: float, origin: np.ndarray, aim: np.ndarray
) -> None:
    d = aim - origin
    if np.linalg.norm(d) < 1e-3 or segment_distance(origin[None], a, b)[0] < r + 1e-3:
        return  # degenerate direction, or a ray starting inside the capsule
    d = d / np.linalg.norm(d)
    t = ray_capsule_distance(origin, d[None], a[None], b[None], np.array([r]))[0, 0]
    t_ref, clearance = oracle(origin, d, a, b, r)
    if abs(clearance) < 1e-3:
        return  # grazing: the sampled oracle cannot decide
    if np.isinf(t_ref):
        assert np.isinf(t)
    else:
        assert t == pytest.approx(t_ref, abs=2 * STEP)


def test_known_hits_body_caps_and_misses() -> None:
    a = np.array([[0.0, 0.0, 0.0]])
    b = np.array([[0.0, 0.0, 1.0]])
    r = np.array([0.1])
    dirs = np.array(
        [
            [1.0, 0.0, 0.0],  # toward the body from x = -2 at z = 0.5
            [0.0, 0.0, 1.0],  # along the axis from below: the lower cap
            [0.0, 1.0, 0.0],  # passes beside
        ]
    )
    origins = np.array([[-2.0, 0.0, 0.5], [0.0, 0.0, -1.0], [-2.0, -5.0, 0.5]])
    t = ray_capsule_distance(origins, dirs, a, b, r)[:, 0]
    assert t[0] == pytest.approx(1.9)
    assert t[1] == pytest.approx(0.9)
    assert np.isinf(t[2])


def test_ray_behind_or_from_inside_reports_no_hit() -> None:
    a, b, r = np.array([[0.0, 0, 0]]), np.array([[1.0, 0, 0]]), np.array([0.2])
    away = ray_capsule_distance(np.array([-1.0, 0, 0]), np.array([[-1.0, 0, 0]]), a, b, r)
    inside = ray_capsule_distance(np.array([0.5, 0, 0]), np.array([[0.0, 1, 0]]), a, b, r)
    assert np.isinf(away).all()
    assert np.isinf(inside).all()


def test_sphere_is_a_zero_length_capsule() -> None:
    c = np.array([[0.0, 0.0, 3.0]])
    t = ray_capsule_distance(np.zeros(3), np.array([[0.0, 0.0, 2.0]]), c, c, np.array([0.5]))
    assert t[0, 0] == pytest.approx(1.25)  # the hit is at z = 2.5 with |d| = 2


def test_capsule_set_checks_shapes_and_concatenates() -> None:
    one = CapsuleSet(np.zeros((1, 3)), np.ones((1, 3)), np.array([0.1]), ("x",))
    both = CapsuleSet.concat([one, one])
    assert len(both) == 2
    assert both.names == ("x", "x")
    with pytest.raises(ValueError, match=r"capsule arrays must be a \(K, 3\)"):
        CapsuleSet(np.zeros((2, 3)), np.ones((1, 3)), np.array([0.1]), ("x",))
    with pytest.raises(ValueError, match="radii must be >= 0"):
        ray_capsule_distance(np.zeros(3), np.ones((1, 3)), np.zeros((1, 3)), np.ones((1, 3)), [-1])
