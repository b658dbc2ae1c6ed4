r"""Joint velocity bounds for the next command that the robot can always execute and brake from.

Eq. 5-6 give the safe band :math:`|\dot q_i| \le |\dot q_{brake,i}|`. The band shrinks at
:math:`a_i` per second while the assumed person closes in, but a joint cruising at constant
speed needs :math:`a_i / j_i` to build up that deceleration, so a command simply clipped to
Eq. 5 is one the rate limiter must clip in turn (DESIGN.md, "a known subtlety").

The bound used here is exact and recursively feasible. Let :math:`D(\dot q, \ddot q)` be the
duration of the time-optimal jerk-limited stop from that state
(:func:`stop_duration`, the closed form of :func:`svcctl.core.braking.braking_rollout`) and

.. math:: T_i = t'_{stop} - 2.5\, a_i / j_i

the time left until Eq. 5's band of joint i reaches zero. The next command :math:`c_i` (reached
after one period with acceleration :math:`(c_i - \dot q_i)/\Delta t`) must satisfy

.. math:: D\big(c_i, (c_i - \dot q_i)/\Delta t\big) \le T_i,

and lie in what the rate limiter accepts in one period,
:math:`c_i - \dot q_i \in \Delta t\,[\max(-a_i, \ddot q_i - j_i\Delta t), \min(a_i, \ddot q_i + j_i\Delta t)]`.

Why this keeps the velocity inside Eq. 5's band: a stop that ends by :math:`T_i` with
:math:`|\ddot q| \le a_i` satisfies :math:`|\dot q(\tau)| \le a_i (T_i - \tau)`, which is Eq. 5's
band as it shrinks. Why it stays feasible: following the stop profile for one period leaves a
state whose stop ends :math:`\Delta t` sooner, while :math:`T_i` drops by at most
:math:`\Delta t` per period for a person no faster than v_h. It also releases the deceleration
in time near rest (the stop profile ends with :math:`\ddot q = 0`), so joints do not undershoot
through zero. When :math:`T_i \le 0` the only admissible state is rest.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def stop_duration(qd: FloatArray, qdd: FloatArray, A: FloatArray, J: FloatArray) -> FloatArray:
    """Duration [s] of the time-optimal stop from (qd [rad/s], qdd [rad/s^2]), per joint.

    Vectorised closed form of :func:`svcctl.core.braking.braking_rollout` (same case split:
    mirror when releasing the acceleration at once would cross zero; cruise at -a when the
    deceleration peak ``a_p = sqrt(j qd + qdd^2 / 2)`` would exceed ``a``).
    """
    a = np.clip(qdd, -A, A)
    v_release = qd + a * np.abs(a) / (2.0 * J)
    sign = np.where(v_release < 0.0, -1.0, 1.0)
    v, a = sign * qd, sign * a
    ap = np.sqrt(np.maximum(J * v + 0.5 * a * a, 0.0))
    cruise = ap > A
    t_cruise = (a + A) / J + (v + 0.5 * a * a / J - A * A / J) / A + A / J
    t_short = (a + 2.0 * ap) / J
    out: FloatArray = np.where(cruise, t_cruise, t_short)
    return out


#: Slack on D <= T [s]: floating-point round-off only.
_T_TOLERANCE_S = 1e-9


def _upper(
    v0: FloatArray, a0: FloatArray, T: FloatArray, A: FloatArray, J: FloatArray, dt: float
) -> tuple[FloatArray, BoolArray, BoolArray]:
    """Largest next velocity c with D(c, (c - v0)/dt) <= T, inside the one-period reach.

    Returns (c, feasible, limiting): ``limiting`` marks joints where the safety condition, not
    the one-period reach, sets the bound.
    """
    a_top = np.minimum(A, a0 + J * dt)
    a_bot = np.maximum(-A, a0 - J * dt)
    c_top = v0 + a_top * dt
    top_ok = stop_duration(c_top, a_top, A, J) <= T + _T_TOLERANCE_S
    negative_branch = c_top + a_top * np.abs(a_top) / (2.0 * J) < 0.0
    # Positive branch: D grows with the next acceleration a_n; solve D = T for a_n.
    with np.errstate(invalid="ignore"):
        # No constant-deceleration phase: (a_n + 2 sqrt(J c + a_n^2 / 2)) / J = T.
        b = 4.0 * J * dt + 2.0 * J * T
        a_short = 0.5 * (-b + np.sqrt(b * b - 4.0 * (4.0 * J * v0 - J * J * T * T)))
        c_short = v0 + a_short * dt
        short_valid = (J * c_short + 0.5 * a_short * a_short <= A * A) & (a_short <= J * T)
        # With a phase at -A: c/A + (a_n + A)/J + a_n^2/(2 A J) = T.
        k = dt + A / J
        a_cruise = J * (-k + np.sqrt(k * k - 2.0 * (v0 + A * A / J - A * T) / J))
    a_star = np.where(short_valid, a_short, a_cruise)
    solved = np.isfinite(a_star) & (a_star >= a_bot - 1e-6)  # round-off of J * (...)
    a_n = np.where(top_ok, a_top, np.clip(np.nan_to_num(a_star, nan=-np.inf), a_bot, a_top))
    c = v0 + a_n * dt
    # The closed forms assume the positive branch; verify the candidate (fail closed).
    verified = stop_duration(c, a_n, A, J) <= T + _T_TOLERANCE_S
    feasible = top_ok | (~negative_branch & solved & verified)
    return c, feasible, ~top_ok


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
    """
    reach_lo = qd + np.maximum(-A, qdd - J * dt) * dt
    reach_hi = qd + np.minimum(A, qdd + J * dt) * dt
    lo = np.maximum(-qd_max, reach_lo)
    hi = np.minimum(qd_max, reach_hi)
    if safe and np.isfinite(t_stop_available_s):
        # Two periods before the band's zero: one because the robot's acceleration is piecewise
        # constant per period (its stop can last a period longer than the continuous
        # profile's), one because the command computed now is reached one period later.
        T = np.full_like(A, max(t_stop_available_s, 0.0)) - 2.5 * A / J - 2.0 * dt
        T = np.maximum(T, 0.0)
        s_hi, ok_hi, limit_hi = _upper(qd, qdd, T, A, J, dt)
        neg_lo, ok_lo, limit_lo = _upper(-qd, -qdd, T, A, J, dt)
        s_lo = -neg_lo
        lo = np.maximum(lo, s_lo)
        hi = np.minimum(hi, s_hi)
        # A joint with no admissible command (the discrete robot's last period before rest, or
        # a person faster than v_h) is pinned to its fastest admissible deceleration.
        pinned = ~(ok_hi & ok_lo) | (lo > hi)
        if np.any(pinned):
            brake = np.clip(braking_command(qd, qdd, A, J, dt), reach_lo, reach_hi)
            lo = np.where(pinned, brake, lo)
            hi = np.where(pinned, brake, hi)
        safe_hi = np.where(limit_hi | pinned, hi, np.inf)
        safe_lo = np.where(limit_lo | pinned, lo, -np.inf)
    else:
        safe_hi = np.full_like(A, np.inf)
        safe_lo = -safe_hi
        pinned = np.zeros(A.shape, dtype=bool)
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
        float(T.max()) if safe and np.isfinite(t_stop_available_s) else np.inf,
    )


def braking_command(
    qd: FloatArray, qdd: FloatArray, A: FloatArray, J: FloatArray, dt: float
) -> FloatArray:
    """The fastest admissible deceleration: the next velocity on the time-optimal stop profile.

    Used when the QP is infeasible or its solution fails the checks (fail closed).
    """
    out = np.empty_like(qd)
    for i in range(qd.shape[0]):
        out[i] = _stop_profile_velocity_after(
            float(qd[i]), float(qdd[i]), float(A[i]), float(J[i]), dt
        )
    return out


def _stop_profile_velocity_after(v: float, a: float, A: float, J: float, dt: float) -> float:
    from svcctl.core.braking import braking_rollout

    roll = braking_rollout(v, a, A, J)
    a = min(max(a, -A), A)
    t_left = dt
    for j, t in roll.phases:
        step = min(t, t_left)
        v += a * step + 0.5 * j * step * step
        a += j * step
        t_left -= step
        if t_left <= 0.0:
            break
    if t_left > 0.0:
        return 0.0
    return v
