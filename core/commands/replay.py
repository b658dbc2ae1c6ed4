"""`svcctl replay`: the simulated robot runs its task while recorded clouds feed the controller.

A replay is :func:`svcctl.core.run.simulation.simulate` with a :class:`BagStream` in place of the
synthetic sensor. Per recorded cloud (``sensor_msgs/PointCloud2`` or ``LaserScan``):

- clock: the capture time is the header stamp (the bag's receive time when the stamp is zero)
  relative to the first cloud of the topic, ``c_i = s_i - s_0``. The run's ``t = 0`` is when the
  first cloud arrives, so in run time a cloud is captured at ``t_cap = c_i - t_acq`` and used from
  ``t_cap + t_acq``, with ``t_acq`` the sensor profile's latency (this is simulate's schedule,
  whose first capture is ``t_acq`` before ``t = 0``);
- frame: the cloud goes to the robot base frame (the URDF's root link, ``panda_link0``, or the
  sensor extrinsic's ``parent_frame`` meaning the same) by ``/tf_static`` + ``/tf`` when they
  connect the cloud's frame to it (looked up at the cloud's stamp), else by the sensor profile's
  extrinsic when the profile describes that frame; any other frame is an input error naming
  the known frames. Frame ids with a leading slash are the same frames;
- order: a cloud captured before the last one used is skipped (counted, an event);
- perception: :class:`svcctl.core.perception.pipeline.Perception` with the simulated robot's
  current configuration for the self-filter, configured as the synthetic sensor's
  (:func:`perception_config`). Its first step, decimation of an organized cloud, happens in
  the decoding: only every k-th row and column is decoded (:func:`decode_stride`), and
  perception runs at decimation 1 on those points (the same points, the same result).

The bag is streamed: clouds are read one at a time when the run reaches their capture time;
the run's length comes from the bags' indexes and the topic's last clouds (:func:`cloud_span`).
Gaps age the last measurement at v_h like any silent sensor, so the robot brakes.
"""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..bags.failures import bag_error
from ..bags.messages import CLOUD_TYPES, JOINTSTATE, normalise_frame, stamp_seconds
from ..bags.reader import BagSet, CloudFrame, open_bags
from ..bags.tf import TfTree
from ..config.pipeline import PipelineOverrides, ResolvedPipeline, resolve_pipeline
from ..config.scenario import ApproachScript
from ..config.sensor_profile import SensorProfile
from ..errors import BagError, InputError
from ..perception.background import (
    BackgroundCheck,
    BackgroundReference,
    element_ranges,
    load_reference,
)
from ..perception.persistence import (
    Persistence,
    invert_planar,
    move_ellipse,
    planar,
    with_held,
)
from ..perception.pipeline import Perception, PerceptionConfig, PerceptionResult
from ..robot.body import RobotBody
from ..robot.profile import RobotProfile
from ..robot.workspace import Circle
from ..run.measured import ReplayedCapture
from ..run.observers import Measurement
from ..run.simulation import Event, RunResult, StreamTail, nominal_reference, simulate
from ..sensing.synthetic import (
    as_recording,
    perception_settings,
    person_regions,
    unobserved_near_m,
)

FloatArray = NDArray[np.float64]

#: Times are rounded to this many decimals of a second (the 1 ns resolution of ROS stamps).
STAMP_DECIMALS = 9
#: The longest replay simulated [s] (the run is stored at the controller rate).
MAX_REPLAY_S = 3600.0
#: At most this many out-of-order events are listed (the count is always complete).
MAX_ORDER_EVENTS = 50


@cache
def _urdf_root(urdf: str) -> str:
    tree = ET.parse(urdf)
    links = [link.get("name", "") for link in tree.getroot().iter("link")]
    children = {c.get("link", "") for c in tree.getroot().iter("child")}
    roots = [name for name in links if name not in children]
    return roots[0] if roots else (links[0] if links else "base_link")


def base_frame(robot: RobotProfile) -> str:
    """The robot base frame: the root link of the robot's URDF (``panda_link0``)."""
    return _urdf_root(str(robot.collision_urdf_path()))


def perception_config(
    resolved: ResolvedPipeline,
    cloud_shape: tuple[int, ...] | None = None,
    scan_range_max_m: float | None = None,
) -> PerceptionConfig:
    """The perception settings of the pipeline's sensor, as the synthetic sensor uses them.

    Decimation (depth cameras): an organized cloud of ``cloud_shape`` (H, W, 3) is decimated by
    the pipeline's k unless it is no wider than the profile's ``width_px / k``: then it was
    already decimated at the source (``simulate`` renders only the pixels perception keeps,
    and ``record`` writes those) and is used as it is.

    Range: a recorded LaserScan vouches for free space only up to its own ``range_max``
    (``scan_range_max_m``, :attr:`CloudFrame.scan_range_max_m`): the range limit is the smaller
    of that and the profile's, so a no-return beam (the point just beyond the scan's
    ``range_max``) is never a return and observes no more than the scanner said.

    Raises:
        InputError: an ``ideal`` sensor profile (it has no points to process).
    """
    sensor = resolved.sensor
    spec = sensor.camera or sensor.scanner
    if spec is None:
        raise InputError(
            f"sensor profile {sensor.name!r} is {sensor.kind}: a replay needs a depth_camera or "
            "laser_scanner profile (its range limits, rate and t_acq)",
            field="sensor",
        )
    cfg = perception_settings(resolved, sensor, cloud_decimation(resolved, cloud_shape or ()))
    if scan_range_max_m is not None and cfg.range_min_m < scan_range_max_m < cfg.range_max_m:
        cfg = cfg.model_copy(update={"range_max_m": scan_range_max_m})
    return cfg


def cloud_decimation(resolved: ResolvedPipeline, cloud_shape: tuple[int, ...]) -> int:
    """The k perception decimates a cloud of ``cloud_shape`` by (:func:`perception_config`).

    The pipeline's ``perception.decimation`` for an organized cloud (H, W, 3) of a depth camera
    wider than the profile's ``width_px / k``; else 1.
    """
    camera = resolved.sensor.camera
    if camera is None or len(cloud_shape) != 3:
        return 1
    k = resolved.config.perception.decimation
    return 1 if cloud_shape[1] * k <= camera.width_px else k


def decode_stride(resolved: ResolvedPipeline) -> Callable[[int, int], int]:
    """``stride(height, width)``: decode an organized cloud at the decimation perception applies.

    Perception's first step keeps every k-th row and column (:func:`cloud_decimation`), so
    :meth:`BagSet.iter_clouds` decodes only those pixels; the :class:`BagStream` then runs
    perception at decimation 1 on them (the same points, so the same result).
    """

    def stride(height: int, width: int) -> int:
        return cloud_decimation(resolved, (height, width, 3))

    return stride


class FramePlacer:
    """``base_T_frame`` (4, 4) for a cloud's frame: identity, tf, or the sensor's extrinsic.

    ``base_frames``: the robot base frame and its aliases (the extrinsic's ``parent_frame``).
    """

    def __init__(
        self, tf: TfTree, robot: RobotProfile, sensor: SensorProfile, source: str, topic: str
    ) -> None:
        self.tf = tf
        self.sensor = sensor
        self.root = base_frame(robot)
        ext = sensor.extrinsic
        self.base_frames = [self.root]
        if ext is not None and normalise_frame(ext.parent_frame) != self.root:
            self.base_frames.append(normalise_frame(ext.parent_frame))
        self.source, self.topic = source, topic
        self.how: dict[str, str] = {}

    def known_frames(self) -> list[str]:
        names = set(self.tf.frames()) | set(self.base_frames)
        if self.sensor.extrinsic is not None:
            names.add(normalise_frame(self.sensor.frame_id))
        return sorted(names)

    def place(self, frame_id: str, t_s: float) -> FloatArray:
        """``base_T_frame`` at absolute time ``t_s`` [s] (the cloud's stamp).

        Raises:
            BagError: a frame neither tf nor the sensor profile connects to the base frame.
        """
        frame = normalise_frame(frame_id)
        if frame in self.base_frames:
            self.how.setdefault(frame, "base frame")
            return np.eye(4)
        tf_frames = set(self.tf.frames())
        if frame in tf_frames:
            failures: list[str] = []
            for base in self.base_frames:
                if base not in tf_frames:
                    continue
                try:
                    T = self.tf.lookup(base, frame, t_s)
                except BagError as exc:
                    failures.append(exc.problems[0].message.split(" (known frames")[0])
                    continue
                self.how.setdefault(frame, "tf")
                return T
            why = failures[-1] if failures else f"the tf tree has no frame {self.root!r}"
        else:
            why = "it is not in the tf tree" if tf_frames else "the bag has no /tf or /tf_static"
        ext = self.sensor.extrinsic
        if ext is not None and frame == normalise_frame(self.sensor.frame_id):
            self.how.setdefault(frame, "sensor extrinsic")
            T_ext: FloatArray = ext.matrix()
            return T_ext
        profile = (
            f"the sensor profile {self.sensor.name!r} places frame {self.sensor.frame_id!r}"
            if ext is not None
            else f"the sensor profile {self.sensor.name!r} has no extrinsic"
        )
        raise bag_error(
            self.source,
            f"topic {self.topic}: cloud frame {frame_id!r} cannot be placed in the robot base "
            f"frame {self.root!r}: {why}, and {profile} (known frames: "
            f"{', '.join(repr(f) for f in self.known_frames())})",
        )


def clock_value(stamp_s: float, bag_time_s: float) -> float:
    """A message's capture clock [s]: its header stamp, or its bag time when the stamp is zero."""
    return stamp_s if stamp_s > 0.0 else bag_time_s


@dataclass
class CaptureClock:
    """Run time of recorded messages: ``t = round(value - origin, 9) - t_acq`` [s]."""

    origin_s: float
    t_acq_s: float

    def run_time(self, value_s: float) -> float:
        return round(value_s - self.origin_s, STAMP_DECIMALS) - self.t_acq_s


@dataclass
class StreamStats:
    """What a :class:`BagStream` saw: clouds used and skipped, frames, events."""

    used: int = 0
    out_of_order: int = 0
    zero_stamps: int = 0
    view_changed: int = 0
    first_view_changed_s: float | None = None
    held_people: int = 0  # persistence: held people summed over the clouds used
    captures: list[ReplayedCapture] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)


def recorded_joint_states(
    bags: BagSet, resolved: ResolvedPipeline
) -> tuple[tuple[FloatArray, FloatArray] | None, str]:
    """The recorded robot for the self-filter: (clock values (M,) [s], q (M, n) [rad]) sorted by
    time, or None, and a sentence saying which. The clouds hold the robot that was recorded,
    so that is the one whose returns are removed (issue 22: ``detect``; replays too)."""
    topics = [t.name for t in bags.topics() if JOINTSTATE in t.msgtypes]
    if len(topics) != 1:
        why = "no JointState topic" if not topics else f"several JointState topics ({topics})"
        return None, f"none: {why}; the robot, if in view, counts as a person"
    names = resolved.robot.joint_names
    ts: list[float] = []
    qs: list[FloatArray] = []
    for f in bags.iter_joint_states(topics[0]):
        if all(n in f.names for n in names):
            ts.append(clock_value(f.stamp_s, f.bag_time_s))
            qs.append(f.position[[f.names.index(n) for n in names]])
    if not ts:
        return None, f"none: {topics[0]} does not name the robot's joints"
    order = np.argsort(ts, kind="stable")
    return (
        (np.asarray(ts)[order], np.asarray(qs)[order]),
        f"the robot at its latest joint state of {topics[0]}",
    )


#: Called with (capture time [s], the points perception clustered (base frame [m]), its
#: result) for every cloud a replay measured: how ``--mcap`` gets the replay's frames.
FrameSink = Callable[[float, FloatArray, PerceptionResult], None]


class BagStream:
    """A :class:`~svcctl.core.run.simulation.MeasurementStream` over a bag topic's clouds.

    ``frames`` is consumed lazily; ``first`` (already read from it) sets the clock's origin.
    Perception runs when a cloud's capture time is reached, with the robot at ``q`` then;
    ``frame_sink`` (optional) is given each measured frame.
    """

    def __init__(
        self,
        frames: Iterator[CloudFrame],
        *,
        placer: FramePlacer,
        resolved: ResolvedPipeline,
        circle: Circle,
        body: RobotBody,
        z_d_m: float,
        t_acq_s: float,
        clock: CaptureClock,
        reference: BackgroundReference | None = None,
        frame_sink: FrameSink | None = None,
        recorded: tuple[FloatArray, FloatArray] | None = None,
        rate: MeasuredRate | None = None,
    ) -> None:
        self._frames = frames
        self.rate = rate
        self.frame_sink = frame_sink
        self.recorded = recorded
        self.reference = reference
        self._hold = (
            Persistence(reference, resolved.config.controller.v_h_m_s)
            if reference is not None and reference.doc.kind == "scan"
            else None
        )
        self._view_changed = False
        self._next: CloudFrame | None = None
        self._next_value = self._next_cap = math.inf  # _next's clock value and capture [s]
        self.placer, self.resolved, self.circle, self.body = placer, resolved, circle, body
        self.z_d, self.t_acq, self.clock = z_d_m, t_acq_s, clock
        self._perception: dict[tuple[bytes, tuple[int, ...], int, float | None], Perception] = {}
        self._last_capture = -math.inf
        self.stats = StreamStats()

    def _perception_for(self, T: FloatArray, f: CloudFrame) -> Perception:
        """Perception for the frame's placement and cloud size; decimation 1 for a cloud
        already decoded at a stride (its perception decimation: :func:`decode_stride`)."""
        shape = f.points.shape
        key = (T.tobytes(), shape if len(shape) == 3 else (), f.stride, f.scan_range_max_m)
        p = self._perception.get(key)
        if p is None:
            config = perception_config(self.resolved, shape, f.scan_range_max_m)
            if f.stride > 1:
                config = config.model_copy(update={"decimation": 1})
            p = self._perception[key] = Perception(config, T, self.circle, self.z_d)
        return p

    def finish(self) -> StreamTail:
        """What the run adds after its loop: the clouds out of order (events), a topic slower
        than its profile and clouds whose view changed (assumption texts)."""
        stats = self.stats
        notes = [self.rate.assumption] if self.rate and self.rate.assumption else []
        if stats.view_changed:
            notes.append(
                f"the sensor's view changed in {stats.view_changed} of "
                f"{stats.used + stats.view_changed} clouds (first captured at "
                f"{stats.first_view_changed_s:.3f} s): returns beyond or missing from the "
                "background reference (sensor moved or covered?); those clouds were no "
                "measurement"
            )
        return StreamTail(list(stats.events), notes)

    def _peek(self) -> CloudFrame | None:
        """The next recorded cloud, read (one of look-ahead) but not yet returned; None: no more."""
        if self._next is None:
            self._next = next(self._frames, None)
            if self._next is not None:
                self._next_value = clock_value(self._next.stamp_s, self._next.bag_time_s)
                self._next_cap = self.clock.run_time(self._next_value)
        return self._next

    def next_due_s(self) -> float:
        """The next cloud's capture time [s] (inf: no more): until then :meth:`due` returns
        nothing and does nothing, so the loop's compiled periods run without asking it
        (:class:`~svcctl.core.run.simulation.TimedStream`)."""
        return self._next_cap if self._peek() is not None else math.inf

    def due(self, t_s: float, q: FloatArray) -> list[Measurement]:
        """Every recorded cloud captured by ``t_s`` not yet returned, measured with the robot at q."""
        out: list[Measurement] = []
        while True:
            f = self._peek()
            if f is None or self._next_cap > t_s + 1e-12:
                return out
            value, t_cap = self._next_value, self._next_cap
            self._next = None
            if f.stamp_s <= 0.0:
                self.stats.zero_stamps += 1
            if t_cap < self._last_capture:
                self.stats.out_of_order += 1
                if self.stats.out_of_order <= MAX_ORDER_EVENTS:
                    self.stats.events.append(
                        Event(
                            t_s,
                            "message_out_of_order",
                            {
                                "captured_s": round(t_cap, 6),
                                "last_used_captured_s": round(self._last_capture, 6),
                            },
                        )
                    )
                continue
            self._last_capture = t_cap
            T = self.placer.place(f.frame_id, value)
            candidates = None
            check: BackgroundCheck | None = None
            if self.reference is not None:
                check = self.reference.check(f)
                if self._view(check, t_s, t_cap):
                    continue  # no measurement: the estimate ages, the robot brakes
                candidates = check.candidates
            perception = self._perception_for(T, f)
            result = perception.process(
                f.points, self.body.capsules(self._q_seen(value, q)), candidates, t_cap
            )
            if self._hold is not None and check is not None and planar(T):
                result = self._with_held(result, perception, f, check, T, value)
            if self.frame_sink is not None:
                self.frame_sink(t_cap, perception.last_points, result)
            self.stats.used += 1
            self.stats.captures.append(
                ReplayedCapture(
                    t_cap,
                    result.separation_m,
                    f.frame_id,
                    f.n_recorded,
                    len(result.people),
                    result.from_person,
                )
            )
            out.append(
                Measurement(
                    result.separation_m,
                    t_cap,
                    t_cap + self.t_acq,
                    self._extra(result, perception, t_cap, f.frame_id),
                )
            )

    def _with_held(
        self,
        result: PerceptionResult,
        perception: Perception,
        f: CloudFrame,
        check: BackgroundCheck,
        T: FloatArray,
        value_s: float,
    ) -> PerceptionResult:
        """Persistence (:mod:`svcctl.core.perception.persistence`) in the scan's plane: the
        people who walked into the static band and may still be there join the frame's people
        (their reach discs moved into the base frame), and its separation."""
        assert self._hold is not None
        to_scan = invert_planar(T)
        held = self._hold.step(
            value_s, element_ranges(f), check,
            [move_ellipse(p.ellipse, to_scan) for p in result.people],
        )  # fmt: skip
        self.stats.held_people += len(held)
        margin = perception.position_uncertainty_m + perception.config.limb_reach_m
        return with_held(result, [move_ellipse(h.ellipse, T) for h in held], self.circle, margin)

    def _q_seen(self, value_s: float, q: FloatArray) -> FloatArray:
        """The robot in the frame taken at clock value ``value_s``: the latest recorded joint
        state by then when the bag has them (the robot the sensor saw), else the replay's own."""
        if self.recorded is None:
            return q
        ts, qs = self.recorded
        k = int(np.searchsorted(ts, value_s, side="right")) - 1
        seen: FloatArray = qs[max(k, 0)]
        return seen

    def _view(self, check: BackgroundCheck, t_s: float, t_cap: float) -> bool:
        """Track the background check's verdict; True: the view changed, drop the frame.

        Events on each change only (``view_changed`` with the counts, ``view_restored``)."""
        if check.view_changed:
            self.stats.view_changed += 1
            if self.stats.first_view_changed_s is None:
                self.stats.first_view_changed_s = t_cap
            if not self._view_changed:
                self.stats.events.append(
                    Event(t_s, "view_changed", {"captured_s": round(t_cap, 6), **check.summary()})
                )
        elif self._view_changed:
            self.stats.events.append(Event(t_s, "view_restored", {"captured_s": round(t_cap, 6)}))
        self._view_changed = check.view_changed
        return check.view_changed

    def _extra(
        self, result: PerceptionResult, perception: Perception, t_cap: float, frame_id: str
    ) -> dict[str, Any]:
        """The measurement's details; ``adaptive-links`` also gets the people's ellipses."""
        extra: dict[str, Any] = {
            "people": len(result.people),
            "frame_id": frame_id,
            "from_person": result.from_person,
        }
        ctrl = self.resolved.config.controller
        if ctrl.mode == "adaptive-links":
            near = unobserved_near_m(self.resolved, self.resolved.sensor)
            extra["regions"] = person_regions(
                result, t_cap, perception, ctrl.clear_distance_m, near
            )
        return extra


@dataclass(frozen=True)
class CloudSpan:
    """A topic's clouds at a glance: count, clock origin [s], last capture relative to it [s]."""

    topic: str
    count: int
    origin_s: float
    span_s: float


def cloud_span(bags: BagSet, topic: str | None) -> tuple[CloudSpan, CloudFrame]:
    """The clouds' count and time span, from the bags' indexes and the topic's last clouds.

    ``count`` is the indexes' message count of the topic. ``span_s``, the run length the clouds
    need, is the longer of (a) the last capture ``c_i`` (header-stamp clock, the stream's) of
    the clouds received in the topic's last 0.25 s (:meth:`BagSet.last_messages`) and (b) the
    topic's receive-time span, last receipt minus the first cloud's. They agree when the
    stamps follow the bag clock at a constant latency; when they differ (jittering latency,
    a stamp clock other than the bag's) the longer one is kept, so the run does not end
    before the last cloud arrives on either clock; a longer run only ages the last
    measurement (the robot brakes), it never drops a cloud. Not covered: a cloud stamped later
    than every cloud of that last window by more than (b) (clouds out of order by more than
    the window); it is then not reached (``clouds_used`` + ``out_of_order_skipped`` <
    ``clouds`` in the report shows it).

    Returns the span and the first cloud (decoded), whose frame the caller checks early.

    Raises:
        BagError: no such topic, no cloud topic, or a topic without messages.
    """
    first = next(bags.iter_clouds(topic), None)
    if first is None:
        name = topic or "?"
        raise bag_error(bags.source, f"topic {name} has no messages")
    origin = clock_value(first.stamp_s, first.bag_time_s)
    count = next(t.count for t in bags.topics() if t.name == first.topic)
    tail = bags.last_messages(first.topic, CLOUD_TYPES)
    last = 0.0
    for m in tail:
        value = clock_value(stamp_seconds(m.msg.header.stamp), m.bag_time_s)
        last = max(last, round(value - origin, STAMP_DECIMALS))
    received = max((m.t_ns for m in tail), default=0)
    last = max(last, round(received * 1e-9 - first.bag_time_s, STAMP_DECIMALS))
    return CloudSpan(first.topic, max(count, len(tail)), origin, last), first


#: A recording is slower than its profile when its measured rate is below this share of it.
RATE_SHARE_MIN = 0.9


@dataclass(frozen=True)
class MeasuredRate:
    """A topic's measured rate [Hz] (None: fewer than 2 clouds or no span), the period the
    staleness check uses [s] (None: the profile's), and the broken assumption, if any."""

    measured_hz: float | None
    period_s: float | None
    assumption: str | None


def measured_rate(span: CloudSpan, sensor: SensorProfile) -> MeasuredRate:
    """The recording's rate ``(count - 1) / span`` against the sensor profile's ``rate_hz``.

    Slower than ``RATE_SHARE_MIN`` of the profile's rate: one assumption violation naming both,
    and the staleness check runs at the measured period (not one stale/fresh event pair per
    cloud)."""
    if span.count < 2 or span.span_s <= 0.0:
        return MeasuredRate(None, None, None)
    hz = (span.count - 1) / span.span_s
    if hz >= RATE_SHARE_MIN * sensor.rate_hz:
        return MeasuredRate(hz, None, None)
    return MeasuredRate(
        hz,
        1.0 / hz,
        f"topic {span.topic} runs at {hz:.2f} Hz ({span.count} clouds over {span.span_s:.2f} s), "
        f"slower than the {sensor.rate_hz:g} Hz of sensor profile {sensor.name!r}",
    )


def topic_stream(
    bags: BagSet,
    span: CloudSpan,
    placer: FramePlacer,
    resolved: ResolvedPipeline,
    circle: Circle,
    *,
    stride: Callable[[int, int], int] | None = None,
    **options: Any,
) -> BagStream:
    """The :class:`BagStream` of ``span``'s topic on the replay's clock (t = 0 when its first
    cloud arrives), with the pipeline's sensor (Z_d, t_acq) and the topic's measured rate;
    ``stride``: decode organized clouds at it (:func:`decode_stride`); ``options``:
    BagStream's others."""
    t_acq = resolved.sensor.t_acq_s
    return BagStream(
        bags.iter_clouds(span.topic, stride=stride),
        placer=placer,
        resolved=resolved,
        circle=circle,
        body=RobotBody(resolved.robot),
        z_d_m=resolved.sensor.position_uncertainty_m,
        t_acq_s=t_acq,
        clock=CaptureClock(span.origin_s, t_acq),
        rate=measured_rate(span, resolved.sensor),
        **options,
    )


class ReplayOutcome(NamedTuple):
    """A replay's report document, its run, what the bag stream saw, and the pipeline."""

    report: dict[str, Any]
    run: RunResult
    stats: StreamStats
    resolved: ResolvedPipeline


def replay_bags(
    paths: Sequence[Path],
    topic: str | None = None,
    pipeline: str | Path | None = None,
    *,
    sensor: str | Path | None = None,
    overrides: dict[str, Any] | PipelineOverrides | None = None,
    reference: str | Path | BackgroundReference | None = None,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    frame_sink: FrameSink | None = None,
) -> ReplayOutcome:
    """Replay the clouds of ``topic`` (the only cloud topic if None) through the pipeline.

    The pipeline's robot runs its task at the controller rate from the first cloud's arrival to
    the last one's; the workspace circle and nominal task time come from a nominal run of the
    pipeline (nobody around), as in ``simulate``. The report is simulate's, with
    ``separation_true_m`` empty, plus a ``replay`` section; write it with
    :func:`svcctl.core.report.writer.write_report` and the outcome's ``resolved``. ``overrides`` are
    pipeline overrides as for :func:`~svcctl.core.config.pipeline.resolve_pipeline` (``sensor`` wins).

    ``reference``: a background reference (:mod:`svcctl.core.perception.background`, or its
    file): static returns are removed before perception, and a frame whose view changed is no
    measurement (event ``view_changed``; the robot brakes as for a silent sensor; listed in
    ``assumption_violations``). Rates: a recording slower than the sensor profile's rate
    (measured as ``(clouds - 1) / span``) is one assumption violation naming both rates, and
    the ``sensor_stale`` threshold follows the measured period (the estimate ages at v_h
    between frames either way).
    ``frame_sink``: given every measured frame (:data:`FrameSink`), e.g. to write it to MCAP.

    Raises:
        InputError: a bad pipeline or sensor profile, a bag that cannot be read, no such
            topic, no clouds, or a cloud frame that cannot be placed in the base frame.
    """
    from ..report.writer import MeasuredRun, build_report

    resolved = resolve_pipeline(pipeline, overrides_with_sensor(overrides, sensor))
    given = sensor_given(sensor, overrides)
    if given:
        perception_config(resolved)  # an ideal sensor fails here, before the bag is read
    if reference is not None and not isinstance(reference, BackgroundReference):
        reference = load_reference(reference)
    with open_bags(list(paths)) as bags:
        span, first = cloud_span(bags, topic)
        resolved, sensor_choice = match_sensor(
            resolved, first.frame_id, given=given, source=bags.source,
            topic=span.topic, pipeline=pipeline, overrides=overrides,
        )  # fmt: skip
        resolved = as_recording(resolved)  # real people: C from ISO 13855 unless set
        perception_config(resolved)
        dt = resolved.config.controller.dt_s
        if span.span_s > MAX_REPLAY_S:
            raise bag_error(
                bags.source,
                f"topic {span.topic}: the clouds span {span.span_s:.1f} s, longer than the "
                f"{MAX_REPLAY_S:.0f} s a replay simulates; replay the bags one at a time",
            )
        placer = FramePlacer(
            bags.tf_tree(), resolved.robot, resolved.sensor, bags.source, span.topic
        )
        placer.place(first.frame_id, clock_value(first.stamp_s, first.bag_time_s))  # fail early
        nominal, circle = nominal_reference(resolved)
        nominal_time = nominal.task_time_s
        recorded, self_filter = recorded_joint_states(bags, resolved)
        if recorded is None:  # the clouds' robot is unknown: filter the replay's own
            self_filter = "the replay's simulated robot (" + self_filter.split(";")[0] + ")"
        stream = topic_stream(
            bags, span, placer, resolved, circle, stride=decode_stride(resolved),
            reference=reference, frame_sink=frame_sink, recorded=recorded,
        )  # fmt: skip
        assert stream.rate is not None
        duration = span.span_s + dt
        script = ApproachScript(name=f"replay of {bags.source}", duration_s=duration)
        run = simulate(
            dataclasses.replace(resolved, scenario=script),
            with_person=False,
            circle=circle,
            stream=stream,
            duration_s=duration,
            progress=progress,
            should_stop=should_stop,
            sensor_period_s=stream.rate.period_s,
        )
        source = bags.source
    stats = stream.stats
    section = {
        "bags": [str(p) for p in paths],
        "source": source,
        "topic": span.topic,
        "sensor": resolved.sensor.name,
        "sensor_choice": sensor_choice,
        "judged_against": (
            "the measured separation (no ground truth in a recording): the robot must be "
            "able to stop before a person at v_h from where the sensor saw them reaches the "
            "workspace circle"
        ),
        "clouds": span.count,
        "clouds_used": stats.used,
        "out_of_order_skipped": stats.out_of_order,
        "zero_stamps": stats.zero_stamps,
        "span_s": span.span_s,
        "frames": dict(placer.how),
        "base_frame": placer.root,
        "self_filter": self_filter,
        "clock": "t = 0 when the first cloud arrives (its capture + t_acq)",
        "rate": {
            "profile_hz": resolved.sensor.rate_hz,
            "measured_hz": stream.rate.measured_hz,
            "how": "(clouds - 1) / span",
        },
        "reference": None
        if reference is None
        else {
            "file": reference.path,
            "frame_id": reference.doc.frame_id,
            "learned": reference.doc.learned,
            "view_changed_clouds": stats.view_changed,
            "held_people": stats.held_people,
        },
    }
    measured = MeasuredRun(stats.captures, stats.out_of_order, "replay", section)
    report = build_report(resolved, run, nominal_time, measured)
    return ReplayOutcome(report, run, stats, resolved)


def sensor_given(
    sensor: str | Path | None, overrides: dict[str, Any] | PipelineOverrides | None
) -> bool:
    """Whether the user named the sensor profile (``--sensor``, ``--set sensor=...``)."""
    values = overrides.values if isinstance(overrides, PipelineOverrides) else overrides or {}
    return sensor is not None or "sensor" in values


def bundled_sensor_frames() -> dict[str, str]:
    """``{frame_id: profile name}`` of the bundled sensor profiles that produce clouds."""
    from ..config.sensor_profile import load_sensor_profile
    from ..files.loading import bundled_names

    out: dict[str, str] = {}
    for name in bundled_names("svcctl.profiles"):
        try:
            prof = load_sensor_profile(name)
        except InputError:
            continue  # a robot profile, not a sensor
        if prof.kind != "ideal":
            out.setdefault(normalise_frame(prof.frame_id), prof.name)
    return out


def match_sensor(
    resolved: ResolvedPipeline,
    frame_id: str,
    *,
    given: bool,
    source: str,
    topic: str,
    pipeline: str | Path | None,
    overrides: dict[str, Any] | PipelineOverrides | None,
) -> tuple[ResolvedPipeline, str]:
    """The sensor profile a replay uses for clouds in ``frame_id``, and why (one sentence).

    ``--sensor`` wins. Otherwise the pipeline's profile is used when its ``frame_id`` is the
    clouds' frame (or the clouds are already in the robot base frame, which names no sensor);
    else the bundled profile whose ``frame_id`` is the clouds' frame; else it is an input
    error asking for ``--sensor``: the rate, t_acq, range and Z_d of the wrong sensor would
    judge the recording against numbers that are not its own.

    Raises:
        BagError: no profile describes the clouds' frame.
    """
    frame = normalise_frame(frame_id)
    prof = resolved.sensor
    if given:
        if frame != normalise_frame(prof.frame_id):
            return resolved, (
                f"{prof.name} (given with --sensor; it describes frame {prof.frame_id!r}, the "
                f"clouds are in {frame_id!r})"
            )
        return resolved, f"{prof.name} (given with --sensor)"
    root = base_frame(resolved.robot)
    bases = {root} | ({normalise_frame(prof.extrinsic.parent_frame)} if prof.extrinsic else set())
    if frame == normalise_frame(prof.frame_id):
        return resolved, f"{prof.name} (the pipeline's; its frame {prof.frame_id!r} is the clouds')"
    if frame in bases:
        return resolved, (
            f"{prof.name} (the pipeline's; the clouds are in the robot base frame {frame!r}, "
            "which names no sensor)"
        )
    match = bundled_sensor_frames().get(frame)
    if match is not None:
        again = resolve_pipeline(pipeline, overrides_with_sensor(overrides, match))
        return again, (
            f"{match} (picked: its frame_id {frame!r} is the clouds' frame; the pipeline's "
            f"{prof.name!r} expects {prof.frame_id!r})"
        )
    raise bag_error(
        source,
        f"topic {topic}: the clouds are in frame {frame_id!r}, the sensor profile "
        f"{prof.name!r} describes frame {prof.frame_id!r}, and no bundled sensor profile has "
        "it: "
        "give the recording's sensor profile with --sensor (its rate, t_acq, range and Z_d "
        "are what the replay is judged with)",
    )


def overrides_with_sensor(
    overrides: dict[str, Any] | PipelineOverrides | None, sensor: str | Path | None
) -> PipelineOverrides:
    """``overrides`` as :class:`PipelineOverrides`, with ``sensor`` (when given) winning."""
    out = (
        overrides
        if isinstance(overrides, PipelineOverrides)
        else PipelineOverrides(dict(overrides or {}), {})
    )
    if sensor is not None:
        out = PipelineOverrides({**out.values, "sensor": str(sensor)}, dict(out.sources))
    return out


def bench_replay(resolved: ResolvedPipeline, path: Path) -> RunResult:
    """Replay a Kinect v2 recording (from :func:`svcctl.core.commands.record.bench_recording`)."""
    return replay_bags([path], pipeline=resolved.source, sensor="kinect-v2").run
