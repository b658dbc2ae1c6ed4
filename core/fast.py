"""The 1 kHz fast path: the per-period safety math compiled with numba.

Each function here is a scalar, loop-per-joint transcription of a readable numpy reference
(named in its docstring); the tests check every kernel against its reference on random
states. numpy calls on 7-element arrays cost about a microsecond each in overhead, so the
reference takes ~300 us per period where these take a few.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
F = TypeVar("F", bound=Callable[..., Any])

#: Slack on D <= T [s] (floating-point round-off), as in :mod:`svcctl.core.braking.safe_bounds`.
T_TOLERANCE_S = 1e-9


def _jit(fn: F) -> F:
    """Compile ``fn`` with numba (cached on disk beside the module after the first run)."""
    return cast(F, numba.njit(cache=True)(fn))


@_jit
def stop_duration_1(v: float, a: float, A: float, J: float) -> float:
    """:func:`svcctl.core.braking.safe_bounds.stop_duration` for one joint [s]."""
    a = min(max(a, -A), A)
    if v + a * abs(a) / (2.0 * J) < 0.0:
        v, a = -v, -a
    ap = math.sqrt(max(J * v + 0.5 * a * a, 0.0))
    if ap > A:
        return (a + A) / J + (v + 0.5 * a * a / J - A * A / J) / A + A / J
    return (a + 2.0 * ap) / J


#: Velocity and acceleration round-off in the discrete stop conditions, as in
#: :mod:`svcctl.core.braking.capability` (REST_TOLERANCE [rad/s], ACCEL_TOLERANCE [rad/s^2]).
REST_TOLERANCE = 1e-12
ACCEL_TOLERANCE = 1e-9


@_jit
def stop_sum_1(x: float, n: int, A: float, u: float) -> float:
    """:func:`svcctl.core.braking.capability.discrete_stop_sum` in closed form (arithmetic series)."""
    if n <= 0:
        return 0.0
    nf = float(n)
    # Terms k < kc follow the ramp down x - (k+1) u, the rest the ramp up -(n-k) u; each is
    # clipped at -A.
    kc = min(max(math.floor((x / u + nf - 1.0) / 2.0) + 1.0, 0.0), nf)
    kd = min(max(math.floor((x + A) / u), 0.0), kc)
    jr = min(max(math.floor(A / u), 0.0), nf - kc)
    return (
        kd * x - u * kd * (kd + 1.0) / 2.0 - A * (kc - kd)
        - u * jr * (jr + 1.0) / 2.0 - A * (nf - kc - jr)
    )  # fmt: skip


@_jit
def _stop_sum_slope(x: float, n: int, A: float, u: float) -> float:
    """d/dx of :func:`stop_sum_1` (from the right): the unclipped ramp-down terms."""
    nf = float(n)
    kc = min(max(math.floor((x / u + nf - 1.0) / 2.0) + 1.0, 0.0), nf)
    return min(max(math.floor((x + A) / u), 0.0), kc)


@_jit
def release_sum_1(x: float, u: float) -> float:
    """:func:`svcctl.core.braking.capability.release_sum` in closed form."""
    if x >= -u:
        return 0.0
    m = math.ceil(-x / u) - 1.0
    return m * x + u * m * (m + 1.0) / 2.0


@_jit
def release_accel_1(v: float, u: float, dt: float) -> float:
    """:func:`svcctl.core.braking.capability.release_accel` in closed form.

    With p periods of release (p (p+1)/2 >= v / (u dt), the smallest such p >= 1) the lowest
    acceleration is ``-v / (p dt) - u (p - 1) / 2``.
    """
    if v <= 0.0:
        return -v / dt
    w = v / (u * dt)
    p = max(math.ceil((math.sqrt(1.0 + 8.0 * w) - 1.0) / 2.0), 1.0)
    while p > 1.0 and (p - 1.0) * p / 2.0 >= w:
        p -= 1.0
    while p * (p + 1.0) / 2.0 < w:
        p += 1.0
    return -v / (p * dt) - u * (p - 1.0) / 2.0


@_jit
def _releases_in_time(v: float, a: float, u: float, dt: float) -> bool:
    return v + dt * release_sum_1(a, u) >= -REST_TOLERANCE


@_jit
def _stops_within(v: float, a: float, n: int, A: float, u: float, dt: float) -> bool:
    """:func:`svcctl.core.braking.capability.stops_within`."""
    return (
        abs(a) <= (n + 1) * u + ACCEL_TOLERANCE
        and v + dt * stop_sum_1(a, n, A, u) <= REST_TOLERANCE
    )


@_jit
def stop_periods_1(v: float, a: float, A: float, J: float, dt: float) -> int:
    """:func:`svcctl.core.braking.capability.discrete_stop_periods`, searched from the continuous stop."""
    u = J * dt
    if abs(v) <= REST_TOLERANCE and abs(a) <= u + ACCEL_TOLERANCE:
        return 0
    if not (v > REST_TOLERANCE or (abs(v) <= REST_TOLERANCE and a > 0.0)):
        v, a = -v, -a
    if not _releases_in_time(v, a, u, dt):
        v, a = -v, -a
    guess = max(int(stop_duration_1(v, a, A, J) / dt), 1)
    # lo: not enough periods (0 never is: the joint is not at rest); hi: enough.
    if _stops_within(v, a, guess, A, u, dt):
        hi, step = guess, 1
        lo = hi - step
        while lo >= 1 and _stops_within(v, a, lo, A, u, dt):
            hi = lo
            step *= 2
            lo = hi - step
        lo = max(lo, 0)
    else:
        lo, step = guess, 1
        hi = lo + step
        while not _stops_within(v, a, hi, A, u, dt):
            lo = hi
            step *= 2
            hi = lo + step
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if _stops_within(v, a, mid, A, u, dt):
            hi = mid
        else:
            lo = mid
    return hi


@_jit
def braking_accel_1(v: float, a: float, A: float, J: float, dt: float) -> float:
    """:func:`svcctl.core.braking.capability.discrete_braking_accel` (the time-optimal braking step)."""
    u = J * dt
    if abs(v) <= REST_TOLERANCE and abs(a) <= u + ACCEL_TOLERANCE:
        return 0.0
    s = 1.0 if v > REST_TOLERANCE or (abs(v) <= REST_TOLERANCE and a > 0.0) else -1.0
    v, a = s * v, s * a
    lo, hi = max(-A, a - u), min(A, a + u)
    return s * min(max(lo, release_accel_1(v, u, dt)), hi)


@_jit
def cap_upper_1(
    v: float, lo: float, hi: float, n: int, A: float, J: float, dt: float
) -> tuple[float, float]:
    """:func:`svcctl.core.braking.capability.cap_interval`: the x in [lo, hi] with
    ``v + x dt + S_n(x) dt <= 0``, an interval [lo, x_max] (lo > hi when empty). The upper end
    by Newton's method on that convex piecewise-linear function (bracketed, from above, each
    step aimed just below the root)."""
    u = J * dt
    if lo > hi:
        return lo, hi
    h_hi = v + hi * dt + dt * stop_sum_1(hi, n, A, u)
    if h_hi <= 0.0:
        return lo, hi
    h_lo = v + lo * dt + dt * stop_sum_1(lo, n, A, u)
    if h_lo > REST_TOLERANCE:
        return 1.0, 0.0
    if h_lo > 0.0:  # tight within round-off: only lo, which carries the residual no further
        return lo, lo
    good, bad, x, hx = lo, hi, hi, h_hi
    for _ in range(200):
        slope = dt * (1.0 + _stop_sum_slope(x, n, A, u))
        x_new = x - hx / slope * (1.0 + 1e-9) - 1e-15  # aim just below the root
        if not good < x_new < bad:
            x_new = 0.5 * (good + bad)
        x = x_new
        hx = v + x * dt + dt * stop_sum_1(x, n, A, u)
        if hx <= 0.0:
            good = x
            if hx >= -1e-14:
                break
        else:
            bad = x
        if bad - good <= 1e-13 * max(1.0, abs(bad)):
            break
    return lo, good


@_jit
def accel_interval_1(
    v: float, a: float, n: int, A: float, J: float, dt: float
) -> tuple[float, float, bool]:
    """:func:`svcctl.core.braking.capability.next_accel_interval`."""
    s = 1.0 if v > 0.0 or (v == 0.0 and a >= 0.0) else -1.0
    v, a = s * v, s * a
    u = J * dt
    fit = (n + 1) * u + ACCEL_TOLERANCE
    r_lo, r_hi = max(-A, a - u, -fit), min(A, a + u, fit)
    a_rel = release_accel_1(v, u, dt)
    if a_rel <= r_hi + ACCEL_TOLERANCE:  # releasing at once is enough, within round-off
        a_rel = min(a_rel, r_hi)
    p_lo, p_hi = cap_upper_1(v, max(r_lo, a_rel), r_hi, n, A, J, dt)
    m_lo, m_hi = cap_upper_1(-v, -min(r_hi, a_rel), -r_lo, n, A, J, dt)
    lo, hi = -m_hi, -m_lo
    if p_lo <= p_hi and m_lo <= m_hi:
        lo, hi = min(lo, p_lo), max(hi, p_hi)
    elif p_lo <= p_hi:
        lo, hi = p_lo, p_hi
    elif not m_lo <= m_hi:
        return 0.0, 0.0, False
    return (lo, hi, True) if s > 0.0 else (-hi, -lo, True)


@_jit
def deadline_periods_1(t_avail: float, A: float, J: float, dt: float) -> int:
    """:func:`svcctl.core.braking.capability.discrete_deadline_periods` (finite t_avail)."""
    return max(0, math.floor((t_avail - 2.5 * A / J) / dt + 1e-9) - 1)


@_jit
def braking_command_kernel(
    qd: FloatArray, qdd: FloatArray, A: FloatArray, J: FloatArray, dt: float, out: FloatArray
) -> None:
    """:func:`svcctl.core.braking.safe_bounds.braking_command` into ``out``."""
    for i in range(qd.shape[0]):
        out[i] = qd[i] + braking_accel_1(qd[i], qdd[i], A[i], J[i], dt) * dt


@_jit
def _rollout_1(v: float, a: float, A: float, J: float, dt: float) -> int:
    """Periods until one joint is at rest, braking with :func:`braking_accel_1` through the rate
    limiter's arithmetic."""
    u = J * dt
    k = 0
    while not (abs(v) <= REST_TOLERANCE and abs(a) <= u + ACCEL_TOLERANCE):
        c = v + braking_accel_1(v, a, A, J, dt) * dt
        a_n = min(max((c - v) / dt, a - u), a + u)
        a = min(max(a_n, -A), A)
        v = v + a * dt
        k += 1
        if k > 100_000_000:
            break
    return k


@_jit
def monitor_periods_kernel(
    qd: FloatArray,
    qdd: FloatArray,
    A: FloatArray,
    J: FloatArray,
    dt: float,
    t_col: FloatArray,
    out: FloatArray,
) -> None:
    """The monitor's stop count per row (T, n) -> ``out`` (T,): the exact count of
    :func:`stop_periods_1` for every joint, and wherever it comes within two periods of the time
    to collision ``t_col`` (T,) [s], also the explicit roll-out of :func:`_rollout_1` (the
    larger of the two is kept; they agree, tests/core/test_fast.py)."""
    rows, n = qd.shape
    for r in range(rows):
        worst = 0
        for i in range(n):
            worst = max(worst, monitor_periods_1(qd[r, i], qdd[r, i], A[i], J[i], dt, t_col[r]))
        out[r] = worst


@_jit
def monitor_periods_1(v: float, a: float, A: float, J: float, dt: float, t_col: float) -> int:
    """:func:`monitor_periods_kernel` for one joint: the exact count of :func:`stop_periods_1`,
    and within two periods of ``t_col`` [s] the larger of it and the roll-out's."""
    k = stop_periods_1(v, a, A, J, dt)
    if k * dt >= t_col - 2.0 * dt:
        k = max(k, _rollout_1(v, a, A, J, dt))
    return k


@_jit
def rollout_periods_kernel(
    qd: FloatArray, qdd: FloatArray, A: FloatArray, J: FloatArray, dt: float, out: FloatArray
) -> None:
    """The monitor's roll-out: per row of ``qd``/``qdd`` (T, n), the periods until every joint
    is at rest braking with :func:`braking_accel_1` through the rate limiter's arithmetic
    (:func:`svcctl.core.braking.capability.discrete_rollout`), into ``out`` (T,)."""
    rows, n = qd.shape
    for r in range(rows):
        worst = 0
        for i in range(n):
            v, a = qd[r, i], qdd[r, i]
            u = J[i] * dt
            k = 0
            while not (abs(v) <= REST_TOLERANCE and abs(a) <= u + ACCEL_TOLERANCE):
                c = v + braking_accel_1(v, a, A[i], J[i], dt) * dt
                a_n = min(max((c - v) / dt, a - u), a + u)
                a = min(max(a_n, -A[i]), A[i])
                v = v + a * dt
                k += 1
                if k > 100_000_000:
                    break
            worst = max(worst, k)
        out[r] = worst


@_jit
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
        reach_lo = qd[i] + max(-A[i], qdd[i] - J[i] * dt) * dt
        reach_hi = qd[i] + min(A[i], qdd[i] + J[i] * dt) * dt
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


@_jit
def qp_kernel(
    J: FloatArray,
    v_fb: FloatArray,
    v_traj: FloatArray,
    qd_reg: FloatArray,
    w_reg: float,
    qd_brake: FloatArray,
    s_override: float,
    s_prev: float,
    s_rise: float,
    lo: FloatArray,
    hi: FloatArray,
    safe_lo: FloatArray,
    safe_hi: FloatArray,
    H: FloatArray,
    g: FloatArray,
    u: FloatArray,
) -> tuple[float, bool, bool]:
    """Eq. 10 without bounds and the time scaling of :mod:`svcctl.core.control.controller`.

    Fills ``H = 2 (J^T J + w I)`` and ``g = -2 (J^T v_des + w qd_reg)`` for the box QP (with
    ``v_des = v_fb + s v_traj``) and ``u = -H^{-1} g``, the unconstrained optimum. ``s`` is
    ``min(1, min_i qd_brake_i / |u_ff,i|, s_prev + s_rise)`` (``s_override`` replaces the band
    when it is not NaN: the baselines). Returns (s, u inside [lo, hi], a safe bound binds).
    """
    m, n = J.shape
    rhs_fb = np.empty(n)
    rhs_ff = np.empty(n)
    for i in range(n):
        sf = 0.0
        st = 0.0
        for r in range(m):
            sf += J[r, i] * v_fb[r]
            st += J[r, i] * v_traj[r]
        rhs_fb[i] = 2.0 * (sf + w_reg * qd_reg[i])
        rhs_ff[i] = 2.0 * st
        for j in range(i, n):
            h = 0.0
            for r in range(m):
                h += J[r, i] * J[r, j]
            H[i, j] = 2.0 * h
            H[j, i] = 2.0 * h
        H[i, i] += 2.0 * w_reg
    # Cholesky H = L L^T, then both solves.
    L = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            acc = H[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            if i == j:
                if acc <= 0.0:
                    return 0.0, False, True
                L[i, i] = math.sqrt(acc)
            else:
                L[i, j] = acc / L[j, j]
    u_fb = np.empty(n)
    u_ff = np.empty(n)
    for col in range(2):
        b = rhs_fb if col == 0 else rhs_ff
        y = np.empty(n)
        for i in range(n):
            acc = b[i]
            for k in range(i):
                acc -= L[i, k] * y[k]
            y[i] = acc / L[i, i]
        x = u_fb if col == 0 else u_ff
        for i in range(n - 1, -1, -1):
            acc = y[i]
            for k in range(i + 1, n):
                acc -= L[k, i] * x[k]
            x[i] = acc / L[i, i]
    if math.isnan(s_override):
        s_band = math.inf
        for i in range(n):
            need = abs(u_ff[i])
            if need > 1e-12:
                s_band = min(s_band, qd_brake[i] / need)
    else:
        s_band = s_override
    s = max(min(1.0, s_band, s_prev + s_rise), 0.0)
    inside = True
    binds = s < 1.0
    for i in range(n):
        u[i] = u_fb[i] + s * u_ff[i]
        g[i] = -(rhs_fb[i] + s * rhs_ff[i])
        if not (lo[i] <= u[i] <= hi[i]):  # also False for NaN
            inside = False
        if u[i] > safe_hi[i] or u[i] < safe_lo[i]:
            binds = True
    return s, inside, binds


@_jit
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


@_jit
def pose_error_kernel(
    R: FloatArray, p: FloatArray, R_t: FloatArray, p_t: FloatArray, e: FloatArray
) -> None:
    """:func:`svcctl.core.robot.kinematics.pose_error` into ``e`` (6,): ``[p_t - p; log3(R_t R^T)]``."""
    E = R_t @ R.T
    for i in range(3):
        e[i] = p_t[i] - p[i]
    vx = E[2, 1] - E[1, 2]
    vy = E[0, 2] - E[2, 0]
    vz = E[1, 0] - E[0, 1]
    c = min(max(0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0), -1.0), 1.0)
    theta = math.acos(c)
    if theta < 1e-6:
        k = 0.5 + theta * theta / 12.0  # theta / (2 sin theta), to second order
    elif theta < math.pi - 1e-6:
        k = theta / (2.0 * math.sin(theta))
    else:  # a half turn: (E + I) / 2 = u u^T, the axis from its largest column
        kk = 0
        for r in range(1, 3):
            if E[r, r] > E[kk, kk]:
                kk = r
        uk = math.sqrt(max(0.5 * (E[kk, kk] + 1.0), 1e-300))
        for r in range(3):
            e[3 + r] = theta * (0.5 * (E[r, kk] + E[kk, r]) / (2.0 * uk) if r != kk else uk)
        return
    e[3], e[4], e[5] = k * vx, k * vy, k * vz


@_jit
def _rot_mul(A: FloatArray, B: FloatArray, out: FloatArray) -> None:
    """``out = A B`` for 3 x 3 rotations, summed in the order pinocchio's Eigen build does
    (rows 0 and 1 as two-lane packets, left to right; row 2 as a reduction, x0 + (x1 + x2)):
    the same bits as ``SE3 * SE3``."""
    for i in range(3):
        for j in range(3):
            x0, x1, x2 = A[i, 0] * B[0, j], A[i, 1] * B[1, j], A[i, 2] * B[2, j]
            out[i, j] = (x0 + x1) + x2 if i < 2 else x0 + (x1 + x2)


@_jit
def _rot_apply(A: FloatArray, v: FloatArray, t: FloatArray, out: FloatArray) -> None:
    """``out = t + A v`` (3,), in the order of :func:`_rot_mul`."""
    for i in range(3):
        x0, x1, x2 = A[i, 0] * v[0], A[i, 1] * v[1], A[i, 2] * v[2]
        out[i] = t[i] + ((x0 + x1) + x2 if i < 2 else x0 + (x1 + x2))


@_jit
def _cross_into(a: Any, b: Any, out: Any) -> None:
    """``out = a x b`` (3,) (Eigen's ``cross``)."""
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@_jit
def forward_kinematics_kernel(
    q: FloatArray, R_joint: FloatArray, p_joint: FloatArray, axis: Any, R_i: FloatArray,
    p_i: FloatArray, J_world: FloatArray,
) -> None:  # fmt: skip
    """pinocchio's ``computeJointJacobians`` for a serial chain of revolute joints about their
    local x, y or z axis (:class:`svcctl.core.robot.kinematics.Kinematics` checks that the model is
    one): joint i's placement in its parent (``R_joint[i]`` (3, 3), ``p_joint[i]`` (3,) [m]),
    its ``axis[i]`` (0, 1, 2) and angle ``q[i]`` [rad] give its pose in the base frame
    ``R_i[i]``, ``p_i[i]`` and the world-frame Jacobian column ``J_world[:, i]`` =
    ``[p_i x z_i; z_i]``, with pinocchio's arithmetic (``TransformRevolute``: the rotated
    columns, the third as a cross product), so the same bits."""
    c0, c1, c2, w = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    L = np.empty((3, 3))
    for i in range(q.shape[0]):
        s, c = math.sin(q[i]), math.cos(q[i])
        P = R_joint[i]
        if axis[i] == 2:
            for r in range(3):
                c0[r] = c * P[r, 0] + s * P[r, 1]
                c2[r] = P[r, 2]
            _cross_into(c2, c0, c1)
        elif axis[i] == 0:
            for r in range(3):
                c0[r] = P[r, 0]
                c1[r] = c * P[r, 1] + s * P[r, 2]
            _cross_into(c0, c1, c2)
        else:
            for r in range(3):
                c1[r] = P[r, 1]
                c2[r] = c * P[r, 2] + s * P[r, 0]
            _cross_into(c1, c2, c0)
        for r in range(3):
            L[r, 0], L[r, 1], L[r, 2] = c0[r], c1[r], c2[r]
        if i == 0:
            R_i[0] = L
            p_i[0] = p_joint[0]
        else:
            _rot_mul(R_i[i - 1], L, R_i[i])
            _rot_apply(R_i[i - 1], p_joint[i], p_i[i - 1], p_i[i])
        for r in range(3):
            w[r] = R_i[i, r, axis[i]]
            J_world[3 + r, i] = w[r]
        _cross_into(p_i[i], w, c0)
        for r in range(3):
            J_world[r, i] = c0[r]


@_jit
def frame_pose_jacobian_kernel(
    q: FloatArray, R_joint: FloatArray, p_joint: FloatArray, axis: Any, R_frame: FloatArray,
    p_frame: FloatArray, R_i: FloatArray, p_i: FloatArray, J_world: FloatArray, R: FloatArray,
    p: FloatArray, J: FloatArray,
) -> None:  # fmt: skip
    """:meth:`svcctl.core.robot.kinematics.Kinematics.update_pose_jacobian` compiled: the joints
    (:func:`forward_kinematics_kernel`), then the frame fixed in the last joint at
    (``R_frame``, ``p_frame``): its pose ``R`` (3, 3), ``p`` (3,) [m] (``updateFramePlacement``)
    and its Jacobian ``J`` (6, n) in ``LOCAL_WORLD_ALIGNED`` (``getFrameJacobian``:
    ``J = J_world`` with ``p x omega`` taken off the linear rows), the same bits."""
    n = q.shape[0]
    forward_kinematics_kernel(q, R_joint, p_joint, axis, R_i, p_i, J_world)
    _rot_mul(R_i[n - 1], R_frame, R)
    _rot_apply(R_i[n - 1], p_frame, p_i[n - 1], p)
    pw = np.empty(3)
    for i in range(n):
        _cross_into(p, J_world[3:, i], pw)
        for r in range(3):
            J[r, i] = J_world[r, i] - pw[r]
            J[3 + r, i] = J_world[3 + r, i]


@_jit
def workspace_excess_kernel(
    q: FloatArray, speed: FloatArray, R_joint: FloatArray, p_joint: FloatArray, axis: Any,
    parent: Any, a_local: FloatArray, b_local: FloatArray, radius: FloatArray, cx: float,
    cy: float, r_circle: float, dt: float, out: FloatArray,
) -> int:  # fmt: skip
    """:func:`svcctl.core.run.monitor.workspace_excess_m` compiled, for a body whose model
    :func:`forward_kinematics_kernel` handles: per row of q (T, n) the robot's reach beyond the
    circle (centre (cx, cy), radius r_circle [m]) into ``out`` (T,), exact
    (:func:`svcctl.core.run.monitor.body_excess_m`: capsule k's ends ``R_j a_k + p_j`` in its
    parent joint j's frame, 0 the base) at the rows it evaluates, the lever-arm bound
    ``speed`` (T,) [m/s] at the rows it skips. Returns the rows evaluated exactly."""
    rows, n = q.shape
    R_i, p_i, J_w = np.empty((n + 1, 3, 3)), np.empty((n + 1, 3)), np.empty((6, n))
    R_i[0] = np.eye(3)  # the base (pinocchio's universe joint)
    p_i[0] = 0.0
    K = a_local.shape[0]
    evaluated = 0
    k = 0
    while k < rows:
        forward_kinematics_kernel(q[k], R_joint, p_joint, axis, R_i[1:], p_i[1:], J_w)
        worst = -math.inf
        for c in range(K):
            R, t = R_i[parent[c]], p_i[parent[c]]
            ends = 0.0
            for e in range(2):
                x = a_local[c] if e == 0 else b_local[c]
                # numpy's einsum sums R[i, 0] x0, R[i, 1] x1, R[i, 2] x2 left to right
                ex = ((R[0, 0] * x[0] + R[0, 1] * x[1]) + R[0, 2] * x[2]) + t[0]
                ey = ((R[1, 0] * x[0] + R[1, 1] * x[1]) + R[1, 2] * x[2]) + t[1]
                d = math.hypot(ex - cx, ey - cy)
                ends = d if e == 0 else max(ends, d)
            worst = max(worst, ends + radius[c])
        out[k] = worst - r_circle
        evaluated += 1
        margin = -out[k]
        k += 1
        while k < rows:
            margin -= dt * max(speed[k - 1], speed[k])
            if margin <= 1e-6:  # close enough to the circle: evaluate this row exactly
                break
            out[k] = -margin
            k += 1
    return evaluated


@_jit
def trajectory_sample_kernel(
    table: FloatArray, tau: float, duration_s: float, p_out: FloatArray, v_out: FloatArray
) -> float:
    """:meth:`svcctl.core.control.trajectory.Trajectory.sample_into` on its ``table`` (S, 12): the
    position [m] and velocity [m/s] at clock ``tau`` [s] into ``p_out``, ``v_out`` (3,) and the
    path covered [m] (:meth:`svcctl.core.control.trajectory.TrapezoidSegment.arc`, the same arithmetic)."""
    tau = min(max(tau, 0.0), duration_s)
    k = 0
    for i in range(table.shape[0]):  # the last segment that started by tau (bisect_right)
        if table[i, 0] <= tau:
            k = i
    T, a, v, L = table[k, 1], table[k, 2], table[k, 3], table[k, 4]
    t = min(max(tau - table[k, 0], 0.0), T)
    t_acc = v / a
    if t < t_acc:
        s, speed = 0.5 * a * t * t, a * t
    elif t > T - t_acc:
        r = T - t
        s, speed = L - 0.5 * a * r * r, a * r
    else:
        s, speed = 0.5 * a * t_acc * t_acc + v * (t - t_acc), v
    for i in range(3):  # p = start + s u, v = speed u
        p_out[i] = table[k, 6 + i] + s * table[k, 9 + i]
        v_out[i] = speed * table[k, 9 + i]
    return float(table[k, 5] + s)


@_jit
def control_kernel(
    R: FloatArray,
    p: FloatArray,
    R_t: FloatArray,
    p_t: FloatArray,
    v_traj: FloatArray,
    J: FloatArray,
    q: FloatArray,
    qd: FloatArray,
    qdd: FloatArray,
    t_avail: float,
    q_min: FloatArray,
    q_max: FloatArray,
    qd_max: FloatArray,
    A: FloatArray,
    Jk: FloatArray,
    k_p: FloatArray,
    k_p_reg: float,
    w_reg: float,
    dt: float,
    margin: float,
    safe: bool,
    band_from_box: bool,
    s_override: float,
    s_prev: float,
    s_rise: float,
    e: FloatArray,
    v_fb: FloatArray,
    qd_reg: FloatArray,
    qd_brake: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    safe_lo: FloatArray,
    safe_hi: FloatArray,
    pinned: BoolArray,
    H: FloatArray,
    g: FloatArray,
    u: FloatArray,
) -> tuple[float, bool, bool, bool, float, bool]:
    """One controller period without the rare paths: pose error (Eq. 7), Eq. 9, Eq. 5, the
    executable braking box, Eq. 10 unconstrained and the time scaling.

    Returns (s, u inside the box, a safe bound binds, any joint pinned, max_i T_i, the box is
    not empty). With
    ``band_from_box`` False the box is left as the caller filled it (sabotage modes).
    """
    n = q.shape[0]
    pose_error_kernel(R, p, R_t, p_t, e)
    for r in range(6):
        v_fb[r] = k_p[r] * e[r]
    for i in range(n):
        qd_reg[i] = k_p_reg * (0.5 * (q_max[i] + q_min[i]) - q[i])
        qd_brake[i] = min(max((t_avail - 2.5 * A[i] / Jk[i]) * A[i], 0.0), qd_max[i])
    t_left = math.inf
    if band_from_box:
        t_left = bounds_kernel(
            qd, qdd, t_avail, A, Jk, qd_max, dt, q, q_min, q_max, margin, safe, True,
            lo, hi, safe_lo, safe_hi, pinned,
        )  # fmt: skip
    any_pinned = False
    feasible = True
    for i in range(n):
        if pinned[i]:
            any_pinned = True
        if not lo[i] <= hi[i] + 1e-12:
            feasible = False
    # The time scaling follows the bound the box enforces: the steady speed from which the
    # discrete joint still rests within the deadline (below Eq. 5's band when a/j is long).
    qd_scale = qd_brake.copy()
    if safe and band_from_box and math.isfinite(t_avail):
        for i in range(n):
            periods = deadline_periods_1(max(t_avail, 0.0), A[i], Jk[i], dt)
            steady = -dt * stop_sum_1(0.0, periods, A[i], Jk[i] * dt)
            qd_scale[i] = min(qd_scale[i], max(steady, 0.0))
    s, inside, binds = qp_kernel(
        J, v_fb, v_traj, qd_reg, w_reg, qd_scale, s_override, s_prev, s_rise,
        lo, hi, safe_lo, safe_hi, H, g, u,
    )  # fmt: skip
    return s, inside and feasible, binds, any_pinned, t_left, feasible


@_jit
def controller_period_kernel(
    q: FloatArray, qd: FloatArray, qdd: FloatArray, tau: float, t_avail: float, safe: bool,
    band_from_box: bool, s_override: float, s_prev: float, R_joint: FloatArray,
    p_joint: FloatArray, axis: Any, R_frame: FloatArray, p_frame: FloatArray,
    table: FloatArray, duration_s: float, R_t: FloatArray, lim: FloatArray, k_p: FloatArray,
    gains: FloatArray, p_t: FloatArray, v_traj: FloatArray, e: FloatArray, v_fb: FloatArray,
    ws: FloatArray, pinned: BoolArray, H: FloatArray,
) -> tuple[float, bool, bool, bool, float, bool]:  # fmt: skip
    """:meth:`svcctl.core.control.controller.Controller.step`'s compiled period in one call: the
    kinematics (:func:`frame_pose_jacobian_kernel`), the task at clock ``tau``
    (:func:`trajectory_sample_kernel` into ``p_t`` and ``v_traj[:3]``) and
    :func:`control_kernel`. The arrays are packed: ``lim`` (5, n) = q_min, q_max, qd_max,
    qdd_max, qddd_max; ``gains`` = k_p_reg, w_reg, dt, position margin, time-scale rise per
    period; ``ws`` (8, n) = qd_reg, qd_brake, lo, hi, safe_lo, safe_hi, u, g (the outputs).
    Returns what :func:`control_kernel` returns."""
    n = q.shape[0]
    R, p, J = np.empty((3, 3)), np.empty(3), np.empty((6, n))
    R_i, p_i, J_w = np.empty((n, 3, 3)), np.empty((n, 3)), np.empty((6, n))
    frame_pose_jacobian_kernel(q, R_joint, p_joint, axis, R_frame, p_frame, R_i, p_i, J_w, R, p, J)
    trajectory_sample_kernel(table, tau, duration_s, p_t, v_traj[:3])
    return control_kernel(
        R, p, R_t, p_t, v_traj, J, q, qd, qdd, t_avail,
        lim[0], lim[1], lim[2], lim[3], lim[4], k_p, gains[0], gains[1], gains[2], gains[3],
        safe, band_from_box, s_override, s_prev, gains[4],
        e, v_fb, ws[0], ws[1], ws[2], ws[3], ws[4], ws[5], pinned, H, ws[7], ws[6],
    )  # fmt: skip


@_jit
def polish_kernel(H: FloatArray, g: FloatArray, lb: FloatArray, ub: FloatArray, x: FloatArray,
                  tol: float) -> bool:  # fmt: skip
    """:func:`svcctl.core.control.qp.polish` in place: refine ``x`` on its active set (exact KKT).

    Returns False (``x`` untouched) when the refined point leaves the box or a multiplier
    has the wrong sign; then the caller keeps the solver's ``x``.
    """
    n = x.shape[0]
    y = x.copy()
    free = np.empty(n, dtype=np.bool_)
    nf = 0
    for i in range(n):
        if x[i] <= lb[i] + tol:
            y[i] = lb[i]
            free[i] = False
        elif x[i] >= ub[i] - tol:
            y[i] = ub[i]
            free[i] = False
        else:
            free[i] = True
            nf += 1
    if nf > 0:
        idx = np.empty(nf, dtype=np.int64)
        k = 0
        for i in range(n):
            if free[i]:
                idx[k] = i
                k += 1
        M = np.empty((nf, nf))
        rhs = np.empty(nf)
        for a in range(nf):
            i = idx[a]
            acc = -g[i]
            for j in range(n):
                if not free[j]:
                    acc -= H[i, j] * y[j]
            rhs[a] = acc
            for b in range(nf):
                M[a, b] = H[i, idx[b]]
        L = np.zeros((nf, nf))  # Cholesky of the free block
        for a in range(nf):
            for b in range(a + 1):
                acc = M[a, b]
                for c in range(b):
                    acc -= L[a, c] * L[b, c]
                if a == b:
                    if acc <= 0.0:
                        return False
                    L[a, a] = math.sqrt(acc)
                else:
                    L[a, b] = acc / L[b, b]
        z = np.empty(nf)
        for a in range(nf):
            acc = rhs[a]
            for c in range(a):
                acc -= L[a, c] * z[c]
            z[a] = acc / L[a, a]
        for a in range(nf - 1, -1, -1):
            acc = z[a]
            for c in range(a + 1, nf):
                acc -= L[c, a] * z[c]
            z[a] = acc / L[a, a]
        for a in range(nf):
            y[idx[a]] = z[a]
    for i in range(n):
        if y[i] < lb[i] - 1e-12 or y[i] > ub[i] + 1e-12:
            return False
        if not free[i]:
            grad = g[i]
            for j in range(n):
                grad += H[i, j] * y[j]
            at_lb = y[i] == lb[i]
            at_ub = y[i] == ub[i]
            if at_lb and not at_ub and grad < -1e-9:
                return False
            if at_ub and not at_lb and grad > 1e-9:
                return False
    for i in range(n):
        x[i] = min(max(y[i], lb[i]), ub[i])
    return True


@_jit
def points_inside_kernel(p: FloatArray, a: FloatArray, b: FloatArray, lim: FloatArray,
                         lo: FloatArray, hi: FloatArray, out: BoolArray) -> None:  # fmt: skip
    """:func:`svcctl.core.robot.body.points_inside`: ``out[n]`` = point n within ``lim[k]`` of
    segment ``[a_k, b_k]`` for some k (``t = clip((p-a).(b-a)/|b-a|^2, 0, 1)``). Points outside
    the box [lo, hi] (which holds every grown capsule) are outside without a distance."""
    K = a.shape[0]
    for n in range(p.shape[0]):
        px, py, pz = p[n, 0], p[n, 1], p[n, 2]
        hit = False
        if lo[0] <= px <= hi[0] and lo[1] <= py <= hi[1] and lo[2] <= pz <= hi[2]:
            for k in range(K):
                abx, aby, abz = b[k, 0] - a[k, 0], b[k, 1] - a[k, 1], b[k, 2] - a[k, 2]
                apx, apy, apz = px - a[k, 0], py - a[k, 1], pz - a[k, 2]
                L2 = abx * abx + aby * aby + abz * abz
                t = 0.0
                if L2 > 0.0:
                    t = min(max((apx * abx + apy * aby + apz * abz) / L2, 0.0), 1.0)
                dx, dy, dz = apx - t * abx, apy - t * aby, apz - t * abz
                if dx * dx + dy * dy + dz * dz <= lim[k] * lim[k]:
                    hit = True
                    break
        out[n] = hit


@_jit
def ellipse_dual_kernel(
    x: FloatArray, tol: float, max_iter: int, inner_tol: float, newton_tol: float
) -> tuple[FloatArray, FloatArray]:
    """:func:`svcctl.core.perception.ellipse._dual_active_set`, compiled: the dual active-set
    method for the minimum-area enclosing ellipse of x (n, 2). Returns (c (2,), A (2, 2))."""
    n = x.shape[0]
    Q = np.empty((n, 3))
    for i in range(n):
        Q[i, 0], Q[i, 1], Q[i, 2] = x[i, 0], x[i, 1], 1.0
    _, V = np.linalg.eigh(x.T @ x)
    along = x @ V[:, 1]
    i0, i1 = int(np.argmin(along)), int(np.argmax(along))
    e0, e1 = x[i1, 0] - x[i0, 0], x[i1, 1] - x[i0, 1]
    side = e0 * (x[:, 1] - x[i0, 1]) - e1 * (x[:, 0] - x[i0, 0])
    W = np.empty(n + 8, dtype=np.int64)
    u = np.empty(n + 8)
    W[0], W[1] = i0, i1
    m = 2
    for k in (int(np.argmax(side)), int(np.argmin(side))):
        seen = False
        for a in range(m):
            if W[a] == k:
                seen = True
        if not seen and abs(side[k]) > 1e-9 * (e0 * e0 + e1 * e1):
            W[m] = k
            m += 1
    for a in range(m):
        u[a] = 1.0 / m
    Minv = np.eye(3)
    h_u = -math.inf
    for _ in range(max_iter):
        QW = Q[W[:m]]
        uw = u[:m]
        M = (QW * uw.reshape(-1, 1)).T @ QW
        Minv = np.linalg.inv(M)  # type: ignore[assignment]  # stubs widen inv's dtype
        G = QW @ Minv @ QW.T
        g = np.diag(G).copy()
        if g.max() - g.min() > 3.0 * inner_tol:
            K = np.ones((m + 1, m + 1))
            K[:m, :m] = -(G * G)
            K[m, m] = 0.0
            rhs = np.zeros(m + 1)
            rhs[:m] = -g
            D = np.linalg.lstsq(K, rhs)[0][:m]
            slope = float(g @ D)
            if slope > newton_tol:
                alpha, block = 1.0, -1
                if D.min() < 0.0:
                    best = math.inf
                    for a in range(m):
                        if D[a] < 0.0:
                            r = -uw[a] / D[a]
                            if r < best:
                                best, block = r, a
                    if best < 1.0:
                        alpha = best
                    else:
                        block = -1
                if h_u > -math.inf:
                    h0 = h_u
                else:
                    sgn, ld = np.linalg.slogdet(M)
                    h0 = ld if sgn > 0 else -math.inf
                un = uw.copy()
                found = block >= 0 and alpha <= 1e-12
                while not found and alpha > 1e-12:
                    trial = uw + alpha * D
                    sgn, ld = np.linalg.slogdet((QW * trial.reshape(-1, 1)).T @ QW)
                    h_t = ld if sgn > 0 else -math.inf
                    if h_t > h0 + 0.25 * alpha * slope:
                        un, h_u, found = trial, h_t, True
                    else:
                        alpha *= 0.5
                        block = -1
                if found:
                    un = np.maximum(un, 0.0)
                    if block >= 0:
                        un[block] = 0.0
                    if un.min() <= 1e-14:
                        mm = 0
                        for a in range(m):
                            if un[a] > 1e-14:
                                W[mm] = W[a]
                                un[mm] = un[a]
                                mm += 1
                        m = mm
                        un = un[:m].copy()
                        h_u = -math.inf
                    s = un.sum()
                    for a in range(m):
                        u[a] = un[a] / s
                    continue
        g_all = ((Q @ Minv) * Q).sum(axis=1)
        if g_all.max() <= 3.0 * (1.0 + tol):
            break
        viol = g_all > 3.0 * (1.0 + tol)
        for a in range(m):
            viol[W[a]] = False
        if not viol.any():
            break
        local = np.zeros(n, dtype=np.bool_)
        any_local = False
        for i in range(n):
            if viol[i] and g_all[i] >= g_all[i - 1] and g_all[i] >= g_all[(i + 1) % n]:
                local[i] = True
                any_local = True
        enter = np.flatnonzero(local if any_local else viol)
        if enter.size > 6:
            enter = enter[np.argsort(-g_all[enter])[:6]]
        ne = enter.size
        for j in enter:
            if m >= W.shape[0]:
                break
            k_j = g_all[j]
            lam = (k_j - 3.0) / (3.0 * (k_j - 1.0)) / ne
            for a in range(m):
                u[a] *= 1.0 - lam
            W[m] = j
            u[m] = lam
            m += 1
        h_u = -math.inf
    xw = x[W[:m]]
    uw = u[:m]
    c = uw @ xw
    d = xw - c
    S = (d * uw.reshape(-1, 1)).T @ d
    A = np.linalg.inv(S) / 2.0
    return c, A  # type: ignore[return-value, unused-ignore]  # some stubs widen inv's dtype


@_jit
def _store_point(out: Any, i: int, j: int, x: float, y: float, z: float) -> None:
    """``out[i, j] = (x, y, z)``, or all-NaN for a point without a return (a coordinate
    NaN/Inf, or exactly (0, 0, 0)), as :func:`svcctl.core.bags.pointcloud2.decode_xyz` marks it."""
    if (
        math.isfinite(x)
        and math.isfinite(y)
        and math.isfinite(z)
        and not (x == 0.0 and y == 0.0 and z == 0.0)
    ):
        out[i, j, 0], out[i, j, 1], out[i, j, 2] = x, y, z
    else:
        nan = np.float32(np.nan)
        out[i, j, 0], out[i, j, 1], out[i, j, 2] = nan, nan, nan


@_jit
def decode_xyz_kernel(view: Any, out: Any) -> None:
    """:func:`svcctl.core.bags.pointcloud2.decode_xyz`'s packed float32 path in one pass:
    copy the (strided) view (H, W, 3) into ``out`` (H, W, 3), no-return points all-NaN
    (:func:`_store_point`)."""
    for i in range(view.shape[0]):
        for j in range(view.shape[1]):
            x, y, z = view[i, j, 0], view[i, j, 1], view[i, j, 2]
            _store_point(out, i, j, x, y, z)


@_jit
def crop_kernel(c: Any, zrow: Any, r2_lim: Any, z_lim: Any, R: FloatArray, t: FloatArray,
                xy_lo: FloatArray, xy_hi: FloatArray, out: FloatArray) -> tuple[int, int]:  # fmt: skip
    """:meth:`svcctl.core.perception.pipeline.Perception.filter_points`' steps before the
    self-filter, fused: for each point p of c (H, W, 3) in the sensor frame, in c's precision,
    ``valid = r2_lim[0] < |p|^2 < r2_lim[1]`` (NaN/Inf fail) and the base-frame height
    ``z_b = zrow . p + zrow[3]`` in ``(z_lim[0], z_lim[1]]``; the survivors are mapped in float64
    to ``R p + t`` and kept when x, y lie in ``[xy_lo, xy_hi]``. They fill ``out`` (H*W, 3) in
    row-major order. Returns (number kept, number valid)."""
    m = 0
    n_valid = 0
    r2min, r2max = r2_lim[0], r2_lim[1]
    zlo, zhi = z_lim[0], z_lim[1]
    for i in range(c.shape[0]):
        for j in range(c.shape[1]):
            x, y, z = c[i, j, 0], c[i, j, 1], c[i, j, 2]
            r2 = x * x + y * y + z * z
            if not (r2 < r2max and r2 > r2min):
                continue
            n_valid += 1
            zb = x * zrow[0] + y * zrow[1] + z * zrow[2] + zrow[3]
            if not (zb > zlo and zb <= zhi):
                continue
            xd, yd, zd = float(x), float(y), float(z)
            bx = R[0, 0] * xd + R[0, 1] * yd + R[0, 2] * zd + t[0]
            by = R[1, 0] * xd + R[1, 1] * yd + R[1, 2] * zd + t[1]
            if not (xy_lo[0] <= bx <= xy_hi[0] and xy_lo[1] <= by <= xy_hi[1]):
                continue
            out[m, 0], out[m, 1] = bx, by
            out[m, 2] = R[2, 0] * xd + R[2, 1] * yd + R[2, 2] * zd + t[2]
            m += 1
    return m, n_valid


@_jit
def max_level_kernel(x: FloatArray, c: FloatArray, A: FloatArray) -> float:
    """``max_i (x_i - c)^T A (x_i - c)`` over x (N, 2), in the order of
    :meth:`svcctl.core.perception.ellipse.Ellipse.level` (so the same rounding) [-]."""
    best = -math.inf
    for i in range(x.shape[0]):
        d0, d1 = x[i, 0] - c[0], x[i, 1] - c[1]
        v: float = A[0, 0] * d0**2 + 2.0 * A[0, 1] * d0 * d1 + A[1, 1] * d1**2
        if v > best or v != v:  # NaN propagates, as np.max would
            best = v
            if v != v:
                return v
    return best


@_jit
def _cross(ox: float, oy: float, ax: float, ay: float, bx: float, by: float) -> float:
    """z of (a - o) x (b - o): > 0 when b is left of the directed line o -> a."""
    return (ax - ox) * (by - oy) - (ay - oy) * (bx - ox)


@_jit
def _chain(x: FloatArray, order: Any, sign: float) -> Any:
    """Andrew's monotone chain over x[order] (sorted by x, then y): the lower hull for
    ``sign = 1``, the upper hull for ``sign = -1``, both left to right (indices into x)."""
    out = np.empty(order.shape[0], dtype=np.int64)
    m = 0
    for i in order:
        while m >= 2:
            o, a = out[m - 2], out[m - 1]
            if sign * _cross(x[o, 0], x[o, 1], x[a, 0], x[a, 1], x[i, 0], x[i, 1]) > 0.0:
                break
            m -= 1
        out[m] = i
        m += 1
    return out[:m]


@_jit
def _chain_at(x: FloatArray, chain: Any, xb: FloatArray, worst: float) -> FloatArray:
    """The chain's height at each of the sorted abscissae xb [m]; NaN outside its x-range. At a
    vertical edge the ``worst`` (+1: higher, -1: lower) end counts."""
    out = np.full(xb.shape[0], np.nan)
    m = chain.shape[0]
    j = 0
    for b in range(xb.shape[0]):
        v = xb[b]
        if m < 2 or v < x[chain[0], 0] or v > x[chain[m - 1], 0]:
            continue
        while j < m - 2 and x[chain[j + 1], 0] < v:
            j += 1
        ax, ay, bx, by = x[chain[j], 0], x[chain[j], 1], x[chain[j + 1], 0], x[chain[j + 1], 1]
        if bx > ax:
            out[b] = ay + (by - ay) * ((v - ax) / (bx - ax))
        else:
            out[b] = max(worst * ay, worst * by) * worst
    return out


@_jit
def hull_prefilter_kernel(x: FloatArray, n_columns: int, keep: BoolArray) -> int:
    """A subset of x (N, 2) with the same convex hull, marked in ``keep`` (N,); returns its size.

    K = the lowest and the highest point of each of ``n_columns`` equal x-columns: hull(K) lies
    inside hull(x), so a point strictly inside hull(K) is no vertex of hull(x) and can go. Per
    column, the heights of hull(K)'s lower chain L and upper chain U at the column's two edges
    bound an interval ``max(L) + eps < y < min(U) - eps`` (L convex, U concave: the extremes
    over the column are at its edges) whose points are strictly inside and are dropped;
    ``eps = 1e-12`` of the extent [m]. K and every other point stay.
    """
    N: int = x.shape[0]
    keep[:] = True
    if N < 4:
        return N
    x0, x1, y0, y1 = x[0, 0], x[0, 0], x[0, 1], x[0, 1]
    for i in range(N):
        x0, x1 = min(x0, x[i, 0]), max(x1, x[i, 0])
        y0, y1 = min(y0, x[i, 1]), max(y1, x[i, 1])
    width = x1 - x0
    extent = max(width, y1 - y0)
    if not (width > 0.0 and extent < math.inf):
        return N
    column = np.empty(N, dtype=np.int64)
    low = np.full(n_columns, -1, dtype=np.int64)
    high = np.full(n_columns, -1, dtype=np.int64)
    for i in range(N):
        k = min(int((x[i, 0] - x0) / width * n_columns), n_columns - 1)
        column[i] = k
        if low[k] < 0 or x[i, 1] < x[low[k], 1]:
            low[k] = i
        if high[k] < 0 or x[i, 1] > x[high[k], 1]:
            high[k] = i
    cand = np.empty(2 * n_columns, dtype=np.int64)
    m = 0
    for k in range(n_columns):
        if low[k] >= 0:
            cand[m] = low[k]
            m += 1
            if high[k] != low[k]:
                cand[m] = high[k]
                m += 1
    cand = cand[:m]
    by_y = cand[np.argsort(x[cand, 1], kind="mergesort")]
    order = by_y[np.argsort(x[by_y, 0], kind="mergesort")]  # by x, then y
    edges = np.empty(n_columns + 1)
    for k in range(n_columns + 1):
        edges[k] = x0 + width * (k / n_columns)
    lower = _chain_at(x, _chain(x, order, 1.0), edges, 1.0)
    upper = _chain_at(x, _chain(x, order, -1.0), edges, -1.0)
    eps = 1e-12 * extent
    y_lo = np.empty(n_columns)
    y_hi = np.empty(n_columns)
    for k in range(n_columns):
        a, b, c, d = lower[k], lower[k + 1], upper[k], upper[k + 1]
        if a == a and b == b and c == c and d == d:
            y_lo[k], y_hi[k] = max(a, b) + eps, min(c, d) - eps
        else:  # a column edge outside hull(K)'s x-range: drop nothing there
            y_lo[k], y_hi[k] = math.inf, -math.inf
    n_keep: int = N
    for i in range(N):
        k = column[i]
        if y_lo[k] < x[i, 1] < y_hi[k]:
            keep[i] = False
            n_keep -= 1
    return n_keep


@_jit
def _root(parent: Any, a: int) -> int:
    """Union-find root of a, halving the path on the way."""
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@_jit
def cell_components_kernel(cells: Any, span: int, comp: Any) -> int:
    """Connected components of occupied grid cells under the 8-neighbourhood.

    ``cells`` (M,) sorted unique keys ``i * span + j`` (:mod:`svcctl.core.perception.clustering`);
    neighbours are found by binary search and joined by union-find. ``comp`` (M,) gets labels
    0..n-1 numbered in order of each component's first cell (as scipy's
    ``connected_components`` numbers them); returns n.
    """
    m = cells.shape[0]
    parent = np.arange(m)
    for c in range(m):
        i = cells[c] // span
        j = cells[c] - i * span
        for d in range(4):  # half of the 8-neighbourhood: each pair once
            di, dj = (1, 0) if d == 0 else (0, 1) if d == 1 else (1, 1) if d == 2 else (1, -1)
            key = (i + di) * span + (j + dj)
            pos = np.searchsorted(cells, key)
            if pos < m and cells[pos] == key:
                ra, rb = _root(parent, c), _root(parent, pos)
                if ra != rb:
                    parent[max(ra, rb)] = min(ra, rb)
    n = 0
    label = np.full(m, -1, dtype=np.int64)
    for c in range(m):
        r = _root(parent, c)
        if label[r] < 0:
            label[r] = n
            n += 1
        comp[c] = label[r]
    return n


@_jit
def decode_xyz_bytes_kernel(buf: Any, offset: int, row_stride: int, point_stride: int,
                            out: Any) -> None:  # fmt: skip
    """:func:`decode_xyz_kernel` reading little-endian float32 x, y, z straight from the message
    bytes ``buf`` (uint8): point (i, j) starts at ``offset + i * row_stride + j * point_stride``.
    Each coordinate is assembled from its four bytes, so the buffer may have any alignment (ROS 1
    messages place ``data`` at arbitrary offsets). For little-endian machines."""
    word = np.empty(3, dtype=np.uint32)
    xyz = word.view(np.float32)
    for i in range(out.shape[0]):
        for j in range(out.shape[1]):
            o = offset + i * row_stride + j * point_stride
            for c in range(3):
                b = o + 4 * c
                word[c] = (
                    np.uint32(buf[b])
                    | (np.uint32(buf[b + 1]) << np.uint32(8))
                    | (np.uint32(buf[b + 2]) << np.uint32(16))
                    | (np.uint32(buf[b + 3]) << np.uint32(24))
                )
            x, y, z = xyz[0], xyz[1], xyz[2]
            _store_point(out, i, j, x, y, z)
