"""Fault scenarios (issue #7): each shipped ``recordings/fault-*.toml`` does what its ``expect``
field says, read from the run's timeseries, events and report.

Runs go through :func:`svcctl.core.run.simulation.simulate` with the workspace circle of the task
run with nobody around (what :func:`~svcctl.core.run.simulation.run_pipeline` does), computed once
per script duration.
"""

from __future__ import annotations

import functools
from importlib import resources
from typing import Any

import numpy as np
import pytest

import svcctl.core.control.controller as controller_module
from svcctl.core.braking.safe_bounds import braking_command
from svcctl.core.config.pipeline import ResolvedPipeline, resolve_pipeline
from svcctl.core.config.scenario import load_approach_script
from svcctl.core.control.controller import Controller
from svcctl.core.control.qp import BoxQP, make_solver
from svcctl.core.errors import SolverError
from svcctl.core.files.loading import bundled_names
from svcctl.core.report.writer import build_report
from svcctl.core.robot.kinematics import Kinematics
from svcctl.core.robot.workspace import Circle
from svcctl.core.run.simulation import (
    REST_SPEED,
    RunResult,
    build_trajectory,
    nominal_reference,
    simulate,
)
from svcctl.core.run.verdict import expected_verdicts, verdict_of

N = 7


@functools.cache
def _circle() -> Circle:
    """The workspace circle run_pipeline uses: the nominal task's (the same for every script)."""
    return nominal_reference(resolve_pipeline(None, {"sensor": "ideal"}))[1]


def _resolve(scenario: str, sensor: str, **controller: Any) -> ResolvedPipeline:
    over: dict[str, Any] = {"scenario": scenario, "sensor": sensor}
    if controller:
        over["controller"] = controller
    return resolve_pipeline(None, over)


@functools.cache
def _run(scenario: str, sensor: str) -> tuple[ResolvedPipeline, RunResult]:
    r = _resolve(scenario, sensor)
    return r, simulate(r, circle=_circle())


def _qd(run: RunResult) -> np.ndarray:
    return np.column_stack([run.columns[f"qd_{i}"] for i in range(1, N + 1)])


def _kinds(run: RunResult) -> list[str]:
    return [e.kind for e in run.events]


def _compliant(r: ResolvedPipeline, run: RunResult) -> bool:
    return bool(build_report(r, run, None)["summary"]["compliant"])


def _fault_scripts() -> list[str]:
    """Every shipped fault scenario, from the files (not a hand-kept list)."""
    root = resources.files("svcctl.recordings")
    return sorted(
        p.name.removesuffix(".toml")
        for p in root.iterdir()
        if p.name.startswith("fault-") and p.name.endswith(".toml")
    )


def _expected_cases() -> list[tuple[str, str, str]]:
    return [
        (name, sensor, verdict)
        for name in _fault_scripts()
        for sensor, verdict in expected_verdicts(load_approach_script(name).expect).items()
    ]


def test_every_fault_script_states_its_expected_behaviour() -> None:
    names = _fault_scripts()
    assert len(names) >= 8
    for name in names:
        script = load_approach_script(name)
        assert script.name == name
        assert script.expect
        assert script.description
        assert script.duration_s <= 12.0  # short enough for CI
        assert expected_verdicts(script.expect)  # it states its verdict, per sensor
    for name in bundled_names("svcctl.recordings"):  # every other script that states one
        expect = load_approach_script(name).expect
        if expect.startswith("verdict:"):
            assert expected_verdicts(expect)


@pytest.mark.parametrize(("scenario", "sensor", "verdict"), _expected_cases())
def test_every_fault_script_gets_the_verdict_its_expect_states(
    scenario: str, sensor: str, verdict: str
) -> None:
    r, run = _run(scenario, sensor)
    summary = build_report(r, run, None)["summary"]
    assert summary["verdict"] == verdict, summary["verdict_reasons"]
    assert summary["verdict"] == verdict_of(summary)
    assert summary["compliant"] is (verdict == "compliant")
    if verdict == "assumptions_broken":
        assert summary["assumptions"]
        for a in summary["assumptions"]:  # each says when and by how much
            assert a["start_s"] is not None
            assert a["value"] is not None
            assert a["limit"] is not None


def test_a_person_first_seen_inside_the_braking_distance_breaks_coverage() -> None:
    r, run = _run("fault-outside-fov", "laser-scanner-side")
    summary = build_report(r, run, None)["summary"]
    assert summary["verdict"] == "assumptions_broken"
    kinds = {a["kind"] for a in summary["assumptions"]}
    assert kinds == {"coverage"}
    cov = summary["coverage"]
    start = summary["braking_start_distance_m"]
    assert cov["first_detection_true_separation_m"] < start
    assert "first detected" in summary["verdict_reasons"][0]
    # The same walk seen by the Kinect on the ceiling: detected far out, compliant.
    r2, run2 = _run("fault-outside-fov", "kinect-v2")
    s2 = build_report(r2, run2, None)["summary"]
    assert s2["coverage"]["first_detection_true_separation_m"] > start
    assert s2["verdict"] == "compliant"


def test_dropout_ages_the_separation_at_v_h_and_brakes_to_rest_before_it_reaches_zero() -> None:
    r, run = _run("fault-dropout", "kinect-v2")
    c = run.columns
    fault = r.scenario.faults[0]
    v_h, dt, t_acq = r.config.controller.v_h_m_s, r.config.controller.dt_s, r.sensor.t_acq_s
    # No delivery between the last capture before the dropout and the first one after it.
    silent = (c["t_s"] > fault.start_s + t_acq + dt) & (c["t_s"] < fault.end_s + t_acq - dt)
    sep = c["separation_m"][silent]
    qd = _qd(run)[silent]
    assert sep[0] > 0.5  # the last measurement said the person was well away
    assert np.abs(qd[0]).max() > 0.1  # and the robot was working when the sensor went silent
    shrinking = sep[1:] > 0.0
    np.testing.assert_allclose(np.diff(sep)[shrinking], -v_h * dt, rtol=0, atol=1e-9)
    zero = np.flatnonzero(sep == 0.0)
    assert zero.size > 0, "the aged separation must reach 0 during the dropout"
    assert np.all(np.abs(qd[zero[0] :]) < REST_SPEED)  # at rest by then, and it stays at rest
    # The real person had not arrived (they are still walking in): braking was for the assumed one.
    assert c["separation_true_m"][silent][zero[0]] > 0.1
    assert run.monitor.violations == 0
    assert _compliant(r, run)
    kinds = _kinds(run)
    assert "sensor_stale" in kinds
    assert "sensor_fresh" in kinds
    stale = next(e for e in run.events if e.kind == "sensor_stale")
    assert fault.start_s <= stale.t_s <= fault.start_s + 0.2


def test_latency_beyond_t_acq_is_flagged_and_stays_compliant() -> None:
    r, run = _run("fault-latency", "kinect-v2")
    fault = r.scenario.faults[0]
    assert any("later than t_acq" in a for a in run.assumption_violations)
    latency = [a for a in run.assumptions if a.kind == "latency"]
    assert len(latency) == 1
    assert latency[0].value == pytest.approx(fault.latency_s + r.sensor.t_acq_s)
    assert latency[0].limit == r.sensor.t_acq_s
    assert fault.start_s <= latency[0].start_s < latency[0].end_s <= fault.end_s  # type: ignore[operator]
    c = run.columns
    during = (c["t_s"] > fault.start_s + 0.3) & (c["t_s"] < fault.end_s)
    assert c["measurement_age_s"][during].min() >= fault.latency_s + r.sensor.t_acq_s - 1e-9
    assert "braking_began" in _kinds(run)
    assert run.monitor.violations == 0
    report = build_report(r, run, None)
    assert report["summary"]["verdict"] == "assumptions_broken"  # no violation, proves nothing
    assert report["summary"]["assumption_violations"] == run.assumption_violations


def test_half_the_points_lost_still_sees_the_person_and_is_compliant() -> None:
    r, run = _run("fault-nan-points", "kinect-v2")
    assert r.scenario.faults[0].fraction == 0.5
    c = run.columns
    assert "braking_began" in _kinds(run)
    assert np.nanmin(c["separation_m"]) < 0.1  # the person was seen at the circle
    assert run.monitor.violations == 0
    assert _compliant(r, run)


def test_clutter_is_safe_and_slows_the_robot_for_phantoms() -> None:
    _, run = _run("fault-clutter", "kinect-v2")
    c = run.columns
    assert run.monitor.violations == 0
    assert run.assumptions == []
    # Phantoms: the robot is slowed while the real person is still far away (> 1.5 m).
    far = c["separation_true_m"] > 1.5
    assert far.sum() > 1000
    assert c["time_scale"][far].min() < 1.0
    assert run.task_completion < 0.4  # the same walk-in without clutter gets to ~0.45


def test_a_person_faster_than_v_h_is_flagged_and_the_monitor_reports_violations() -> None:
    r, run = _run("fault-fast-person", "ideal")
    assert any("2.50 m/s, faster than v_h" in a for a in run.assumption_violations)
    # Expected with the ideal sensor (no margin): not compliant; the bounds assume v_h, the
    # person closes in 1.56 times faster. (With the Kinect, Z_d = 0.10 m may absorb it.)
    assert run.monitor.violations > 0
    assert run.monitor.first_violation_s is not None
    assert run.monitor.first_violation_s > 1.0  # only once the person runs
    report = build_report(r, run, None)
    assert report["summary"]["compliant"] is False
    assert report["summary"]["verdict"] == "assumptions_broken"  # whatever its violations
    speed = next(a for a in report["summary"]["assumptions"] if a["kind"] == "person_speed")
    assert speed["value"] == pytest.approx(2.5)
    assert speed["excess"] == pytest.approx(2.5 - r.config.controller.v_h_m_s)
    assert "violation" in _kinds(run)


@pytest.mark.parametrize("sensor", ["ideal", "kinect-v2"])
def test_a_person_appearing_inside_the_braking_distance_is_reported_honestly(sensor: str) -> None:
    """The person jumps to 0.1 m from the circle while the robot moves at task speed. Whether
    the exact discrete stop still fits the time left depends on the robot's state at that
    instant (with the ideal sensor it fits; the Kinect learns of the person t_acq later), so
    the test does not ask for a count of violations: it asks that the verdict is never
    compliant, that it names the broken assumption (the closing speed; with the Kinect also
    the coverage: first seen inside the braking start distance), that whatever violations
    there are lie within Eq. 3's worst case (0.3 s) of the appearance and are all reported,
    and that the robot then works on inside Eq. 5's band."""
    r, run = _run("fault-occlusion", sensor)
    t_appear = r.scenario.human.waypoints[2].t if r.scenario.human else 0.0
    report = build_report(r, run, None)
    s = report["summary"]
    assert s["compliant"] is False
    assert s["verdict"] == "assumptions_broken"
    assert any("closes in" in a for a in s["verdict_reasons"])
    c = run.columns
    after = c["t_s"] >= t_appear
    assert np.nanmin(c["separation_true_m"][after]) < s["braking_start_distance_m"]
    if sensor != "ideal":  # seen only once it appears: the coverage names it
        assert s["coverage"]["first_detection_s"] >= t_appear
        assert any(
            a.startswith("coverage:") and "inside the braking start distance" in a
            for a in s["verdict_reasons"]
        )
    assert all(e.t_s >= t_appear for e in run.events if e.kind == "braking_fallback")
    assert s["braking_fallbacks"] == run.fallbacks
    assert s["violations"] == run.monitor.violations
    if run.monitor.violations:
        assert run.monitor.first_violation_s is not None
        assert run.monitor.first_violation_s >= t_appear - 1e-9
        assert c["t_s"][run.monitor.violation].max() < t_appear + 0.3
    qd = np.abs(_qd(run))
    assert qd[c["t_s"] < t_appear].max() > 1.0
    standing = (c["t_s"] > t_appear + 0.3) & (c["t_s"] < 5.0)
    band = np.column_stack([c[f"qd_brake_{i}"] for i in range(1, N + 1)])
    slack = r.robot.arrays().qdd_max * r.config.controller.dt_s  # one period's shrink
    assert np.all(qd[standing] <= band[standing] + slack)


class FailingSolver:
    """A QP solver that always fails (forced failure)."""

    name = "failing"

    def __init__(self) -> None:
        self.calls = 0

    def solve(self, qp: BoxQP) -> np.ndarray:
        self.calls += 1
        raise SolverError("failing: forced failure")


def test_a_failed_qp_gives_the_fastest_admissible_deceleration() -> None:
    r = resolve_pipeline(None, {"sensor": "ideal"})
    lim = r.robot.arrays()
    kin = Kinematics(r.robot)
    traj = build_trajectory(r.config.trajectory)
    solver = FailingSolver()
    ctl = Controller(r.robot, kin, traj, r.config.controller, solver=solver)
    q = np.array(r.config.trajectory.q_init_rad or [])
    qd = np.array([0.3, -0.2, 0.1, 0.2, -0.1, 0.05, 0.4])
    qdd = np.array([1.0, -2.0, 0.5, 0.0, 3.0, -1.0, 2.0])
    out = ctl.step(q, qd, qdd, 0.6)
    assert solver.calls == 1  # the unconstrained minimiser left the box: the QP was needed
    assert out.fallback == "failing: forced failure"
    expected = braking_command(qd, qdd, lim.qdd_max, lim.qddd_max, r.config.controller.dt_s)
    np.testing.assert_array_equal(out.command, expected)
    # The same state with a working solver gives a command inside its box.
    ok = Controller(r.robot, kin, traj, r.config.controller, solver=make_solver("piqp", lim.n))
    good = ok.step(q, qd, qdd, 0.6)
    assert good.fallback is None
    assert np.all(good.command >= good.lower - 1e-9)
    assert np.all(good.command <= good.upper + 1e-9)


def test_a_run_whose_solver_always_fails_brakes_reports_it_and_stays_safe(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    solvers: list[FailingSolver] = []

    def failing(name: str, n: int) -> FailingSolver:
        solvers.append(FailingSolver())
        return solvers[-1]

    monkeypatch.setattr(controller_module, "make_solver", failing)
    r = _resolve("fault-vh-straight-in", "ideal")
    run = simulate(r, circle=_circle())
    assert solvers
    assert solvers[0].calls > 0
    assert run.fallbacks >= solvers[0].calls
    events = [e for e in run.events if e.kind == "braking_fallback"]
    assert events
    assert events[0].detail["reason"] == "failing: forced failure"
    assert run.monitor.violations == 0
    report = build_report(r, run, None)
    # A robot that never moves tests nothing: inconclusive, flagged with the likely cause.
    assert report["summary"]["verdict"] == "inconclusive"
    task = report["summary"]["task_usefulness"]
    assert task["moved"] is False
    assert task["flag"].startswith("robot idle: the robot never moved")
    assert "failing: forced failure" in task["likely_cause"]
    assert report["summary"]["braking_fallbacks"] == run.fallbacks
    assert any(e["kind"] == "braking_fallback" for e in report["events"])


@pytest.mark.parametrize("sensor", ["ideal", "kinect-v2"])
def test_walking_straight_in_at_exactly_v_h_is_compliant(sensor: str) -> None:
    r, run = _run("fault-vh-straight-in", sensor)
    assert run.assumption_violations == []
    assert np.nanmin(run.columns["separation_true_m"]) < 1e-3  # they do reach the circle
    assert run.monitor.violations == 0
    assert _compliant(r, run)
