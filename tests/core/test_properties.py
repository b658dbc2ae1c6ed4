"""Property-based invariants of the safety math (issue #7), >= 500 examples each.

- Eq. 5's braking bounds are monotone in t_col and never above the velocity limits.
- The QP command always lies inside its box: command_bounds + PiqpBoxSolver + check_solution
  on random states, singular Jacobians and zero boxes, and the whole Controller step.
- The monitor never calls a run compliant when an explicit Ruckig stop from a recorded state
  cannot end before a person at v_h from the recorded separation arrives.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support import ruckig_stop

from svcctl.core.braking.capability import available_stop_time, braking_velocity_limits
from svcctl.core.braking.discrete import discrete_stop_periods
from svcctl.core.braking.safe_bounds import command_bounds
from svcctl.core.config.pipeline import resolve_pipeline
from svcctl.core.control.controller import Controller
from svcctl.core.control.qp import BoxQP, PiqpBoxSolver, QpsolversBoxSolver, build_qp
from svcctl.core.control.trajectory import build_trajectory
from svcctl.core.errors import SolverError
from svcctl.core.robot.kinematics import Kinematics
from svcctl.core.robot.profile import JointArrays, load_robot_profile
from svcctl.core.run.monitor import check_run

N = 7
EXAMPLES = 500
PROFILE = load_robot_profile("franka-panda")
LIM = PROFILE.arrays()
DT = 1e-3

unit = st.floats(-1.0, 1.0, allow_nan=False)
joints7 = st.lists(unit, min_size=N, max_size=N)


@st.composite
def limits(draw: st.DrawFn) -> JointArrays:
    """A random but physical limit sheet: positive velocity, acceleration and jerk limits."""
    n = draw(st.integers(1, 8))
    pos = st.floats(1e-3, 1e4, allow_nan=False, allow_infinity=False)
    arr = lambda: np.array(draw(st.lists(pos, min_size=n, max_size=n)))  # noqa: E731
    names = tuple(f"j{i}" for i in range(n))
    return JointArrays(names, -np.ones(n), np.ones(n), arr(), arr(), arr())


# --- Eq. 5: monotone, bounded ---------------------------------------------------------------


@settings(max_examples=EXAMPLES, deadline=None)
@given(
    lim=st.one_of(st.just(LIM), limits()),
    t1=st.floats(0.0, 10.0),
    t2=st.floats(0.0, 10.0),
    t_acq=st.floats(0.0, 0.2),
)
def test_braking_bounds_are_monotone_in_t_col_and_within_the_velocity_limits(
    lim: JointArrays, t1: float, t2: float, t_acq: float
) -> None:
    lo, hi = sorted((t1, t2))
    b_lo = braking_velocity_limits(available_stop_time(lo, DT, t_acq), lim)
    b_hi = braking_velocity_limits(available_stop_time(hi, DT, t_acq), lim)
    assert np.all(b_lo <= b_hi)
    for b in (b_lo, b_hi):
        assert np.all(np.isfinite(b))
        assert np.all(b >= 0.0)
        assert np.all(b <= lim.qd_max)
    # And Eq. 3 from the band's edge still stops within the time it was given.
    t_avail = available_stop_time(hi, DT, t_acq)
    stop = b_hi / lim.qdd_max + 2.5 * lim.qdd_max / lim.qddd_max
    assert np.all((b_hi == 0.0) | (stop <= t_avail * (1 + 1e-12) + 1e-12))


@settings(max_examples=EXAMPLES, deadline=None)
@given(lim=st.one_of(st.just(LIM), limits()), t=st.sampled_from([math.nan, -1.0, 0.0, math.inf]))
def test_braking_bounds_fail_closed_on_odd_times(lim: JointArrays, t: float) -> None:
    b = braking_velocity_limits(available_stop_time(t, DT, 0.03), lim)
    assert np.all(b >= 0.0)
    assert np.all(b <= lim.qd_max)
    if not t > 0.0 or math.isnan(t):
        assert np.all(b == 0.0)  # no time, or an unknown one: rest only


# --- The QP command lies inside its box ------------------------------------------------------


@st.composite
def jacobians(draw: st.DrawFn) -> np.ndarray:
    """Random (6, 7) Jacobians, often singular: zero, rank-deficient, repeated columns."""
    kind = draw(st.sampled_from(["full", "zero", "rank1", "rank3", "repeated", "tiny"]))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(6, N))
    if kind == "zero":
        J[:] = 0.0
    elif kind == "rank1":
        J = np.outer(rng.normal(size=6), rng.normal(size=N))
    elif kind == "rank3":
        J = rng.normal(size=(6, 3)) @ rng.normal(size=(3, N))
    elif kind == "repeated":
        J[:, 1:] = J[:, :1]
    elif kind == "tiny":
        J *= 1e-9
    return J


@st.composite
def boxes(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    """Boxes of Eq. 10: from command_bounds at a random state, or zero / point / thin boxes."""
    kind = draw(st.sampled_from(["state", "zero", "point", "thin"]))
    if kind == "state":
        qd = np.array(draw(joints7)) * LIM.qd_max
        qdd = np.array(draw(joints7)) * LIM.qdd_max
        t_avail = draw(st.one_of(st.floats(0.0, 0.5), st.just(math.inf)))
        q = LIM.q_min + (np.array(draw(joints7)) + 1.0) / 2.0 * (LIM.q_max - LIM.q_min)
        b = command_bounds(
            qd, qdd, t_avail, LIM.qdd_max, LIM.qddd_max, LIM.qd_max, DT, q, LIM.q_min, LIM.q_max
        )
        lo, hi = b.lower.copy(), b.upper.copy()
        hi = np.maximum(hi, lo)  # an infeasible box never reaches the solver (controller.py)
        return lo, hi
    if kind == "zero":
        return np.zeros(N), np.zeros(N)
    c = np.array(draw(joints7)) * LIM.qd_max
    if kind == "point":
        return c, c.copy()
    return c, c + draw(st.floats(0.0, 1e-6))


PIQP = PiqpBoxSolver(N)


@settings(max_examples=EXAMPLES, deadline=None)
@given(
    J=jacobians(),
    box=boxes(),
    v_des=st.lists(st.floats(-5.0, 5.0), min_size=6, max_size=6),
    qd_reg=joints7,
    w_reg=st.sampled_from([0.0, 1e-12, 1e-7, 1e-3, 1.0]),
)
def test_the_qp_solution_is_inside_its_box(
    J: np.ndarray,
    box: tuple[np.ndarray, np.ndarray],
    v_des: list[float],
    qd_reg: list[float],
    w_reg: float,
) -> None:
    lb, ub = box
    qp = build_qp(J, np.array(v_des), np.array(qd_reg), w_reg, lb, ub)
    try:
        x = PIQP.solve(qp)  # check_solution is inside: finite, shape, box; then clipped
    except SolverError:
        # A failure is allowed only where the problem is ill-posed (H singular); the
        # controller then brakes. With a regularised H the box QP is always solvable.
        assert w_reg < 1e-3
        return
    assert x.shape == (N,)
    assert np.all(np.isfinite(x))
    assert np.all(x >= lb)
    assert np.all(x <= ub)
    # Strictly convex with a box of some width: the optimum is unique, a second solver agrees
    # (quadprog itself fails on point boxes, which piqp solves).
    if w_reg >= 1e-3 and np.all(ub - lb > 1e-6):
        y = QpsolversBoxSolver("quadprog").solve(
            BoxQP(qp.H.copy(), qp.g.copy(), lb.copy(), ub.copy())
        )

        def f(z: np.ndarray) -> float:
            return float(0.5 * z @ qp.H @ z + qp.g @ z)

        assert f(x) <= f(y) + 1e-6 * (1.0 + abs(f(y)))


R = resolve_pipeline(None, {"sensor": "ideal"})
KIN = Kinematics(R.robot)
TRAJ = build_trajectory(R.config.trajectory)
CTL = Controller(R.robot, KIN, TRAJ, R.config.controller)


@settings(max_examples=EXAMPLES, deadline=None)
@given(
    q_frac=st.lists(st.floats(0.0, 1.0), min_size=N, max_size=N),
    qd_frac=joints7,
    qdd_frac=joints7,
    separation=st.one_of(
        st.floats(0.0, 5.0), st.sampled_from([0.0, math.nan, math.inf, 1e-9, 0.52])
    ),
    tau=st.floats(0.0, 1.0),
    time_scale=st.floats(0.0, 1.0),
)
def test_the_controller_command_is_inside_its_box_or_a_reported_fallback(
    q_frac: list[float],
    qd_frac: list[float],
    qdd_frac: list[float],
    separation: float,
    tau: float,
    time_scale: float,
) -> None:
    q = LIM.q_min + np.array(q_frac) * (LIM.q_max - LIM.q_min)
    qd = np.array(qd_frac) * LIM.qd_max
    qdd = np.array(qdd_frac) * LIM.qdd_max
    CTL.tau = tau * TRAJ.duration_s
    CTL.time_scale = time_scale
    out = CTL.step(q, qd, qdd, separation)
    assert out.command.shape == (N,)
    assert np.all(np.isfinite(out.command))
    assert 0.0 <= out.time_scale <= 1.0
    feasible = bool(np.all(out.lower <= out.upper + 1e-12))
    if out.fallback is None or out.fallback.startswith("no admissible command"):
        assert feasible
        assert np.all(out.command >= out.lower - 1e-9)
        assert np.all(out.command <= out.upper + 1e-9)
    if not feasible:
        assert out.fallback == "infeasible bounds"
    if not separation > 0.0 or math.isnan(separation):
        assert np.all(out.qd_brake == 0.0)  # nobody is ever assumed where data is missing


# --- The monitor against an explicit roll-out --------------------------------------------------


@settings(max_examples=EXAMPLES, deadline=None)
@given(
    rows=st.integers(1, 12),
    seed=st.integers(0, 2**32 - 1),
    v_h=st.sampled_from([1.6, 0.5, 2.5]),
    near=st.floats(0.0, 1.0),
)
def test_the_monitor_never_passes_a_state_that_cannot_stop_in_time(
    rows: int, seed: int, v_h: float, near: float
) -> None:
    rng = np.random.default_rng(seed)
    qd = rng.uniform(-1, 1, (rows, N)) * LIM.qd_max * rng.uniform(0, 1, (rows, 1))
    qdd = rng.uniform(-1, 1, (rows, N)) * LIM.qdd_max
    qd[rng.random((rows, N)) < 0.2] = 0.0  # some joints at rest
    # Separations around what these states need, so both verdicts occur; NaN = unknown.
    sep = rng.uniform(0.0, 0.6 * near + 1e-3, rows)
    sep[rng.random(rows) < 0.1] = np.nan
    t = np.arange(rows) * DT
    mon = check_run(t, qd, qdd, sep, LIM, v_h, DT)
    cannot_stop = False
    for k in range(rows):
        d = 0.0 if math.isnan(sep[k]) else sep[k]
        t_col = d / v_h
        # the discrete robot's exact stop (test_discrete_braking: a linear program's optimum)
        stop = DT * max(
            discrete_stop_periods(qd[k, i], qdd[k, i], LIM.qdd_max[i], LIM.qddd_max[i], DT)
            for i in range(N)
        )
        ruckig = max(
            ruckig_stop(qd[k, i], qdd[k, i], LIM.qdd_max[i], LIM.qddd_max[i])[0] for i in range(N)
        )
        assert abs(stop - ruckig) <= 5 * DT  # near the continuous oracle
        assert mon.stop_duration_s[k] == pytest.approx(stop, abs=1e-12)
        if stop > t_col + 1e-9:
            cannot_stop = True
            assert mon.violation[k], f"row {k}: stop {stop:.6f} s > t_col {t_col:.6f} s"
        else:
            assert not mon.violation[k]  # nor does it flag a state that can stop
    if cannot_stop:
        assert mon.violations > 0  # so the report's "compliant" is false
        assert mon.first_violation_s is not None
