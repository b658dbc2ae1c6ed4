r"""The kinematic robot: integrates velocity commands through the profile's limits.

Like libfranka's rate limiter, each period the commanded velocity is turned into an
acceleration :math:`(c - \dot q)/\Delta t`, clipped to the jerk limit around the last
acceleration and to the acceleration limit, and the resulting velocity to the velocity limit.
The robot cannot do what the real one cannot; every period where a clip changed the command
is counted.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from svcctl.core.robot_profile import JointArrays

FloatArray = NDArray[np.float64]

#: A command within this of what the limiter accepts is not counted as clipped [rad/s].
CLIP_TOLERANCE = 1e-9


class KinematicRobot:
    """State q [rad], qd [rad/s], qdd [rad/s^2]; :meth:`step` applies one command."""

    def __init__(self, limits: JointArrays, q0: FloatArray, dt: float) -> None:
        self.limits = limits
        self.dt = dt
        self.q = np.array(q0, dtype=np.float64)
        self.qd = np.zeros(limits.n)
        self.qdd = np.zeros(limits.n)
        self.clipped_cycles = 0
        self._jdt = limits.qddd_max * dt

    def step(self, command: FloatArray) -> bool:
        """Advance one period under ``command`` [rad/s]; True when the limiter clipped it."""
        lim, dt = self.limits, self.dt
        a = (command - self.qd) / dt
        a_lim = np.clip(a, self.qdd - self._jdt, self.qdd + self._jdt)
        np.clip(a_lim, -lim.qdd_max, lim.qdd_max, out=a_lim)
        qd_new = self.qd + a_lim * dt
        np.clip(qd_new, -lim.qd_max, lim.qd_max, out=qd_new)
        a_lim = (qd_new - self.qd) / dt
        clipped = bool(np.any(np.abs(qd_new - command) > CLIP_TOLERANCE))
        self.q = self.q + 0.5 * (self.qd + qd_new) * dt
        self.qd = qd_new
        self.qdd = a_lim
        if clipped:
            self.clipped_cycles += 1
        return clipped
