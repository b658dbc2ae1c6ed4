"""`svcctl simulate`: a kinematic Panda runs its task at 1 kHz while a scripted person moves.

A run is a pure function of its :class:`~svcctl.core.config.pipeline.ResolvedPipeline`: no global
state, every random draw seeded from the pipeline. Per period ``t_k = k dt``:

1. sensor: captures at the sensor's rate (the first one ``t_acq`` before the run starts, so data
   is there at t = 0), each delivered ``t_acq`` (plus any ``latency`` fault) after capture;
   ``dropout`` faults drop captures; the controller's separation is the last delivered one,
   aged at v_h since capture (:mod:`svcctl.core.run.separation`);
2. controller (Eq. 7-10, :mod:`svcctl.core.control.controller`) -> joint velocity command;
3. the kinematic robot integrates it through its rate limiter;
4. one timeseries row; afterwards the independent monitor checks every row.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from ..braking.capability import stopping_times
from ..braking.paths import braking_paths
from ..compiled import jit
from ..config.pipeline import ResolvedPipeline
from ..config.scenario import ApproachScript, HumanSpec
from ..control.baselines import speed_override_for
from ..control.controller import Controller, common_step_kernel
from ..control.links import PersonRegions
from ..control.trajectory import Trajectory, build_trajectory
from ..errors import SolverError
from ..robot.body import RobotBody
from ..robot.kinematic import CLIP_TOLERANCE, KinematicRobot, rate_limit_kernel
from ..robot.kinematics import Kinematics, Pose
from ..robot.workspace import Circle, workspace_circle_auto
from ..sensing.synthetic import (
    BODY_SPEED_WINDOW_S,
    GroundTruth,
    IdealSource,
    Reading,
    limb_reach_m,
    make_people,
)
from .coverage import (
    Coverage,
    braking_start_distance_m,
    coverage,
    coverage_assumptions,
    fence_assumptions,
    in_view,
)
from .delivery import DeliveryQueue
from .links_monitor import check_links_run
from .monitor import (
    MonitorResult,
    body_excess_rows,
    check_run,
    lever_arms_m,
    with_containment,
    workspace_excess_m,
)
from .observers import Measurement, RunObserver
from .parts import SHIPPED, RunParts, non_shipped
from .separation import SeparationEstimate
from .verdict import Assumption

FloatArray = NDArray[np.float64]

#: Joint speed below which a joint counts as at rest [rad/s].
REST_SPEED = 1e-3
#: After a stop, the robot has resumed once a joint moves faster than this [rad/s].
RESUME_SPEED = 2e-2
#: A braking episode ends after this long without a binding safe bound [s].
RELEASE_HOLD_S = 0.25
#: After compiled calls that ran no period, the loop runs up to this many periods itself
#: before it tries again (only speed depends on it: both paths give the same bits).
MAX_BACKOFF = 16


class MeasurementSource(Protocol):
    def read(self, t_capture_s: float, q: FloatArray) -> Reading: ...


class MeasurementStream(Protocol):
    """Where measurements come from: a synthetic sensor on its schedule, or a recording."""

    def due(self, t_s: float, q: FloatArray) -> list[Measurement]:
        """Every measurement captured by ``t_s`` not yet returned (q: the robot, now)."""
        ...

    def finish(self) -> StreamTail:
        """After the loop: the stream's own events and assumption texts, for the run."""
        ...


@runtime_checkable
class TimedStream(Protocol):
    """A stream that knows when it next has something: the loop's compiled periods
    (:class:`CompiledPeriods`) run until then without asking it."""

    def due(self, t_s: float, q: FloatArray) -> list[Measurement]: ...

    def next_due_s(self) -> float:
        """The earliest time [s] :meth:`due` may return a measurement (inf: never)."""
        ...


class ScheduledSensor:
    """A synthetic sensor: captures at ``rate_hz`` (the first ``t_acq`` before t = 0), each
    delivered ``t_acq`` (plus any ``latency`` fault) later; ``dropout`` faults drop captures."""

    def __init__(
        self, source: MeasurementSource, period_s: float, t_acq_s: float, script: ApproachScript
    ) -> None:
        self.source, self.period, self.t_acq, self.script = source, period_s, t_acq_s, script
        self._j = 0
        self._next_s = self._j * period_s - t_acq_s  # the next capture [s]
        # the script's schedule faults, in script order (most scripts have none)
        self._dropouts = [f for f in script.faults if f.kind == "dropout"]
        self._latencies = [f for f in script.faults if f.kind == "latency"]

    def due(self, t_s: float, q: FloatArray) -> list[Measurement]:
        out = []
        while self._next_s <= t_s + 1e-12:
            t_cap = self._next_s
            self._j += 1
            self._next_s = self._j * self.period - self.t_acq
            t_fault = max(t_cap, 0.0)
            if self._dropouts and any(f.active(t_fault) for f in self._dropouts):
                continue
            reading = self.source.read(t_cap, q)
            latency = (
                sum(f.latency_s for f in self._latencies if f.active(t_fault))
                if self._latencies
                else 0
            )
            out.append(
                Measurement(
                    reading.separation_m,
                    t_cap,
                    t_cap + self.t_acq + latency,
                    reading.extra,
                    reading.valid,
                    reading.cloud,
                )
            )
        return out

    def finish(self) -> StreamTail:
        """A synthetic sensor adds nothing to the run (:class:`MeasurementStream`)."""
        return StreamTail()

    def next_due_s(self) -> float:
        """When :meth:`due` next has a capture to take [s] (:class:`TimedStream`)."""
        return self._next_s

    def schedule(self, t_end_s: float) -> SensorSchedule | None:
        """Every capture by ``t_end_s`` [s] at once, before the run, when nothing about the
        readings depends on the robot (an :class:`IdealSource` without regions) and no
        ``dropout`` or ``latency`` fault changes the schedule; None otherwise (then
        :meth:`due`). The same captures and values as :meth:`due` would return, in order."""
        src = self.source
        if self._dropouts or self._latencies or self._j != 0:
            return None
        if not isinstance(src, IdealSource) or not src.depends_on_time_only:
            return None
        captured = []
        j = 0
        t_cap = j * self.period - self.t_acq
        while t_cap <= t_end_s + 1e-12:
            captured.append(t_cap)
            j += 1
            t_cap = j * self.period - self.t_acq
        cap = np.array(captured, dtype=np.float64)
        readings = src.readings(cap)
        return SensorSchedule(
            np.array([t + self.t_acq for t in captured], dtype=np.float64), cap,
            readings.separation_m, readings.people, readings.raw_separation_m,
        )  # fmt: skip


@dataclass(frozen=True)
class SensorSchedule:
    """:meth:`ScheduledSensor.schedule`: per capture (M,), in order, delivered and captured
    [s], the separation [m] (after Z_d and C), the people count of its extra and the raw
    separation (the truth at capture)."""

    delivered_s: FloatArray
    captured_s: FloatArray
    separation_m: FloatArray
    people: FloatArray
    raw_separation_m: FloatArray

    def used(self, m: int) -> FloatArray:
        """The first ``m`` as :attr:`RunResult.measurements` rows (M, 5) (the truth at capture
        is the raw separation)."""
        raw = self.raw_separation_m[:m]
        return np.column_stack(
            [self.captured_s[:m], self.delivered_s[:m], self.separation_m[:m], raw, raw]
        ).reshape(-1, 5)


@dataclass
class Event:
    t_s: float
    kind: str
    detail: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {"t_s": round(self.t_s, 6), "kind": self.kind, **self.detail}


@dataclass
class StreamTail:
    """What a :class:`MeasurementStream` adds to its run after the loop (:meth:`finish`): its
    events (a replay's clouds out of order) and assumption texts (its rate, its view)."""

    events: list[Event] = field(default_factory=list)
    assumptions: list[str] = field(default_factory=list)


@dataclass
class RunResult:
    """Everything a run produced; :mod:`svcctl.core.report.writer` turns it into files."""

    columns: dict[str, FloatArray]
    events: list[Event]
    monitor: MonitorResult
    circle: Circle
    trajectory: Trajectory
    complete: bool
    cycles: int
    clipped_cycles: int
    fallbacks: int
    task_time_s: float | None
    task_completion: float
    assumption_violations: list[str]
    q_samples: FloatArray
    #: Every measurement used, (M, 5): captured_s, delivered_s, separation_m (after Z_d),
    #: raw_separation_m (before Z_d), true separation at capture [m] (NaN in replays).
    measurements: FloatArray = field(default_factory=lambda: np.zeros((0, 5)))
    #: The broken assumptions, with when and by how much (``assumption_violations``: their text).
    assumptions: list[Assumption] = field(default_factory=list)
    #: Coverage of person 1 (synthetic runs with a person; None in replays).
    coverage: Coverage | None = None
    #: Coverage of every scripted person, in script order (empty in replays).
    coverages: list[Coverage] = field(default_factory=list)
    #: Which criterion the monitor judged the run by: ``workspace-circle`` (the paper's,
    #: svcctl.core.run.monitor), ``links-swept-volume`` (adaptive-links, svcctl.core.run.links_monitor)
    #: or, replaying adaptive-links (no true body), ``links-measured-clearance``: the circle
    #: criterion's roll-out against the measured clearance of the nearest link's envelope.
    monitor_criterion: str = "workspace-circle"
    #: The parts the run was built from that are not the shipped ones, by role (empty: all
    #: shipped; :func:`svcctl.core.run.parts.non_shipped`).
    parts: dict[str, str] = field(default_factory=dict)


def _start_configuration(
    kin: Kinematics, resolved: ResolvedPipeline, traj: Trajectory
) -> FloatArray:
    lim = resolved.robot.arrays()
    seed = resolved.config.trajectory.q_init_rad
    q0 = np.array(seed) if seed else 0.5 * (lim.q_min + lim.q_max)
    p0, _, _ = traj.sample(0.0)
    return kin.inverse(Pose(traj.R, p0), q0, lim.q_min, lim.q_max)


#: The timeseries' last columns, written by offset from ``tracking_error_m`` each period.
TAIL_COLUMNS = [
    "tracking_error_m", "time_scale", "v_des_m_s", "task_progress", "measurement_age_s",
    "people", "closest_x_m", "closest_y_m",
]  # fmt: skip


def _invalid_detail(m: Measurement) -> dict[str, Any]:
    """What a sensor_invalid event says: the capture and its share of rays with a return."""
    out: dict[str, Any] = {"captured_s": round(m.captured_s, 6)}
    if "valid_fraction" in m.extra:
        out["valid_fraction"] = round(float(m.extra["valid_fraction"]), 4)
    return out


class CompiledPeriods:
    """The loop's common periods, many per call (:func:`common_periods_kernel`), for a run
    whose controller allows it (:meth:`Controller.compiled_step_args`) and whose stream says
    when it next has something (:class:`TimedStream`: a :class:`ScheduledSensor`); the loop
    runs every other period itself. Holds the kernel's
    arguments and writes its state back into the controller, the estimate and the robot."""

    def __init__(
        self, controller: Controller, ctl_args: tuple[Any, ...], robot: KinematicRobot,
        estimate: SeparationEstimate, schedule: SensorSchedule | None, data: FloatArray,
        i_qd: int, i_err: int, q_samples: FloatArray, stale_after: float,
        report_progress: bool,
    ) -> None:  # fmt: skip
        self.controller, self.ctl_args, self.robot, self.estimate = (
            controller,
            ctl_args,
            robot,
            estimate,
        )
        self.sched = (
            np.vstack([schedule.delivered_s, schedule.captured_s, schedule.separation_m,
                       schedule.people])
            if schedule is not None
            else np.zeros((4, 0))
        )  # fmt: skip
        self.scheduled = schedule is not None
        self.data, self.i_qd, self.i_err, self.q_samples = data, i_qd, i_err, q_samples
        self.stale_after = stale_after
        self.report_progress = report_progress
        self.est_cfg = np.array([estimate.v_h, estimate.clear_distance_m, estimate.z_d_m])
        self.v_des_xyz = np.zeros((data.shape[0], 3))
        self.rows = np.zeros(data.shape[0], dtype=np.bool_)  # the rows done compiled
        self.fs = np.zeros(9)
        self.ints = np.zeros(2, dtype=np.int64)
        self.flags = np.zeros(8, dtype=np.bool_)
        self.command = np.zeros(controller.lim.n)  # a QP period's solution (QP_DUE)
        self.extra = np.full(3, math.nan)

    def run(
        self, k: int, j_sched: int, last_bind_t: float, braking: bool, stopped: bool,
        stale: bool, task_done: bool, t_sensor_s: float, last_extra: dict[str, Any],
    ) -> tuple[int, int, float, int]:  # fmt: skip
        """Periods from ``k`` on: returns (the next period for the loop, the next scheduled
        capture, the last binding bound's time, why it returned)."""
        ctl, est, robot = self.controller, self.estimate, self.robot
        fs, flags = self.fs, self.flags
        fs[:] = (
            ctl.tau, ctl.time_scale, last_bind_t, est.value_m, est.anchor_s, est.captured_s,
            est.latest_m, float(est.has_data), float(est.contradictions),
        )  # fmt: skip
        self.ints[:] = (j_sched, 0)
        flags[:] = (braking, stopped, stale, task_done, self.report_progress, bool(last_extra),
                    self.scheduled, False)  # fmt: skip
        if last_extra:
            self.extra[:] = (
                last_extra.get("people", math.nan), last_extra.get("closest_x_m", math.nan),
                last_extra.get("closest_y_m", math.nan),
            )  # fmt: skip
        while True:
            k_next, why = common_periods_kernel(
                k, self.data.shape[0], ctl.dt, t_sensor_s, self.sched, fs, self.ints, flags,
                self.est_cfg, self.stale_after, self.extra, robot.q, robot.qd, robot.qdd,
                ctl.cfg.v_h_m_s, ctl._safe, self.ctl_args, self.data, self.i_qd, self.i_err,
                self.q_samples, self.v_des_xyz, self.rows, self.command,
            )  # fmt: skip
            flags[SOLVED] = False
            if why != QP_DUE:
                break
            # period k_next's box QP, as Controller._finish solves it; a failure goes to the
            # loop's period, which takes the fallback (not solving again: the same solver calls)
            try:
                self.command[:] = ctl.solve_box()
            except SolverError as exc:
                ctl.failed_solve = exc
                why = PYTHON_PERIOD
                break
            k, flags[SOLVED] = int(k_next), True
        ctl.tau, ctl.time_scale = float(fs[TAU]), float(fs[TIME_SCALE])
        est.value_m, est.anchor_s = float(fs[EST_VALUE]), float(fs[EST_ANCHOR])
        est.captured_s, est.latest_m = float(fs[EST_CAPTURED]), float(fs[EST_LATEST])
        est.has_data, est.contradictions = bool(fs[EST_HAS]), int(fs[EST_CONTRADICTIONS])
        robot.clipped_cycles += int(self.ints[CLIPPED])
        return int(k_next), int(self.ints[J_SCHED]), float(fs[LAST_BIND_S]), int(why)

    def finish(self, data: FloatArray, i_vdes: int) -> None:
        """The rows done compiled: |v_des| with Python's ``math.hypot`` (as Controller.step)."""
        rows = np.flatnonzero(self.rows[: data.shape[0]])
        data[rows, i_vdes] = [math.hypot(*v) for v in self.v_des_xyz[rows].tolist()]


def simulate(
    resolved: ResolvedPipeline,
    *,
    with_person: bool = True,
    circle: Circle | None = None,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    stream: MeasurementStream | None = None,
    duration_s: float | None = None,
    until_task_done: bool = False,
    sensor_period_s: float | None = None,
    parts: RunParts = SHIPPED,
    observers: Sequence[RunObserver] = (),
) -> RunResult:
    """Run the pipeline's scenario (or the same task with nobody when ``with_person`` is False).

    ``stream`` replaces the synthetic sensor (replays); then there is no ground truth and the
    monitor checks against the measured separation. ``duration_s`` overrides the script's;
    ``until_task_done`` ends the run with the task (the nominal reference needs no more).
    ``sensor_period_s``: the stream's measured period [s] where it differs from the profile's
    (a slower recording); only the ``sensor_stale`` threshold uses it. ``parts``: what the
    run is built from (:mod:`svcctl.core.run.parts`; mutation tests pass broken ones).
    ``observers`` (:mod:`svcctl.core.run.observers`) see every period as the loop makes it.

    The loop below is the reference; its periods that need no Python object (no capture or
    delivery to handle except the ideal sensor's schedule, no event, the controller's common
    path) run compiled, many per call: :func:`common_periods_kernel` (:class:`CompiledPeriods`;
    not with ``should_stop``, which is asked every period, nor with observers, nor with parts
    other than the shipped controller and separation estimate, whose methods it transcribes).
    """
    cfg = resolved.config
    ccfg = cfg.controller
    robot_profile = resolved.robot
    lim = robot_profile.arrays()
    dt = ccfg.dt_s
    kin = Kinematics(robot_profile)
    traj = build_trajectory(cfg.trajectory)
    q0 = _start_configuration(kin, resolved, traj)
    if circle is None:
        circle = Circle((0.0, 0.0), 0.0)
    specs = resolved.scenario.people if with_person else []
    spec = specs[0] if specs else None
    sensor = resolved.sensor
    humans = make_people(specs)
    human = humans or None
    script = resolved.scenario
    n_cycles = round((duration_s if duration_s is not None else script.duration_s) / dt)
    truth = GroundTruth(human, circle, np.arange(n_cycles, dtype=np.float64) * dt)
    replay = stream is not None
    links_mode = ccfg.mode == "adaptive-links"
    links = (
        parts.link_bounds(RobotBody(robot_profile), lim, ccfg.v_h_m_s, dt)
        if links_mode
        else None
    )  # fmt: skip
    regions: PersonRegions | None = None  # adaptive-links: the last delivered measurement's
    if stream is None:
        source: MeasurementSource
        if sensor.kind == "ideal" or human is None:
            source = IdealSource(
                truth, sensor.position_uncertainty_m, limb_reach_m(resolved), links_mode,
                ccfg.clear_distance_m,
            )  # fmt: skip
        else:
            source = parts.rendered_source(resolved, human, circle, cfg.seed)
        stream = ScheduledSensor(source, sensor.period_s, sensor.t_acq_s, script)
    # The ideal sensor's readings depend on time alone: taken ahead, used as they are delivered.
    schedule = (
        stream.schedule((n_cycles - 1) * dt)
        if isinstance(stream, ScheduledSensor) and not observers  # they see each capture
        else None
    )
    n_sched = len(schedule.captured_s) if schedule is not None else 0
    # the loop's own reads of the schedule, on Python floats
    sched_delivered, sched_captured, sched_sep, sched_people = (
        (schedule.delivered_s.tolist(), schedule.captured_s.tolist(),
         schedule.separation_m.tolist(), schedule.people.tolist())
        if schedule is not None
        else ([], [], [], [])
    )  # fmt: skip
    j_sched = 0  # the next scheduled capture not yet delivered

    controller = parts.controller(
        robot_profile, kin, traj, ccfg, speed_override=speed_override_for(resolved, circle),
        links=links,
    )  # fmt: skip
    robot = KinematicRobot(lim, q0, dt)
    estimate = parts.separation(
        ccfg.v_h_m_s, ccfg.clear_distance_m, z_d_m=sensor.position_uncertainty_m
    )
    n = lim.n
    names = [
        "t_s",
        "separation_m",
        "separation_true_m",
        "t_col_s",
        "t_stop_available_s",
        "t_stop_s",
    ]
    names += [f"qd_{i + 1}" for i in range(n)] + [f"qdd_{i + 1}" for i in range(n)]
    names += [f"qd_brake_{i + 1}" for i in range(n)]
    names += [f"qd_cmd_{i + 1}" for i in range(n)]
    names += [f"q_{i + 1}" for i in range(n)]
    names += TAIL_COLUMNS
    col = {k: i for i, k in enumerate(names)}
    data = np.full((n_cycles, len(names)), np.nan)
    i_qd, i_qdd, i_brake, i_cmd, i_q = (
        col["qd_1"],
        col["qdd_1"],
        col["qd_brake_1"],
        col["qd_cmd_1"],
        col["q_1"],
    )
    i_err = col["tracking_error_m"]  # TAIL_COLUMNS follow it in order
    assert (i_qdd, i_brake, i_cmd, i_q) == (i_qd + n, i_qd + 2 * n, i_qd + 3 * n, i_qd + 4 * n)

    period = sensor.period_s if sensor_period_s is None else sensor_period_s
    t_acq = sensor.t_acq_s
    pending = DeliveryQueue()  # captures in flight (t_acq)
    events: list[Event] = []
    if controller.gains_capped:  # the jerk limits allow less feedback than configured
        events.append(
            Event(
                0.0,
                "feedback_gains_capped",
                {
                    "k_p": [round(float(k), 4) for k in controller.k_p],
                    "k_p_reg": round(controller.k_p_reg, 4),
                    "cap_1_s": round(controller.gain_cap, 4),
                },
            )
        )
    fallbacks = 0
    stale = False
    invalid = False
    inside = False  # the last measurement: a person may be hidden inside the circle
    braking = False
    last_bind_t = -math.inf
    stopped = False
    task_time: float | None = None
    stale_after = 2.0 * period + t_acq + 1e-9
    q_samples = np.empty(((n_cycles + 49) // 50, n))  # q every 50 periods
    used: list[tuple[float, float, float, float, float]] = []
    detected: list[float] = []  # per used measurement: nearest detected person [m] (coverage)
    last_extra: dict[str, Any] = {}
    # The periods that need no Python object run compiled, many per call (the same bits).
    timed = stream if isinstance(stream, TimedStream) else None
    ctl_args = controller.compiled_step_args()
    compiled = (
        CompiledPeriods(
            controller, ctl_args, robot, estimate, schedule, data, i_qd, i_err, q_samples,
            stale_after, progress is not None,
        )
        if ctl_args is not None
        and timed is not None
        and type(estimate) is SeparationEstimate  # the one it transcribes (not a mutant's)
        and not links_mode
        and should_stop is None
        and not observers
        else None
    )  # fmt: skip
    skip_to = 0  # periods before this were run compiled
    python_at = -1  # the periods up to this one stay in the loop (the compiled path's back-off)
    backoff = 1  # after a call that ran no period, the loop keeps the next ones (doubling)
    k = 0
    interrupted = finished_early = False
    captured: list[Measurement] = []  # the stream's captures this period
    for k in range(n_cycles):
        if k < skip_to:
            continue
        t = k * dt
        if should_stop is not None and should_stop():
            interrupted = True
            break
        if compiled is not None and k > python_at:
            assert timed is not None
            t_sensor = math.inf if schedule is not None else timed.next_due_s()
            t_sensor = min(t_sensor, pending.next_delivery_s())
            if t_sensor > t + 1e-12:  # else the sensor needs this period (the kernel's test)
                skip_to, j_sched, last_bind_t, why = compiled.run(
                    k, j_sched, last_bind_t, braking, stopped, stale, task_time is not None,
                    t_sensor, last_extra,
                )  # fmt: skip
                if why == PROGRESS_DUE and progress is not None:
                    progress(skip_to - 1, n_cycles)
                if why == PYTHON_PERIOD:
                    # a stretch of periods that need the loop (QP solves while braking): back off
                    backoff = 1 if skip_to > k else min(2 * backoff, MAX_BACKOFF)
                    python_at = skip_to + (backoff - 1 if skip_to == k else 0)
                if skip_to > k:
                    continue
        # 1. sensor: captures due by now, used once delivered (t_acq, or latency, later).
        if schedule is not None:  # the same measurements, known ahead: valid, none inside
            while j_sched < n_sched and sched_delivered[j_sched] <= t + 1e-12:
                estimate.update(sched_sep[j_sched], sched_captured[j_sched])
                j_sched += 1
        else:
            captured = stream.due(t, robot.q)
            pending.add(captured)
            while (m := pending.take(t)) is not None:
                if not m.valid:  # no data is not "nobody": keep ageing the last measurement
                    if not invalid:
                        invalid = True
                        events.append(Event(t, "sensor_invalid", _invalid_detail(m)))
                    continue
                if invalid:
                    invalid = False
                    events.append(Event(t, "sensor_valid"))
                estimate.update(
                    m.separation_m, m.captured_s, bounded=m.extra.get("from_person", True)
                )
                last_extra = m.extra
                cells = int(m.extra.get("inside_cells", 0))
                if (cells > 0) != inside:  # issue 13: someone may be hidden inside the circle
                    inside = cells > 0
                    detail = {"captured_s": round(m.captured_s, 6), "cells": cells}
                    events.append(
                        Event(t, "person_may_be_inside" if inside else "inside_clear", detail)
                    )
                detected.append(
                    float(
                        m.extra.get(
                            "person_separation_m", m.extra.get("raw_separation_m", math.nan)
                        )
                    )
                )

                if links_mode:
                    regions = _newer_regions(regions, m.extra.get("regions"))
                used.append(
                    (
                        m.captured_s,
                        m.delivered_s,
                        m.separation_m,
                        float(m.extra.get("raw_separation_m", math.nan)),
                        truth.at(m.captured_s) if not replay else math.nan,
                    )
                )
        age = estimate.age_s(t)
        if age > stale_after and not stale:
            stale = True
            events.append(Event(t, "sensor_stale", {"age_s": round(age, 4)}))
        elif stale and age <= stale_after:
            stale = False
            events.append(Event(t, "sensor_fresh"))
        sep = estimate.at(t)

        # 2. controller
        q, qd, qdd = robot.q, robot.qd, robot.qdd
        out = controller.step(q, qd, qdd, sep, regions, t)
        if out.fallback is not None:
            fallbacks += 1
            if fallbacks == 1 or not events or events[-1].kind != "braking_fallback":
                events.append(Event(t, "braking_fallback", {"reason": out.fallback}))
        # Braking events, debounced: released only after RELEASE_HOLD_S without a binding bound.
        if out.safe_bound_binds or out.time_scale < 1.0:
            last_bind_t = t
        if out.safe_bound_binds and not braking:
            braking = True
            events.append(Event(t, "braking_began", {"t_col_s": round(out.t_col_s, 4)}))
        elif braking and t - last_bind_t >= RELEASE_HOLD_S:
            braking = False
            events.append(Event(t, "braking_released", {"t_col_s": round(out.t_col_s, 4)}))
        if braking or stopped:  # rest and restart only matter while braking or stopped
            speed = max(-float(qd.min()), float(qd.max()))
            if braking and speed < REST_SPEED and not stopped and out.time_scale == 0.0:
                stopped = True
                events.append(Event(t, "stopped"))
            elif stopped and speed > RESUME_SPEED:  # hysteresis: noise near rest is no restart
                stopped = False
                events.append(Event(t, "resumed"))

        row = data[k]
        row[0] = t
        row[1] = sep if not links_mode else out.t_col_s * ccfg.v_h_m_s
        row[3] = out.t_col_s
        row[4] = out.t_stop_available_s
        # qd, qdd, qd_brake, qd_cmd and q are adjacent columns: one copy
        np.concatenate((qd, qdd, out.qd_brake, out.command, q), out=row[i_qd : i_q + n])
        row[i_err] = out.tracking_error_m
        row[i_err + 1] = out.time_scale
        row[i_err + 2] = out.v_des_m_s
        row[i_err + 3] = controller.tau / traj.duration_s
        row[i_err + 4] = age
        if schedule is not None:
            if j_sched:  # an ideal reading's extra has the people count only
                row[i_err + 5] = sched_people[j_sched - 1]
        elif last_extra:
            row[i_err + 5] = last_extra.get("people", math.nan)
            row[i_err + 6] = last_extra.get("closest_x_m", math.nan)
            row[i_err + 7] = last_extra.get("closest_y_m", math.nan)
        if task_time is None and controller.tau >= traj.duration_s:
            task_time = t + dt
            events.append(Event(t + dt, "task_done"))
        if k % 50 == 0:
            q_samples[k // 50] = q
        for o in observers:
            o.on_period(k, t, q, qd, captured)
        # 3. robot
        robot.step(out.command)
        if progress is not None and k % 1000 == 0:
            progress(k, n_cycles)
        if until_task_done and task_time is not None:
            finished_early = True
            break
    # frames closer than Z_d and v_h allow: taken, fail closed (adaptive-links: its own anchors)
    contradicted = links.contradictions if links is not None else estimate.contradictions
    if contradicted:
        events.append(Event(0.0, "measurements_contradicted", {"frames": contradicted}))
    done = k if interrupted else (k + 1 if n_cycles else 0)
    if compiled is not None:
        compiled.finish(data[:done], i_err + 2)
    if schedule is not None:  # the measurements used, as the loop above records them
        used_m = schedule.used(j_sched)
        detected_m = schedule.raw_separation_m[:j_sched]
    else:
        used_m = np.array(used, dtype=np.float64).reshape(-1, 5)
        detected_m = np.asarray(detected, dtype=np.float64)
    data = data[:done]
    if progress is not None:
        progress(done, n_cycles)

    # True separation and Eq. 3 at the actual velocity, then the independent monitor.
    t_col_idx = col["separation_true_m"]
    data[:, t_col_idx] = truth.samples[:done] if not replay else np.nan
    monitor_sep = data[:, t_col_idx] if not replay else data[:, col["separation_m"]]
    qd_all = data[:, i_qd : i_qd + n]
    data[:, col["t_stop_s"]] = (
        (np.abs(qd_all) / lim.qdd_max + 2.5 * lim.qdd_max / lim.qddd_max).max(axis=1)
        if done
        else []
    )
    criterion = "workspace-circle"
    if links_mode and human is not None and not replay:
        criterion = "links-swept-volume"
        mon = check_links_run(
            data[:, 0], data[:, i_q : i_q + n], qd_all, data[:, i_qdd : i_qdd + n],
            human, RobotBody(robot_profile), lim, ccfg.v_h_m_s, dt_s=dt,
        )  # fmt: skip
    elif links_mode and not replay:  # nobody: nothing can be touched
        criterion = "links-swept-volume"
        mon = check_run(
            data[:, 0], qd_all, data[:, i_qdd : i_qdd + n], np.full(done, np.inf), lim,
            ccfg.v_h_m_s, dt,
        )  # fmt: skip
    else:
        if links_mode:  # a replay: the measured clearance of the nearest link (no truth)
            criterion = "links-measured-clearance"
        mon = check_run(
            data[:, 0], qd_all, data[:, i_qdd : i_qdd + n], monitor_sep, lim, ccfg.v_h_m_s, dt
        )
    if criterion == "workspace-circle" and circle.radius_m > 0.0:
        # the robot must stay inside the circle it is judged by
        excess = workspace_excess_m(
            data[:, i_q : i_q + n], qd_all, RobotBody(robot_profile), circle, dt
        )
        mon = with_containment(mon, data[:, 0], excess)
        if mon.breaches:
            k_worst = int(np.argmax(excess))
            events.append(
                Event(
                    float(data[k_worst, 0]),
                    "workspace_breach",
                    {"periods": mon.breaches, "max_excess_m": round(float(excess[k_worst]), 6)},
                )
            )
    assumptions = run_assumptions(
        resolved,
        spec,
        truth,
        used_m,
        done,
    )
    covs: list[Coverage] = []
    if specs and not replay:
        body_true = truth.torso_each_at(used_m[:, 0])  # (P, M): the person model's bodies
        start_m = braking_start_distance_m(resolved)
        for i, person in enumerate(specs):
            who = "the person" if len(specs) == 1 else f"person {i + 1}"
            cov_i = coverage(
                used_m[:, 0],
                detected_m,
                body_true[i],
                in_view(resolved, person, used_m[:, 0]),
                z_d_m=sensor.position_uncertainty_m,
                period_s=period,
                person=i + 1,
            )
            covs.append(cov_i)
            assumptions += coverage_assumptions(cov_i, start_m, who)
            assumptions += fence_assumptions(resolved, person, truth.t_s[:done:10], who)
    if mon.first_violation_s is not None:
        events.append(Event(mon.first_violation_s, "violation", {"periods": mon.violations}))
    tail = stream.finish()  # a replay's skipped clouds, its rate and view (none: synthetic)
    events.extend(tail.events)
    events.sort(key=lambda e: e.t_s)
    columns = {name: data[:, i] for name, i in col.items()}
    _ = stopping_times  # Eq. 3 per joint is what verify-limits tabulates; here the max is logged
    return RunResult(
        columns=columns,
        events=events,
        monitor=MonitorResult(
            mon.stop_duration_s,
            mon.time_to_collision_s,
            mon.violation,
            mon.first_violation_s,
            [a.message for a in assumptions],
            mon.workspace_excess_m,
        ),
        circle=circle,
        trajectory=traj,
        complete=done == n_cycles or finished_early,
        cycles=done,
        clipped_cycles=robot.clipped_cycles,
        fallbacks=fallbacks,
        task_time_s=task_time,
        task_completion=min(1.0, traj.completion(controller.tau)),
        assumption_violations=[a.message for a in assumptions] + tail.assumptions,
        assumptions=assumptions,
        coverage=covs[0] if covs else None,
        coverages=covs,
        q_samples=q_samples[: (done + 49) // 50].copy() if done else q0[None, :],
        measurements=used_m,
        monitor_criterion=criterion,
        parts=non_shipped(parts),
    )


def _spans(t_s: FloatArray, mask: NDArray[np.bool_]) -> tuple[float, float]:
    """First and last time of ``mask`` (assumed to have a True)."""
    idx = np.flatnonzero(mask)
    return float(t_s[idx[0]]), float(t_s[idx[-1]])


def run_assumptions(
    resolved: ResolvedPipeline,
    spec: HumanSpec | None,
    truth: GroundTruth,
    measurements: FloatArray,
    done: int,
) -> list[Assumption]:
    """The design assumptions a synthetic run broke (person speed, closing speed, latency).

    ``measurements``: :attr:`RunResult.measurements` (captured_s, delivered_s, ...); ``done``:
    the periods simulated. Each one says when and by how much (:class:`Assumption`).
    """
    ccfg = resolved.config.controller
    v_h = ccfg.v_h_m_s
    t_acq = resolved.sensor.t_acq_s
    out: list[Assumption] = []
    for person in resolved.scenario.people if spec is not None else []:
        w = person.waypoints
        fast = [
            (w[k - 1].t, w[k].t, float(np.hypot(*np.subtract(w[k].xy, w[k - 1].xy)))
             / (w[k].t - w[k - 1].t))
            for k in range(1, len(w))
        ]  # fmt: skip
        fast = [f for f in fast if f[2] > v_h + 1e-9]
        if fast:
            vmax = max(f[2] for f in fast)
            a, b = fast[0][0], fast[-1][1]
            out.append(
                Assumption(
                    "person_speed",
                    f"person walks at {vmax:.2f} m/s, faster than v_h = {v_h:.2f} m/s "
                    f"(by {vmax - v_h:.2f} m/s, {a:g}-{b:g} s)",
                    a,
                    b,
                    vmax,
                    v_h,
                    "m/s",
                )
            )
    # The person model (ISO 13855 / ISO/TS 15066, issue 13): the body (the disc about the
    # person's position that holds trunk and head: turning on the spot is no approach) at
    # <= v_h, judged over BODY_SPEED_WINDOW_S; a limb up to C beyond the trunk at any speed.
    t = truth.t_s[:done]
    k = max(1, round(BODY_SPEED_WINDOW_S / ccfg.dt_s))
    for d_all in truth.body_per_person:
        d = d_all[:done]
        if d.size <= k or not np.isfinite(d).any():
            continue
        with np.errstate(invalid="ignore"):
            v = (d[:-k] - d[k:]) / (t[k:] - t[:-k])
            over = np.isfinite(v) & (v > v_h + 1e-6)
        if over.any():
            vmax = float(v[over].max())
            a, b = _spans(t[k:], over)
            out.append(
                Assumption(
                    "closing_speed",
                    f"the person's body closes in at up to {vmax:.2f} m/s, "
                    f"faster than v_h = {v_h:.2f} m/s (by {vmax - v_h:.2f} m/s, "
                    f"{a:.3f}-{b:.3f} s)",
                    a,
                    b,
                    vmax,
                    v_h,
                    "m/s",
                )
            )
    c = limb_reach_m(resolved)
    if truth.people and done:
        gap = truth.torso_per_person[:, :done] - truth.per_person[:, :done]
        with np.errstate(invalid="ignore"):
            beyond = np.isfinite(gap) & (gap > c + 1e-6)
        if beyond.any():
            reach = float(gap[beyond].max())
            when: NDArray[np.bool_] = np.asarray(beyond.any(axis=0), dtype=bool)
            a, b = _spans(t, when)
            out.append(
                Assumption(
                    "limb_reach",
                    f"a limb reaches {reach:.2f} m beyond the person's body, more than "
                    f"C = {c:.2f} m (by {reach - c:.2f} m, {a:.3f}-{b:.3f} s)",
                    a,
                    b,
                    reach,
                    c,
                    "m",
                )
            )
    if measurements.size:
        age = measurements[:, 1] - measurements[:, 0]
        late = age > t_acq + 1e-9
        if late.any():
            a, b = _spans(measurements[:, 0], late)
            worst = float(age[late].max())
            out.append(
                Assumption(
                    "latency",
                    f"measurements {worst - t_acq:.3f} s later than t_acq = {t_acq:.3f} s "
                    f"(captured between {a:.3f} and {b:.3f} s, {int(late.sum())} of them)",
                    a,
                    b,
                    worst,
                    t_acq,
                    "s",
                )
            )
    return out


def _newer_regions(current: PersonRegions | None, new: object) -> PersonRegions | None:
    """adaptive-links: a delivered measurement's regions replace older ones (a measurement
    without regions is no measurement of where the person is: the old ones keep aging)."""
    if not isinstance(new, PersonRegions):
        return current
    if current is not None and new.captured_s < current.captured_s:
        return current
    return new


def workspace_circle(resolved: ResolvedPipeline, q_samples: FloatArray) -> Circle:
    """The circle the separation is measured to (DESIGN.md: workspace).

    ``auto``: the smallest circle around the robot's collision capsules over the task, with the
    configurations ``q_samples`` (M, n) sampled from a run of the task with nobody around.
    """
    ws = resolved.config.workspace
    if ws.mode == "fixed":
        assert ws.center_xy_m is not None
        assert ws.radius_m is not None
        return Circle(ws.center_xy_m, ws.radius_m)
    body = RobotBody(resolved.robot)
    step = max(1, len(q_samples) // ws.samples)
    return workspace_circle_auto(body, q_samples[::step])


#: The circle holds the robot's hardest stop from every this many periods of the nominal run.
BRAKING_PATH_EVERY = 50
#: Each such stop is judged at this many configurations along it (its end included).
BRAKING_PATH_POINTS = 4
#: The circle's radius also grows by this many times the nominal run's largest tracking error.
TRACKING_MARGIN_FACTOR = 2.0


def nominal_workspace_circle(
    resolved: ResolvedPipeline, nominal: RunResult, *, containment: bool = True
) -> Circle:
    """:func:`workspace_circle` over the nominal run's samples, grown until it contains the
    robot at *every* period of that run (the samples are 50 ms apart; the periods between them
    are judged by :func:`svcctl.core.run.monitor.workspace_excess_m` and the configurations that
    stick out join the samples), braking included: also along the robot's hardest stop
    (:func:`svcctl.core.braking.paths.braking_paths`, every joint's time-optimal stop, as in the
    controller's fallback) from every :data:`BRAKING_PATH_EVERY`-th period, judged at
    :data:`BRAKING_PATH_POINTS` configurations of each stop. A robot slowed or stopped by a
    person leaves the task's path by about that much (joints that brake at their own rates
    do not keep the hand on its line), so a circle fitted to the unhindered task alone is left
    by microns to millimetres (issue 14). Last, the radius grows by
    :data:`TRACKING_MARGIN_FACTOR` times the nominal run's largest tracking error: a run
    with a person follows the same reference with its own error (after a stop, the arm's
    redundant joint has drifted and the hand reaches the task's ends with another lag), so
    the hand can be that much farther out than it ever was in the nominal run.
    ``containment`` False leaves out the stops and the tracking margin (the circle before
    issue 14, for tests). ``fixed`` circles are returned as given."""
    circle = workspace_circle(resolved, nominal.q_samples)
    if resolved.config.workspace.mode == "fixed" or nominal.cycles == 0:
        return circle
    lim = resolved.robot.arrays()
    n, dt = lim.n, resolved.config.controller.dt_s
    c = nominal.columns
    q, qd, qdd = (
        np.column_stack([c[f"{k}_{i + 1}"] for i in range(n)]) for k in ("q", "qd", "qdd")
    )
    body = RobotBody(resolved.robot)
    step = max(1, len(nominal.q_samples) // resolved.config.workspace.samples)
    samples = nominal.q_samples[::step]
    every = BRAKING_PATH_EVERY if containment else q.shape[0] + 1  # (one stop, never judged)
    starts = np.arange(0, q.shape[0], every)
    stops, joint_travel = braking_paths(
        q[starts], qd[starts], qdd[starts], lim, dt, BRAKING_PATH_POINTS
    )  # (P, M, n), (M, n)
    travel = joint_travel @ lever_arms_m(body)  # how far any body point moves in each stop [m]
    for _ in range(10):
        excess = workspace_excess_m(q, qd, body, circle, dt)
        out = np.flatnonzero(excess > 0.0)
        grow = [q[out[:: max(1, out.size // 32)]]] if out.size else []
        if out.size:
            worst = int(np.argmax(excess))
            grow.append(q[worst : worst + 1])
        # the stops that could reach the circle (closer to it than they travel)
        near = np.flatnonzero((-excess[starts] <= travel + 1e-9) & containment)
        if len(near):
            stop_q = stops[:, near].transpose(1, 0, 2)  # (stops, points, n)
            stop_ex = body_excess_rows(body, stop_q.reshape(-1, n), circle).reshape(
                stop_q.shape[:2]
            )
            for m in range(len(near)):
                if stop_ex[m].max() > 0.0:
                    grow.append(stop_q[m][stop_ex[m] > 0.0])
        if not grow:
            break
        samples = np.vstack([samples, *grow])
        circle = workspace_circle_auto(body, samples)
    if not containment:
        return circle
    # the hand within its own tracking error of the reference, the reference within the
    # nominal run's of a nominal configuration
    margin = TRACKING_MARGIN_FACTOR * float(np.nanmax(c["tracking_error_m"]))
    return Circle(circle.center_xy, circle.radius_m + margin)


def nominal_reference(
    resolved: ResolvedPipeline, parts: RunParts = SHIPPED
) -> tuple[RunResult, Circle]:
    """The pipeline's task with nobody around, until it is done, and the workspace circle from
    its configurations: the reference every run (simulate, replay, compare) is measured to."""
    nominal = simulate(
        resolved, with_person=False, circle=Circle((0.0, 0.0), 0.0), until_task_done=True,
        parts=parts,
    )  # fmt: skip
    return nominal, nominal_workspace_circle(resolved, nominal)


@dataclass
class SimulationOutcome:
    """The run with the person, the nominal run without, and the circle both used."""

    run: RunResult
    nominal: RunResult
    circle: Circle


def run_pipeline(
    resolved: ResolvedPipeline,
    *,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    parts: RunParts = SHIPPED,
) -> SimulationOutcome:
    """The nominal task (nobody around: nominal task time, workspace samples), then the run,
    both built from ``parts`` (:mod:`svcctl.core.run.parts`)."""
    nominal, circle = nominal_reference(resolved, parts)
    run = simulate(resolved, circle=circle, progress=progress, should_stop=should_stop, parts=parts)
    return SimulationOutcome(run, nominal, circle)


# Compiled kernels: each transcribes the readable reference its docstring names.

#: :func:`common_periods_kernel`'s float state (in and out), by index: the trajectory clock
#: and time scale, the last binding bound's time, then the separation estimate's fields.
TAU, TIME_SCALE, LAST_BIND_S, EST_VALUE, EST_ANCHOR, EST_CAPTURED, EST_LATEST, EST_HAS = range(8)
EST_CONTRADICTIONS = 8
#: ... its int state: the next scheduled capture, the clipped periods.
J_SCHED, CLIPPED = 0, 1
#: ... its flags (in): braking, stopped, stale, task done, report progress, a last extra to log,
#: the measurements come from the schedule.
#: the box QP of period k0 was solved by the caller (its solution: ``command``).
BRAKING, STOPPED, STALE, TASK_DONE, REPORT_PROGRESS, HAS_EXTRA, SCHEDULED, SOLVED = range(8)
#: Why it returned: every period done; the loop in Python must run period k; progress is due;
#: period k needs the box QP solved (Controller.solve_box), then the kernel goes on from k.
ALL_DONE, PYTHON_PERIOD, PROGRESS_DUE, QP_DUE = 0, 1, 2, 3


@jit
def common_periods_kernel(
    k0: int, n_cycles: int, dt: float, t_sensor_s: float, sched: FloatArray, fs: FloatArray,
    ints: Any, flags: Any, est_cfg: FloatArray, stale_after: float, extra: FloatArray,
    q: FloatArray, qd: FloatArray, qdd: FloatArray, ctl_v_h: float, safe: bool, ctl_args: Any,
    data: FloatArray, i_qd: int, i_err: int, q_samples: FloatArray, v_des_xyz: FloatArray,
    compiled_rows: Any, command: FloatArray,
) -> tuple[int, int]:  # fmt: skip
    """:func:`svcctl.core.run.simulation.simulate`'s loop from period ``k0`` for as long as
    its periods take the common path, which needs no Python object: no sensor capture or
    delivery due except the scheduled ones (``sched`` (4, M): delivered, captured,
    separation, people; :meth:`ScheduledSensor.schedule`) and none before ``t_sensor_s``, no
    event, the controller's common path (:func:`common_step_kernel`) or its box QP. Per
    period, as the
    loop: the scheduled measurements delivered by now (:class:`SeparationEstimate`'s update
    and d_s(t)), the controller, the row, the q sample, the rate limiter
    (:func:`rate_limit_kernel`). The first period that needs more is left untouched for the
    loop (returns (k, PYTHON_PERIOD)). A period that needs only the box QP of Eq. 10 (no
    pinned joint, a feasible box without the unconstrained optimum: ``Controller._finish``'s
    QP path) returns (k, QP_DUE) untouched, the controller's H, g and box filled; the caller
    solves it and calls again from k with ``flags[SOLVED]`` and the solution in ``command``,
    which that period then takes as ``_finish`` does. After a period with ``k % 1000 == 0`` it
    returns
    (k + 1, PROGRESS_DUE) when progress is reported. ``fs``, ``ints`` hold the state (in and
    out, indices above), ``est_cfg`` = v_h, clear distance, Z_d of the
    estimate; ``v_des_xyz`` (T, 3) the linear part of v_des of each row done here
    (``compiled_rows``), whose norm the loop takes with Python's ``math.hypot``."""
    n = q.shape[0]
    tables, table, pinned, H = ctl_args  # Controller.compiled_step_args()
    c = tables[0]  # the controller's record (step_tables_dtype)
    lim, duration, ws = c.lim[:], c.duration_s, c.ws[:]
    e, v_fb, v_traj = c.e[:], c.v_fb[:], c.v_traj[:]
    tau, s_prev, last_bind = fs[TAU], fs[TIME_SCALE], fs[LAST_BIND_S]
    value, anchor, captured = fs[EST_VALUE], fs[EST_ANCHOR], fs[EST_CAPTURED]
    latest, has, contradictions = fs[EST_LATEST], fs[EST_HAS] > 0.5, fs[EST_CONTRADICTIONS]
    j, clipped = ints[J_SCHED], ints[CLIPPED]
    braking, stopped, stale = flags[BRAKING], flags[STOPPED], flags[STALE]
    v_h, clear, z_d = est_cfg[0], est_cfg[1], est_cfg[2]
    n_sched = sched.shape[1] if flags[SCHEDULED] else 0
    xyz = np.empty(3)
    k = k0
    why = ALL_DONE
    while k < n_cycles:
        t = k * dt
        if t_sensor_s <= t + 1e-12:  # a capture or delivery the loop takes
            why = PYTHON_PERIOD
            break
        # 1. the scheduled measurements delivered by now (SeparationEstimate.update, bounded)
        jj, e_value, e_anchor, e_captured, e_latest, e_has, e_contra = (
            j,
            value,
            anchor,
            captured,
            latest,
            has,
            contradictions,
        )
        while jj < n_sched and sched[0, jj] <= t + 1e-12:
            sep_m, cap_s = sched[2, jj], sched[1, jj]
            jj += 1
            if cap_s < e_captured:
                continue
            if math.isnan(sep_m):
                sep_m = 0.0
            m = clear if clear < sep_m else sep_m  # Python's min(sep_m, clear)
            m = m if m > 0.0 else 0.0  # max(0.0, m)
            e_captured, e_latest = cap_s, m
            if not e_has:
                e_value, e_anchor, e_has = m, cap_s, True
                continue
            aged = e_value - v_h * (cap_s - e_anchor)
            if m >= aged:
                e_value, e_anchor = m, cap_s
            elif m + 2.0 * z_d < aged:
                e_value, e_anchor = m, cap_s
                e_contra += 1.0
        age = t - e_captured
        if (age > stale_after and not stale) or (stale and age <= stale_after):
            why = PYTHON_PERIOD  # a sensor_stale / sensor_fresh event
            break
        if not e_has:  # SeparationEstimate.at
            sep = 0.0
        else:
            x = e_value - v_h * (t - e_anchor)
            sep = x if x > 0.0 else 0.0
        # 2. controller
        ok, s, t_col, t_avail, binds, tracking, tau_new, _, any_pinned, _, feasible = (
            common_step_kernel(
                q, qd, qdd, sep, ctl_v_h, dt, safe, tau, s_prev, tables, table, pinned, H, xyz
            )
        )  # fmt: skip
        cmd = ws[6]  # the common path's command: u
        needs_qp = not ok and not any_pinned and feasible
        if not ok and not needs_qp:  # pinned joints or an infeasible box: the loop's _finish
            why = PYTHON_PERIOD
            break
        if needs_qp:  # _finish's QP path: the clock, the tracking error, v_des
            advanced = tau + s * dt  # min(tau + s dt, duration)
            tau_new = duration if duration < advanced else advanced
            tracking = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
            for i in range(3):
                xyz[i] = v_fb[i] + s * v_traj[i]
            cmd = command
        bind_t = t if (binds or s < 1.0) else last_bind
        event = (binds and not braking) or (braking and t - bind_t >= RELEASE_HOLD_S)
        if not event and (braking or stopped):
            lo_qd, hi_qd, nan = math.inf, -math.inf, False
            for i in range(n):
                nan = nan or math.isnan(qd[i])
                lo_qd = qd[i] if qd[i] < lo_qd else lo_qd
                hi_qd = qd[i] if qd[i] > hi_qd else hi_qd
            speed = math.nan if nan else (hi_qd if hi_qd > -lo_qd else -lo_qd)
            event = (braking and speed < REST_SPEED and not stopped and s == 0.0) or (
                stopped and speed > RESUME_SPEED
            )
        if event or (not flags[TASK_DONE] and tau_new >= duration):
            why = PYTHON_PERIOD
            break
        if needs_qp and not (k == k0 and flags[SOLVED]):
            why = QP_DUE  # the box QP (no event: the loop would solve it again)
            break
        # the period is the loop's: its row, its q sample, the robot
        row = data[k]
        row[0], row[1], row[3], row[4] = t, sep, t_col, t_avail
        for i in range(n):
            row[i_qd + i] = qd[i]
            row[i_qd + n + i] = qdd[i]
            row[i_qd + 2 * n + i] = ws[1, i]  # qd_brake
            row[i_qd + 3 * n + i] = cmd[i]  # the command
            row[i_qd + 4 * n + i] = q[i]
        row[i_err], row[i_err + 1], row[i_err + 3], row[i_err + 4] = (
            tracking,
            s,
            tau_new / duration,
            age,
        )
        if n_sched:
            if jj:
                row[i_err + 5] = sched[3, jj - 1]
        elif flags[HAS_EXTRA]:
            row[i_err + 5], row[i_err + 6], row[i_err + 7] = extra[0], extra[1], extra[2]
        v_des_xyz[k, 0], v_des_xyz[k, 1], v_des_xyz[k, 2] = xyz[0], xyz[1], xyz[2]
        compiled_rows[k] = True
        if k % 50 == 0:
            q_samples[k // 50] = q
        if rate_limit_kernel(cmd, q, qd, qdd, lim[2], lim[3], lim[4], dt, CLIP_TOLERANCE):
            clipped += 1
        tau, s_prev, last_bind, j = tau_new, s, bind_t, jj
        value, anchor, captured, latest, has, contradictions = (
            e_value,
            e_anchor,
            e_captured,
            e_latest,
            e_has,
            e_contra,
        )
        k += 1
        if flags[REPORT_PROGRESS] and (k - 1) % 1000 == 0:
            why = PROGRESS_DUE
            break
    fs[TAU], fs[TIME_SCALE], fs[LAST_BIND_S] = tau, s_prev, last_bind
    fs[EST_VALUE], fs[EST_ANCHOR], fs[EST_CAPTURED] = value, anchor, captured
    fs[EST_LATEST], fs[EST_HAS], fs[EST_CONTRADICTIONS] = (
        latest,
        1.0 if has else 0.0,
        contradictions,
    )
    ints[J_SCHED], ints[CLIPPED] = j, clipped
    return k, why
