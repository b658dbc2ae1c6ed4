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

from ..compiled import jit
from .profile import JointArrays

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

    def step(self, command: FloatArray) -> bool:
        """Advance one period under ``command`` [rad/s]; True when the limiter clipped it.

        ``a = clip((c - qd)/dt, qdd -+ j dt, -+a_max)``, ``qd' = clip(qd + a dt, -+qd_max)``,
        ``q' = q + (qd + qd') dt / 2`` (:func:`svcctl.core.robot.kinematic.rate_limit_kernel`).
        """
        lim = self.limits
        if not (isinstance(command, np.ndarray) and command.dtype == np.float64):
            command = np.ascontiguousarray(command, dtype=np.float64)
        clipped = rate_limit_kernel(
            command, self.q, self.qd, self.qdd, lim.qd_max, lim.qdd_max, lim.qddd_max, self.dt,
            CLIP_TOLERANCE,
        )  # fmt: skip
        if clipped:
            self.clipped_cycles += 1
        return bool(clipped)


# Compiled kernels: each transcribes the readable reference its docstring names.


@jit
def rate_limit_kernel(
    command: FloatArray,
    q: FloatArray,
    qd: FloatArray,
    qdd: FloatArray,
    qd_max: FloatArray,
    qdd_max: FloatArray,
    qddd_max: FloatArray,
    dt: float,
    tolerance: float,
) -> bool:
    """:meth:`svcctl.core.robot.kinematic.KinematicRobot.step` in place; True when it clipped."""
    clipped = False
    for i in range(q.shape[0]):
        a = (command[i] - qd[i]) / dt
        jdt = qddd_max[i] * dt
        a = min(max(a, qdd[i] - jdt), qdd[i] + jdt)
        a = min(max(a, -qdd_max[i]), qdd_max[i])
        v = min(max(qd[i] + a * dt, -qd_max[i]), qd_max[i])
        if abs(v - command[i]) > tolerance:
            clipped = True
        q[i] += 0.5 * (qd[i] + v) * dt
        qdd[i] = (v - qd[i]) / dt
        qd[i] = v
    return clipped


def one_period_reach(
    qd: FloatArray, qdd: FloatArray, A: FloatArray, J: FloatArray, dt: float
) -> tuple[FloatArray, FloatArray]:
    """The velocities [rad/s] the rate limiter can reach in one period from (qd [rad/s], qdd
    [rad/s^2]), per joint: ``qd + clip(qdd -+ J dt, -A, A) dt``, as (lowest, highest).

    Compiled, one joint: :func:`one_period_reach_1`.
    """
    lo = qd + np.maximum(-A, qdd - J * dt) * dt
    hi = qd + np.minimum(A, qdd + J * dt) * dt
    return lo, hi


@jit
def one_period_reach_1(qd: float, qdd: float, A: float, J: float, dt: float) -> tuple[float, float]:
    """:func:`one_period_reach` for one joint."""
    return qd + max(-A, qdd - J * dt) * dt, qd + min(A, qdd + J * dt) * dt
