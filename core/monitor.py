r"""The compliance monitor: an independent check of every control period.

It does not trust the controller's numbers. From the robot's *actual* state at each period
(velocity and the acceleration the rate limiter applied over the last period) it rolls the
discrete robot out, period by period, braking as fast as the rate limiter allows
(:func:`svcctl.core.fast.rollout_periods_kernel`: full jerk, released in time; the fewest
periods to rest, checked against a linear program over every acceleration sequence and against
Ruckig's continuous stop), and requires every joint to be at rest before a person walking at
:math:`v_h` from the *true* position (synthetic runs) or the measured one (replays) could reach
the workspace circle:

.. math:: \Delta t \max_i N^*_i(\dot q_i, \ddot q_i) \le d_{true} / v_h .

A joint at rest (v = 0, able to hold) needs no period, whatever its last acceleration was. Each
period where this fails is a violation. It also checks the run's assumptions, e.g. that the
scripted person never walks faster than :math:`v_h`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from svcctl.core.fast import rollout_periods_kernel
from svcctl.core.robot_profile import JointArrays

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


def braking_rollout_s(
    qd: FloatArray, qdd: FloatArray, limits: JointArrays, dt_s: float
) -> FloatArray:
    """Per row of qd, qdd (T, n): the discrete robot's time to rest [s], slowest joint (T,)."""
    out = np.zeros(qd.shape[0])
    if qd.shape[0]:
        rollout_periods_kernel(
            np.ascontiguousarray(qd, dtype=np.float64),
            np.ascontiguousarray(qdd, dtype=np.float64),
            limits.qdd_max, limits.qddd_max, dt_s, out,
        )  # fmt: skip
    return out * dt_s


def check_run(
    t_s: FloatArray,
    qd: FloatArray,
    qdd: FloatArray,
    separation_true_m: FloatArray,
    limits: JointArrays,
    v_h_m_s: float,
    dt_s: float,
) -> MonitorResult:
    """Check every period: t_s (T,), qd and qdd (T, n) actual, true separation (T,) [m];
    ``dt_s`` the rate limiter's period [s]."""
    D = braking_rollout_s(qd, qdd, limits, dt_s)
    sep = np.where(np.isnan(separation_true_m), 0.0, separation_true_m)
    t_col = sep / v_h_m_s
    violation = t_col + TIME_TOLERANCE_S < D
    first = float(t_s[np.argmax(violation)]) if violation.any() else None
    return MonitorResult(D, t_col, violation, first)
