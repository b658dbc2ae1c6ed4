"""The discrete robot's stop (issue 14): exact, at the full jerk limit, no undershoot.

The rate limiter holds the acceleration constant over each period and changes it by at most
``j dt`` per period. Oracles:

- a linear program over every acceleration sequence (scipy's HiGHS): the fewest periods to rest
  is exactly :func:`discrete_stop_periods`;
- Ruckig, the continuous time-optimal stop: the discrete stop converges to it as the period
  shrinks (within a few periods, the continuous state's acceleration being the period's mean);
- the period-by-period roll-out of the braking step through the rate limiter itself.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog
from support import ruckig_stop

from svcctl.core.braking.discrete import (
    braking_accel_1,
    discrete_rollout,
    discrete_stop_periods,
    releases_in_time,
    stop_periods_1,
)
from svcctl.core.robot.kinematic import rate_limit_kernel

DT = 1e-3


def _lp_can_rest_within(v: float, a: float, A: float, J: float, n: int, cross: bool) -> bool:
    """Is there an acceleration sequence a_0..a_{n-1} the rate limiter accepts from (v, a) that
    ends at rest (v = 0, |a_{n-1}| <= j dt so that a = 0 can be held)? ``cross`` False: also
    without the velocity changing sign."""
    u = J * DT
    if n == 0:
        return abs(v) <= 1e-12 and abs(a) <= u
    s = 1.0 if v > 0 or (v == 0 and a > 0) else -1.0
    v, a = s * v, s * a
    rows, rhs = [], []
    for k in range(n):
        for sign in (1.0, -1.0):  # |a_k - a_{k-1}| <= u
            r = np.zeros(n)
            r[k] = sign
            if k:
                r[k - 1] = -sign
            rows.append(r)
            rhs.append(u + (sign * a if k == 0 else 0.0))
    for sign in (1.0, -1.0):  # |a_{n-1}| <= u
        r = np.zeros(n)
        r[n - 1] = sign
        rows.append(r)
        rhs.append(u)
    if not cross:
        for k in range(n):  # v + dt sum_{i <= k} a_i >= 0
            r = np.zeros(n)
            r[: k + 1] = -DT
            rows.append(r)
            rhs.append(v)
    res = linprog(
        np.zeros(n),
        A_ub=np.array(rows),
        b_ub=np.array(rhs),
        A_eq=np.full((1, n), DT),
        b_eq=[-v],
        bounds=[(-A, A)] * n,
        method="highs",
    )
    return bool(res.status == 0)


def _random_state(rng: np.random.Generator) -> tuple[float, float, float, float]:
    A, J = rng.uniform(1, 30), float(10 ** rng.uniform(2, np.log10(20000)))
    v = rng.uniform(-3, 3) * rng.choice([0.05, 0.01])  # short stops keep the LP small
    return A, J, v, rng.uniform(-1, 1) * A


def test_the_stop_count_is_what_a_linear_program_over_every_sequence_finds() -> None:
    rng = np.random.default_rng(14)
    checked = 0
    while checked < 60:
        A, J, v, a = _random_state(rng)
        n = discrete_stop_periods(v, a, A, J, DT)
        if n > 250:
            continue
        checked += 1
        assert _lp_can_rest_within(v, a, A, J, n, cross=True)
        assert n == 0 or not _lp_can_rest_within(v, a, A, J, n - 1, cross=True)
        s = 1.0 if v > 0 or (v == 0 and a > 0) else -1.0
        if releases_in_time(s * v, s * a, J * DT, DT):  # and it needs no undershoot
            assert _lp_can_rest_within(v, a, A, J, n, cross=False)


def test_the_braking_step_is_time_optimal_at_the_full_jerk_limit_without_undershoot() -> None:
    """The roll-out through the rate limiter reaches rest in exactly the stop count, never
    crossing zero from a state that can release in time, jerk at the limit until released."""
    rng = np.random.default_rng(7)
    for _ in range(400):
        A, J = rng.uniform(1, 30), rng.uniform(100, 20000)
        v, a = rng.uniform(0.0, 3.0) * rng.choice([1.0, 0.1]), rng.uniform(-0.2, 1) * A
        if not releases_in_time(v, a, J * DT, DT):
            continue
        n = stop_periods_1(v, a, A, J, DT)
        q, qd, qdd = np.zeros(1), np.array([v]), np.array([a])
        accels = []
        for _k in range(n):
            c = qd + braking_accel_1(qd[0], qdd[0], A, J, DT) * DT  # paired in test_kernels
            clipped = rate_limit_kernel(
                c, q, qd, qdd, np.array([10.0]), np.array([A]), np.array([J]), DT, 1e-9
            )
            assert not clipped  # the limiter executes every braking step
            assert qd[0] >= -1e-12  # no undershoot through zero
            accels.append(qdd[0])
        assert abs(qd[0]) <= 1e-12
        assert abs(qdd[0]) <= J * DT + 1e-9
        steps = np.diff(np.concatenate([[a], accels]))
        # First the deceleration builds up at the full jerk limit (or holds at -A) ...
        acc = np.array(accels)
        k_peak = int(np.flatnonzero(acc <= acc.min() + 1e-9)[-1])  # end of any plateau at -A
        down = slice(0, k_peak)  # the peak step itself may be partial: the release begins
        assert np.all(np.isclose(steps[down], -J * DT) | np.isclose(acc[down], -A))
        # ... and it is released at the full jerk limit, save the one step that lands on 0.
        rising = steps[k_peak + 1 :]
        assert np.sum(~np.isclose(rising, J * DT)) <= 1


@pytest.mark.parametrize("dt", [1e-3, 1e-4])
def test_the_discrete_stop_converges_to_ruckigs_continuous_stop(dt: float) -> None:
    rng = np.random.default_rng(3)
    gaps = []
    for _ in range(400):
        A, J = rng.uniform(1, 30), rng.uniform(100, 20000)
        v, a = rng.uniform(-3, 3) * rng.choice([1.0, 0.01]), rng.uniform(-1, 1) * A
        t_ruckig, _ = ruckig_stop(v, a, A, J)
        gaps.append(stop_periods_1(v, a, A, J, dt) - t_ruckig / dt)
    # Measured: -4.5 .. +0.9 periods; the period-mean acceleration of the discrete state, not a
    # modelling error, since the gap in seconds shrinks with the period.
    assert min(gaps) >= -5.0
    assert max(gaps) <= 1.0


def test_from_rest_the_stop_is_empty_whatever_the_last_mean_acceleration() -> None:
    """A joint at v = 0 that can hold still needs no period (the 4-microsecond false alarm)."""
    J = 7500.0
    for a in (0.0, 3.0, -J * DT):
        assert discrete_stop_periods(0.0, a, 15.0, J, DT) == 0
        assert len(discrete_rollout(0.0, a, 15.0, J, DT)) == 1
    assert discrete_stop_periods(0.0, 2 * J * DT, 15.0, J, DT) > 0  # still accelerating
