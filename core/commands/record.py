"""`svcctl record`: render a scripted approach with a synthetic sensor into a rosbag.

Two passes over one deterministic run, so the bag holds exactly what ``simulate`` saw:

1. ``simulate`` runs the pipeline with the script (the nominal run first for the workspace
   circle, as :func:`~svcctl.core.run.simulation.run_pipeline` does);
2. the sensor schedule is played again against the run's joint positions: at each control
   period ``t_k`` the same :class:`~svcctl.core.run.simulation.ScheduledSensor` is asked what is due
   with the robot at ``q(t_k)``, so every capture renders the same person, robot and noise draw
   as in pass 1; the rendered clouds are written as they come (the bag is never held in memory).

Topics (stamps on a simulated clock: run time ``t`` is stamp ``t + CLOCK_OFFSET_S``):

- the sensor's topic (``/<sensor name>/points``): ``sensor_msgs/PointCloud2`` in the SENSOR
  frame (``frame_id`` of the profile), xyz float32, stamped at capture, received at capture +
  ``t_acq`` (+ any latency fault); a depth camera's cloud is organized (H, W), a laser
  scanner's returns are z = 0 points of its scan plane; dropped captures are missing;
- ``/tf_static``: the sensor extrinsic, ``parent_frame`` -> sensor frame;
- ``/person/pose``: ``geometry_msgs/PoseStamped``, the scripted person's true floor position and
  heading in the base frame, at every scheduled capture time;
- with ``with_robot``: ``/joint_states`` (positions, velocities of the simulated robot) at
  ``joint_state_rate_hz``.

The bag is written atomically and never replaces an existing one unless ``force``.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..bags.messages import BAG_FORMATS, BagFormat
from ..bags.writer import (
    BagItem,
    FrameTransform,
    WrittenBag,
    _check_target,
    check_compression,
    joint_state_message,
    pointcloud2_message,
    pose_stamped_message,
    tf_message,
    write_bag,
)
from ..config.pipeline import PipelineOverrides, ResolvedPipeline, resolve_pipeline
from ..config.scenario import human_heading, human_xy
from ..errors import InputError
from ..perception.pipeline import Perception, PerceptionResult
from ..robot.body import Capsules
from ..robot.workspace import Circle
from ..run.simulation import (
    RunResult,
    ScheduledSensor,
    nominal_workspace_circle,
    simulate,
)
from ..sensing.synthetic import RenderedSource, make_people
from .replay import base_frame

FloatArray = NDArray[np.float64]

#: Run time 0 is this stamp [s] (a simulated clock; stamps must be positive and exact in float64).
CLOCK_OFFSET_S = 100
_OFFSET_NS = CLOCK_OFFSET_S * 1_000_000_000
PERSON_TOPIC = "/person/pose"
JOINT_STATES_TOPIC = "/joint_states"
TF_STATIC_TOPIC = "/tf_static"


def cloud_topic(sensor_name: str) -> str:
    """The topic a sensor's clouds are recorded on: ``/<sensor name>/points``."""
    return f"/{sensor_name}/points"


class RecordingInterrupted(Exception):
    """The run was stopped before its end: nothing was written."""


def _ns(t_s: float) -> int:
    """Run time [s] -> stamp [ns] on the simulated clock."""
    return _OFFSET_NS + round(t_s * 1e9)


class _CloudTap(Perception):
    """The sensor's perception, keeping every cloud it is given (in the order given)."""

    def __init__(self, inner: Perception) -> None:
        super().__init__(
            inner.config, inner.base_T_sensor, inner.workspace, inner.position_uncertainty_m
        )
        self.clouds: list[NDArray[np.floating]] = []

    def process(
        self,
        cloud: NDArray[np.floating],
        robot_capsules: Capsules | None,
        candidates: NDArray[np.bool_] | None = None,
        captured_s: float | None = None,
    ) -> PerceptionResult:
        self.clouds.append(cloud)
        return super().process(cloud, robot_capsules, candidates, captured_s)


@dataclass(frozen=True)
class RecordedCapture:
    """One recorded cloud: run-time capture and arrival [s], what perception measured [m]."""

    captured_s: float
    delivered_s: float
    separation_m: float
    n_points: int


@dataclass
class RecordResult:
    """The written bag, the run it shows, the workspace circle, and each recorded capture."""

    bag: WrittenBag
    run: RunResult
    circle: Circle
    captures: list[RecordedCapture] = field(default_factory=list)
    topic: str = ""
    duration_s: float = 0.0


def _check_sensor(resolved: ResolvedPipeline) -> None:
    s = resolved.sensor
    if s.kind not in ("depth_camera", "laser_scanner"):
        raise InputError(
            f"sensor profile {s.name!r} is {s.kind}: it renders no clouds; record with a "
            "depth_camera or laser_scanner profile",
            field="sensor",
        )
    if s.extrinsic is None:
        raise InputError(
            f"sensor profile {s.name!r} has no [extrinsic]: a synthetic sensor needs its pose "
            "in the robot base frame",
            field="extrinsic",
        )


def _messages(
    resolved: ResolvedPipeline,
    run: RunResult,
    circle: Circle,
    fmt: BagFormat,
    *,
    with_robot: bool,
    start_s: float,
    decimation: int,
    joint_state_rate_hz: float,
    captures: list[RecordedCapture],
    progress: Callable[[int, int], None] | None,
) -> Iterator[BagItem]:
    """Pass 2 (module docstring): every message of the bag, in receive-time order."""
    cfg, sensor, script = resolved.config, resolved.sensor, resolved.scenario
    assert sensor.extrinsic is not None
    dt, period, t_acq = cfg.controller.dt_s, sensor.period_s, sensor.t_acq_s
    spec = script.human
    source = RenderedSource(resolved, make_people(script.people), circle, cfg.seed)
    tap = _CloudTap(source.perception)
    source.perception = tap
    schedule = ScheduledSensor(source, period, t_acq, script)
    n = resolved.robot.n
    q_all = np.column_stack([run.columns[f"q_{i + 1}"] for i in range(n)])
    qd_all = np.column_stack([run.columns[f"qd_{i + 1}"] for i in range(n)])
    names = resolved.robot.joint_names
    base = base_frame(resolved.robot)
    topic = cloud_topic(sensor.name)
    t_first = max(start_s, 0.0) - t_acq - 1e-9  # nothing stamped earlier is written
    js_every = max(1, round(1.0 / (joint_state_rate_hz * dt)))
    tf_static = FrameTransform(
        sensor.extrinsic.parent_frame, sensor.frame_id, sensor.extrinsic.matrix()
    )
    t0 = max(start_s, 0.0) - t_acq
    yield (
        TF_STATIC_TOPIC,
        "tf2_msgs/msg/TFMessage",
        _ns(t0),
        tf_message(fmt, [tf_static], stamp_ns=_ns(t0)),
    )
    pending: list[tuple[int, int, BagItem]] = []  # (receive ns, sequence, item)
    seq = 0
    j_pose = 0
    for k in range(run.cycles):
        t = k * dt
        for m in schedule.due(t, q_all[k]):
            cloud = tap.clouds.pop(0)
            if m.captured_s < t_first:
                continue
            if decimation > 1 and cloud.ndim == 3:
                cloud = cloud[::decimation, ::decimation]
            msg = pointcloud2_message(
                fmt, cloud, stamp_ns=_ns(m.captured_s), frame_id=sensor.frame_id, point_step=12
            )
            item = (topic, "sensor_msgs/msg/PointCloud2", _ns(m.delivered_s), msg)
            heapq.heappush(pending, (_ns(m.delivered_s), seq, item))
            seq += 1
            captures.append(
                RecordedCapture(
                    m.captured_s, m.delivered_s, m.separation_m, int(np.prod(cloud.shape[:-1]))
                )
            )
        while spec is not None and j_pose * period - t_acq <= t + 1e-12:
            t_cap = j_pose * period - t_acq
            j_pose += 1
            if t_cap < t_first:
                continue
            xy = human_xy(spec, max(t_cap, 0.0))
            h = human_heading(spec, max(t_cap, 0.0))
            pose = pose_stamped_message(
                fmt,
                stamp_ns=_ns(t_cap),
                frame_id=base,
                position=(float(xy[0]), float(xy[1]), 0.0),
                orientation_xyzw=(0.0, 0.0, math.sin(h / 2), math.cos(h / 2)),
            )
            heapq.heappush(
                pending,
                (
                    _ns(t_cap),
                    seq,
                    (PERSON_TOPIC, "geometry_msgs/msg/PoseStamped", _ns(t_cap), pose),
                ),
            )
            seq += 1
        if with_robot and k % js_every == 0 and t >= start_s - 1e-9:
            js = joint_state_message(
                fmt, stamp_ns=_ns(t), names=names, position=q_all[k], velocity=qd_all[k]
            )
            heapq.heappush(
                pending,
                (_ns(t), seq, (JOINT_STATES_TOPIC, "sensor_msgs/msg/JointState", _ns(t), js)),
            )
            seq += 1
        now = _ns(t)
        while pending and pending[0][0] <= now:
            yield heapq.heappop(pending)[2]
        if progress is not None and k % 1000 == 0:
            progress(k, run.cycles)
    while pending:
        yield heapq.heappop(pending)[2]
    if progress is not None:
        progress(run.cycles, run.cycles)


def record_script(
    script: str | Path,
    out: Path,
    fmt: BagFormat,
    sensor: str | Path | None = None,
    with_robot: bool = False,
    force: bool = False,
    pipeline: str | Path | None = None,
    *,
    duration_s: float | None = None,
    start_s: float = 0.0,
    decimation: int = 1,
    joint_state_rate_hz: float = 100.0,
    compression: str = "none",
    overrides: PipelineOverrides | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> RecordResult:
    """Render ``script`` with the pipeline's (or ``sensor``'s) synthetic sensor into a bag at ``out``.

    ``duration_s`` cuts the run short (default: the script's); only clouds and poses captured
    from ``start_s - t_acq`` on (so the first arrives at ``start_s``) and joint states from
    ``start_s`` on are written; ``decimation`` keeps every k-th row and column of a
    depth camera's cloud (smaller bags; then not the cloud simulate saw); ``compression``
    (``lz4`` / ``bz2`` for ROS 1, ``zstd`` for ROS 2) keeps the clouds exact. ``progress`` gets
    (phase, done, total) with phase ``"simulate"`` or ``"write"``.

    Raises:
        InputError: a bad script, pipeline or sensor profile (one that renders nothing), a bad
            option, or a target that exists (without ``force``) or cannot be written.
        RecordingInterrupted: ``should_stop`` became true; nothing was written.
    """
    if fmt not in BAG_FORMATS:
        raise InputError(
            f"unknown bag format {fmt!r}; expected one of {', '.join(BAG_FORMATS)}", field="format"
        )
    if decimation < 1:
        raise InputError(f"decimation must be >= 1, not {decimation}", field="decimation")
    if not (joint_state_rate_hz > 0 and math.isfinite(joint_state_rate_hz)):
        raise InputError(
            f"joint state rate must be > 0 Hz, not {joint_state_rate_hz}", field="joint_state_rate"
        )
    if duration_s is not None and not (duration_s > 0 and math.isfinite(duration_s)):
        raise InputError(f"duration must be > 0 s, not {duration_s}", field="duration")
    if not (start_s >= 0 and math.isfinite(start_s)):
        raise InputError(f"start must be >= 0 s, not {start_s}", field="start")
    out = Path(out)
    _check_target(out, fmt, force)  # fail before the run, not after it
    check_compression(out, fmt, compression)
    over = overrides or PipelineOverrides()
    extra: dict[str, Any] = {"scenario": str(script)}
    if sensor is not None:
        extra["sensor"] = str(sensor)
    resolved = resolve_pipeline(
        pipeline, PipelineOverrides({**over.values, **extra}, dict(over.sources))
    )
    _check_sensor(resolved)
    duration = duration_s if duration_s is not None else resolved.scenario.duration_s
    if start_s >= duration:
        raise InputError(
            f"start ({start_s:g} s) must be before the end of the run ({duration:g} s)",
            field="start",
        )

    nominal = simulate(resolved, with_person=False, circle=Circle((0.0, 0.0), 0.0))
    circle = nominal_workspace_circle(resolved, nominal)
    run = simulate(
        resolved,
        circle=circle,
        duration_s=duration,
        progress=(lambda d, t: progress("simulate", d, t)) if progress else None,
        should_stop=should_stop,
    )
    if not run.complete:
        raise RecordingInterrupted(
            f"interrupted at t = {run.cycles * resolved.config.controller.dt_s:.3f} s; {out} not written"
        )
    captures: list[RecordedCapture] = []
    items = _messages(
        resolved,
        run,
        circle,
        fmt,
        with_robot=with_robot,
        start_s=start_s,
        decimation=decimation,
        joint_state_rate_hz=joint_state_rate_hz,
        captures=captures,
        progress=(lambda d, t: progress("write", d, t)) if progress else None,
    )
    bag = write_bag(out, fmt, _stoppable(items, should_stop), force=force, compression=compression)
    dt = resolved.config.controller.dt_s
    return RecordResult(
        bag, run, circle, captures, cloud_topic(resolved.sensor.name), run.cycles * dt
    )


def _stoppable(
    items: Iterator[BagItem], should_stop: Callable[[], bool] | None
) -> Iterator[BagItem]:
    """``items``, raising :class:`RecordingInterrupted` (write_bag then removes its partial bag)."""
    for item in items:
        if should_stop is not None and should_stop():
            raise RecordingInterrupted("interrupted while writing; nothing was written")
        yield item


def bench_recording(resolved: ResolvedPipeline, path: Path, duration_s: float) -> RecordResult:
    """A full-resolution Kinect v2 recording of the pipeline's script for ``svcctl bench``.

    What a real Kinect v2 driver publishes: organized 512 x 424 clouds at 30 Hz (about 2.6 MB
    each), rendered with ``perception.render_decimated = false`` (every pixel, not the 1/k
    camera ``simulate`` renders by default), so the timed replay decodes and decimates full
    frames. ``record_script``'s two passes (module docstring) on that pipeline; the bag at
    ``path`` (``.bag``: ROS 1, else ROS 2 MCAP) is replaced if it exists.
    """
    full = resolve_pipeline(
        resolved.source,
        {
            "scenario": str(resolved.config.scenario),
            "sensor": "kinect-v2",
            "perception": {"render_decimated": False},
        },
    )
    _check_sensor(full)
    fmt: BagFormat = "ros1" if path.suffix == ".bag" else "ros2-mcap"
    nominal = simulate(full, with_person=False, circle=Circle((0.0, 0.0), 0.0))
    circle = nominal_workspace_circle(full, nominal)
    run = simulate(full, circle=circle, duration_s=duration_s)
    captures: list[RecordedCapture] = []
    items = _messages(
        full, run, circle, fmt, with_robot=False, start_s=0.0, decimation=1,
        joint_state_rate_hz=100.0, captures=captures, progress=None,
    )  # fmt: skip
    bag = write_bag(path, fmt, items, force=True)
    dt = full.config.controller.dt_s
    return RecordResult(bag, run, circle, captures, cloud_topic(full.sensor.name), run.cycles * dt)
