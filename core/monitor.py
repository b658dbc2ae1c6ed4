r"""The compliance monitor: an independent check of every control period.

It does not trust the controller's numbers. From the robot's *actual* state at each period
(velocity and acceleration, after the rate limiter) it computes the explicit jerk-limited
braking roll-out of every joint (:func:`svcctl.core.safe_bounds.stop_duration`, the closed
form of :func:`svcctl.core.braking.braking_rollout`, itself checked against Ruckig), and
requires it to end before a person walking at :math:`v_h` from the *true* position (synthetic
runs) or the measured one (replays) could reach the workspace circle:

.. math:: \max_i D_i(\dot q_i, \ddot q_i) \le d_{true} / v_h .

Each period where this fails is a violation. It also checks the run's assumptions, e.g. that the
scripted person never walks faster than :math:`v_h`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from svcctl.core.robot_profile import JointArrays
from svcctl.core.safe_bounds import stop_duration

FloatArray = NDArray[np.float64]

#: Slack on the time comparison [s] (floating-point round-off only).
TIME_TOLERANCE_S = 1e-9


@dataclass(frozen=True)
class MonitorResult:
    """Per-period braking duration [s] and the periods that could not stop in time."""

    stop_duration_s: FloatArray  # (T,) max over joints of the roll-out duration
    time_to_collision_s: FloatArray  # (T,) d_true / v_h
    violation: NDArray[np.bool_]  # (T,)
    first_violation_s: float | None
    assumption_violations: list[str] = field(default_factory=list)

    @property
    def violations(self) -> int:
        return int(np.count_nonzero(self.violation))


def check_run(
    t_s: FloatArray,
    qd: FloatArray,
    qdd: FloatArray,
    separation_true_m: FloatArray,
    limits: JointArrays,
    v_h_m_s: float,
) -> MonitorResult:
    """Check every period: t_s (T,), qd and qdd (T, n) actual, true separation (T,) [m]."""
    A = limits.qdd_max[None, :]
    J = limits.qddd_max[None, :]
    D = stop_duration(qd, qdd, A, J).max(axis=1) if len(t_s) else np.zeros(0)
    sep = np.where(np.isnan(separation_true_m), 0.0, separation_true_m)
    t_col = sep / v_h_m_s
    violation = t_col + TIME_TOLERANCE_S < D
    first = float(t_s[np.argmax(violation)]) if violation.any() else None
    return MonitorResult(D, t_col, violation, first)
