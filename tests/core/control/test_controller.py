"""The controller's feedback bandwidth (issue 14): Eq. 7's and Eq. 9's gains held below what
the jerk-limited joints follow, so a slow-jerk limit sheet does not wind the task up."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from support import BUNDLED_PANDA

import svcctl.core.control.controller as controller_module
from svcctl.core.config.pipeline import ResolvedPipeline, resolve_pipeline
from svcctl.core.control.controller import FEEDBACK_BANDWIDTH, Controller, feedback_gain_cap
from svcctl.core.control.trajectory import build_trajectory
from svcctl.core.robot.kinematics import Kinematics
from svcctl.core.run.simulation import run_pipeline


def _jerk_sheet(tmp_path: Path, jerk: float) -> Path:
    """The bundled Panda with ``jerk_max`` on every joint (a sheet verify-limits accepts)."""
    text = re.sub(r"(?m)^jerk_max = .*$", f"jerk_max = {jerk}", BUNDLED_PANDA.read_text())
    path = tmp_path / f"panda-jerk{jerk:g}.toml"
    path.write_text(text)
    return path


def _controller(r: ResolvedPipeline) -> Controller:
    return Controller(
        r.robot, Kinematics(r.robot), build_trajectory(r.config.trajectory), r.config.controller
    )


def test_the_paper_gains_are_kept_with_every_bundled_robot() -> None:
    for robot in ("franka-panda", "ur5", "xarm7", "z1"):
        r = resolve_pipeline(None, {"robot": robot})
        lim = r.robot.arrays()
        cap = feedback_gain_cap(lim.qdd_max, lim.qddd_max, r.config.controller.dt_s)
        # a / j = 2 ms on every joint: kappa / (2 ms + 1 ms)
        assert cap == pytest.approx(FEEDBACK_BANDWIDTH / 0.003)
        assert cap > max(r.config.controller.k_p) > r.config.controller.k_p_reg
    ctl = _controller(resolve_pipeline(None))
    assert not ctl.gains_capped
    np.testing.assert_array_equal(ctl.k_p, resolve_pipeline(None).config.controller.k_p)


def test_a_slow_jerk_sheet_caps_the_gains(tmp_path: Path) -> None:
    r = resolve_pipeline(None, {"robot": str(_jerk_sheet(tmp_path, 500.0))})
    ctl = _controller(r)
    # joint 7: a / j = 20 / 500 = 40 ms
    cap = FEEDBACK_BANDWIDTH / (0.040 + 0.001)
    assert ctl.gain_cap == pytest.approx(cap)
    assert ctl.gains_capped
    np.testing.assert_allclose(ctl.k_p, np.full(6, cap))
    assert ctl.k_p_reg == pytest.approx(min(r.config.controller.k_p_reg, cap))


def _jerk500_straight_in(tmp_path: Path) -> ResolvedPipeline:
    return resolve_pipeline(
        None,
        {
            "robot": str(_jerk_sheet(tmp_path, 500.0)),
            "sensor": "ideal",
            "scenario": "fault-vh-straight-in",
        },
    )


def test_a_slow_jerk_sheet_keeps_the_robot_inside_its_workspace(tmp_path: Path) -> None:
    """The person walks in at v_h, stands on the circle, leaves: the robot brakes, waits and
    resumes. With the paper's gains the resumed task winds up (tracking error 0.25 m, the hand
    up to 4 cm outside the circle for 891 periods); with the gains capped it stays inside."""
    out = run_pipeline(_jerk500_straight_in(tmp_path))
    run = out.run
    assert "feedback_gains_capped" in [e.kind for e in run.events]
    assert run.monitor.violations == 0
    assert run.monitor.breaches == 0
    assert run.monitor.workspace_excess_m.size == run.cycles
    assert float(run.monitor.workspace_excess_m.max()) <= 0.0
    assert run.clipped_cycles == 0
    assert run.fallbacks == 0
    assert float(np.nanmax(run.columns["tracking_error_m"])) < 0.02


def test_without_the_cap_the_same_run_leaves_the_workspace(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The test above can fail: the paper's gains on the same sheet breach the circle."""
    monkeypatch.setattr(controller_module, "FEEDBACK_BANDWIDTH", math.inf)
    run = run_pipeline(_jerk500_straight_in(tmp_path)).run
    assert "feedback_gains_capped" not in [e.kind for e in run.events]
    assert run.monitor.breaches > 0
    assert run.monitor.violations >= run.monitor.breaches
    assert float(np.nanmax(run.columns["tracking_error_m"])) > 0.02


def test_the_time_scaling_follows_the_box_the_robot_is_held_in(tmp_path: Path) -> None:
    """A person standing 0.23 m from the circle: with jerk_max = 500 the discrete braking box
    holds the joints well below Eq. 5's band (about a^2/j lower). Time scaling by the band
    alone let the reference run ahead at full speed (tracking error 0.19 m, the hand 7 cm
    outside the circle); scaled by the box's steady speed the robot tracks its reference."""
    r = resolve_pipeline(
        None,
        {
            "robot": str(_jerk_sheet(tmp_path, 500.0)),
            "sensor": "ideal",
            "scenario": "fault-outside-fov",
        },
    )
    run = run_pipeline(r).run
    assert run.monitor.violations == 0
    assert run.monitor.breaches == 0
    assert float(np.nanmax(run.columns["tracking_error_m"])) < 0.005


class _TwoCallController(Controller):
    """The same controller through the two-call period (controller_period_kernel + _finish):
    a subclass never takes the one-call period (compiled_step_args is None)."""


@pytest.mark.parametrize("robot", ["franka-panda", "ur5"])
def test_the_one_call_step_is_the_two_call_step_bit_for_bit(robot: str) -> None:
    """Controller.step's one compiled call (common_step_kernel on the controller's record,
    step_tables_dtype) gives the bits of the two-call period: on the default run's states
    (person far, approaching, close: the box inactive, binding, the QP solved) and on random
    states (pinned joints, infeasible boxes, NaN separations)."""
    r = resolve_pipeline(None, {"robot": robot, "sensor": "ideal"})
    one, two = (
        _controller(r),
        _TwoCallController(
            r.robot, Kinematics(r.robot), build_trajectory(r.config.trajectory), r.config.controller
        ),
    )
    assert one.compiled_step_args() is not None
    assert two.compiled_step_args() is None
    c = run_pipeline(r).run.columns
    lim = r.robot.arrays()

    def col(name: str, k: int) -> np.ndarray:
        return np.array([c[f"{name}_{i + 1}"][k] for i in range(lim.n)])

    solves = []
    solve = one.solver.solve
    one.solver.solve = lambda qp: solves.append(1) or solve(qp)  # type: ignore[method-assign]
    rng = np.random.default_rng(1)
    binds = 0
    periods = range(1, len(c["t_s"]), 9)
    for k in list(periods) + [-1] * 300:
        if k >= 0:
            q, qd, qdd, sep = col("q", k), col("qd", k), col("qdd", k), c["separation_m"][k]
            tau = c["task_progress"][k - 1] * one.traj.duration_s  # the clock before period k
            s = c["time_scale"][k - 1]
        else:  # random states, also outside what a run reaches
            q = rng.uniform(lim.q_min, lim.q_max)
            qd = rng.uniform(-1.0, 1.0, lim.n) * lim.qd_max * rng.uniform(0.0, 1.0)
            qdd = rng.uniform(-1.0, 1.0, lim.n) * lim.qdd_max * rng.uniform(0.0, 1.0)
            sep = float(rng.choice([0.0, 0.3, 0.8, 3.0, math.nan])) * rng.uniform(0.5, 1.5)
            tau, s = rng.uniform(0.0, one.traj.duration_s), rng.uniform(0.0, 1.0)
        one.tau, one.time_scale, two.tau, two.time_scale = tau, s, tau, s
        outs = []
        for ctl in (one, two):
            out = ctl.step(q, qd, qdd, float(sep))
            outs.append(
                (out.command.tobytes(), out.qd_brake.tobytes(), out.lower.tobytes(),
                 out.upper.tobytes(), out.t_col_s, out.t_stop_available_s, out.time_scale,
                 out.tracking_error_m, out.v_des_m_s, out.safe_bound_binds, out.fallback,
                 ctl.tau, ctl.time_scale)
            )  # fmt: skip
        assert all(
            x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))
            for x, y in zip(outs[0], outs[1], strict=True)
        )
        binds += out.safe_bound_binds
    run_solves = len(periods)
    assert 0 < len(solves) < run_solves  # the common path and the QP both occurred
    assert binds > 0


def test_always_solve_set_after_construction_solves_the_box_qp() -> None:
    """The bench sets ``always_solve`` after construction: from then on every period solves
    the box QP (no one-call period), and clearing it brings the one-call period back."""
    r = resolve_pipeline(None)
    ctl = _controller(r)
    assert ctl.compiled_step_args() is not None
    ctl.always_solve = True
    assert ctl.compiled_step_args() is None
    calls = []
    solve = ctl.solver.solve
    ctl.solver.solve = lambda qp: calls.append(1) or solve(qp)  # type: ignore[method-assign]
    c = run_pipeline(resolve_pipeline(None, {"sensor": "ideal"})).run.columns
    n = r.robot.n
    q, qd, qdd = (np.array([c[f"{x}_{i + 1}"][100] for i in range(n)]) for x in ("q", "qd", "qdd"))
    before = (c["task_progress"][99] * ctl.traj.duration_s, c["time_scale"][99])
    ctl.tau, ctl.time_scale = before  # the clock before period 100
    ctl.step(q, qd, qdd, 5.0)  # far, on the run's path: the optimum is inside the box
    assert calls == [1]
    ctl.always_solve = False
    ctl.tau, ctl.time_scale = before
    ctl.step(q, qd, qdd, 5.0)
    assert calls == [1]
    assert ctl.compiled_step_args() is not None
