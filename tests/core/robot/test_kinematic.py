"""The kinematic robot's rate limiter enforces velocity, acceleration and jerk limits."""

from __future__ import annotations

import numpy as np

from svcctl.core.robot.kinematic import KinematicRobot
from svcctl.core.robot.profile import load_robot_profile

LIM = load_robot_profile("franka-panda").arrays()


def test_an_impossible_command_is_clipped_and_counted() -> None:
    r = KinematicRobot(LIM, np.zeros(7), 1e-3)
    assert r.step(np.full(7, 10.0))
    np.testing.assert_allclose(r.qdd, LIM.qddd_max * 1e-3)  # jerk-limited
    assert r.clipped_cycles == 1
    for _ in range(2000):
        r.step(np.full(7, 10.0))
        assert np.all(np.abs(r.qd) <= LIM.qd_max + 1e-12)
        assert np.all(np.abs(r.qdd) <= LIM.qdd_max + 1e-9)


def test_an_executable_command_is_followed_exactly() -> None:
    r = KinematicRobot(LIM, np.zeros(7), 1e-3)
    c = LIM.qddd_max * 1e-6 * 0.5
    assert not r.step(c)
    np.testing.assert_allclose(r.qd, c)
    np.testing.assert_allclose(r.q, 0.5 * c * 1e-3)
    assert r.clipped_cycles == 0
