r"""The discrete robot's stop: what the rate limiter lets a joint do, period by period.

The continuous model (:mod:`.capability`, Eq. 3-6) stops a joint along a jerk-limited profile;
the kinematic robot (:mod:`svcctl.core.robot.kinematic`) holds each period's acceleration
constant, so its stop takes a whole number of periods. Here, per joint: the duration of the
continuous time-optimal stop from a state (v, a) (:func:`stop_duration_1`, compiled: the stop
itself is :func:`svcctl.core.braking.capability.braking_rollout`), the exact number of
periods the discrete robot needs to rest (:func:`discrete_stop_periods`), the time-optimal
braking step (:func:`discrete_braking_accel`), the accelerations the next period may take and
still stop in time (:func:`next_accel_interval`), and the roll-out (:func:`discrete_rollout`).

Each readable reference below has a compiled kernel at the end of the module (numba, scalar,
loop-free closed forms where the reference sums or bisects), named in its docstring; the tests
check each pair on random states.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..compiled import jit

FloatArray = NDArray[np.float64]


# The rate limiter (svcctl.core.robot.kinematic) holds the acceleration constant over each period: the
# robot's state at a period boundary is (v, a) with v the velocity [rad/s] and a the acceleration
# applied over the last period [rad/s^2]; the next one may be anything in
# [max(-A, a - u), min(A, a + u)], u = j dt [rad/s^2], and v' = v + a' dt. The robot is at rest
# once v = 0 and |a| <= u (it can then hold a = 0). These readable references (explicit sums,
# bisection) are what the compiled kernels at the end of this module transcribe in closed form.

#: Velocity round-off [rad/s]: |v| below this counts as 0 in the discrete stop conditions.
REST_TOLERANCE = 1e-12
#: Acceleration round-off [rad/s^2] in the discrete stop conditions.
ACCEL_TOLERANCE = 1e-9


def discrete_stop_sum(x: float, n: int, A: float, u: float) -> float:
    r"""The largest velocity change [rad/s per dt] of an n-period stop after acceleration x.

    :math:`S_n(x) = \sum_{k=0}^{n-1} \max(-A, x - (k+1) u, -(n-k) u)`: the lowest acceleration
    sequence that the jerk limit allows from x (ramp down at u per period, hold -A, ramp back
    up to end within one step u of zero); any n-period stop from x lies above it term by term.

    Compiled: :func:`stop_sum_1`.
    """
    k = np.arange(n, dtype=np.float64)
    return float(np.maximum(np.maximum(-A, x - (k + 1.0) * u), -(n - k) * u).sum())


def release_sum(x: float, u: float) -> float:
    r"""Velocity change [rad/s per dt] of the fastest release of a deceleration x to zero:
    :math:`R(x) = \sum_{m \ge 1} \min(0, x + m u)` (0 for x >= -u).

    Compiled: :func:`release_sum_1`.
    """
    if x >= -u:
        return 0.0
    m = np.arange(1.0, -x / u + 1.0)
    return float(np.minimum(0.0, x + m * u).sum())


def releases_in_time(v: float, a: float, u: float, dt: float) -> bool:
    """From (v >= 0, a), the fastest release of the deceleration ends at a velocity >= 0:
    the stop need not undershoot through zero."""
    return v + dt * release_sum(a, u) >= -REST_TOLERANCE


def stops_within(v: float, a: float, n: int, A: float, u: float, dt: float) -> bool:
    r"""The state (v, a) can be at rest within n periods, moving up to rest from below or not
    crossing zero: :math:`|a| \le (n+1) u` and :math:`v + S_n(a)\,\Delta t \le 0`.

    Necessary (:math:`S_n` is the lower envelope of every stop) and sufficient: the sequences
    ``max(L_k, min(a + (k+1) u, -alpha))`` for alpha in [0, A] sweep the final velocity
    continuously from >= 0 (with :func:`releases_in_time`) down to <= 0.
    """
    return (
        abs(a) <= (n + 1) * u + ACCEL_TOLERANCE
        and v + dt * discrete_stop_sum(a, n, A, u) <= REST_TOLERANCE
    )


def _branch(v: float, a: float, u: float, dt: float) -> tuple[float, float]:
    """(v, a) mirrored so that :func:`stops_within` applies: moving (or accelerating) positive
    and able to release in time, or else the mirror of such a state that must cross zero (its
    stop ends from the other side)."""
    s = 1.0 if v > REST_TOLERANCE or (abs(v) <= REST_TOLERANCE and a > 0.0) else -1.0
    v, a = s * v, s * a
    if not releases_in_time(v, a, u, dt):
        v, a = -v, -a  # the stop must cross zero: it ends from the other side
    return v, a


def at_rest(v: float, a: float, u: float) -> bool:
    """The discrete robot is at rest: v = 0 and it can hold a = 0 next period."""
    return abs(v) <= REST_TOLERANCE and abs(a) <= u + ACCEL_TOLERANCE


def discrete_stop_periods(v: float, a: float, A: float, j: float, dt: float) -> int:
    """The fewest periods the rate-limited joint needs from (v [rad/s], a [rad/s^2]) to rest.

    Exact for the discrete robot (checked against a linear program over every acceleration
    sequence, and against the period-by-period roll-out of :func:`discrete_braking_accel`).

    Compiled: :func:`stop_periods_1`.
    """
    u = j * dt
    if at_rest(v, a, u):
        return 0
    v, a = _branch(v, a, u, dt)
    n = 1
    while not stops_within(v, a, n, A, u, dt):
        n *= 2
    lo = n // 2  # stops_within is monotone in n (rest can be held): bisect (lo, n]
    while n - lo > 1:
        mid = (lo + n) // 2
        if stops_within(v, a, mid, A, u, dt):
            n = mid
        else:
            lo = mid
    return n


def release_accel(v: float, u: float, dt: float) -> float:
    """The lowest next acceleration from velocity v [rad/s] whose fastest release still ends at
    a velocity >= 0 (bisection on :func:`releases_in_time`, increasing in the acceleration).

    Compiled: :func:`release_accel_1`.
    """
    if v <= 0.0:
        return -v / dt
    lo, hi = -v / dt - u * (1.0 + math.sqrt(2.0 * v / (u * dt))), 0.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if v + mid * dt + dt * release_sum(mid, u) >= 0.0:  # the root, not the tolerance
            hi = mid
        else:
            lo = mid
    return hi


def discrete_braking_accel(v: float, a: float, A: float, j: float, dt: float) -> float:
    """The time-optimal braking step of the discrete robot: the next acceleration [rad/s^2].

    Decelerate at the full jerk limit (down to -A) as long as the fastest release still ends at
    a velocity >= 0, then release at the full jerk limit (no undershoot through zero). From a
    state that cannot release in time it releases at once (the stop then crosses zero).

    Compiled: :func:`braking_accel_1`.
    """
    u = j * dt
    if at_rest(v, a, u):
        return 0.0
    s = 1.0 if v > REST_TOLERANCE or (abs(v) <= REST_TOLERANCE and a > 0.0) else -1.0
    v, a = s * v, s * a
    lo, hi = max(-A, a - u), min(A, a + u)
    return s * min(max(lo, release_accel(v, u, dt)), hi)


def cap_interval(
    v: float, lo: float, hi: float, n: int, A: float, j: float, dt: float
) -> tuple[float, float]:
    """The next accelerations x in [lo, hi] after which (v + x dt, x) meets the capacity
    condition of :func:`stops_within` for n periods: [lo, x_max] (lo > hi when empty), by
    bisection (the condition's left side increases with x).

    The plan asks for no residual (<= 0), so that round-off does not build up over the periods
    the robot rides the bound; a state tight within :data:`REST_TOLERANCE` keeps only ``lo``.

    Compiled: :func:`cap_upper_1`.
    """
    u = j * dt

    def h(x: float) -> float:
        return v + x * dt + dt * discrete_stop_sum(x, n, A, u)

    def ok(x: float) -> bool:
        return h(x) <= 0.0

    if lo > hi or ok(hi):
        return lo, hi
    if h(lo) > REST_TOLERANCE:
        return 1.0, 0.0
    if h(lo) > 0.0:  # tight within round-off: only lo, which carries the residual no further
        return lo, lo
    good, bad = lo, hi
    for _ in range(80):
        mid = 0.5 * (good + bad)
        if ok(mid):
            good = mid
        else:
            bad = mid
    return lo, good


def next_accel_interval(
    v: float, a: float, n: int, A: float, j: float, dt: float
) -> tuple[float, float, bool]:
    """Every next acceleration from (v, a) after which the joint can be at rest within n more
    periods (:func:`discrete_stop_periods` <= n): (lo, hi, nonempty) [rad/s^2].

    Mirrored so that v >= 0. From ``release_accel(v)`` up the next state releases in time (the
    capacity condition bounds it from above); below it, the next state must cross zero (or
    already moves the other way) and the mirrored capacity condition bounds it from below. The
    two parts meet at ``release_accel(v)``, so the admissible set is one interval.

    Compiled: :func:`accel_interval_1`.
    """
    s = 1.0 if v > 0.0 or (v == 0.0 and a >= 0.0) else -1.0
    v, a = s * v, s * a
    u = j * dt
    fit = (n + 1) * u + ACCEL_TOLERANCE
    r_lo, r_hi = max(-A, a - u, -fit), min(A, a + u, fit)
    a_rel = release_accel(v, u, dt)
    if a_rel <= r_hi + ACCEL_TOLERANCE:  # releasing at once is enough, within round-off
        a_rel = min(a_rel, r_hi)
    p_lo, p_hi = cap_interval(v, max(r_lo, a_rel), r_hi, n, A, j, dt)
    m_lo, m_hi = cap_interval(-v, -min(r_hi, a_rel), -r_lo, n, A, j, dt)
    lo, hi = -m_hi, -m_lo
    if p_lo <= p_hi and m_lo <= m_hi:
        lo, hi = min(lo, p_lo), max(hi, p_hi)
    elif p_lo <= p_hi:
        lo, hi = p_lo, p_hi
    elif not m_lo <= m_hi:
        return 0.0, 0.0, False
    return (lo, hi, True) if s > 0.0 else (-hi, -lo, True)


def discrete_rollout(
    v: float, a: float, A: float, j: float, dt: float, max_periods: int = 1_000_000
) -> FloatArray:
    """The velocities [rad/s] of the discrete robot braking with :func:`discrete_braking_accel`
    from (v, a) until at rest, through the rate limiter's own arithmetic; v first.

    Compiled: :func:`rollout_periods_1`, :func:`rollout_periods_kernel`.
    """
    u = j * dt
    out = [v]
    for _ in range(max_periods):
        if at_rest(v, a, u):
            break
        a_n = discrete_braking_accel(v, a, A, j, dt)
        c = v + a_n * dt
        a = min(max((c - v) / dt, a - u, -A), a + u, A)
        v = v + a * dt
        out.append(v)
    return np.array(out)


def discrete_deadline_periods(t_stop_available_s: float, A: float, j: float, dt: float) -> int:
    r"""Periods the joint may still need to rest after the next one, for Eq. 5's band.

    A discrete stop that ends :math:`2.5 a/j` before the band's zero,
    :math:`(n + 1)\Delta t \le t'_{stop} - 2.5 a/j`, keeps
    :math:`|\dot q| \le a\,(t'_{stop} - 2.5 a/j)` (Eq. 5) at every period; 0 (rest) is always
    allowed.

    Compiled: :func:`deadline_periods_1`.
    """
    T = t_stop_available_s - 2.5 * A / j
    if not math.isfinite(T):
        return 1 << 40
    return max(0, math.floor(T / dt + 1e-9) - 1)


def discrete_worst_stop_s(qd_max: float, A: float, j: float, dt: float) -> tuple[float, float]:
    r"""The discrete robot's slowest stop against Eq. 3 over :math:`0 < \dot q \le \dot q_{max}`,
    from the state Eq. 3 assumes (:math:`\ddot q = a`, still accelerating away from rest).

    Returns ``(excess_s, speed)``: the supremum of
    :math:`N^*(\dot q, a)\,\Delta t - (\dot q / a + 2.5\, a / j)` [s] and the speed [rad/s] where
    it is approached. With :math:`V_n = -\Delta t\, S_n(a)` the highest speed that stops within
    n periods, :math:`N^* = n` on :math:`(V_{n-1}, V_n]`, so the supremum is at the left ends.
    Positive when the period is long against :math:`a / j`: Eq. 3 then understates the stop.
    It takes one step per period of that stop.
    """

    u = j * dt
    eq3_margin = 2.5 * A / j
    n = max(1, math.ceil(A / u - 1.0 - 1e-12))  # fewest periods that can release a
    v_prev = 0.0
    worst, at = -math.inf, 0.0
    while True:
        v_n = -dt * stop_sum_1(A, n, A, u)
        if v_n >= v_prev:  # speeds in (v_prev, v_n] need exactly n periods
            excess = n * dt - v_prev / A - eq3_margin
            if excess > worst:
                worst, at = excess, v_prev
            v_prev = v_n
        if v_prev >= qd_max:
            return worst, at
        n += 1


# Compiled kernels: each transcribes the readable reference its docstring names.


@jit
def stop_duration_1(v: float, a: float, A: float, J: float) -> float:
    """The ``duration_s`` of :func:`svcctl.core.braking.capability.braking_rollout` [s], one
    joint: the same case split and the same operations (its phases summed, none negative)."""
    a = min(max(a, -A), A)
    if v + a * abs(a) / (2.0 * J) < 0.0:
        v, a = -v, -a
    ap = math.sqrt(max(J * v + 0.5 * a * a, 0.0))
    if ap <= A:
        return max((a + ap) / J, 0.0) + max(ap / J, 0.0)
    t_const = (v + 0.5 * a * a / J - A * A / J) / A
    return max((a + A) / J, 0.0) + max(t_const, 0.0) + max(A / J, 0.0)


@jit
def stop_sum_1(x: float, n: int, A: float, u: float) -> float:
    """:func:`svcctl.core.braking.discrete.discrete_stop_sum` in closed form (arithmetic series)."""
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


@jit
def _stop_sum_slope(x: float, n: int, A: float, u: float) -> float:
    """d/dx of :func:`stop_sum_1` (from the right): the unclipped ramp-down terms."""
    nf = float(n)
    kc = min(max(math.floor((x / u + nf - 1.0) / 2.0) + 1.0, 0.0), nf)
    return min(max(math.floor((x + A) / u), 0.0), kc)


@jit
def release_sum_1(x: float, u: float) -> float:
    """:func:`svcctl.core.braking.discrete.release_sum` in closed form."""
    if x >= -u:
        return 0.0
    m = math.ceil(-x / u) - 1.0
    return m * x + u * m * (m + 1.0) / 2.0


@jit
def release_accel_1(v: float, u: float, dt: float) -> float:
    """:func:`svcctl.core.braking.discrete.release_accel` in closed form.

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


@jit
def _releases_in_time(v: float, a: float, u: float, dt: float) -> bool:
    return v + dt * release_sum_1(a, u) >= -REST_TOLERANCE


@jit
def _stops_within(v: float, a: float, n: int, A: float, u: float, dt: float) -> bool:
    """:func:`svcctl.core.braking.discrete.stops_within`."""
    return (
        abs(a) <= (n + 1) * u + ACCEL_TOLERANCE
        and v + dt * stop_sum_1(a, n, A, u) <= REST_TOLERANCE
    )


@jit
def stop_periods_1(v: float, a: float, A: float, J: float, dt: float) -> int:
    """:func:`svcctl.core.braking.discrete.discrete_stop_periods`, searched from the continuous stop."""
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


@jit
def braking_accel_1(v: float, a: float, A: float, J: float, dt: float) -> float:
    """:func:`svcctl.core.braking.discrete.discrete_braking_accel` (the time-optimal braking step)."""
    u = J * dt
    if abs(v) <= REST_TOLERANCE and abs(a) <= u + ACCEL_TOLERANCE:
        return 0.0
    s = 1.0 if v > REST_TOLERANCE or (abs(v) <= REST_TOLERANCE and a > 0.0) else -1.0
    v, a = s * v, s * a
    lo, hi = max(-A, a - u), min(A, a + u)
    return s * min(max(lo, release_accel_1(v, u, dt)), hi)


@jit
def cap_upper_1(
    v: float, lo: float, hi: float, n: int, A: float, J: float, dt: float
) -> tuple[float, float]:
    """:func:`svcctl.core.braking.discrete.cap_interval`: the x in [lo, hi] with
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
    if n <= 0 and v == 0.0 and lo == 0.0:
        # At rest with no period left (a joint stopped near the person): S_0 = 0, so every
        # point the search tries, x in (lo, hi), x > 0, gives h = x dt > 0 exactly (0.0 + y ==
        # y; its points are bisection midpoints >= 5e-14, Newton's aim -1e-9 x - 1e-15 < 0
        # leaves the bracket): it ends at lo after ~46 bisections. The same bits at once.
        return lo, lo
    return lo, _cap_search_1(v, lo, hi, h_hi, n, A, J, dt)


@jit
def _cap_search_1(
    v: float, lo: float, hi: float, h_hi: float, n: int, A: float, J: float, dt: float
) -> float:
    """:func:`cap_upper_1`'s search: the largest x in [lo, hi] found with
    ``h(x) = v + x dt + S_n(x) dt <= 0``, given h(lo) <= 0 < h(hi) = ``h_hi``: Newton's method
    on that convex piecewise-linear function, bracketed, from above, each step aimed just
    below the root (a bisection step when the aim leaves the bracket)."""
    u = J * dt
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
    return good


@jit
def accel_interval_1(
    v: float, a: float, n: int, A: float, J: float, dt: float
) -> tuple[float, float, bool]:
    """:func:`svcctl.core.braking.discrete.next_accel_interval`."""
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


@jit
def deadline_periods_1(t_avail: float, A: float, J: float, dt: float) -> int:
    """:func:`svcctl.core.braking.discrete.discrete_deadline_periods` (finite t_avail)."""
    return max(0, math.floor((t_avail - 2.5 * A / J) / dt + 1e-9) - 1)


@jit
def rollout_periods_1(v: float, a: float, A: float, J: float, dt: float) -> int:
    """:func:`discrete_rollout`'s length less one, compiled: periods until one joint is at
    rest, braking with :func:`braking_accel_1` through the rate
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


@jit
def rollout_periods_kernel(
    qd: FloatArray, qdd: FloatArray, A: FloatArray, J: FloatArray, dt: float, out: FloatArray
) -> None:
    """The monitor's roll-out: per row of ``qd``/``qdd`` (T, n), the periods until every joint
    is at rest braking with :func:`braking_accel_1` through the rate limiter's arithmetic
    (:func:`svcctl.core.braking.discrete.discrete_rollout`), into ``out`` (T,)."""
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
