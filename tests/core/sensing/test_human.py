"""The posed human: fit, gait, standing still, reach gestures, and the true footprint."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from svcctl.core.config.scenario import Gesture, HumanSpec, Waypoint
from svcctl.core.errors import InputError
from svcctl.core.sensing.capsules import CapsuleSet
from svcctl.core.sensing.human import (
    CylinderHuman,
    Footprint,
    UrdfHuman,
    body_footprint,
    fit_capsule,
    gesture_weight,
)

WALK = HumanSpec(
    waypoints=[Waypoint(t=0.0, xy=(3.0, 0.5)), Waypoint(t=3.0, xy=(1.0, 0.5))],
    gestures=[Gesture(start_s=5.0, end_s=8.0, toward_xyz=(0.3, 0.5, 1.0), arm="right")],
)


@pytest.fixture(scope="module")
def walker() -> UrdfHuman:
    return UrdfHuman(WALK)


def exact_outline(c: CapsuleSet, n: int = 720) -> np.ndarray:
    """Dense points on the boundary of every capsule's XY projection (hull of two disks)."""
    ang = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    ring = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    pts = [
        c.a[:, None, :2] + c.radius[:, None, None] * ring,
        c.b[:, None, :2] + c.radius[:, None, None] * ring,
    ]
    return np.concatenate(pts, axis=1).reshape(-1, 2)


def foot_forward(h: UrdfHuman, t: float) -> float:
    """Left foot minus right foot along the heading (+x is toward -x for WALK) [m]."""
    c = h.capsules(t)
    left = c.b[c.names.index("left_foot")]
    right = c.b[c.names.index("right_foot")]
    return float(-(left[0] - right[0]))  # heading is -x


def test_one_capsule_per_link_scaled_to_height_feet_on_floor(walker: UrdfHuman) -> None:
    c = walker.capsules(10.0)  # standing at the end
    assert len(c) == 16
    assert {"left_foot", "right_hand", "middle_head", "middle_thorax"} <= set(c.names)
    lo = np.minimum(c.a[:, 2], c.b[:, 2]) - c.radius
    hi = np.maximum(c.a[:, 2], c.b[:, 2]) + c.radius
    assert lo.min() == pytest.approx(0.0, abs=1e-9)
    assert hi.max() == pytest.approx(WALK.height_m, abs=1e-6)
    head = c.a[c.names.index("middle_head")]
    assert np.hypot(head[0] - 1.0, head[1] - 0.5) < 0.1  # over the scripted position
    assert (c.radius > 0.02).all()
    assert (c.radius < 0.15).all()


def test_gait_alternates_the_feet_while_walking(walker: UrdfHuman) -> None:
    ts = np.linspace(0.3, 2.7, 97)
    d = np.array([foot_forward(walker, t) for t in ts])
    assert d.max() > 0.2
    assert d.min() < -0.2
    # 1.6 m walked with a 1.4 m gait cycle (two steps): the lead changes twice.
    assert np.count_nonzero(np.diff(np.sign(d)) != 0) == 2


def test_standing_still_when_the_script_stops(walker: UrdfHuman) -> None:
    c1, c2 = walker.capsules(3.5), walker.capsules(4.5)
    np.testing.assert_allclose(c1.a, c2.a, atol=1e-12)
    np.testing.assert_allclose(c1.b, c2.b, atol=1e-12)
    assert abs(foot_forward(walker, 4.0)) < 1e-6  # both feet side by side


def test_reach_gesture_moves_the_hand_toward_the_target(walker: UrdfHuman) -> None:
    target = np.array(WALK.gestures[0].toward_xyz)

    def hand_gap(t: float) -> float:
        c = walker.capsules(t)
        return float(np.linalg.norm(c.b[c.names.index("right_hand")] - target))

    rest, mid, after = hand_gap(4.5), hand_gap(6.5), hand_gap(9.0)
    assert mid < rest - 0.25
    assert after == pytest.approx(rest, abs=1e-9)
    # The straight arm points at the target: shoulder, hand and target are aligned.
    c = walker.capsules(6.5)
    shoulder = c.a[c.names.index("right_upperarm")]
    hand = c.b[c.names.index("right_hand")]
    u, v = hand - shoulder, target - shoulder
    assert np.dot(u, v) / np.linalg.norm(u) / np.linalg.norm(v) > 0.98
    # Smooth blend: 0 before, rising, 1 in the middle, falling, 0 after.
    g = WALK.gestures[0]
    w = [gesture_weight(g, t) for t in (4.9, 5.2, 6.5, 7.8, 8.1)]
    assert w[0] == 0.0
    assert w[4] == 0.0
    assert w[2] == 1.0
    assert 0.0 < w[1] < 1.0
    assert 0.0 < w[3] < 1.0


@settings(max_examples=40, deadline=None, database=None)
@given(t=st.floats(0.0, 10.0))
def test_footprint_contains_every_capsule_projection(walker: UrdfHuman, t: float) -> None:
    fp = walker.footprint(t)
    assert fp.contains(exact_outline(walker.capsules(t)))
    # Never smaller than the nominal ellipse.
    assert fp.semi_axes[0] >= WALK.shoulder_width_m / 2 - 1e-12
    assert fp.semi_axes[1] >= WALK.body_depth_m / 2 - 1e-12


def test_footprint_grows_to_include_the_reaching_arm(walker: UrdfHuman) -> None:
    rest, reach = walker.footprint(4.5), walker.footprint(6.5)
    assert reach.semi_axes[1] > rest.semi_axes[1] + 0.15  # along the heading: the arm
    c = walker.capsules(6.5)
    hand = c.b[c.names.index("right_hand")][None, :2]
    assert reach.contains(hand)
    assert not rest.contains(hand)
    # Heading -x: the first semi-axis lies along the heading + pi/2.
    assert math.cos(reach.angle_rad - (math.pi + math.pi / 2)) == pytest.approx(1.0)


def test_nominal_footprint_when_the_body_fits() -> None:
    inside = CapsuleSet(
        np.array([[1.0, 2.0, 0.1]]), np.array([[1.0, 2.0, 1.5]]), np.array([0.1]), ("x",)
    )
    fp = body_footprint(np.array([1.0, 2.0]), 0.3, 0.45, 0.28, inside)
    assert fp == Footprint((1.0, 2.0), (0.225, 0.14), 0.3 + math.pi / 2)
    assert body_footprint(np.array([1.0, 2.0]), 0.3, 0.45, 0.28, None) == fp
    # A point 0.14 m ahead (along the heading) is on the boundary, 0.15 m is out.
    ahead = np.array([1.0, 2.0]) + np.array([math.cos(0.3), math.sin(0.3)])[None] * [[0.14], [0.15]]
    assert fp.contains(ahead[:1])
    assert not fp.contains(ahead[1:])


def test_cylinder_human_is_one_vertical_capsule_inside_its_footprint() -> None:
    h = CylinderHuman(WALK)
    c = h.capsules(1.5)
    assert len(c) == 1
    np.testing.assert_allclose(c.a[0, :2], [2.0, 0.5])
    r = math.sqrt(0.225 * 0.14)
    assert c.radius[0] == pytest.approx(r)
    assert c.a[0, 2] == pytest.approx(r)
    assert c.b[0, 2] == pytest.approx(WALK.height_m - r)
    fp = h.footprint(1.5)
    assert fp.contains(exact_outline(c))
    track = h.footprints(np.array([0.0, 1.5, 4.0]))
    assert track[1] == fp
    A, B, _ = h.capsules_batch([1.5])
    np.testing.assert_allclose(A[0], c.a)
    np.testing.assert_allclose(B[0], c.b)
    assert fp.semi_axes[0] >= 0.225
    assert fp.semi_axes[1] >= r - 1e-9


def test_fit_capsule_recovers_a_sampled_capsule() -> None:
    rng = np.random.default_rng(0)
    # Points on the surface of a cylinder of radius 0.05 along x, length 0.4, plus caps.
    s = rng.uniform(0.0, 0.4, 4000)
    ang = rng.uniform(0, 2 * np.pi, 4000)
    pts = np.stack([s, 0.05 * np.cos(ang), 0.05 * np.sin(ang)], axis=1)
    a, b, r = fit_capsule(pts)
    assert r == pytest.approx(0.05, abs=1e-3)
    assert abs(a[0] - b[0]) == pytest.approx(0.3, abs=0.01)  # 0.4 minus a radius per end
    assert np.abs(a[1:]).max() < 5e-3


def test_missing_urdf_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="human URDF not found"):
        UrdfHuman(WALK, urdf=tmp_path / "nope.urdf")


TWO_ARMS = HumanSpec(
    waypoints=[Waypoint(t=0.0, xy=(3.0, 0.0)), Waypoint(t=2.0, xy=(1.0, 0.5))],
    gestures=[
        Gesture(start_s=3.0, end_s=5.0, toward_xyz=(0.3, 0.0, 0.8)),
        Gesture(start_s=3.5, end_s=6.0, toward_xyz=(0.3, 1.0, 1.8), arm="left"),
        Gesture(start_s=4.5, end_s=5.5, toward_xyz=(2.0, -1.0, 0.5)),
    ],
)


def test_batched_kinematics_match_pinocchio_at_every_time() -> None:
    h = UrdfHuman(TWO_ARMS)
    ts = np.linspace(0.0, 7.0, 141)
    A, B, r = h.capsules_batch(ts)
    assert A.shape == (141, 16, 3)
    for k, t in enumerate(ts):
        c = h.capsules(float(t))
        np.testing.assert_allclose(A[k], c.a, atol=1e-12)
        np.testing.assert_allclose(B[k], c.b, atol=1e-12)
        np.testing.assert_allclose(r, c.radius)
        np.testing.assert_allclose(h.configuration(float(t)), h.configurations(ts)[k])


def test_body_clearance_is_the_distance_from_the_projected_body_to_a_disc() -> None:
    h = UrdfHuman(TWO_ARMS)
    ts = np.linspace(0.0, 7.0, 29)
    center, radius = np.array([0.2, 0.1]), 0.5
    got = h.body_clearance(ts, center, radius)
    for k, t in enumerate(ts):
        pts = exact_outline(h.capsules(float(t)), n=2000)
        # The outline of each stadium's end disks; the nearest body point to the disc's
        # center is on one of them or on a straight side (within the outline's hull).
        brute = max(0.0, float(np.min(np.linalg.norm(pts - center, axis=1))) - radius)
        assert got[k] <= brute + 1e-6
        assert got[k] >= brute - 0.02  # a straight side can be nearer than the end disks
    assert got.min() == 0.0  # the reaching arm gets over the disc


def test_vectorised_footprints_match_the_scalar_rule_and_contain_the_body() -> None:
    h = UrdfHuman(TWO_ARMS)
    ts = np.linspace(0.0, 7.0, 57)
    track = h.footprints(ts)
    assert len(track) == 57
    for k, t in enumerate(ts):
        one = h.footprint(float(t))
        np.testing.assert_allclose(track[k].semi_axes, one.semi_axes, rtol=1e-12)
        assert track[k].angle_rad == pytest.approx(one.angle_rad)
        assert track[k].center_xy == pytest.approx(one.center_xy)
        assert track[k].contains(exact_outline(h.capsules(float(t))))


def _walk_and_turn(speed: float) -> HumanSpec:
    """Walk in at ``speed`` [m/s], stop, back off the way they came (a 180 deg turn at the
    walk's end), with a reach gesture while standing."""
    d = 2.0
    t1 = 1.0 + d / speed
    return HumanSpec(
        waypoints=[
            Waypoint(t=0.0, xy=(2.8, 0.3)),
            Waypoint(t=1.0, xy=(2.8, 0.3)),
            Waypoint(t=t1, xy=(0.8, 0.3)),
            Waypoint(t=t1 + 1.5, xy=(0.8, 0.3)),
            Waypoint(t=t1 + 1.5 + d / speed, xy=(2.8, 0.3)),
        ],
        gestures=[
            Gesture(start_s=t1 + 0.1, end_s=t1 + 1.4, toward_xyz=(0.3, 0.3, 1.0), arm="right")
        ],
    )


def _closing(d: np.ndarray, dt: float, window_s: float = 0.05) -> float:
    k = round(window_s / dt)
    return float(np.max((d[:-k] - d[k:]) / (k * dt)))


def test_the_trunk_swings_at_a_walks_end_but_the_body_disc_closes_at_the_walking_speed() -> None:
    """Issue 13: at a walk's end the URDF human turns to its next heading within one period,
    so its trunk's capsules close in on the circle faster than it walked (measured 1.75-1.92
    m/s after walks at 1.41-1.55 m/s, above v_h). The person model's body is the disc about
    the scripted position holding trunk and head: it contains the trunk in every pose and
    closes in at the script's speed."""
    h = UrdfHuman(_walk_and_turn(1.55))
    dt = 1e-3
    ts = np.arange(0.0, 6.0, dt)
    center, radius = (0.0, 0.3), 0.46
    trunk = h.torso_clearance(ts, center, radius)
    body = h.body_disc_clearance(ts, center, radius)
    assert _closing(trunk, dt) > 1.6  # what the model did and still does to its trunk
    assert _closing(body, dt) <= 1.55 + 1e-9
    assert np.all(body <= trunk + 1e-12)  # the disc holds the trunk
    assert 0.1 < h.body_radius_m < 0.35


@settings(max_examples=25, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.floats(0.0, 1.6),  # speed [m/s]
            st.floats(-math.pi, math.pi),  # direction [rad]
            st.floats(0.05, 1.0),  # duration [s]
        ),
        min_size=1,
        max_size=6,
    ),
    st.floats(-math.pi, math.pi),
)
def test_a_script_at_or_below_v_h_never_makes_the_body_close_in_faster(
    legs: list[tuple[float, float, float]], bearing: float
) -> None:
    """Any script, any turns, stops and speeds up to v_h: the body disc closes in on a disc
    no faster than the fastest leg, and holds the trunk and head at every time."""
    t, xy = 0.0, np.array([2.0, 0.0])
    wps = [Waypoint(t=0.0, xy=(2.0, 0.0))]
    for v, a, dur in legs:
        xy = xy + v * dur * np.array([math.cos(a), math.sin(a)])
        t += dur
        wps.append(Waypoint(t=t, xy=(float(xy[0]), float(xy[1]))))
    spec = HumanSpec(waypoints=wps)
    dt = 2e-3
    ts = np.arange(0.0, t + 0.2, dt)
    center = 2.0 * np.array([math.cos(bearing), math.sin(bearing)])
    vmax = max(v for v, _, _ in legs)
    for h in (UrdfHuman(spec), CylinderHuman(spec)):
        body = h.body_disc_clearance(ts, center, 0.4)
        if ts.size > 25:
            assert _closing(body, dt) <= vmax + 1e-6
        assert np.all(body <= h.torso_clearance(ts, center, 0.4) + 1e-9)
