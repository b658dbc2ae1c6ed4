"""`svcctl record`: render a scripted approach with a synthetic sensor into a rosbag.

One pass: ``simulate`` runs the pipeline with the script (the nominal run first for the
workspace circle, as :func:`~svcctl.core.run.simulation.run_pipeline` does) and a
:class:`BagRecorder` observing it (:mod:`svcctl.core.run.observers`) writes every message as
the loop makes it, so the bag holds exactly the clouds ``simulate`` measured (each capture's
rendered cloud, with the person, robot and noise draw of that period); the bag is never held
in memory.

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
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..bags.messages import BAG_FORMATS, BagFormat
from ..bags.writer import (
    BagItem,
    BagWriter,
    FrameTransform,
    WrittenBag,
    _check_target,
    check_compression,
    joint_state_message,
    pointcloud2_message,
    pose_stamped_message,
    tf_message,
)
from ..config.pipeline import PipelineOverrides, ResolvedPipeline, resolve_pipeline
from ..config.scenario import human_heading, human_xy
from ..errors import InputError
from ..robot.workspace import Circle
from ..run.observers import Measurement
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


class BagRecorder:
    """A :class:`~svcctl.core.run.observers.RunObserver` writing the bag as the run goes.

    Each period (module docstring): the captures the run's sensor took (their clouds), the
    person's poses captured by now, with ``with_robot`` the joint state; every message is
    written once its receive time is reached (in receive-time order; the same time: in the
    order made). ``render``: the run's sensor renders nothing (nobody in the script: an ideal
    reading), so the recorder renders the clouds of its captures itself, on the run's schedule,
    with the robot where the run has it. :meth:`finish` writes what is left and moves the bag
    into place; without it (``with`` block left) nothing is written.
    """

    def __init__(
        self,
        bag: BagWriter,
        resolved: ResolvedPipeline,
        circle: Circle,
        *,
        with_robot: bool,
        start_s: float,
        decimation: int,
        joint_state_rate_hz: float,
    ) -> None:
        cfg, sensor, script = resolved.config, resolved.sensor, resolved.scenario
        assert sensor.extrinsic is not None
        self.bag, self.fmt = bag, bag.fmt
        self.dt, self.period, self.t_acq = cfg.controller.dt_s, sensor.period_s, sensor.t_acq_s
        self.spec = script.human
        self.render = (
            ScheduledSensor(
                RenderedSource(resolved, make_people(script.people), circle, cfg.seed),
                self.period, self.t_acq, script,
            )
            if not script.people
            else None
        )  # fmt: skip
        self.names = resolved.robot.joint_names
        self.base = base_frame(resolved.robot)
        self.topic, self.frame_id = cloud_topic(sensor.name), sensor.frame_id
        self.with_robot, self.start_s, self.decimation = with_robot, start_s, decimation
        self.t_first = max(start_s, 0.0) - self.t_acq - 1e-9  # nothing stamped earlier
        self.js_every = max(1, round(1.0 / (joint_state_rate_hz * self.dt)))
        self.captures: list[RecordedCapture] = []
        self.pending: list[tuple[int, int, BagItem]] = []  # (receive ns, sequence, item)
        self.seq = self.j_pose = 0
        tf_static = FrameTransform(
            sensor.extrinsic.parent_frame, sensor.frame_id, sensor.extrinsic.matrix()
        )
        t0 = _ns(max(start_s, 0.0) - self.t_acq)
        bag.write(TF_STATIC_TOPIC, "tf2_msgs/msg/TFMessage", t0,
                  tf_message(self.fmt, [tf_static], stamp_ns=t0))  # fmt: skip

    def _push(self, item: BagItem) -> None:
        heapq.heappush(self.pending, (item[2], self.seq, item))
        self.seq += 1

    def on_period(
        self, k: int, t: float, q: FloatArray, qd: FloatArray, captured: Sequence[Measurement]
    ) -> None:
        """:class:`~svcctl.core.run.observers.RunObserver`: period ``k``'s messages."""
        fmt = self.fmt
        for m in captured if self.render is None else self.render.due(t, q):
            cloud = m.cloud
            assert cloud is not None, "a rendering sensor's capture without its cloud"
            if m.captured_s < self.t_first:
                continue
            if self.decimation > 1 and cloud.ndim == 3:
                cloud = cloud[:: self.decimation, :: self.decimation]
            msg = pointcloud2_message(
                fmt, cloud, stamp_ns=_ns(m.captured_s), frame_id=self.frame_id, point_step=12
            )
            self._push((self.topic, "sensor_msgs/msg/PointCloud2", _ns(m.delivered_s), msg))
            self.captures.append(
                RecordedCapture(
                    m.captured_s, m.delivered_s, m.separation_m, int(np.prod(cloud.shape[:-1]))
                )
            )
        spec = self.spec
        while spec is not None and self.j_pose * self.period - self.t_acq <= t + 1e-12:
            t_cap = self.j_pose * self.period - self.t_acq
            self.j_pose += 1
            if t_cap < self.t_first:
                continue
            xy = human_xy(spec, max(t_cap, 0.0))
            h = human_heading(spec, max(t_cap, 0.0))
            pose = pose_stamped_message(
                fmt,
                stamp_ns=_ns(t_cap),
                frame_id=self.base,
                position=(float(xy[0]), float(xy[1]), 0.0),
                orientation_xyzw=(0.0, 0.0, math.sin(h / 2), math.cos(h / 2)),
            )
            self._push((PERSON_TOPIC, "geometry_msgs/msg/PoseStamped", _ns(t_cap), pose))
        if self.with_robot and k % self.js_every == 0 and t >= self.start_s - 1e-9:
            js = joint_state_message(
                fmt, stamp_ns=_ns(t), names=self.names, position=q, velocity=qd
            )
            self._push((JOINT_STATES_TOPIC, "sensor_msgs/msg/JointState", _ns(t), js))
        self._flush(_ns(t))

    def _flush(self, now_ns: float) -> None:
        while self.pending and self.pending[0][0] <= now_ns:
            self.bag.write(*heapq.heappop(self.pending)[2])

    def finish(self) -> WrittenBag:
        """The messages still in flight, then the bag moved into place."""
        self._flush(math.inf)
        return self.bag.commit()


def _record(
    resolved: ResolvedPipeline,
    out: Path,
    fmt: BagFormat,
    *,
    force: bool,
    compression: str = "none",
    duration_s: float,
    should_stop: Callable[[], bool] | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    **options: Any,
) -> RecordResult:
    """The nominal run (the workspace circle), then the run with the bag written as it goes
    (:class:`BagRecorder`; ``options``: its own)."""
    nominal = simulate(resolved, with_person=False, circle=Circle((0.0, 0.0), 0.0))
    circle = nominal_workspace_circle(resolved, nominal)
    dt = resolved.config.controller.dt_s
    with BagWriter(out, fmt, force=force, compression=compression) as bag:
        recorder = BagRecorder(bag, resolved, circle, **options)
        run = simulate(
            resolved, circle=circle, duration_s=duration_s, should_stop=should_stop,
            progress=(lambda d, t: progress("record", d, t)) if progress else None,
            observers=[recorder],
        )  # fmt: skip
        if not run.complete:
            raise RecordingInterrupted(
                f"interrupted at t = {run.cycles * dt:.3f} s; {out} not written"
            )
        written = recorder.finish()
    return RecordResult(
        written, run, circle, recorder.captures, cloud_topic(resolved.sensor.name), run.cycles * dt
    )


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
    (phase, done, total) with phase ``"record"`` (the run, its bag written as it goes).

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

    return _record(
        resolved, out, fmt, force=force, compression=compression, duration_s=duration,
        should_stop=should_stop, progress=progress, with_robot=with_robot, start_s=start_s,
        decimation=decimation, joint_state_rate_hz=joint_state_rate_hz,
    )  # fmt: skip


def bench_recording(resolved: ResolvedPipeline, path: Path, duration_s: float) -> RecordResult:
    """A full-resolution Kinect v2 recording of the pipeline's script for ``svcctl bench``.

    What a real Kinect v2 driver publishes: organized 512 x 424 clouds at 30 Hz (about 2.6 MB
    each), rendered with ``perception.render_decimated = false`` (every pixel, not the 1/k
    camera ``simulate`` renders by default), so the timed replay decodes and decimates full
    frames. ``record_script``'s one pass (module docstring) on that pipeline; the bag at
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
    return _record(
        full, path, fmt, force=True, duration_s=duration_s, with_robot=False, start_s=0.0,
        decimation=1, joint_state_rate_hz=100.0, progress=None,
    )  # fmt: skip
