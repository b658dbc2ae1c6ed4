r"""Joint velocity bounds for the next command that the discrete robot can always execute and
brake from.

Eq. 5-6 give the safe band :math:`|\dot q_i| \le |\dot q_{brake,i}|`. The band shrinks at
:math:`a_i` per second while the assumed person closes in, but a joint cruising at constant
speed needs :math:`a_i / j_i` to build up that deceleration, so a command simply clipped to
Eq. 5 is one the rate limiter must clip in turn (DESIGN.md, "a known subtlety").

The robot is the rate limiter of :mod:`svcctl.core.robot.kinematic`: its acceleration is constant over
each period and changes by at most :math:`u_i = j_i \Delta t` from one period to the next. Let
:math:`N^*(\dot q, \ddot q)` be the fewest periods it needs from that state to rest
(:func:`svcctl.core.braking.discrete.discrete_stop_periods`, exact) and

.. math:: n_i = \max\big(0, \lfloor (t'_{stop} - 2.5\, a_i / j_i) / \Delta t \rfloor - 1\big)

the periods left after the next one before Eq. 5's band of joint i reaches zero
(:func:`svcctl.core.braking.discrete.discrete_deadline_periods`). The next command :math:`c_i`, reached
after one period with acceleration :math:`(c_i - \dot q_i)/\Delta t`, must satisfy

.. math:: N^*\big(c_i, (c_i - \dot q_i)/\Delta t\big) \le n_i

without undershooting through zero, and lie in what the rate limiter accepts in one period. The
admissible accelerations form an interval (:func:`svcctl.core.braking.discrete.next_accel_interval`).

Why this keeps the velocity inside Eq. 5's band: a stop that ends :math:`(n_i + 1)\Delta t`
after now with :math:`|\ddot q| \le a_i` has :math:`|\dot q| \le a_i (t'_{stop} - 2.5 a_i/j_i)`
at the next period, which is the band then (it shrinks by at most :math:`a_i\Delta t` per
period for a person no faster than v_h). Why it stays feasible: the first step of the discrete
stop leaves a state whose stop takes one period less, while :math:`n_i` drops by at most one
per period. The stop releases the deceleration at the full jerk limit in time, so joints do not
undershoot through zero. When :math:`n_i = 0` the only admissible next state is rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..compiled import jit
from ..robot.kinematic import one_period_reach, one_period_reach_1
from .discrete import (
    accel_interval_1,
    braking_accel_1,
    deadline_periods_1,
    discrete_braking_accel,
    discrete_deadline_periods,
    next_accel_interval,
    release_accel,
    release_accel_1,
)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class CommandBounds:
    """Bounds on the next joint velocity command [rad/s], shape (n,) each."""

    lower: FloatArray
    upper: FloatArray
    safe_lower: FloatArray  # the person-dependent part alone (-inf where it does not limit)
    safe_upper: FloatArray  # (+inf where it does not limit): what "a safe bound binds" means
    feasible: bool
    pinned: BoolArray  # joints held to their fastest admissible deceleration
    time_left_s: float  # max_i T_i, time until the band reaches zero, less one period [s]


def command_bounds(
    qd: FloatArray,
    qdd: FloatArray,
    t_stop_available_s: float,
    A: FloatArray,
    J: FloatArray,
    qd_max: FloatArray,
    dt: float,
    q: FloatArray | None = None,
    q_min: FloatArray | None = None,
    q_max: FloatArray | None = None,
    position_margin: float = 0.0,
    safe: bool = True,
) -> CommandBounds:
    """The box of Eq. 10 for the next command: safe (see module doc), velocity, position, reach.

    ``t_stop_available_s`` is Eq. 4's :math:`t'_{stop}` as applied (inf: nobody around).
    Position limits become velocity bounds the joint can still brake from before the limit:
    :math:`\\dot q \\le -a\\tau + \\sqrt{(a\\tau)^2 + 2 a (q_{max} - q)}`, :math:`\\tau = a/j + \\Delta t`.

    Compiled: :func:`bounds_kernel`.
    """
    reach_lo, reach_hi = one_period_reach(qd, qdd, A, J, dt)
    # The velocity limit as a bound each joint can still release its acceleration before (the
    # limiter would clip a joint that reaches qd_max still accelerating).
    u = J * dt
    v_hi = np.array(
        [qd[i] - release_accel(qd_max[i] - qd[i], u[i], dt) * dt for i in range(len(qd))]
    )
    v_lo = np.array(
        [qd[i] + release_accel(qd_max[i] + qd[i], u[i], dt) * dt for i in range(len(qd))]
    )
    lo = np.maximum(np.maximum(-qd_max, reach_lo), np.minimum(v_lo, reach_hi))
    hi = np.minimum(np.minimum(qd_max, reach_hi), np.maximum(v_hi, reach_lo))
    apply_safe = safe and np.isfinite(t_stop_available_s)
    pinned = np.zeros(A.shape, dtype=bool)
    safe_hi = np.full_like(A, np.inf)
    safe_lo = -safe_hi
    if apply_safe:
        t_avail = max(t_stop_available_s, 0.0)
        for i in range(A.shape[0]):
            Ai, Ji = float(A[i]), float(J[i])
            n = discrete_deadline_periods(t_avail, Ai, Ji, dt)
            a_lo, a_hi, ok = next_accel_interval(float(qd[i]), float(qdd[i]), n, Ai, Ji, dt)
            if ok:
                lo[i] = max(lo[i], qd[i] + a_lo * dt)
                hi[i] = min(hi[i], qd[i] + a_hi * dt)
                if a_hi < min(Ai, qdd[i] + Ji * dt) - 1e-12:
                    safe_hi[i] = hi[i]
                if a_lo > max(-Ai, qdd[i] - Ji * dt) + 1e-12:
                    safe_lo[i] = lo[i]
            # No admissible command (a person faster than v_h, a band that fell faster than one
            # period's shrink): the joint is pinned to its fastest admissible deceleration.
            if ok and hi[i] < lo[i] <= hi[i] + 1e-12:
                hi[i] = lo[i]  # a box tight within round-off (riding a bound exactly)
            pinned[i] = not ok or lo[i] > hi[i]
        if np.any(pinned):
            brake = np.clip(braking_command(qd, qdd, A, J, dt), reach_lo, reach_hi)
            lo = np.where(pinned, brake, lo)
            hi = np.where(pinned, brake, hi)
            safe_hi = np.where(pinned, hi, safe_hi)
            safe_lo = np.where(pinned, lo, safe_lo)
    if q is not None and q_min is not None and q_max is not None:
        tau = A / J + dt
        room_hi = np.maximum(q_max - position_margin - q, 0.0)
        room_lo = np.maximum(q - q_min - position_margin, 0.0)
        hi = np.minimum(hi, -A * tau + np.sqrt((A * tau) ** 2 + 2.0 * A * room_hi))
        lo = np.maximum(lo, A * tau - np.sqrt((A * tau) ** 2 + 2.0 * A * room_lo))
    feasible = bool(np.all(lo <= hi + 1e-12))
    return CommandBounds(
        lo,
        hi,
        safe_lo,
        safe_hi,
        feasible,
        pinned,
        float(np.max(max(t_stop_available_s, 0.0) - 2.5 * A / J - dt)) if apply_safe else np.inf,
    )


def braking_command(
    qd: FloatArray, qdd: FloatArray, A: FloatArray, J: FloatArray, dt: float
) -> FloatArray:
    """The fastest admissible deceleration of the discrete robot: the next velocity [rad/s] of its
    time-optimal stop (:func:`svcctl.core.braking.discrete.discrete_braking_accel`: full jerk, released in
    time so that no joint undershoots through zero).

    Used when the QP is infeasible or its solution fails the checks (fail closed).

    Compiled: :func:`braking_command_kernel`.
    """
    out = np.empty_like(qd)
    for i in range(qd.shape[0]):
        a_n = discrete_braking_accel(float(qd[i]), float(qdd[i]), float(A[i]), float(J[i]), dt)
        out[i] = qd[i] + a_n * dt
    return out


# Compiled kernels: each transcribes the readable reference its docstring names.


#: Slack on D <= T [s] (floating-point round-off), as in :mod:`svcctl.core.braking.safe_bounds`.
T_TOLERANCE_S = 1e-9


@jit
def braking_command_kernel(
    qd: FloatArray, qdd: FloatArray, A: FloatArray, J: FloatArray, dt: float, out: FloatArray
) -> None:
    """:func:`svcctl.core.braking.safe_bounds.braking_command` into ``out``."""
    for i in range(qd.shape[0]):
        out[i] = qd[i] + braking_accel_1(qd[i], qdd[i], A[i], J[i], dt) * dt


@jit
def bounds_kernel(
    qd: FloatArray,
    qdd: FloatArray,
    t_avail: float,
    A: FloatArray,
    J: FloatArray,
    qd_max: FloatArray,
    dt: float,
    q: FloatArray,
    q_min: FloatArray,
    q_max: FloatArray,
    margin: float,
    safe: bool,
    use_position: bool,
    lo: FloatArray,
    hi: FloatArray,
    safe_lo: FloatArray,
    safe_hi: FloatArray,
    pinned: BoolArray,
) -> float:
    """:func:`svcctl.core.braking.safe_bounds.command_bounds` without the pinned joints' braking
    command (the caller fills those in). Writes the outputs; returns max_i T_i [s]
    (t'_stop - 2.5 a_i / j_i - dt)."""
    n = qd.shape[0]
    apply_safe = safe and math.isfinite(t_avail)
    t_left = -math.inf
    for i in range(n):
        reach_lo, reach_hi = one_period_reach_1(qd[i], qdd[i], A[i], J[i], dt)
        u = J[i] * dt
        # The velocity limit as a bound the joint can still release its acceleration before.
        v_hi = qd[i] - release_accel_1(qd_max[i] - qd[i], u, dt) * dt
        v_lo = qd[i] + release_accel_1(qd_max[i] + qd[i], u, dt) * dt
        low = max(-qd_max[i], reach_lo, min(v_lo, reach_hi))
        high = min(qd_max[i], reach_hi, max(v_hi, reach_lo))
        pinned[i] = False
        safe_lo[i] = -math.inf
        safe_hi[i] = math.inf
        if apply_safe:
            t_left = max(t_left, max(t_avail, 0.0) - 2.5 * A[i] / J[i] - dt)
            periods = deadline_periods_1(max(t_avail, 0.0), A[i], J[i], dt)
            a_lo, a_hi, ok = accel_interval_1(qd[i], qdd[i], periods, A[i], J[i], dt)
            lim_lo = lim_hi = False
            if ok:
                lim_lo = a_lo > max(-A[i], qdd[i] - J[i] * dt) + 1e-12
                lim_hi = a_hi < min(A[i], qdd[i] + J[i] * dt) - 1e-12
                low = max(low, qd[i] + a_lo * dt)
                high = min(high, qd[i] + a_hi * dt)
            if ok and high < low <= high + 1e-12:
                high = low  # a box tight within round-off (riding a bound exactly)
            if not ok or low > high:
                pinned[i] = True
            if lim_hi or pinned[i]:
                safe_hi[i] = high
            if lim_lo or pinned[i]:
                safe_lo[i] = low
        if use_position:
            tau = A[i] / J[i] + dt
            room_hi = max(q_max[i] - margin - q[i], 0.0)
            room_lo = max(q[i] - q_min[i] - margin, 0.0)
            high = min(high, -A[i] * tau + math.sqrt((A[i] * tau) ** 2 + 2.0 * A[i] * room_hi))
            low = max(low, A[i] * tau - math.sqrt((A[i] * tau) ** 2 + 2.0 * A[i] * room_lo))
        lo[i] = low
        hi[i] = high
    return t_left if apply_safe else math.inf
