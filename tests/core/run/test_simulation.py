"""`simulate` end to end on the paper's experiment (issue #3's acceptance points)."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mutants import MUTANTS
from support import BUNDLED_PANDA

from svcctl.core.config.pipeline import resolve_pipeline
from svcctl.core.control.controller import Controller
from svcctl.core.control.qp import BoxQP, make_solver
from svcctl.core.errors import SolverError
from svcctl.core.robot.workspace import Circle
from svcctl.core.run.parts import RunParts
from svcctl.core.run.simulation import (
    RunResult,
    ScheduledSensor,
    SimulationOutcome,
    nominal_reference,
    nominal_workspace_circle,
    simulate,
)
from svcctl.core.sensing.synthetic import GroundTruth, IdealSource, make_people

N = 7


def _qd(cols: dict[str, np.ndarray]) -> np.ndarray:
    return np.column_stack([cols[f"qd_{i}"] for i in range(1, N + 1)])


@pytest.fixture(scope="module")
def default(default_run: SimulationOutcome) -> SimulationOutcome:
    return default_run


def test_default_run_is_compliant_and_completes_slower_than_nominal(
    default: SimulationOutcome,
) -> None:
    run = default.run
    assert run.complete
    assert run.monitor.violations == 0
    assert run.task_completion == pytest.approx(1.0)
    assert run.task_time_s is not None
    assert default.nominal.task_time_s is not None
    assert run.task_time_s > default.nominal.task_time_s + 1.0  # the person slowed it
    assert run.clipped_cycles == 0
    assert run.assumption_violations == []


def test_robot_is_at_rest_while_the_person_is_at_the_workspace_circle(
    default: SimulationOutcome,
) -> None:
    r = resolve_pipeline(None)
    c = default.run.columns
    threshold = (
        r.config.controller.dt_s
        + r.sensor.t_acq_s
        + 2.5 * max(j.acceleration_max / j.jerk_max for j in r.robot.joints)
    )
    # The paper's t_col: the measured separation over v_h (the controller's, plus its age).
    t_col = c["t_col_s"] + c["measurement_age_s"]
    at_circle = t_col <= threshold
    assert at_circle.sum() > 300  # the scenario does bring the person there
    assert np.abs(_qd(c)[at_circle]).max() < 1e-3


def test_full_task_speed_after_the_person_leaves(default: SimulationOutcome) -> None:
    c = default.run.columns
    t_done = default.run.task_time_s
    assert t_done is not None
    near = c["separation_true_m"] < 0.6  # beyond 0.6 m the band is wide open again
    t_left = c["t_s"][near].max()
    after = (c["t_s"] > t_left + 0.3) & (c["t_s"] < t_done - 0.01)
    assert after.sum() > 100
    assert np.all(c["time_scale"][after] == 1.0)


def test_braking_is_never_early(default: SimulationOutcome) -> None:
    """Until the first cycle a safe bound binds, the motion equals the run with nobody."""
    first = next(e.t_s for e in default.run.events if e.kind == "braking_began")
    a, b = default.run.columns, default.nominal.columns
    t = a["t_s"]
    before = np.flatnonzero(t < first - 1e-9)
    assert before.size > 1000
    np.testing.assert_allclose(_qd(a)[before], _qd(b)[before], atol=1e-9, rtol=0)
    after = np.flatnonzero((t > first + 0.05) & (t < first + 0.5))
    assert np.abs(_qd(a)[after] - _qd(b)[after]).max() > 1e-3  # and then it does brake


def test_nobody_equals_the_unconstrained_controller(default: SimulationOutcome) -> None:
    unconstrained = simulate(
        resolve_pipeline(None, {"controller": {"safe_bounds": False}}),
        with_person=False,
        circle=default.circle,
    )
    nominal = default.nominal  # it ends with the task
    n = nominal.cycles
    assert n > 10000
    np.testing.assert_allclose(
        nominal.columns["tracking_error_m"],
        unconstrained.columns["tracking_error_m"][:n],
        atol=1e-12,
    )
    assert nominal.task_time_s is not None
    assert unconstrained.task_time_s is not None
    assert abs(nominal.task_time_s - unconstrained.task_time_s) <= 1e-3


def test_the_monitor_catches_a_controller_that_ignores_the_bounds(
    default: SimulationOutcome,
) -> None:
    sabotaged = simulate(
        resolve_pipeline(None), circle=default.circle, parts=MUTANTS["ignore-bounds"]
    )
    assert sabotaged.monitor.violations > 0
    assert sabotaged.monitor.first_violation_s is not None


def test_kinect_never_overstates_the_separation_beyond_its_tolerance(
    default: SimulationOutcome,
) -> None:
    """Issue #4: sensed (before Z_d) minus true separation <= Z_d while within 1 m."""
    from svcctl.core.report.writer import sensing_accuracy

    z_d = resolve_pipeline(None).sensor.position_uncertainty_m
    acc = sensing_accuracy(default.run, z_d)
    assert acc["frames_within_1m"] > 100
    assert acc["worst_over_m"] <= z_d
    assert acc["within_tolerance"] is True
    # and the report's columns carry what perception saw
    c = default.run.columns
    near = c["separation_true_m"] < 1.0
    assert np.nanmax(c["people"][near]) >= 1
    assert np.isfinite(c["closest_x_m"][near]).any()


def test_the_workspace_circle_holds_the_robot_after_a_hard_stop(tmp_path: Path) -> None:
    """jerk_max = 500 on every joint (a/j 30-40 ms), and a person seen suddenly 0.1 m from the
    circle by the laser scanner (fault-occlusion): the robot stops hard and resumes with its
    redundant joints drifted (q1, q3 about 0.01 rad from the nominal run's) and reaches the
    task's end with another lag, 0.1 mm farther out than the nominal run ever was. A circle
    fitted to the nominal run alone is left (measured: 19 periods, up to 26 um); with the
    hardest stops from the nominal states and the tracking margin the circle holds the robot
    at every period, and is only a fraction of a millimetre larger."""
    text = re.sub(r"(?m)^jerk_max = .*$", "jerk_max = 500.0", BUNDLED_PANDA.read_text())
    (tmp_path / "panda-jerk500.toml").write_text(text)
    r = resolve_pipeline(
        None,
        {
            "robot": str(tmp_path / "panda-jerk500.toml"),
            "sensor": "laser-scanner",
            "scenario": "fault-occlusion",
        },
    )
    nominal, circle = nominal_reference(r)
    bare = nominal_workspace_circle(r, nominal, containment=False)
    assert circle.center_xy == pytest.approx(bare.center_xy, abs=1e-3)
    assert bare.radius_m < circle.radius_m < bare.radius_m + 1e-3
    run = simulate(r, circle=circle)
    assert run.monitor.workspace_excess_m.size == run.cycles
    assert run.monitor.breaches == 0
    assert float(run.monitor.workspace_excess_m.max()) <= 0.0
    before = simulate(r, circle=bare)
    assert before.monitor.breaches > 0  # the test can fail: the bare circle is left


def _assert_same_run(fast: RunResult, ref: RunResult) -> None:
    """Bit for bit: every column, event, measurement, sample and count."""
    assert fast.columns.keys() == ref.columns.keys()
    for name in ref.columns:
        assert fast.columns[name].tobytes() == ref.columns[name].tobytes(), name
    assert [e.as_dict() for e in fast.events] == [e.as_dict() for e in ref.events]
    assert fast.measurements.tobytes() == ref.measurements.tobytes()
    assert fast.q_samples.tobytes() == ref.q_samples.tobytes()
    assert fast.monitor.violation.tobytes() == ref.monitor.violation.tobytes()
    assert (fast.cycles, fast.clipped_cycles, fast.fallbacks, fast.complete) == (
        ref.cycles, ref.clipped_cycles, ref.fallbacks, ref.complete,
    )  # fmt: skip
    assert (fast.task_time_s, fast.task_completion, fast.assumption_violations) == (
        ref.task_time_s, ref.task_completion, ref.assumption_violations,
    )  # fmt: skip


@pytest.mark.parametrize(
    ("overrides", "kw"),
    [
        # the paper's walk-in with the ideal sensor: braking, stops, restarts, QP periods
        ({"sensor": "ideal"}, {}),
        # the nominal reference of the default pipeline: an ideal source at the Kinect's 30 Hz
        ({}, {"with_person": False, "until_task_done": True}),
        # rendered Kinect frames: the compiled periods between captures and deliveries
        ({}, {"duration_s": 2.0}),
        # a dropout fault: no schedule ahead, the ideal source read capture by capture
        ({"sensor": "ideal", "scenario": "fault-dropout"}, {"duration_s": 6.0}),
        # the band alone (no executable box), and a slower person model
        ({"sensor": "ideal", "controller": {"safe_bounds": False}}, {"duration_s": 8.0}),
        ({"sensor": "ideal", "controller": {"v_h_m_s": 1.2}}, {"duration_s": 8.0}),
    ],
)
def test_the_compiled_periods_are_the_loop_bit_for_bit(
    overrides: dict[str, Any], kw: dict[str, Any], default_run: SimulationOutcome
) -> None:
    """simulate's common periods run compiled (common_periods_kernel); asking ``should_stop``
    every period keeps the whole run in the Python loop, the reference."""
    r = resolve_pipeline(None, overrides)
    circle = default_run.circle
    calls: tuple[list[tuple[int, int]], list[tuple[int, int]]] = ([], [])
    fast = simulate(r, circle=circle, progress=lambda d, t: calls[0].append((d, t)), **kw)
    ref = simulate(
        r, circle=circle, progress=lambda d, t: calls[1].append((d, t)),
        should_stop=lambda: False, **kw,
    )  # fmt: skip
    _assert_same_run(fast, ref)
    assert calls[0] == calls[1]
    if overrides == {"sensor": "ideal"}:  # the scenario does exercise the loop's events
        kinds = {e.kind for e in ref.events}
        assert {"braking_began", "stopped", "resumed", "braking_released"} <= kinds
        assert np.any(ref.columns["time_scale"] == 0.0)


@pytest.mark.parametrize("sensor", ["ideal", "kinect-v2"])
def test_the_ideal_schedule_is_what_due_returns_capture_by_capture(sensor: str) -> None:
    """ScheduledSensor.schedule (every reading ahead, vectorised) against due() period by period
    with the same ideal source: the same captures, deliveries and readings, bit for bit."""
    r = resolve_pipeline(None, {"sensor": sensor})
    circle = Circle((0.28, 0.0), 0.46)
    t = np.arange(6000) * 1e-3
    truth = GroundTruth(make_people(r.scenario.people), circle, t)
    source = IdealSource(truth, 0.02, 0.85)  # with a Z_d and a limb reach
    ahead = ScheduledSensor(source, r.sensor.period_s, r.sensor.t_acq_s, r.scenario)
    schedule = ahead.schedule(float(t[-1]))
    assert schedule is not None
    stepped = ScheduledSensor(source, r.sensor.period_s, r.sensor.t_acq_s, r.scenario)
    got = [m for tk in t.tolist() for m in stepped.due(tk, np.zeros(7))]
    assert len(got) == schedule.captured_s.size > 100
    rows = np.array(
        [(m.delivered_s, m.captured_s, m.separation_m, m.extra["people"],
          m.extra["raw_separation_m"]) for m in got]
    )  # fmt: skip
    want = np.vstack(
        [schedule.delivered_s, schedule.captured_s, schedule.separation_m, schedule.people,
         schedule.raw_separation_m]
    ).T  # fmt: skip
    assert rows.tobytes() == want.tobytes()
    assert np.isfinite(rows[:, 2]).any()  # the person is in the scene
    assert rows[0, 1] == -r.sensor.t_acq_s  # the first capture t_acq before the run
    # a schedule fault or a source that depends on the robot: no schedule
    regions = IdealSource(truth, 0.02, 0.85, regions=True)
    assert ScheduledSensor(regions, 1e-3, 0.0, r.scenario).schedule(1.0) is None
    dropout = resolve_pipeline(None, {"scenario": "fault-dropout"}).scenario
    assert ScheduledSensor(source, 1e-3, 0.0, dropout).schedule(1.0) is None


class _SometimesFailing:
    """piqp that fails every 7th solve (a SolverError, as piqp's own failures)."""

    name = "piqp"

    def __init__(self, n: int) -> None:
        self.inner, self.calls = make_solver("piqp", n), 0

    def solve(self, qp: BoxQP) -> np.ndarray:
        self.calls += 1
        if self.calls % 7 == 0:
            raise SolverError("piqp: failed on purpose")
        return self.inner.solve(qp)


def test_the_compiled_qp_periods_call_the_solver_as_the_loop_does() -> None:
    """The compiled periods hand the box QP back to the controller's solver (QP_DUE) and take
    its solution; a failed solve is the loop's period with the braking fallback, without a
    second call: the same run, bit for bit, and the same solver calls as the Python loop."""
    r = resolve_pipeline(None, {"sensor": "ideal"})
    circle = Circle((0.28, 0.0), 0.46)
    solvers: list[_SometimesFailing] = []

    def controller(*args: Any, **kw: Any) -> Controller:
        solvers.append(_SometimesFailing(r.robot.n))
        return Controller(*args, solver=solvers[-1], **kw)

    parts = RunParts(controller=controller)
    fast = simulate(r, circle=circle, parts=parts, duration_s=12.0)
    ref = simulate(r, circle=circle, parts=parts, duration_s=12.0, should_stop=lambda: False)
    _assert_same_run(fast, ref)
    assert solvers[0].calls == solvers[1].calls > 100
    assert sum(e.kind == "braking_fallback" for e in ref.events) > 0
