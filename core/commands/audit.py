r"""`svcctl replay --audit`: check a recorded robot against the bounds its recorded clouds imply.

No simulation: the recorded ``sensor_msgs/JointState`` messages (positions, velocities; the
velocity by forward differences of the positions when the publisher left it out) are checked at
each message time :math:`t` against the separation the recorded clouds give. With the clouds on
the replay's clock (:mod:`svcctl.core.commands.replay`: captured at :math:`t_m`, usable from
:math:`t_m + t_{acq}`), the last usable measurement :math:`d_m` is aged at :math:`v_h`:

.. math:: d_s = \max(0, d_m - v_h (t - t_m)), \quad t_{col} = d_s / v_h,
          \quad t'_{stop} = \max(0, t_{col} - \Delta t)

(the age already covers :math:`t_{acq}`), before any measurement :math:`d_s = 0`. Two checks per
joint i, each failure listed with its time and joint:

- ``eq5_band``: :math:`|\dot q_i| \le |\dot q_{brake,i}|(t'_{stop})` (Eq. 5-6);
- ``braking_rollout``: the monitor's criterion (:func:`svcctl.core.run.monitor.joint_braking_s`):
  the discrete robot (the controller's period, acceleration piecewise constant, the rate
  limiter as it is) braking from :math:`(\dot q_i, \ddot q_i)` is at rest within
  :math:`t_{col}`, with :math:`\ddot q_i` the acceleration over the last interval (the backward
  difference of the recorded velocities, forward at the first message; held inside
  :math:`\pm\ddot q_{max,i}`, the most the rate limiter applies). The roll-out adds what the
  band cannot see: a joint whose acceleration still has to be released.

Perception runs per cloud with the robot at the last joint state recorded at or before its
capture (the self-filter). The workspace circle is the pipeline's ``fixed`` one, or (``auto``)
the smallest circle around the robot's capsules over the *recorded* configurations.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..bags.failures import bag_error
from ..bags.reader import BagSet, JointStateFrame, open_bags
from ..braking.capability import available_stop_time, braking_velocity_limits, stopping_times
from ..config.pipeline import PipelineOverrides, ResolvedPipeline, resolve_pipeline
from ..files.serialize import to_jsonable
from ..report.schema import SCHEMA_VERSION
from ..robot.body import RobotBody
from ..robot.workspace import Circle, workspace_circle_auto
from ..run.delivery import DeliveryQueue
from ..run.measured import ReplayedCapture, judge_measured
from ..run.monitor import joint_braking_s
from ..run.separation import SeparationEstimate
from ..run.simulation import REST_SPEED, Event
from ..sensing.synthetic import as_recording, limb_reach_m, limb_reach_source
from .replay import (
    MAX_ORDER_EVENTS,
    STAMP_DECIMALS,
    CaptureClock,
    FramePlacer,
    clock_value,
    cloud_span,
    match_sensor,
    perception_config,
    sensor_given,
    topic_stream,
)

FloatArray = NDArray[np.float64]

#: Slack of both checks: floating-point round-off only [rad/s] and [s].
TOLERANCE = 1e-9
#: Run times are whole multiples of this apart (rounded stamps: the replay's clock) [s].
STAMP_RESOLUTION_S = 10.0**-STAMP_DECIMALS


@dataclass(frozen=True)
class AuditViolation:
    """One joint breaking one check at one joint-state message.

    ``eq5_band``: ``value`` = |qd| [rad/s], ``limit`` = |qd_brake| [rad/s];
    ``braking_rollout``: ``value`` = stop duration [s], ``limit`` = t_col [s].
    """

    t_s: float
    joint: str
    kind: Literal["eq5_band", "braking_rollout"]
    value: float
    limit: float
    separation_m: float

    def as_dict(self) -> dict[str, Any]:
        units = "rad/s" if self.kind == "eq5_band" else "s"
        return {
            "t_s": round(self.t_s, 6),
            "joint": self.joint,
            "kind": self.kind,
            "value": self.value,
            "limit": self.limit,
            "unit": units,
            "separation_m": self.separation_m,
        }


@dataclass
class AuditResult:
    """Every violation, and what the audit saw."""

    violations: list[AuditViolation] = field(default_factory=list)
    joint_states: int = 0
    violating_joint_states: int = 0
    captures: list[ReplayedCapture] = field(default_factory=list)
    clouds_out_of_order: int = 0
    joint_states_out_of_order: int = 0
    events: list[Event] = field(default_factory=list)
    min_time_to_collision_s: float = math.inf
    max_stop_time_s: float = 0.0
    max_braking_rollout_s: float = 0.0
    max_joint_speed_rad_s: float = 0.0
    first_t_s: float | None = None
    last_t_s: float | None = None
    complete: bool = True


class AuditOutcome(NamedTuple):
    report: dict[str, Any]
    result: AuditResult


@dataclass(frozen=True)
class _State:
    """One joint-state message on the run clock: t [s], q [rad], qd [rad/s] (profile order)."""

    t_s: float
    q: FloatArray
    qd: FloatArray | None


def _states(
    frames: Iterator[JointStateFrame],
    names: list[str],
    clock: CaptureClock,
    source: str,
    result: AuditResult,
) -> Iterator[_State]:
    """The joint states in the profile's joint order, on the run clock; older ones skipped."""
    index: tuple[tuple[str, ...], list[int]] | None = None
    last = -math.inf
    for f in frames:
        if index is None or index[0] != f.names:
            missing = [n for n in names if n not in f.names]
            if missing:
                raise bag_error(
                    source,
                    f"joint states at bag time {f.bag_time_s:.6f} s lack the robot's joints "
                    f"{', '.join(missing)} (they name {', '.join(f.names) or 'none'})",
                )
            index = (f.names, [f.names.index(n) for n in names])
        t = clock.run_time(clock_value(f.stamp_s, f.bag_time_s))
        if t <= last:
            result.joint_states_out_of_order += 1
            if result.joint_states_out_of_order <= MAX_ORDER_EVENTS:
                result.events.append(Event(t, "joint_state_out_of_order", {"last_t_s": last}))
            continue
        last = t
        idx = index[1]
        qd = f.velocity[idx] if f.velocity.size else None
        yield _State(t, f.position[idx].copy(), None if qd is None else qd.copy())


def _auto_circle(bags: BagSet, topic: str | None, resolved: ResolvedPipeline) -> Circle:
    """The smallest circle around the robot's capsules over the recorded configurations."""
    names = resolved.robot.joint_names
    count = next((t.count for t in bags.topics() if topic is not None and t.name == topic), 0)
    stride = max(1, count // resolved.config.workspace.samples)
    qs: list[FloatArray] = []
    for k, f in enumerate(bags.iter_joint_states(topic)):
        if k % stride == 0 and all(n in f.names for n in names):
            qs.append(f.position[[f.names.index(n) for n in names]])
    if not qs:
        raise bag_error(bags.source, "no joint states with the robot's joints: no workspace")
    return workspace_circle_auto(RobotBody(resolved.robot), np.array(qs))


def _js_topic(bags: BagSet, topic: str | None) -> str:
    first = next(bags.iter_joint_states(topic), None)
    if first is None:
        raise bag_error(bags.source, f"topic {topic or '?'} has no joint states")
    # the resolved name: the only JointState topic, or the one asked for (with its slash)
    for t in bags.topics():
        if "sensor_msgs/msg/JointState" in t.msgtypes and (
            topic is None or t.name in (topic, "/" + topic)
        ):
            return t.name
    return topic or ""


def audit_bags(
    paths: Sequence[Path],
    topic: str | None = None,
    joint_states_topic: str | None = None,
    pipeline: str | Path | None = None,
    *,
    sensor: str | Path | None = None,
    overrides: PipelineOverrides | None = None,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> AuditOutcome:
    """Audit the recorded joint states against the safe bounds of the recorded clouds.

    Raises:
        InputError: a bad pipeline or sensor, an unreadable bag, a missing cloud or joint-state
            topic, joint states without the robot's joints, or a cloud frame that cannot be
            placed in the base frame.
    """
    over = overrides or PipelineOverrides()
    if sensor is not None:
        over = PipelineOverrides({**over.values, "sensor": str(sensor)}, dict(over.sources))
    resolved = resolve_pipeline(pipeline, over)
    given = sensor_given(sensor, over)
    if given:
        perception_config(resolved)  # an ideal sensor fails before the bag is read
    result = AuditResult()
    with open_bags(list(paths)) as bags, open_bags(list(paths)) as js_bags:
        span, first = cloud_span(bags, topic)
        resolved, sensor_choice = match_sensor(
            resolved, first.frame_id, given=given, source=bags.source,
            topic=span.topic, pipeline=pipeline, overrides=over,
        )  # fmt: skip
        resolved = as_recording(resolved)  # real people: C from ISO 13855 unless set
        perception_config(resolved)
        ccfg = resolved.config.controller
        lim = resolved.robot.arrays()
        names = resolved.robot.joint_names
        js_name = _js_topic(js_bags, joint_states_topic)
        placer = FramePlacer(
            bags.tf_tree(), resolved.robot, resolved.sensor, bags.source, span.topic
        )
        placer.place(first.frame_id, clock_value(first.stamp_s, first.bag_time_s))
        ws = resolved.config.workspace
        if ws.mode == "fixed":
            assert ws.center_xy_m is not None
            assert ws.radius_m is not None
            circle = Circle(ws.center_xy_m, ws.radius_m)
        else:
            circle = _auto_circle(js_bags, js_name, resolved)
        # The clouds on the replay's clock, measured as a replay measures them (every pixel
        # decoded: the audit's perception decimates, as it always did).
        stream = topic_stream(bags, span, placer, resolved, circle)
        clock = stream.clock
        pending = DeliveryQueue()  # measured, not yet delivered (t_acq)
        estimate = SeparationEstimate(
            ccfg.v_h_m_s, ccfg.clear_distance_m, z_d_m=resolved.sensor.position_uncertainty_m
        )
        js_count = next((t.count for t in js_bags.topics() if t.name == js_name), 0)

        states = _states(js_bags.iter_joint_states(js_name), names, clock, bags.source, result)
        prev: _State | None = None
        cur = next(states, None)
        nxt = next(states, None)
        while cur is not None:
            if should_stop is not None and should_stop():
                result.complete = False
                break
            # clouds captured by now, perceived with the robot at its last state by their
            # capture: before this one (stamps are whole nanoseconds apart), then at it
            if prev is not None:
                pending.add(stream.due(cur.t_s - 0.5 * STAMP_RESOLUTION_S, prev.q))
            pending.add(stream.due(cur.t_s, cur.q))
            while (m := pending.take(cur.t_s)) is not None:
                estimate.update(m.separation_m, m.captured_s, bounded=m.extra["from_person"])
            _check(cur, prev, nxt, estimate, lim, names, ccfg.dt_s, ccfg.v_h_m_s, result)
            if progress is not None and result.joint_states % 1000 == 0:
                progress(result.joint_states, js_count)
            prev, cur, nxt = cur, nxt, next(states, None)
        source = bags.source
    result.captures = stream.stats.captures
    result.clouds_out_of_order = stream.stats.out_of_order
    for e in stream.stats.events:  # clouds out of order, listed at their capture
        result.events.append(
            Event(e.detail["captured_s"], e.kind, {"captured_s": e.detail["captured_s"]})
        )
    if progress is not None:
        progress(result.joint_states, result.joint_states)
    report = audit_report(
        resolved, result, circle, paths, source, span.topic, js_name, placer, sensor_choice
    )
    return AuditOutcome(report, result)


def _check(
    cur: _State,
    prev: _State | None,
    nxt: _State | None,
    estimate: SeparationEstimate,
    lim: Any,
    names: list[str],
    dt: float,
    v_h: float,
    result: AuditResult,
) -> None:
    """Both checks of the module docstring at one joint state."""
    # Backward differences (the motion over the last interval; forward at the first message).
    lo, hi = (prev, cur) if prev is not None else (cur, nxt if nxt is not None else cur)
    span = hi.t_s - lo.t_s
    if cur.qd is not None:
        qd = cur.qd
        qdd = (
            (hi.qd - lo.qd) / span
            if span > 0 and hi.qd is not None and lo.qd is not None
            else np.zeros_like(qd)
        )
    else:  # no recorded velocities: differences of the positions
        qd = (hi.q - lo.q) / span if span > 0 else np.zeros_like(cur.q)
        qdd = np.zeros_like(qd)
    sep = estimate.at(cur.t_s)
    t_col = sep / v_h
    qd_brake = braking_velocity_limits(available_stop_time(t_col, dt, 0.0), lim)  # Eq. 4-5
    D = joint_braking_s(qd, np.clip(qdd, -lim.qdd_max, lim.qdd_max), lim, dt, t_col)
    result.joint_states += 1
    result.first_t_s = cur.t_s if result.first_t_s is None else result.first_t_s
    result.last_t_s = cur.t_s
    result.min_time_to_collision_s = min(result.min_time_to_collision_s, t_col)
    result.max_stop_time_s = max(result.max_stop_time_s, float(stopping_times(qd, lim).max()))
    result.max_braking_rollout_s = max(result.max_braking_rollout_s, float(D.max()))
    result.max_joint_speed_rad_s = max(result.max_joint_speed_rad_s, float(np.abs(qd).max()))
    band = np.flatnonzero(np.abs(qd) > qd_brake + TOLERANCE)
    roll = np.flatnonzero(t_col + TOLERANCE < D)
    for i in band:
        result.violations.append(
            AuditViolation(
                cur.t_s, names[i], "eq5_band", float(abs(qd[i])), float(qd_brake[i]), sep
            )
        )
    for i in roll:
        result.violations.append(
            AuditViolation(cur.t_s, names[i], "braking_rollout", float(D[i]), t_col, sep)
        )
    if band.size or roll.size:
        result.violating_joint_states += 1


def audit_report(
    resolved: ResolvedPipeline,
    result: AuditResult,
    circle: Circle,
    paths: Sequence[Path],
    source: str,
    cloud_topic: str,
    js_topic: str,
    placer: FramePlacer,
    sensor_choice: str,
) -> dict[str, Any]:
    """The audit's report document (``report.json``), judged on the measured separation
    (:func:`svcctl.core.run.measured.judge_measured`); ``sensor_choice``: why the sensor
    profile is the recording's (:func:`svcctl.core.commands.replay.match_sensor`)."""
    lim = resolved.robot.arrays()
    per_joint = stopping_times(lim.qd_max, lim)
    worst = int(np.argmax(per_joint))
    measured = [c.separation_m for c in result.captures if math.isfinite(c.separation_m)]
    first = result.violations[0].t_s if result.violations else None
    duration = (
        result.last_t_s - result.first_t_s
        if result.first_t_s is not None and result.last_t_s is not None
        else 0.0
    )
    events = [e.as_dict() for e in sorted(result.events, key=lambda e: e.t_s)]
    if first is not None:
        events.append(
            {"t_s": round(first, 6), "kind": "violation", "count": len(result.violations)}
        )
    doc: dict[str, Any] = to_jsonable(
        {
            "schema_version": SCHEMA_VERSION,
            "mode": "audit",
            "summary": {
                "compliant": not result.violations and result.complete,
                "complete": result.complete,
                "violations": len(result.violations),
                "violating_joint_states": result.violating_joint_states,
                "joint_states": result.joint_states,
                "clouds_used": len(result.captures),
                "out_of_order_skipped": result.clouds_out_of_order
                + result.joint_states_out_of_order,
                "duration_s": duration,
                "min_measured_separation_m": min(measured) if measured else None,
                "min_time_to_collision_s": result.min_time_to_collision_s,
                "max_stop_time_s": result.max_stop_time_s,
                "max_braking_rollout_s": result.max_braking_rollout_s,
                "first_violation_s": first,
                "assumption_violations": [],
                "assumptions": [],
                "task_usefulness": {
                    "moved": result.max_joint_speed_rad_s > REST_SPEED,
                    "max_joint_speed_rad_s": result.max_joint_speed_rad_s,
                },
            },
            "violations": [v.as_dict() for v in result.violations],
            "stop_time": {
                "joints": list(lim.names),
                "per_joint_worst_case_s": [float(x) for x in per_joint],
                "limiting_joint": lim.names[worst],
                "worst_case_s": float(per_joint[worst]),
            },
            "events": events,
            "workspace": {
                "center_xy": [float(circle.center_xy[0]), float(circle.center_xy[1])],
                "radius_m": float(circle.radius_m),
            },
            "audit": {
                "bags": [str(p) for p in paths],
                "source": source,
                "cloud_topic": cloud_topic,
                "joint_states_topic": js_topic,
                "frames": dict(placer.how),
                "base_frame": placer.root,
                "clouds_out_of_order": result.clouds_out_of_order,
                "joint_states_out_of_order": result.joint_states_out_of_order,
                "clock": "t = 0 when the first cloud arrives (its capture + t_acq)",
                "sensor": resolved.sensor.name,
                "sensor_choice": sensor_choice,
            },
            "pipeline": {
                "name": resolved.config.name,
                "source": resolved.source,
                "robot": resolved.robot.name,
                "sensor": resolved.sensor.name,
                "dt_s": resolved.config.controller.dt_s,
                "v_h_m_s": resolved.config.controller.v_h_m_s,
                "t_acq_s": resolved.sensor.t_acq_s,
                "limb_reach_m": limb_reach_m(resolved),
                "limb_reach_source": limb_reach_source(resolved),
            },
        }
    )
    judge_measured(doc["summary"], result.captures, resolved)
    return doc
