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
