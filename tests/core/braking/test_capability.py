"""Eq. 3-5 and the exact braking roll-out, with Ruckig as the independent oracle.

Ruckig's velocity interface computes the time-optimal jerk-limited trajectory from (qd, qdd) to
rest; that is exactly the stop Eq. 3 bounds and :func:`braking_rollout` computes.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support import ruckig_stop

from svcctl.core.braking.capability import (
    ConstantLimitsBraking,
    available_stop_time,
    braking_rollout,
    braking_rollouts,
    braking_velocity_limit_1,
    braking_velocity_limits,
    stopping_time,
    stopping_times,
    time_to_collision,
    worst_case_rollout,
)
from svcctl.core.robot.profile import JointArrays, RobotProfile, load_robot_profile

N_RANDOM = 3000  # seeded numpy states per oracle test, on top of hypothesis' examples
# Hypothesis runs with database=None: no example database written into the repository.


def one_joint(a: float, j: float, qd_max: float = 1e6) -> JointArrays:
    v = lambda x: np.array([x], dtype=np.float64)  # noqa: E731
    return JointArrays(("j",), v(-1.0), v(1.0), v(qd_max), v(a), v(j))


@pytest.fixture(scope="module")
def panda() -> RobotProfile:
    return load_robot_profile("franka-panda")


# Limits spanning small arms to fast axes: a in [1, 50] rad/s^2, j in [100, 30000] rad/s^3.
accelerations = st.floats(1.0, 50.0)
jerks = st.floats(100.0, 30000.0)


def random_limits(rng: np.random.Generator) -> tuple[float, float]:
    return float(10 ** rng.uniform(0.0, 1.7)), float(10 ** rng.uniform(2.0, 4.5))


# --- Eq. 3 --------------------------------------------------------------------------------


def test_eq3_check_figure_is_0_295_s_on_joint_2(panda: RobotProfile) -> None:
    lim = panda.arrays()
    t = stopping_times(lim.qd_max, panda)
    assert stopping_time(lim.qd_max, panda) == pytest.approx(0.295, abs=1e-12)
    assert int(np.argmax(t)) == 1
    assert lim.names[1] == "panda_joint2"
    assert worst_case_rollout(1, panda).duration_s == pytest.approx(0.295, abs=1e-12)


def test_eq3_rejects_a_velocity_of_the_wrong_shape(panda: RobotProfile) -> None:
    with pytest.raises(ValueError, match=r"qd must have shape \(7,\), got \(3,\)"):
        stopping_time([0.0, 0.0, 0.0], panda)


def test_eq3_is_symmetric_and_uses_the_largest_joint(panda: RobotProfile) -> None:
    qd = np.array([1.0, -0.5, 0.2, 0.0, 0.0, 0.0, 0.0])
    assert stopping_time(qd, panda) == stopping_time(-qd, panda)
    assert stopping_time(qd, panda) == pytest.approx(
        max(1.0 / 15 + 2.5 * 15 / 7500, 0.5 / 7.5 + 0.005)
    )


@settings(max_examples=400, deadline=None, database=None)
@given(a=accelerations, j=jerks, extra=st.floats(0.0, 5.0), negative=st.booleans())
def test_eq3_equals_ruckig_from_the_worst_case_state(
    a: float, j: float, extra: float, negative: bool
) -> None:
    """|qd| >= a^2/(2j), still accelerating away (qdd = sign(qd) a): Eq. 3 is exact."""
    qd = (a * a / (2.0 * j) + extra) * (-1.0 if negative else 1.0)
    t_ruckig, _ = ruckig_stop(qd, math.copysign(a, qd), a, j)
    assert stopping_time([qd], one_joint(a, j)) == pytest.approx(t_ruckig, abs=1e-9)


def test_eq3_equals_ruckig_from_the_worst_case_state_seeded() -> None:
    rng = np.random.default_rng(20200)
    worst = 0.0
    for _ in range(N_RANDOM):
        a, j = random_limits(rng)
        qd = float(rng.choice([-1.0, 1.0])) * (a * a / (2 * j) + float(rng.uniform(0.0, 5.0)))
        t_ruckig, _ = ruckig_stop(qd, math.copysign(a, qd), a, j)
        worst = max(worst, abs(stopping_time([qd], one_joint(a, j)) - t_ruckig))
    assert worst < 1e-9


@settings(max_examples=400, deadline=None, database=None)
@given(a=accelerations, j=jerks, frac=st.floats(0.0, 1.0), u=st.floats(-1.0, 1.0))
def test_eq3_bounds_ruckig_below_the_threshold(a: float, j: float, frac: float, u: float) -> None:
    """|qd| < a^2/(2j) (no constant-deceleration phase): Eq. 3 over-estimates, any |qdd| <= a."""
    qd = frac * a * a / (2.0 * j)
    t_ruckig, _ = ruckig_stop(qd, u * a, a, j)
    assert stopping_time([qd], one_joint(a, j)) >= t_ruckig - 1e-12


def test_eq3_bounds_ruckig_for_any_state_seeded() -> None:
    rng = np.random.default_rng(15066)
    for _ in range(N_RANDOM):
        a, j = random_limits(rng)
        qd = float(rng.uniform(-5.0, 5.0))
        if rng.random() < 0.3:  # many states below the threshold too
            qd *= a * a / (2 * j) / 5.0
        qdd = float(rng.uniform(-a, a))
        t_ruckig, _ = ruckig_stop(qd, qdd, a, j)
        assert stopping_time([qd], one_joint(a, j)) >= t_ruckig - 1e-12, (qd, qdd, a, j)


# --- braking_rollout ----------------------------------------------------------------------


@settings(max_examples=500, deadline=None, database=None)
@given(a=accelerations, j=jerks, qd=st.floats(-5.0, 5.0), u=st.floats(-1.0, 1.0))
def test_rollout_matches_ruckig(a: float, j: float, qd: float, u: float) -> None:
    qdd = u * a
    t_ruckig, p_ruckig = ruckig_stop(qd, qdd, a, j)
    r = braking_rollout(qd, qdd, a, j)
    assert r.duration_s == pytest.approx(t_ruckig, abs=1e-6)
    assert r.travel_rad == pytest.approx(p_ruckig, abs=1e-6)


def test_rollout_matches_ruckig_seeded() -> None:
    rng = np.random.default_rng(2020)
    err_t = err_p = 0.0
    for _ in range(N_RANDOM):
        a, j = random_limits(rng)
        qd = float(rng.uniform(-5.0, 5.0))
        if rng.random() < 0.3:
            qd *= a * a / (2 * j) / 5.0
        qdd = float(rng.choice([-a, a, rng.uniform(-a, a)]))
        t_ruckig, p_ruckig = ruckig_stop(qd, qdd, a, j)
        r = braking_rollout(qd, qdd, a, j)
        err_t = max(err_t, abs(r.duration_s - t_ruckig))
        err_p = max(err_p, abs(r.travel_rad - p_ruckig))
    assert err_t < 1e-6
    assert err_p < 1e-6


def test_rollout_phases_respect_the_limits_and_reach_rest() -> None:
    r = braking_rollout(2.175, 7.5, 7.5, 3750.0)
    assert r.duration_s == pytest.approx(sum(t for _, t in r.phases))
    v, acc = 2.175, 7.5
    for jerk, t in r.phases:
        assert abs(jerk) <= 3750.0
        v += acc * t + 0.5 * jerk * t * t
        acc += jerk * t
        assert abs(acc) <= 7.5 + 1e-9
    assert v == pytest.approx(0.0, abs=1e-12)
    assert acc == pytest.approx(0.0, abs=1e-9)


def test_rollout_at_rest_is_empty() -> None:
    r = braking_rollout(0.0, 0.0, 7.5, 3750.0)
    assert (r.duration_s, r.travel_rad, r.phases) == (0.0, 0.0, ())


def test_rollouts_are_per_joint(panda: RobotProfile) -> None:
    lim = panda.arrays()
    rs = braking_rollouts(lim.qd_max, lim.qdd_max, panda)
    assert [r.duration_s for r in rs] == pytest.approx(list(stopping_times(lim.qd_max, panda)))
    assert rs[1].travel_rad == pytest.approx(worst_case_rollout(1, panda).travel_rad)


# --- Eq. 4 ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("t_col", "dt", "t_acq", "expected"),
    [
        (0.5, 0.001, 0.03, 0.469),
        (0.5216 / 1.6, 0.001, 0.03, 0.295),
        (0.02, 0.001, 0.03, 0.0),
        (0.0, 0.001, 0.0, 0.0),
        (-1.0, 0.001, 0.03, 0.0),
        (float("nan"), 0.001, 0.03, 0.0),
        (float("inf"), 0.001, 0.03, float("inf")),
    ],
)
def test_eq4_values(t_col: float, dt: float, t_acq: float, expected: float) -> None:
    assert available_stop_time(t_col, dt, t_acq) == pytest.approx(expected, abs=1e-12)


# --- Eq. 5 ----------------------------------------------------------------------------------


@settings(max_examples=400, deadline=None, database=None)
@given(t=st.floats(0.0, 2.0))
def test_eq5_bound_stops_in_time(t: float) -> None:
    """Eq. 5 is the inverse of Eq. 3: a joint at its bound stops within t'_stop."""
    lim = load_robot_profile("franka-panda").arrays()
    qd_brake = braking_velocity_limits(t, lim)
    t_stop = stopping_times(qd_brake, lim)
    positive = qd_brake > 0.0
    assert np.all(t_stop[positive] <= t + 1e-12)
    if positive.all():
        assert stopping_time(qd_brake, lim) <= t + 1e-12


def test_eq5_bound_stops_in_time_for_random_limits() -> None:
    rng = np.random.default_rng(5)
    for _ in range(N_RANDOM):
        a, j = random_limits(rng)
        lim = one_joint(a, j, qd_max=float(rng.uniform(0.5, 5.0)))
        t = float(rng.uniform(0.0, 1.0))
        qd_brake = braking_velocity_limits(t, lim)
        if qd_brake[0] > 0.0:
            assert stopping_time(qd_brake, lim) <= t + 1e-12
            t_ruckig, _ = ruckig_stop(float(qd_brake[0]), a, a, j)  # worst case at the bound
            assert t_ruckig <= t + 1e-9


@settings(max_examples=300, deadline=None, database=None)
@given(t1=st.floats(-1.0, 2.0), t2=st.floats(-1.0, 2.0))
def test_eq5_is_monotone_and_within_0_qd_max(t1: float, t2: float) -> None:
    lim = load_robot_profile("franka-panda").arrays()
    lo, hi = sorted((t1, t2))
    b_lo, b_hi = braking_velocity_limits(lo, lim), braking_velocity_limits(hi, lim)
    assert np.all(b_lo <= b_hi)
    for b in (b_lo, b_hi):
        assert np.all(b >= 0.0)
        assert np.all(b <= lim.qd_max)


def test_eq5_values(panda: RobotProfile) -> None:
    lim = panda.arrays()
    # Joint 2 reaches full speed exactly at the check figure's 0.295 s.
    assert braking_velocity_limits(0.295, panda)[1] == pytest.approx(2.175, abs=1e-12)
    assert braking_velocity_limits(0.1, panda)[1] == pytest.approx((0.1 - 0.005) * 7.5)
    # Nothing left to stop in: rest; an unknown time fails closed.
    assert np.all(braking_velocity_limits(0.0, panda) == 0.0)
    assert np.all(braking_velocity_limits(float("nan"), panda) == 0.0)
    assert np.array_equal(braking_velocity_limits(10.0, panda), lim.qd_max)


def test_constant_limits_braking_is_eq3_and_eq5(panda: RobotProfile) -> None:
    lim = panda.arrays()
    cap = ConstantLimitsBraking(lim)
    assert cap.stop_time_s(lim.qd_max) == stopping_time(lim.qd_max, lim)
    assert np.array_equal(cap.braking_limits(0.2), braking_velocity_limits(0.2, lim))


def test_eq4_time_to_collision_fails_closed_and_eq5_kernel_matches() -> None:
    assert time_to_collision(float("nan"), 1.6) == 0.0
    assert time_to_collision(0.8, 1.6) == 0.5
    assert available_stop_time(0.5, 0.001, 0.03) == max(0.0, 0.5 - 0.001 - 0.03)
    lim = load_robot_profile("franka-panda").arrays()
    for t in (0.0, 0.01, 0.1, 0.2, 0.5, 10.0):
        ref = braking_velocity_limits(t, lim)
        for i in range(lim.n):
            assert (
                braking_velocity_limit_1(t, lim.qdd_max[i], lim.qddd_max[i], lim.qd_max[i])
                == ref[i]
            )
