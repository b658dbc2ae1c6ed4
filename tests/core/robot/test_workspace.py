"""Smallest enclosing circle (vs brute force) and the robot's workspace circle."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from svcctl.core.robot.body import RobotBody
from svcctl.core.robot.profile import load_robot_profile
from svcctl.core.robot.workspace import Circle, smallest_enclosing_circle, workspace_circle_auto

FloatArray = NDArray[np.float64]

coords = st.floats(-3.0, 3.0, allow_nan=False)
small_sets = st.lists(st.tuples(coords, coords), min_size=1, max_size=9).map(np.array)


def brute_force_radius(p: FloatArray) -> float:
    """The smallest radius over every circle through 2 (diameter) or 3 points containing all."""
    best = math.inf
    cands: list[tuple[FloatArray, float]] = [(p[0], 0.0)]
    for a, b in itertools.combinations(p, 2):
        cands.append((0.5 * (a + b), 0.5 * float(np.linalg.norm(a - b))))
    for a, b, c in itertools.combinations(p, 3):
        M = 2 * np.array([b - a, c - a])
        if abs(np.linalg.det(M)) < 1e-12:
            continue
        center = a + np.linalg.solve(M, [np.dot(b - a, b - a), np.dot(c - a, c - a)])
        cands.append((center, float(np.linalg.norm(center - a))))
    for center, r in cands:
        if np.all(np.linalg.norm(p - center, axis=1) <= r + 1e-9):
            best = min(best, r)
    return best


@settings(max_examples=400, deadline=None)
@given(small_sets)
def test_matches_brute_force(p: FloatArray) -> None:
    c = smallest_enclosing_circle(p)
    assert np.all(c.contains(p, tol=1e-12))
    assert c.radius_m == pytest.approx(brute_force_radius(p), abs=1e-9)


def test_known_circles() -> None:
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0], [1.0, 1.0]])
    c = smallest_enclosing_circle(square)
    assert c.center_xy == pytest.approx((1.0, 1.0))
    assert c.radius_m == pytest.approx(math.sqrt(2))
    line = np.array([[0.0, 0.0], [1.0, 1.0], [3.0, 3.0], [2.0, 2.0]])
    c = smallest_enclosing_circle(line)
    assert c.radius_m == pytest.approx(1.5 * math.sqrt(2))
    one = smallest_enclosing_circle(np.array([[0.5, -0.5]]))
    assert one.radius_m == 0.0
    assert one.center_xy == (0.5, -0.5)


def test_deterministic() -> None:
    rng = np.random.default_rng(3)
    p = rng.normal(size=(500, 2))
    assert smallest_enclosing_circle(p) == smallest_enclosing_circle(p)


@pytest.mark.parametrize(
    ("bad", "match"),
    [(np.zeros((0, 2)), r"shape \(N, 2\) with N >= 1"), (np.array([[np.nan, 0.0]]), "finite")],
)
def test_bad_points(bad: FloatArray, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        smallest_enclosing_circle(bad)


def test_circle_validation() -> None:
    with pytest.raises(ValueError, match="radius_m must be finite and >= 0"):
        Circle((0.0, 0.0), -1.0)
    with pytest.raises(ValueError, match="center must be finite"):
        Circle((math.nan, 0.0), 1.0)


@pytest.fixture(scope="module")
def body() -> RobotBody:
    return RobotBody(load_robot_profile("franka-panda"))


def test_workspace_circle_encloses_every_capsule(body: RobotBody) -> None:
    arrays = load_robot_profile("franka-panda").arrays()
    q = np.random.default_rng(7).uniform(arrays.q_min, arrays.q_max, size=(60, 7))
    ws = workspace_circle_auto(body, q)
    # the panda reaches about 0.855 m, plus the hand's capsules
    assert 0.6 < ws.radius_m < 1.3
    theta = np.linspace(0, 2 * math.pi, 360, endpoint=False)
    ring = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    worst = 0.0
    for qi in q:
        caps = body.capsules(qi)
        for s in np.linspace(0, 1, 5):
            centers = caps.a[:, :2] + s * (caps.b[:, :2] - caps.a[:, :2])
            rim = centers[:, None, :] + caps.radius[:, None, None] * ring[None]
            d = np.linalg.norm(rim.reshape(-1, 2) - ws.center, axis=1)
            worst = max(worst, float(d.max()))
    assert worst <= ws.radius_m + 1e-9
    # and it is tight: within the polygon bound r_max (1 / cos(pi / 64) - 1) of the sampled rims
    assert ws.radius_m - worst <= 0.09 * (1 / math.cos(math.pi / 64) - 1) + 1e-3


def test_workspace_circle_bad_samples(body: RobotBody) -> None:
    with pytest.raises(ValueError, match=r"q_samples must have shape \(M, n\)"):
        workspace_circle_auto(body, np.zeros((0, 7)))
    with pytest.raises(ValueError, match="q must be 7 finite joint positions"):
        workspace_circle_auto(body, np.zeros((2, 6)))
