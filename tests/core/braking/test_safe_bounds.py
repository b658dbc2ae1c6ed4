"""Executable braking bounds for the discrete robot: exact against brute force, always
executable, inside Eq. 5."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from svcctl.core.braking.capability import braking_rollout, braking_velocity_limits
from svcctl.core.braking.discrete import (
    discrete_deadline_periods,
    discrete_stop_periods,
    next_accel_interval,
    stop_duration_1,
    stop_periods_1,
)
from svcctl.core.braking.safe_bounds import braking_command, command_bounds
from svcctl.core.robot.profile import load_robot_profile

LIM = load_robot_profile("franka-panda").arrays()
DT = 1e-3


def test_stop_duration_is_the_rollout_duration() -> None:
    rng = np.random.default_rng(0)
    for _ in range(500):
        A, J = rng.uniform(1, 20, 7), rng.uniform(100, 10000, 7)
        v, a = rng.uniform(-3, 3, 7), rng.uniform(-1, 1, 7) * A
        want = [braking_rollout(v[i], a[i], A[i], J[i]).duration_s for i in range(7)]
        assert [stop_duration_1(v[i], a[i], A[i], J[i]) for i in range(7)] == want


#: Random limit sheets: the property campaign's ranges (issue 14).
sheets = st.tuples(st.floats(1.0, 30.0), st.floats(100.0, 20000.0))


@settings(max_examples=300, deadline=None)
@given(
    sheet=sheets,
    v_frac=st.floats(-1, 1),
    scale=st.sampled_from([1.0, 0.1, 0.01]),
    a_frac=st.floats(-1, 1),
    n=st.integers(0, 300),
)
def test_the_interval_is_every_admissible_next_acceleration(
    sheet: tuple[float, float], v_frac: float, scale: float, a_frac: float, n: int
) -> None:
    """Brute force over the rate limiter's reach: a next acceleration is admissible when the
    discrete robot can then be at rest within n periods; the interval holds exactly those."""
    A, J = sheet
    v, a = 3.0 * v_frac * scale, a_frac * A
    lo, hi, ok = next_accel_interval(v, a, n, A, J, DT)
    grid = np.linspace(max(-A, a - J * DT), min(A, a + J * DT), 401)
    # the compiled stop count (test_kernels pairs it with the reference) keeps this brute force fast
    fits = np.array([stop_periods_1(v + x * DT, x, A, J, DT) <= n for x in grid])
    if fits.any():
        assert ok
        assert lo <= grid[fits].min() + 1e-9
        assert hi >= grid[fits].max() - 1e-9
        inside = (grid > lo + 1e-9) & (grid < hi - 1e-9)
        assert fits[inside].all()  # one interval, no gap
    if ok:
        for x in (lo, hi, 0.5 * (lo + hi)):
            assert discrete_stop_periods(v + x * DT, x, A, J, DT) <= n


@settings(max_examples=100, deadline=None)
@given(
    qd_frac=st.lists(st.floats(-1, 1), min_size=7, max_size=7),
    qdd_frac=st.lists(st.floats(-1, 1), min_size=7, max_size=7),
    t_avail=st.one_of(st.floats(0.0, 0.5), st.just(float("inf"))),
)
def test_command_bounds_are_executable_and_safe(
    qd_frac: list[float], qdd_frac: list[float], t_avail: float
) -> None:
    qd = np.array(qd_frac) * LIM.qd_max
    qdd = np.array(qdd_frac) * LIM.qdd_max
    reach_lo = qd + np.maximum(-LIM.qdd_max, qdd - LIM.qddd_max * DT) * DT
    reach_hi = qd + np.minimum(LIM.qdd_max, qdd + LIM.qddd_max * DT) * DT
    # states the robot can be in: its rate limiter never lets qdd push qd past qd_max
    assume(np.all(reach_lo <= LIM.qd_max) and np.all(reach_hi >= -LIM.qd_max))
    b = command_bounds(qd, qdd, t_avail, LIM.qdd_max, LIM.qddd_max, LIM.qd_max, DT)
    assert b.feasible
    assert np.all(b.lower <= b.upper + 1e-12)
    # every command in the box is one the rate limiter accepts
    assert np.all(b.lower >= reach_lo - 1e-12)
    assert np.all(b.upper <= reach_hi + 1e-12)
    free = ~b.pinned
    if np.isfinite(t_avail):
        # the band one period later, when the command is reached (the person closes in at v_h)
        band = braking_velocity_limits(t_avail - DT, LIM)
        for c in (b.lower, b.upper):
            a_n = (c - qd) / DT
            for i in np.flatnonzero(free):
                A, J = LIM.qdd_max[i], LIM.qddd_max[i]
                n = discrete_deadline_periods(t_avail, A, J, DT)
                assert discrete_stop_periods(c[i], a_n[i], A, J, DT) <= n
            assert np.all(np.abs(c[free]) <= band[free] + 1e-9)  # inside Eq. 5's band


def test_the_velocity_limit_is_approached_without_clipping() -> None:
    """A joint accelerating at its limit toward qd_max is bounded so that it releases in time:
    the rate limiter never has to clip it at qd_max."""
    A, J, v_max = LIM.qdd_max[:1], np.full(1, 500.0), LIM.qd_max[:1]
    qd, qdd = np.zeros(1), np.zeros(1)
    for _ in range(2000):
        b = command_bounds(qd, qdd, np.inf, A, J, v_max, DT)
        c = b.upper.copy()  # as fast as allowed
        a_n = (c - qd) / DT
        assert abs(a_n[0] - qdd[0]) <= J[0] * DT + 1e-9
        assert abs(a_n[0]) <= A[0] + 1e-9
        assert c[0] <= v_max[0] + 1e-12
        qd, qdd = c, a_n
    assert qd[0] == pytest.approx(v_max[0], abs=1e-9)
    assert abs(qdd[0]) <= J[0] * DT + 1e-9


def test_zero_time_leaves_only_rest() -> None:
    z = np.zeros(7)
    b = command_bounds(z, z, 0.0, LIM.qdd_max, LIM.qddd_max, LIM.qd_max, DT)
    np.testing.assert_allclose(b.lower, 0.0, atol=1e-15)
    np.testing.assert_allclose(b.upper, 0.0, atol=1e-15)


def test_braking_command_decelerates_toward_rest() -> None:
    qd = LIM.qd_max * 0.9
    qdd = np.zeros(7)
    c = braking_command(qd, qdd, LIM.qdd_max, LIM.qddd_max, DT)
    assert np.all(c < qd)
    np.testing.assert_allclose(qd - c, LIM.qddd_max * DT * DT)  # at the full jerk limit


def test_position_limits_become_brakeable_velocity_bounds() -> None:
    q = LIM.q_max - 0.001
    z = np.zeros(7)
    b = command_bounds(
        z,
        z,
        np.inf,
        LIM.qdd_max,
        LIM.qddd_max,
        LIM.qd_max,
        DT,
        q=q,
        q_min=LIM.q_min,
        q_max=LIM.q_max,
    )
    assert np.all(b.upper < 0.2)
    assert np.all(b.lower < 0)
