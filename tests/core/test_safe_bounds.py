"""Executable braking bounds: exact against brute force, always executable, inside Eq. 5."""

from __future__ import annotations

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from svcctl.core.braking import braking_rollout, braking_velocity_limits
from svcctl.core.robot_profile import load_robot_profile
from svcctl.core.safe_bounds import _upper, braking_command, command_bounds, stop_duration

LIM = load_robot_profile("franka-panda").arrays()
DT = 1e-3


def test_stop_duration_is_the_rollout_duration() -> None:
    rng = np.random.default_rng(0)
    for _ in range(500):
        A, J = rng.uniform(1, 20, 7), rng.uniform(100, 10000, 7)
        v, a = rng.uniform(-3, 3, 7), rng.uniform(-1, 1, 7) * A
        want = [braking_rollout(v[i], a[i], A[i], J[i]).duration_s for i in range(7)]
        np.testing.assert_allclose(stop_duration(v, a, A, J), want, atol=1e-12)


@settings(max_examples=500, deadline=None)
@given(
    v=st.floats(-2.5, 2.5),
    a_frac=st.floats(-1, 1),
    T=st.floats(0.0, 0.4),
    i=st.integers(0, 6),
)
def test_upper_bound_is_the_largest_admissible_command(
    v: float, a_frac: float, T: float, i: int
) -> None:
    A, J = LIM.qdd_max[i : i + 1], LIM.qddd_max[i : i + 1]
    a = a_frac * A
    c, ok, _ = _upper(np.array([v]), a, np.array([T]), A, J, DT)
    grid = np.linspace(max(-A[0], a[0] - J[0] * DT), min(A[0], a[0] + J[0] * DT), 4001)
    cs = v + grid * DT
    D = stop_duration(cs, grid, np.full_like(grid, A[0]), np.full_like(grid, J[0]))
    feasible = D <= T
    if feasible.any():  # a brute-force admissible command exists: the bound finds it
        assert ok[0]
        assert c[0] >= cs[feasible].max() - 1e-12  # nothing admissible above it
    if ok[0]:
        a_n = (c[0] - v) / DT
        assert stop_duration(np.array([c[0]]), np.array([a_n]), A, J)[0] <= T + 1e-9


@settings(max_examples=500, deadline=None)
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
    b = command_bounds(qd, qdd, t_avail, LIM.qdd_max, LIM.qddd_max, LIM.qd_max, DT)
    reach_lo = qd + np.maximum(-LIM.qdd_max, qdd - LIM.qddd_max * DT) * DT
    reach_hi = qd + np.minimum(LIM.qdd_max, qdd + LIM.qddd_max * DT) * DT
    # states the robot can be in: its rate limiter never lets qdd push qd past qd_max
    assume(np.all(reach_lo <= LIM.qd_max) and np.all(reach_hi >= -LIM.qd_max))
    assert b.feasible
    assert np.all(b.lower <= b.upper + 1e-12)
    # every command in the box is one the rate limiter accepts
    assert np.all(b.lower >= reach_lo - 1e-12)
    assert np.all(b.upper <= reach_hi + 1e-12)
    free = ~b.pinned
    if np.isfinite(t_avail):
        band = braking_velocity_limits(t_avail, LIM)
        for c in (b.lower, b.upper):
            a_n = (c - qd) / DT
            D = stop_duration(c, a_n, LIM.qdd_max, LIM.qddd_max)
            T = np.maximum(t_avail - 2.5 * LIM.qdd_max / LIM.qddd_max - 2 * DT, 0.0)
            assert np.all(D[free] <= T[free] + 1e-9)
            assert np.all(np.abs(c[free]) <= band[free] + 1e-9)  # inside Eq. 5's band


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
    assert np.all(qd - c <= LIM.qddd_max * DT * DT + 1e-12)  # one jerk-limited period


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
