"""Kinematics: the Jacobian against finite differences, the pose error, IK."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from svcctl.core.errors import InputError
from svcctl.core.robot.kinematics import Kinematics, Pose, pose_error
from svcctl.core.robot.profile import load_robot_profile


@pytest.fixture(scope="module")
def kin() -> Kinematics:
    return Kinematics(load_robot_profile("franka-panda"))


def test_reduced_model_has_the_profile_joints(kin: Kinematics) -> None:
    assert kin.model.nq == 7
    assert [kin.model.names[i] for i in range(1, 8)] == [f"panda_joint{i}" for i in range(1, 8)]


@pytest.mark.parametrize("seed", range(5))
def test_jacobian_matches_finite_differences(kin: Kinematics, seed: int) -> None:
    rng = np.random.default_rng(seed)
    lim = load_robot_profile("franka-panda").arrays()
    q = rng.uniform(lim.q_min + 0.1, lim.q_max - 0.1)
    kin.update(q)
    J = kin.jacobian()
    P0 = kin.pose()
    h = 1e-7
    Jfd = np.zeros((6, 7))
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = h
        P1 = kin.forward(q + dq)
        Jfd[:3, i] = (P1.p - P0.p) / h
        Jfd[3:, i] = pin.log3(P1.R @ P0.R.T) / h
    np.testing.assert_allclose(J, Jfd, atol=1e-5)


def test_pose_error_is_zero_at_the_target_and_points_toward_it(kin: Kinematics) -> None:
    P = kin.forward(np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]))
    np.testing.assert_allclose(pose_error(P, P), np.zeros(6), atol=1e-12)
    R = pin.exp3(np.array([0.0, 0.0, 0.1])) @ P.R
    e = pose_error(Pose(R, P.p + np.array([0.01, 0.0, 0.0])), P)
    np.testing.assert_allclose(e, [0.01, 0, 0, 0, 0, 0.1], atol=1e-12)


def test_inverse_kinematics_reaches_the_task_start(kin: Kinematics) -> None:
    lim = load_robot_profile("franka-panda").arrays()
    target = Pose(np.diag([1.0, -1.0, -1.0]), np.array([0.45, -0.3, 0.4]))
    q = kin.inverse(target, 0.5 * (lim.q_min + lim.q_max), lim.q_min, lim.q_max)
    assert np.linalg.norm(pose_error(target, kin.forward(q))) < 1e-6
    assert np.all(q >= lim.q_min)
    assert np.all(q <= lim.q_max)


def test_unreachable_start_pose_is_an_input_error(kin: Kinematics) -> None:
    lim = load_robot_profile("franka-panda").arrays()
    target = Pose(np.eye(3), np.array([3.0, 0.0, 0.4]))
    with pytest.raises(InputError, match="out of reach"):
        kin.inverse(target, 0.5 * (lim.q_min + lim.q_max), lim.q_min, lim.q_max)


@pytest.mark.parametrize("robot", ["franka-panda", "ur5", "xarm7", "z1"])
def test_the_compiled_pose_and_jacobian_are_pinocchios(robot: str) -> None:
    """The controller's compiled path (svcctl.core.robot.kinematics.frame_pose_jacobian_kernel) against
    pinocchio's update / pose / jacobian, far outside the joint limits too (with pinocchio 4.1's
    wheels the bits are the same; the tolerance is round-off only)."""
    profile = load_robot_profile(robot)
    kin = Kinematics(profile)
    assert kin._fast is not None  # every bundled robot is a serial chain of revolute joints
    lim = profile.arrays()
    rng = np.random.default_rng(0)
    for _ in range(500):
        q = rng.uniform(lim.q_min - 2.0, lim.q_max + 2.0)
        R, p, J = (x.copy() for x in kin.update_pose_jacobian(q))
        kin.update(q)
        pose = kin.pose()
        np.testing.assert_allclose(R, pose.R, rtol=0, atol=1e-14)
        np.testing.assert_allclose(p, pose.p, rtol=0, atol=1e-14)
        np.testing.assert_allclose(J, kin.jacobian(), rtol=0, atol=1e-14)
