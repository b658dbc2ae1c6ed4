"""A run as an MCAP file that Foxglove opens as it is (``--mcap PATH``).

ROS 2 messages (``ros2msg`` schemas, CDR), written with the ``mcap`` package; the messages are
built and serialised with rosbags' ROS 2 Humble typestore, the one svcctl's bags use:

- ``/robot_description`` (``std_msgs/String``, once): the robot's URDF, ``package://`` mesh
  references made ``file://`` paths so Foxglove finds the meshes on this machine;
- ``/tf`` (``tf2_msgs/TFMessage``): every link of the robot in the base frame;
- ``/joint_states`` (``sensor_msgs/JointState``): q [rad] and qd [rad/s];
- ``/svcctl/markers`` (``visualization_msgs/MarkerArray``): the workspace circle and, in
  synthetic runs, every scripted person's true body (the cylinder human as its elliptic
  cylinder, the URDF human as one cylinder per posed capsule) and nominal footprint ellipse;
- at each capture of a depth camera or laser scanner: ``/svcctl/person_points``
  (``sensor_msgs/PointCloud2``, base frame: the points perception clustered, after crop, floor
  and self-filter, evenly thinned to at most 1500 for display) and ``/svcctl/ellipses``
  (``MarkerArray``: every fitted ellipse). Synthetic runs render their frames again, from the
  same seed, exactly as the run saw them; a replay keeps the frames it measured (the
  recorded clouds as perception clustered them);
- ``/svcctl/signals/*`` (``std_msgs/Float64``): separation_m, separation_true_m, t_col_s,
  t_stop_available_s, t_stop_s, time_scale, tracking_error_m; ``/svcctl/qd_brake``
  (``sensor_msgs/JointState``, velocity = Eq. 5's band |qd_brake_i| [rad/s]).

The per-period topics are sampled every ``period_s`` of run time (``--mcap-rate``; default
10 ms, 100 Hz; at most the controller's 1 kHz). The file is written atomically.
"""

from __future__ import annotations

import math
import os
import re
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from mcap.writer import CompressionType, Writer

from ..bags.messages import BagFormat, typestore_for
from ..bags.writer import (
    FrameTransform,
    joint_state_message,
    pointcloud2_message,
    tf_message,
)
from ..config.pipeline import ResolvedPipeline
from ..errors import InputError
from ..perception.pipeline import Perception, PerceptionResult
from ..robot.body import Capsules
from ..run.simulation import RunResult

FloatArray = npt.NDArray[np.float64]

#: Topic -> ROS 2 type of every channel the file can hold.
CHANNELS: dict[str, str] = {
    "/robot_description": "std_msgs/msg/String",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/joint_states": "sensor_msgs/msg/JointState",
    "/svcctl/markers": "visualization_msgs/msg/MarkerArray",
    "/svcctl/qd_brake": "sensor_msgs/msg/JointState",
    "/svcctl/person_points": "sensor_msgs/msg/PointCloud2",
    "/svcctl/ellipses": "visualization_msgs/msg/MarkerArray",
}
#: At most this many of a frame's clustered points go into ``/svcctl/person_points``.
MAX_CLOUD_POINTS = 1500
#: Channels of a synthetic run with a rendering sensor only.
PERCEPTION_CHANNELS = ("/svcctl/person_points", "/svcctl/ellipses")
#: The per-period columns published as ``/svcctl/signals/<name>`` (std_msgs/Float64).
SIGNALS: tuple[str, ...] = (
    "separation_m",
    "separation_true_m",
    "t_col_s",
    "t_stop_available_s",
    "t_stop_s",
    "time_scale",
    "tracking_error_m",
)
_FMT: BagFormat = "ros2-mcap"


def foxglove_urdf(urdf: Path) -> str:
    """The URDF text with each ``package://NAME/...`` made ``file:///.../NAME/...`` when a
    folder ``NAME`` is found above the URDF (as ROS's package path would resolve it)."""
    text = urdf.read_text(encoding="utf-8")

    def resolve(match: re.Match[str]) -> str:
        name, rest = match.group(1), match.group(2)
        for parent in urdf.resolve().parents:
            if (parent / name).is_dir():
                return (parent / name / rest).as_uri()
        return match.group(0)

    return re.sub(r"package://([^/\"]+)/([^\"]*)", resolve, text)


def _marker(
    ts: Any,
    stamp_ns: int,
    frame: str,
    ns: str,
    marker_id: int,
    *,
    xyz: tuple[float, float, float],
    yaw: float,
    scale: tuple[float, float, float],
    rgba: tuple[float, float, float, float],
    shape: int = 3,  # CYLINDER
    action: int = 0,  # ADD (3: DELETEALL)
    quat: tuple[float, float, float, float] | None = None,  # (x, y, z, w); None: yaw about z
) -> Any:
    t = ts.types
    qx, qy, qz, qw = quat if quat is not None else (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    from ..bags.messages import make_header

    dur = t["builtin_interfaces/msg/Duration"](sec=0, nanosec=0)
    return t["visualization_msgs/msg/Marker"](
        header=make_header(ts, stamp_ns, frame),
        ns=ns,
        id=marker_id,
        type=shape,
        action=action,
        pose=t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=xyz[0], y=xyz[1], z=xyz[2]),
            orientation=t["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
        ),
        scale=t["geometry_msgs/msg/Vector3"](x=scale[0], y=scale[1], z=scale[2]),
        color=t["std_msgs/msg/ColorRGBA"](r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3]),
        lifetime=dur,
        frame_locked=False,
        points=[],
        colors=[],
        texture_resource="",
        texture=t["sensor_msgs/msg/CompressedImage"](
            header=make_header(ts, 0, ""), format="", data=np.zeros(0, dtype=np.uint8)
        ),
        uv_coordinates=[],
        text="",
        mesh_resource="",
        mesh_file=t["visualization_msgs/msg/MeshFile"](
            filename="", data=np.zeros(0, dtype=np.uint8)
        ),
        mesh_use_embedded_materials=False,
    )


def _thinned(points: FloatArray) -> FloatArray:
    """At most :data:`MAX_CLOUD_POINTS` of ``points``, evenly spaced, as float32 (for display)."""
    if len(points) > MAX_CLOUD_POINTS:
        points = points[:: math.ceil(len(points) / MAX_CLOUD_POINTS)]
    return np.asarray(points, dtype=np.float32)


#: (capture time [s], clustered points (base frame [m], thinned), the frame's result).
ViewedFrame = tuple[float, FloatArray, PerceptionResult]


class FrameCollector:
    """Keeps what each measured frame gave, thinned for display: a replay's ``frame_sink``
    (:func:`svcctl.core.commands.replay.replay_bags`) when the run is written to MCAP."""

    def __init__(self) -> None:
        self.frames: list[ViewedFrame] = []

    def __call__(self, t_cap_s: float, points: FloatArray, result: PerceptionResult) -> None:
        self.frames.append((t_cap_s, _thinned(points), result))


class _PerceptionTap(Perception):
    """The run's perception, keeping what each frame gave: the points it clustered (base
    frame) and its result (the fitted ellipses)."""

    def __init__(self, inner: Perception) -> None:
        super().__init__(
            inner.config, inner.base_T_sensor, inner.workspace, inner.position_uncertainty_m
        )
        self.frames = FrameCollector()

    def process(
        self,
        cloud: Any,
        robot_capsules: Capsules | None,
        candidates: Any = None,
        captured_s: float | None = None,
    ) -> PerceptionResult:
        result = super().process(cloud, robot_capsules, candidates, captured_s)
        self.frames(math.nan, self.last_points, result)
        return result


def _perception_frames(resolved: ResolvedPipeline, run: RunResult) -> Iterator[ViewedFrame]:
    """Every frame of a synthetic run with a rendering sensor, rendered again in the run's
    order from its seed (so the same frames)."""
    from ..run.simulation import ScheduledSensor
    from ..sensing.synthetic import RenderedSource, make_people

    specs = resolved.scenario.people
    sensor = resolved.sensor
    if not specs or sensor.kind == "ideal":
        return
    source = RenderedSource(resolved, make_people(specs), run.circle, resolved.config.seed)
    tap = _PerceptionTap(source.perception)
    source.perception = tap
    schedule = ScheduledSensor(source, sensor.period_s, sensor.t_acq_s, resolved.scenario)
    n = resolved.robot.n
    q_all = np.column_stack([run.columns[f"q_{i + 1}"] for i in range(n)])
    dt = resolved.config.controller.dt_s
    kept = tap.frames.frames
    for k in range(run.cycles):
        for m in schedule.due(k * dt, q_all[k]):
            _, points, result = kept.pop(0)
            yield m.captured_s, points, result
        kept.clear()  # frames a dropout fault discarded


def _ellipse_markers(ts: Any, stamp: int, frame: str, result: PerceptionResult) -> Any:
    t = ts.types
    clear = _marker(
        ts, stamp, frame, "fitted_ellipse", 0, xyz=(0.0, 0.0, 0.0), yaw=0.0,
        scale=(0.0, 0.0, 0.0), rgba=(0.0, 0.0, 0.0, 0.0), action=3,
    )  # fmt: skip
    markers = [clear]
    for i, person in enumerate(result.people):
        e = person.ellipse
        a, b = (float(v) for v in e.semi_axes)
        markers.append(
            _marker(
                ts, stamp, frame, "fitted_ellipse", i + 1,
                xyz=(float(e.center[0]), float(e.center[1]), 0.015), yaw=float(e.angle_rad),
                scale=(2 * a, 2 * b, 0.03),
                rgba=(1.0, 0.0, 0.6, 0.7) if i == result.nearest else (0.6, 0.0, 1.0, 0.5),
            )
        )  # fmt: skip
    return t["visualization_msgs/msg/MarkerArray"](markers=markers)


def _z_to(u: FloatArray) -> tuple[float, float, float, float]:
    """The quaternion (x, y, z, w) turning the z axis onto the unit vector ``u``."""
    x, y, w = -float(u[1]), float(u[0]), 1.0 + float(u[2])
    if w < 1e-9:  # u = -z: half a turn about x
        return (1.0, 0.0, 0.0, 0.0)
    norm = math.sqrt(x * x + y * y + w * w)
    return (x / norm, y / norm, 0.0, w / norm)


def _person_markers(
    ts: Any, stamp: int, frame: str, people: Sequence[Any], t_s: float
) -> list[Any]:
    """Each scripted person at ``t_s``: the body (the cylinder human as its elliptic cylinder;
    the URDF human as one cylinder per posed capsule, ends left round-less) and the nominal
    footprint ellipse on the floor."""
    from ..config.scenario import human_heading, human_xy
    from ..sensing.human import CylinderHuman

    markers: list[Any] = []
    body_id = 0
    for k, human in enumerate(people):
        spec = human.spec
        x, y = (float(v) for v in human_xy(spec, t_s))
        yaw = float(human_heading(spec, t_s))
        if isinstance(human, CylinderHuman):
            body_id += 1
            markers.append(
                _marker(
                    ts, stamp, frame, "person", body_id, xyz=(x, y, spec.height_m / 2), yaw=yaw,
                    scale=(spec.body_depth_m, spec.shoulder_width_m, spec.height_m),
                    rgba=(1.0, 0.55, 0.1, 0.8),
                )
            )  # fmt: skip
        else:
            caps = human.capsules(t_s)
            for a, b, r in zip(caps.a, caps.b, caps.radius, strict=True):
                axis = b - a
                length = float(np.linalg.norm(axis))
                u = axis / length if length > 1e-12 else np.array([0.0, 0.0, 1.0])
                c = (a + b) / 2.0
                body_id += 1
                markers.append(
                    _marker(
                        ts, stamp, frame, "person", body_id,
                        xyz=(float(c[0]), float(c[1]), float(c[2])), yaw=0.0,
                        scale=(2 * float(r), 2 * float(r), length + 2 * float(r)),
                        rgba=(1.0, 0.55, 0.1, 0.8), quat=_z_to(u),
                    )
                )  # fmt: skip
        markers.append(
            _marker(
                ts, stamp, frame, "footprint_ellipse", k + 1, xyz=(x, y, 0.01), yaw=yaw,
                scale=(spec.body_depth_m, spec.shoulder_width_m, 0.02),
                rgba=(1.0, 0.1, 0.1, 0.6),
            )
        )  # fmt: skip
    return markers


def _messages(
    resolved: ResolvedPipeline,
    run: RunResult,
    report: dict[str, Any],
    period_s: float,
    frames: Sequence[ViewedFrame] | None,
) -> Iterator[tuple[str, int, Any]]:
    """(topic, time [ns], message) in time order; ``frames``: a replay's measured frames."""
    import pinocchio as pin

    from ..robot.kinematics import Kinematics
    from ..sensing.synthetic import make_people

    ts = typestore_for(_FMT)
    t = ts.types
    cols = run.columns
    n = run.cycles
    dt = resolved.config.controller.dt_s
    step = max(1, round(period_s / dt))
    robot = resolved.robot
    names = robot.joint_names
    kin = Kinematics(robot)
    model, data = kin.model, kin.data
    links = [
        (i, f.name) for i, f in enumerate(model.frames) if f.type == pin.FrameType.BODY and f.name
    ]
    root = links[0][1] if links else "base"
    yield "/robot_description", 0, t["std_msgs/msg/String"](data=foxglove_urdf(robot.urdf_path()))
    circle = report["workspace"]
    cx, cy = (float(v) for v in circle["center_xy"])
    radius = float(circle["radius_m"])
    synthetic = "replay" not in report
    people = make_people(resolved.scenario.people) if synthetic else []
    viewed: Iterator[ViewedFrame]
    if frames is not None:
        viewed = iter(sorted(frames, key=lambda f: f[0]))
    else:
        viewed = _perception_frames(resolved, run) if synthetic else iter(())
    frame = next(viewed, None)
    for k in range(0, n, step):
        t_s = float(cols["t_s"][k])
        stamp = round(t_s * 1e9)
        while frame is not None and frame[0] <= t_s + 1e-12:
            t_cap, points, result = frame
            cap = max(0, round(t_cap * 1e9))
            yield (
                "/svcctl/person_points",
                cap,
                pointcloud2_message(
                    _FMT, _thinned(points), stamp_ns=cap, frame_id=root, point_step=12
                ),
            )
            yield "/svcctl/ellipses", cap, _ellipse_markers(ts, cap, root, result)
            frame = next(viewed, None)
        q = np.array([cols[f"q_{j + 1}"][k] for j in range(len(names))], dtype=np.float64)
        qd = np.array([cols[f"qd_{j + 1}"][k] for j in range(len(names))], dtype=np.float64)
        pin.framesForwardKinematics(model, data, q)
        transforms = [
            FrameTransform(root, name, np.asarray(data.oMf[i].homogeneous))
            for i, name in links
            if name != root
        ]
        yield "/tf", stamp, tf_message(_FMT, transforms, stamp_ns=stamp)
        yield (
            "/joint_states",
            stamp,
            joint_state_message(_FMT, stamp_ns=stamp, names=names, position=q, velocity=qd),
        )
        band = np.array([cols[f"qd_brake_{j + 1}"][k] for j in range(len(names))])
        yield (
            "/svcctl/qd_brake",
            stamp,
            joint_state_message(
                _FMT, stamp_ns=stamp, names=names, position=np.zeros(len(names)), velocity=band
            ),
        )
        for name in SIGNALS:
            if name in cols:
                v = float(cols[name][k])
                yield (
                    f"/svcctl/signals/{name}",
                    stamp,
                    t["std_msgs/msg/Float64"](data=v if math.isfinite(v) else math.nan),
                )
        markers = [
            _marker(
                ts, stamp, root, "workspace", 0, xyz=(cx, cy, 0.005), yaw=0.0,
                scale=(2 * radius, 2 * radius, 0.01), rgba=(0.2, 0.5, 1.0, 0.35),
            )
        ]  # fmt: skip
        markers.extend(_person_markers(ts, stamp, root, people, t_s))
        yield "/svcctl/markers", stamp, t["visualization_msgs/msg/MarkerArray"](markers=markers)


def check_mcap_target(path: Path) -> None:
    """Fail before a run, not after it, when ``--mcap`` cannot be written.

    Raises:
        InputError: the folder does not exist, or ``path`` is a folder.
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise InputError(f"folder {path.parent} does not exist", file=path, field="--mcap")
    if path.is_dir():
        raise InputError("is a folder; --mcap names a file", file=path, field="--mcap")


def mcap_period_s(rate_hz: float, dt_s: float, *, field: str = "--mcap-rate") -> float:
    """The sampling period [s] of ``rate_hz`` [Hz]: a whole number of controller periods.

    Raises:
        InputError: ``rate_hz`` is not positive or above the controller's rate ``1 / dt_s``.
    """
    if not (math.isfinite(rate_hz) and rate_hz > 0.0):
        raise InputError(f"expected a rate > 0 Hz, got {rate_hz}", field=field)
    control_hz = 1.0 / dt_s
    if rate_hz > control_hz * (1.0 + 1e-9):
        raise InputError(
            f"{rate_hz:g} Hz is above the controller's rate ({control_hz:g} Hz): a run has "
            "one sample per controller period",
            field=field,
        )
    return dt_s * max(1, round(control_hz / rate_hz))


def write_run_mcap(
    path: Path,
    resolved: ResolvedPipeline,
    run: RunResult,
    report: dict[str, Any],
    *,
    period_s: float = 0.01,
    frames: Sequence[ViewedFrame] | None = None,
) -> dict[str, int]:
    """Write ``run`` to ``path`` (atomically); message count per topic.

    ``period_s``: the sampling period of the per-period topics [s] (at least the controller's
    period). ``frames``: a replay's measured frames (:class:`FrameCollector`); a synthetic run
    renders its frames again instead, so it needs none.

    Raises:
        InputError: the folder does not exist or the file cannot be written.
    """
    path = Path(path)
    check_mcap_target(path)
    ts = typestore_for(_FMT)
    counts: dict[str, int] = {}
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            writer = Writer(f, compression=CompressionType.LZ4)
            writer.start(profile="ros2", library="svcctl")
            schemas: dict[str, int] = {}
            channels: dict[str, int] = {}
            for topic, stamp, msg in _messages(resolved, run, report, period_s, frames):
                msgtype = msg.__msgtype__
                if msgtype not in schemas:
                    text = ts.generate_msgdef(msgtype, ros_version=2)[0]
                    schemas[msgtype] = writer.register_schema(
                        name=msgtype.replace("/msg/", "/"),
                        encoding="ros2msg",
                        data=text.encode(),
                    )
                if topic not in channels:
                    channels[topic] = writer.register_channel(
                        topic=topic, message_encoding="cdr", schema_id=schemas[msgtype]
                    )
                writer.add_message(
                    channel_id=channels[topic],
                    log_time=stamp,
                    publish_time=stamp,
                    data=bytes(ts.serialize_cdr(msg, msgtype)),
                )
                counts[topic] = counts.get(topic, 0) + 1
            writer.finish()  # type: ignore[no-untyped-call, unused-ignore]
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except OSError as exc:
        raise InputError(f"cannot write MCAP: {exc.strerror or exc}", file=path) from exc
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return counts
