"""Write ROS 1 and ROS 2 (sqlite3 or mcap) bags atomically, and build the messages they hold.

:func:`write_bag` streams ``(topic, msgtype, t_ns, msg)`` items into a bag staged in a hidden
folder beside the target, then renames it into place: a reader never sees a half-written bag,
and a failure leaves nothing behind. Messages must come from the typestore of the format
(:func:`svcctl.core.bags.messages.typestore_for`); the ``*_message`` helpers build them so.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import struct
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
from rosbags.rosbag1 import Writer as Rosbag1Writer
from rosbags.rosbag1 import WriterError as Rosbag1WriterError
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2 import Writer as Rosbag2Writer
from rosbags.rosbag2 import WriterError as Rosbag2WriterError
from rosbags.serde import SerdeError

from .failures import bag_error, describe
from .laserscan import encode_laserscan
from .messages import (
    BAG_FORMATS,
    JOINTSTATE,
    POSESTAMPED,
    TFMESSAGE,
    BagFormat,
    make_header,
    typestore_for,
)
from .pointcloud2 import encode_pointcloud2
from .tf import Matrix4, matrix_to_quaternion

if TYPE_CHECKING:
    from rosbags.interfaces import Connection

#: One message to write: topic, ROS 2 style type name, receive time [ns], message object.
BagItem = tuple[str, str, int, Any]

_SERIALIZE_ERRORS = (
    SerdeError,
    AttributeError,
    TypeError,
    ValueError,
    KeyError,
    IndexError,
    OverflowError,
    struct.error,
)
_WRITER_ERRORS = (Rosbag1WriterError, Rosbag2WriterError, OSError)


@dataclass(frozen=True)
class WrittenBag:
    """What :func:`write_bag` wrote: where, in which format, how many messages per topic."""

    path: Path
    fmt: BagFormat
    message_count: int
    topics: dict[str, int]


#: Compression each format accepts: chunk-level bz2 or lz4 in ROS 1; zstd in ROS 2 (MCAP: its
#: own zstd-compressed chunks, which every MCAP reader and Foxglove open; sqlite3: each message).
COMPRESSIONS: dict[str, tuple[str, ...]] = {
    "ros1": ("none", "lz4", "bz2"),
    "ros2-sqlite3": ("none", "zstd"),
    "ros2-mcap": ("none", "zstd"),
}


def check_compression(path: Path, fmt: str, compression: str) -> None:
    """Raise the one-line error for a compression the format does not have."""
    allowed = COMPRESSIONS.get(fmt)
    if allowed is not None and compression not in allowed:
        raise bag_error(
            path,
            f"compression {compression!r} is not available for {fmt} bags; "
            f"expected one of {', '.join(allowed)}",
        )


def _check_target(path: Path, fmt: str, force: bool) -> None:
    if fmt not in BAG_FORMATS:
        raise bag_error(
            path, f"unknown bag format {fmt!r}; expected one of {', '.join(BAG_FORMATS)}"
        )
    if fmt == "ros1" and path.suffix != ".bag":
        raise bag_error(path, "a ROS 1 bag must be named *.bag (readers tell ROS 1 by it)")
    if fmt != "ros1" and path.suffix == ".bag":
        raise bag_error(
            path, "a ROS 2 bag folder must not be named *.bag (readers take it for ROS 1)"
        )
    if (path.exists() or path.is_symlink()) and not force:
        raise bag_error(path, "exists already; not overwriting (use --force to replace it)")
    if not path.parent.is_dir():
        raise bag_error(path, f"folder {path.parent} does not exist")


class BagWriter:
    """A new bag at ``path``, written one message at a time (:meth:`write`) and moved into
    place by :meth:`commit`: staged in a hidden temporary folder beside ``path`` until then.
    Used as a context manager: leaving it without a commit (an error, an interruption) removes
    the partial bag and leaves ``path`` as it was. Errors name ``path``.

    Raises:
        BagError: (on opening) unknown format or compression, wrong name for the format,
            ``path`` exists and not ``force``, or a folder that cannot be written.
    """

    def __init__(
        self, path: Path, fmt: BagFormat, force: bool = False, compression: str = "none"
    ) -> None:
        path = Path(path)
        _check_target(path, fmt, force)
        check_compression(path, fmt, compression)
        self.path, self.fmt, self.force = path, fmt, force
        try:
            self._stage = Path(
                tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
            )
        except OSError as exc:
            raise bag_error(path, f"cannot write beside it: {describe(exc)}") from exc
        self._typestore = typestore_for(fmt)
        self._connections: dict[tuple[str, str], Connection] = {}
        self.counts: dict[str, int] = {}
        self._n = 0
        writer: Rosbag1Writer | Rosbag2Writer
        staged = self._stage / path.name
        try:
            if fmt == "ros1":
                writer = Rosbag1Writer(staged)
                if compression != "none":
                    writer.set_compression(Rosbag1Writer.CompressionFormat[compression.upper()])
            else:
                plugin = StoragePlugin.MCAP if fmt == "ros2-mcap" else StoragePlugin.SQLITE3
                writer = Rosbag2Writer(
                    staged, version=Rosbag2Writer.VERSION_LATEST, storage_plugin=plugin
                )
                if compression == "zstd":
                    mode = (
                        CompressionMode.STORAGE if fmt == "ros2-mcap" else CompressionMode.MESSAGE
                    )
                    writer.set_compression(mode, CompressionFormat.ZSTD)
            writer.open()
        except _WRITER_ERRORS as exc:
            self.discard()
            raise bag_error(path, f"cannot write bag: {describe(exc)}") from exc
        except BaseException:
            self.discard()
            raise
        self._writer: Rosbag1Writer | Rosbag2Writer | None = writer

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.discard()  # after a commit: nothing left to remove

    def write(self, topic: str, msgtype: str, t_ns: int, msg: Any) -> None:
        """Append one message (receive time ``t_ns`` [ns]).

        Raises:
            BagError: a message of another type or typestore, a bad time, a failed write.
        """
        target, fmt, typestore, writer = self.path, self.fmt, self._typestore, self._writer
        assert writer is not None, "written after commit or discard"
        where = f"message {self._n} on {topic}"
        self._n += 1
        if getattr(msg, "__msgtype__", None) != msgtype:
            have = getattr(msg, "__msgtype__", type(msg).__name__)
            raise bag_error(target, f"{where} is {have}, not {msgtype}")
        if not isinstance(t_ns, int | np.integer) or t_ns < 0:
            raise bag_error(target, f"{where}: time {t_ns!r} is not a nanosecond count >= 0")
        key = (topic, msgtype)
        if key not in self._connections:
            try:
                self._connections[key] = writer.add_connection(topic, msgtype, typestore=typestore)
            except (*_WRITER_ERRORS, KeyError) as exc:
                raise bag_error(target, f"{where}: {describe(exc)}") from exc
        try:
            data = (
                typestore.serialize_ros1(msg, msgtype)
                if fmt == "ros1"
                else typestore.serialize_cdr(msg, msgtype)
            )
        except _SERIALIZE_ERRORS as exc:
            raise bag_error(
                target,
                f"{where} cannot be serialised as {fmt} {msgtype} ({describe(exc)}); "
                f"build it with typestore_for({fmt!r})",
            ) from exc
        try:
            writer.write(self._connections[key], int(t_ns), data)
        except _WRITER_ERRORS as exc:
            raise bag_error(target, f"cannot write bag: {describe(exc)}") from exc
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def commit(self) -> WrittenBag:
        """Close the bag and move it into place (an existing one is replaced only with
        ``force``).

        Raises:
            BagError: closing or moving fails, or ``path`` appeared meanwhile (without ``force``).
        """
        path, stage, writer = self.path, self._stage, self._writer
        assert writer is not None, "committed twice or after discard"
        self._writer = None
        try:
            try:
                writer.close()
            except _WRITER_ERRORS as exc:
                raise bag_error(path, f"cannot write bag: {describe(exc)}") from exc
            if path.exists() or path.is_symlink():
                if not self.force:  # appeared while we were writing
                    raise bag_error(
                        path, "exists already; not overwriting (use --force to replace it)"
                    )
                os.replace(path, stage / "replaced")
            try:
                os.replace(stage / path.name, path)
            except OSError as exc:
                if (stage / "replaced").exists():
                    os.replace(stage / "replaced", path)
                raise bag_error(
                    path, f"cannot move the written bag into place: {describe(exc)}"
                ) from exc
        finally:
            shutil.rmtree(stage, ignore_errors=True)
        return WrittenBag(path, self.fmt, sum(self.counts.values()), dict(self.counts))

    def discard(self) -> None:
        """Remove the partial bag (nothing after a commit)."""
        writer, self._writer = self._writer, None
        if writer is not None:
            with contextlib.suppress(*_WRITER_ERRORS):  # thrown away: its close may fail
                writer.close()
        shutil.rmtree(self._stage, ignore_errors=True)


def write_bag(
    path: Path,
    fmt: BagFormat,
    messages: Iterable[BagItem],
    force: bool = False,
    compression: str = "none",
) -> WrittenBag:
    """Write ``messages`` to a new bag at ``path``: a ``.bag`` file, or a ROS 2 bag folder.

    The bag is written into a hidden temporary folder beside ``path`` and renamed into place
    once complete (an existing bag is replaced only with ``force``, and only then); on any
    error the partial bag is removed and ``path`` is left as it was (:class:`BagWriter`).
    ``compression`` is one of :data:`COMPRESSIONS` for the format.

    Raises:
        BagError: unknown format or compression, wrong name for the format, ``path`` exists and not
            ``force``, a message of another type or typestore, or a write that fails.
    """
    with BagWriter(path, fmt, force, compression) as bag:
        for item in messages:
            bag.write(*item)
        return bag.commit()


# --- message builders, each in the typestore of the target format -------------------------


@dataclass(frozen=True)
class FrameTransform:
    """A transform ``T_parent_child`` (4x4): points in ``child`` mapped to ``parent``."""

    parent: str
    child: str
    T_parent_child: Matrix4


def pointcloud2_message(
    fmt: BagFormat,
    points: npt.ArrayLike,
    *,
    stamp_ns: int,
    frame_id: str,
    point_step: int = 16,
) -> Any:
    """A ``sensor_msgs/msg/PointCloud2`` for ``fmt``: xyz float32, ``(N, 3)`` or ``(H, W, 3)``."""
    return encode_pointcloud2(
        points, typestore=typestore_for(fmt), stamp_ns=stamp_ns, frame_id=frame_id,
        point_step=point_step,
    )  # fmt: skip


def laserscan_message(fmt: BagFormat, ranges: npt.ArrayLike, **kwargs: Any) -> Any:
    """A ``sensor_msgs/msg/LaserScan`` for ``fmt`` (keywords of :func:`encode_laserscan`)."""
    return encode_laserscan(ranges, typestore=typestore_for(fmt), **kwargs)


def tf_message(fmt: BagFormat, transforms: Sequence[FrameTransform], *, stamp_ns: int) -> Any:
    """A ``tf2_msgs/msg/TFMessage`` for ``fmt`` (for ``/tf_static`` or ``/tf``).

    Raises:
        ValueError: a transform whose matrix is not 4x4.
    """
    ts = typestore_for(fmt)
    types = ts.types
    stamped = []
    for ft in transforms:
        T = np.asarray(ft.T_parent_child, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"transform {ft.parent} -> {ft.child} is {T.shape}, not 4x4")
        x, y, z, w = (float(v) for v in matrix_to_quaternion(T))
        stamped.append(
            types["geometry_msgs/msg/TransformStamped"](
                header=make_header(ts, stamp_ns, ft.parent),
                child_frame_id=ft.child,
                transform=types["geometry_msgs/msg/Transform"](
                    translation=types["geometry_msgs/msg/Vector3"](
                        x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])
                    ),
                    rotation=types["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w),
                ),
            )
        )
    return types[TFMESSAGE](transforms=stamped)


def joint_state_message(
    fmt: BagFormat,
    *,
    stamp_ns: int,
    names: Sequence[str],
    position: npt.ArrayLike,
    velocity: npt.ArrayLike | None = None,
    effort: npt.ArrayLike | None = None,
) -> Any:
    """A ``sensor_msgs/msg/JointState`` for ``fmt``: positions [rad], velocities [rad/s].

    Raises:
        ValueError: position, velocity or effort of another length than ``names``.
    """
    ts = typestore_for(fmt)
    arrays = []
    for label, values in (("position", position), ("velocity", velocity), ("effort", effort)):
        a = np.zeros(0) if values is None else np.asarray(values, dtype=np.float64).reshape(-1)
        if values is not None and a.size != len(names):
            raise ValueError(f"{label} has {a.size} values for {len(names)} joint names")
        arrays.append(a)
    return ts.types[JOINTSTATE](
        header=make_header(ts, stamp_ns, ""),
        name=list(names),
        position=arrays[0],
        velocity=arrays[1],
        effort=arrays[2],
    )


def pose_stamped_message(
    fmt: BagFormat,
    *,
    stamp_ns: int,
    frame_id: str,
    position: npt.ArrayLike,
    orientation_xyzw: npt.ArrayLike = (0.0, 0.0, 0.0, 1.0),
) -> Any:
    """A ``geometry_msgs/msg/PoseStamped`` for ``fmt``: position [m], unit quaternion."""
    ts = typestore_for(fmt)
    p = np.asarray(position, dtype=np.float64).reshape(3)
    q = np.asarray(orientation_xyzw, dtype=np.float64).reshape(4)
    types = ts.types
    return types[POSESTAMPED](
        header=make_header(ts, stamp_ns, frame_id),
        pose=types["geometry_msgs/msg/Pose"](
            position=types["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
            orientation=types["geometry_msgs/msg/Quaternion"](
                x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])
            ),
        ),
    )
