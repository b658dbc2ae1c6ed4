r"""The robot's braking capability (paper Section II, Eq. 2-6, errata corrected).

Notation per joint i: :math:`\dot q_i` velocity [rad/s], :math:`a_i` = ``qdd_max`` maximum
acceleration [rad/s^2], :math:`j_i` = ``qddd_max`` maximum jerk [rad/s^3].

- Eq. 3, worst-case stop time: :math:`t_{stop} = \max_i (|\dot q_i| / a_i + 2.5\, a_i / j_i)`.
  It is the time-optimal jerk-limited stop from the worst state, still accelerating away from
  rest (:math:`\ddot q_i = \mathrm{sign}(\dot q_i) a_i`); exact whenever
  :math:`|\dot q_i| \ge a_i^2 / (2 j_i)`, a safe over-estimate below.
- Eq. 4: :math:`t'_{stop} = \max(0, t_{col} - \Delta t - t_{acq})`.
- Eq. 5 (corrected): :math:`|\dot q_{brake,i}| = \mathrm{clip}((t'_{stop} - 2.5 a_i/j_i) a_i,
  0, \dot q_{max,i})` and Eq. 6: :math:`[\dot q_{safe}] = [-|\dot q_{brake}|, |\dot q_{brake}|]`.

:func:`braking_rollout` is the exact time-optimal stop from any (velocity, acceleration), used by
the compliance monitor and by the controller's executable-command bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..compiled import jit
from ..robot.profile import JointArrays, RobotProfile

FloatArray = NDArray[np.float64]


def _limits(profile: RobotProfile | JointArrays) -> JointArrays:
    return profile.arrays() if isinstance(profile, RobotProfile) else profile


def stopping_times(qd: ArrayLike, profile: RobotProfile | JointArrays) -> FloatArray:
    """Eq. 3 per joint: :math:`|\\dot q_i| / a_i + 2.5 a_i / j_i` [s], shape (n,)."""
    lim = _limits(profile)
    qd_arr = np.abs(np.asarray(qd, dtype=np.float64))
    if qd_arr.shape != (lim.n,):
        raise ValueError(f"qd must have shape ({lim.n},), got {qd_arr.shape}")
    out: FloatArray = qd_arr / lim.qdd_max + 2.5 * lim.qdd_max / lim.qddd_max
    return out


def stopping_time(qd: ArrayLike, profile: RobotProfile | JointArrays) -> float:
    """Eq. 3: the worst-case time to stop from joint velocities ``qd`` [rad/s], in [s]."""
    return float(np.max(stopping_times(qd, profile)))


def time_to_collision(d_s: float, v_h: float) -> float:
    """:math:`t_{col} = d_s / v_h` [s]: the time a person at the assumed separation ``d_s`` [m]
    walking straight at ``v_h`` [m/s] needs to reach the workspace; an unknown separation (NaN)
    fails closed to 0."""
    return d_s / v_h if d_s == d_s else 0.0


def available_stop_time(t_col: float, dt: float, t_acq: float) -> float:
    """Eq. 4: :math:`t'_{stop} = \\max(0, t_{col} - \\Delta t - t_{acq})` [s]."""
    if math.isnan(t_col):
        return 0.0  # fail closed: an unknown time to collision leaves no time to stop
    return max(0.0, t_col - dt - t_acq)


def braking_velocity_limits(
    t_stop_available: float, profile: RobotProfile | JointArrays
) -> FloatArray:
    """Eq. 5 (corrected): :math:`|\\dot q_{brake}|` [rad/s], shape (n,).

    The largest speed of each joint from which Eq. 3 still stops within ``t_stop_available``:
    ``clip((t'_stop - 2.5 a_i / j_i) * a_i, 0, qd_max_i)``. The safe interval of Eq. 6 is
    ``[-qd_brake, qd_brake]``.

    Compiled, one joint: :func:`braking_velocity_limit_1`.
    """
    lim = _limits(profile)
    t = 0.0 if math.isnan(t_stop_available) else t_stop_available
    out: FloatArray = np.clip((t - 2.5 * lim.qdd_max / lim.qddd_max) * lim.qdd_max, 0.0, lim.qd_max)
    return out


@jit
def braking_velocity_limit_1(t_stop_available: float, A: float, J: float, qd_max: float) -> float:
    """:func:`braking_velocity_limits` (Eq. 5) for one joint [rad/s], as the controller's
    compiled period applies it (``t_stop_available`` finite)."""
    return min(max((t_stop_available - 2.5 * A / J) * A, 0.0), qd_max)


@dataclass(frozen=True)
class BrakingRollout:
    """The time-optimal jerk-limited stop of one joint from (qd, qdd) to rest.

    Three constant-jerk phases ``(jerk [rad/s^3], duration [s])``; ``duration_s`` is their sum
    and ``travel_rad`` the joint displacement until rest (signed).
    """

    duration_s: float
    travel_rad: float
    phases: tuple[tuple[float, float], ...]


def _integrate(v: float, a: float, phases: tuple[tuple[float, float], ...]) -> float:
    """Position change over constant-jerk phases from velocity v, acceleration a."""
    p = 0.0
    for j, t in phases:
        p += v * t + 0.5 * a * t * t + j * t * t * t / 6.0
        v += a * t + 0.5 * j * t * t
        a += j * t
    return p


def braking_rollout(qd: float, qdd: float, a_max: float, j_max: float) -> BrakingRollout:
    """Time-optimal stop of one joint from velocity ``qd`` [rad/s], acceleration ``qdd``.

    ``|qdd|`` is clipped to ``a_max`` [rad/s^2]; jerk is bounded by ``j_max`` [rad/s^3].
    With ``v_r = qd + qdd |qdd| / (2 j)`` the velocity reached by releasing the acceleration at
    once: if ``v_r >= 0`` the joint decelerates to a peak ``-a_p``, with
    ``a_p^2 = j qd + qdd^2 / 2`` (capped at ``a_max`` with a constant-deceleration phase);
    if ``v_r < 0`` the mirrored problem is solved. This is what Ruckig returns for a
    velocity-interface stop (the tests check it to 1e-9 s).

    Compiled (the duration): :func:`svcctl.core.braking.discrete.stop_duration_1`.
    """
    A, J = float(a_max), float(j_max)
    v0 = float(qd)
    a0 = min(max(float(qdd), -A), A)
    if v0 == 0.0 and a0 == 0.0:
        return BrakingRollout(0.0, 0.0, ())
    sign = 1.0
    if v0 + a0 * abs(a0) / (2.0 * J) < 0.0:
        sign, v0, a0 = -1.0, -v0, -a0
    ap_sq = J * v0 + 0.5 * a0 * a0
    ap = math.sqrt(max(ap_sq, 0.0))
    if ap <= A:
        phases: tuple[tuple[float, float], ...] = ((-J, (a0 + ap) / J), (J, ap / J))
    else:
        t_const = (v0 + 0.5 * a0 * a0 / J - A * A / J) / A
        phases = ((-J, (a0 + A) / J), (0.0, max(t_const, 0.0)), (J, A / J))
    phases = tuple((j, t) for j, t in phases if t > 0.0)
    travel = _integrate(v0, a0, phases)
    return BrakingRollout(
        duration_s=sum(t for _, t in phases),
        travel_rad=sign * travel,
        phases=tuple((sign * j, t) for j, t in phases),
    )


def braking_rollouts(
    qd: ArrayLike, qdd: ArrayLike, profile: RobotProfile | JointArrays
) -> list[BrakingRollout]:
    """:func:`braking_rollout` for every joint, in joint order."""
    lim = _limits(profile)
    qd_a = np.asarray(qd, dtype=np.float64)
    qdd_a = np.asarray(qdd, dtype=np.float64)
    return [
        braking_rollout(
            float(qd_a[i]), float(qdd_a[i]), float(lim.qdd_max[i]), float(lim.qddd_max[i])
        )
        for i in range(lim.n)
    ]


def worst_case_rollout(i: int, profile: RobotProfile | JointArrays) -> BrakingRollout:
    """Joint i's stop from full speed while still accelerating away (the state of Eq. 3)."""
    lim = _limits(profile)
    return braking_rollout(
        float(lim.qd_max[i]), float(lim.qdd_max[i]), float(lim.qdd_max[i]), float(lim.qddd_max[i])
    )


class BrakingCapability(Protocol):
    """What the controller and monitor need to know about how the robot can brake.

    :class:`ConstantLimitsBraking` implements it with the sheet's constant limits (Eq. 3-5); a
    state-dependent model (paper Section V, Eq. 12-13) can sit beside it.
    """

    def stop_time_s(self, qd: FloatArray) -> float: ...

    def braking_limits(self, t_stop_available_s: float) -> FloatArray: ...


@dataclass(frozen=True)
class ConstantLimitsBraking:
    """Braking with constant acceleration and jerk limits (paper Eq. 3-5)."""

    limits: JointArrays

    def stop_time_s(self, qd: FloatArray) -> float:
        return stopping_time(qd, self.limits)

    def braking_limits(self, t_stop_available_s: float) -> FloatArray:
        return braking_velocity_limits(t_stop_available_s, self.limits)


# --- The discrete robot ------------------------------------------------------------------------
#
