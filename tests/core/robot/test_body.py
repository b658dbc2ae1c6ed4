"""RobotBody: capsules follow the kinematic model; points_inside is exact."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from svcctl.core.robot.body import Capsules, RobotBody, points_inside, segment_distances
from svcctl.core.robot.profile import load_robot_profile


@pytest.fixture(scope="module")
def body() -> RobotBody:
    return RobotBody(load_robot_profile("franka-panda"))


@pytest.fixture(scope="module")
def kinematic() -> tuple[pin.Model, pin.Data]:
    """The kinematic panda.urdf (not the collision one), fingers locked."""
    path = str(load_robot_profile("franka-panda").urdf_path())
    full = pin.buildModelFromUrdf(path)
    lock = [full.getJointId(n) for n in ("panda_finger_joint1", "panda_finger_joint2")]
    model = pin.buildReducedModel(full, lock, pin.neutral(full))
    return model, model.createData()


def test_capsule_table(body: RobotBody) -> None:
    assert body.n == 7
    assert len(body.names) == 13  # 13 cylinders; every sphere is one of their caps
    caps = body.capsules(np.zeros(7))
    assert caps.a.shape == caps.b.shape == (13, 3)
    assert caps.radius.shape == (13,)
    k = caps.names.index("panda_link1_0")
    # link1's capsule: spheres at z = -0.05 and -0.333 in the link frame, radius 9 cm
    assert caps.radius[k] == pytest.approx(0.09)
    assert float(np.linalg.norm(caps.b[k] - caps.a[k])) == pytest.approx(0.283, abs=1e-9)


def test_capsules_follow_the_kinematic_frames(
    body: RobotBody, kinematic: tuple[pin.Model, pin.Data]
) -> None:
    model, data = kinematic
    arrays = load_robot_profile("franka-panda").arrays()
    rng = np.random.default_rng(11)
    fid = model.getFrameId("panda_link4")
    hand = model.getFrameId("panda_hand")
    local: list[np.ndarray] = []
    for _ in range(20):
        q = rng.uniform(arrays.q_min, arrays.q_max)
        caps = body.capsules(q)
        pin.framesForwardKinematics(model, data, q)  # same joint order for the Panda
        k = caps.names.index("panda_link4_0")
        center = 0.5 * (caps.a[k] + caps.b[k])
        # the capsule's center sits at the link4 frame's origin (URDF origin xyz="0 0 0")
        np.testing.assert_allclose(center, data.oMf[fid].translation, atol=1e-9)
        k = caps.names.index("panda_hand_0")
        local.append(
            np.sort([data.oMf[hand].actInv(caps.a[k]), data.oMf[hand].actInv(caps.b[k])], axis=0)
        )
    # the hand capsule is rigid in the hand frame, its ends the URDF's cap spheres:
    # (0, -+0.075, 0.03) m
    expected = np.array([[0.0, -0.075, 0.03], [0.0, 0.075, 0.03]])
    for ends in local:
        np.testing.assert_allclose(ends, expected, atol=1e-9)


def test_bad_q(body: RobotBody) -> None:
    with pytest.raises(ValueError, match="q must be 7 finite joint positions"):
        body.capsules(np.zeros(9))
    with pytest.raises(ValueError, match="q must be 7 finite joint positions"):
        body.capsules(np.full(7, np.nan))


def one_capsule(a: list[float], b: list[float], r: float) -> Capsules:
    return Capsules(np.array([a]), np.array([b]), np.array([r]), ("c",))


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.tuples(*[st.floats(-1, 1)] * 3), min_size=1, max_size=50),
    st.floats(0.0, 0.1),
)
def test_points_inside_matches_dense_segment_sampling(
    pts: list[tuple[float, ...]], m: float
) -> None:
    caps = Capsules(
        np.array([[0.0, 0.0, 0.0], [0.3, -0.2, 0.1]]),
        np.array([[0.5, 0.2, 0.4], [0.3, -0.2, 0.1]]),  # the second is a sphere
        np.array([0.2, 0.15]),
        ("seg", "ball"),
    )
    p = np.array(pts)
    mask = points_inside(p, caps, margin=m)
    s = np.linspace(0, 1, 20001)
    for i, x in enumerate(p):
        inside = False
        for a, b, r in zip(caps.a, caps.b, caps.radius, strict=True):
            d = np.min(np.linalg.norm(a + s[:, None] * (b - a) - x, axis=1))
            if abs(d - (r + m)) < 1e-4:
                break  # too close to the surface for the sampled oracle to decide
            inside |= bool(d <= r + m)
        else:
            assert mask[i] == inside


def test_points_inside_edges() -> None:
    caps = one_capsule([0, 0, 0], [1, 0, 0], 0.1)
    p = np.array([[0.5, 0.0, 0.0], [0.5, 0.1 + 1e-9, 0.0], [1.1 - 1e-9, 0, 0], [-0.2, 0, 0]])
    np.testing.assert_array_equal(points_inside(p, caps), [True, False, True, False])
    np.testing.assert_array_equal(points_inside(p, caps, margin=0.1), [True, True, True, True])
    np.testing.assert_allclose(segment_distances(p, caps.a, caps.b)[:, 0], [0, 0.1, 0.1, 0.2])
    assert points_inside(np.zeros((0, 3)), caps).shape == (0,)
    with pytest.raises(ValueError, match=r"points must have shape \(N, 3\)"):
        points_inside(np.zeros((3, 2)), caps)


def test_points_on_the_robot_are_inside(body: RobotBody) -> None:
    arrays = load_robot_profile("franka-panda").arrays()
    q = np.random.default_rng(5).uniform(arrays.q_min, arrays.q_max)
    caps = body.capsules(q)
    rng = np.random.default_rng(0)
    k = rng.integers(0, len(caps), 2000)
    t = rng.random(2000)[:, None]
    d = rng.normal(size=(2000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    surface = caps.a[k] + t * (caps.b[k] - caps.a[k]) + 0.999 * caps.radius[k, None] * d
    assert points_inside(surface, caps).all()
