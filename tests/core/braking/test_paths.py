"""The robot braking to rest from many states at once (braking/paths.py)."""

from __future__ import annotations

import numpy as np

from svcctl.core.braking.paths import braking_paths
from svcctl.core.braking.safe_bounds import braking_command_kernel
from svcctl.core.robot.kinematic import KinematicRobot
from svcctl.core.robot.profile import load_robot_profile

LIM = load_robot_profile("franka-panda").arrays()


def test_braking_paths_follow_the_fallback_through_the_limiter_to_rest() -> None:
    """braking_paths rolls every state out in lockstep exactly as the robot itself would move
    under the fallback's braking command, and ends every joint at rest."""
    rng = np.random.default_rng(3)
    m = 5
    q = rng.uniform(-1.0, 1.0, (m, 7))
    qd = rng.uniform(-1.0, 1.0, (m, 7)) * LIM.qd_max
    qdd = rng.uniform(-0.5, 0.5, (m, 7)) * LIM.qdd_max
    qd[0], qdd[0] = 0.0, 0.0  # one state already at rest
    configs, travel = braking_paths(q, qd, qdd, LIM, 1e-3, points=4)
    assert configs.shape[1:] == (m, 7)
    assert configs.shape[0] <= 4
    np.testing.assert_array_equal(configs[-1, 0], q[0])
    np.testing.assert_array_equal(travel[0], 0.0)
    periods = []
    for k in range(1, m):
        r = KinematicRobot(LIM, q[k], 1e-3)
        r.qd, r.qdd = qd[k].copy(), qdd[k].copy()
        moved = np.zeros(7)
        steps = 0
        while np.any(np.abs(r.qd) > 1e-12):
            before = r.qd.copy()
            out = np.empty(7)
            braking_command_kernel(r.qd, r.qdd, LIM.qdd_max, LIM.qddd_max, 1e-3, out)
            assert not r.step(out)  # the fallback's command is always executable
            moved += 0.5 * np.abs(before + r.qd) * 1e-3
            steps += 1
        periods.append(steps)
        np.testing.assert_allclose(configs[-1, k], r.q, rtol=0, atol=1e-12)  # at rest there
        np.testing.assert_allclose(travel[k], moved, rtol=0, atol=1e-12)
    assert max(periods) > 50  # real stops, not a trivial case
