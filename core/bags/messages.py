"""Bag formats, their typestores, and the small message pieces every encoder needs.

rosbags builds a message from the classes of one *typestore*; ROS 1 and ROS 2 messages differ
(a ROS 1 ``std_msgs/Header`` has a ``seq`` field, a ROS 2 one has not), so a message must be
built with the typestore of the format it will be written in: :func:`typestore_for`.
"""

from __future__ import annotations

from functools import cache
from typing import TYPE_CHECKING, Any, Literal

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

#: The bag formats :func:`svcctl.core.bags.writer.write_bag` can write.
BagFormat = Literal["ros1", "ros2-sqlite3", "ros2-mcap"]
BAG_FORMATS: tuple[BagFormat, ...] = ("ros1", "ros2-sqlite3", "ros2-mcap")

#: Message types the readers decode into points.
POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
LASERSCAN = "sensor_msgs/msg/LaserScan"
CLOUD_TYPES = frozenset({POINTCLOUD2, LASERSCAN})
JOINTSTATE = "sensor_msgs/msg/JointState"
POSESTAMPED = "geometry_msgs/msg/PoseStamped"
#: tf2's message and the legacy ROS 1 ``tf/tfMessage`` (same layout).
TF_TYPES = frozenset({"tf2_msgs/msg/TFMessage", "tf/msg/tfMessage"})
TFMESSAGE = "tf2_msgs/msg/TFMessage"
_TFMESSAGE_ROS1 = "geometry_msgs/TransformStamped[] transforms\n"


@cache
def typestore_for(fmt: BagFormat) -> Typestore:
    """The typestore whose message classes ``fmt`` serialises: ROS 1 Noetic or ROS 2 Humble.

    rosbags' Noetic store lacks ``tf2_msgs/msg/TFMessage``; it is added here (its ROS 1
    definition, so the md5sum written matches what ``rosbag`` / tf2 expect).
    """
    if fmt == "ros1":
        store = get_typestore(Stores.ROS1_NOETIC)
        store.register(get_types_from_msg(_TFMESSAGE_ROS1, TFMESSAGE))
        return store
    if fmt in ("ros2-sqlite3", "ros2-mcap"):
        return get_typestore(Stores.ROS2_HUMBLE)
    raise ValueError(f"unknown bag format {fmt!r}; expected one of {', '.join(BAG_FORMATS)}")


def is_ros1_typestore(typestore: Typestore) -> bool:
    """Whether ``typestore``'s ``std_msgs/msg/Header`` is the ROS 1 one (it has ``seq``)."""
    header = typestore.types["std_msgs/msg/Header"]
    return "seq" in getattr(header, "__dataclass_fields__", {})


def split_ns(t_ns: int) -> tuple[int, int]:
    """A time in integer nanoseconds as ``(sec, nanosec)`` with ``0 <= nanosec < 1e9``."""
    if t_ns < 0:
        raise ValueError(f"time {t_ns} ns is negative; ROS times start at 0")
    return t_ns // 1_000_000_000, t_ns % 1_000_000_000


def make_time(typestore: Typestore, t_ns: int) -> Any:
    """A ``builtin_interfaces/msg/Time`` (the type rosbags uses for ROS 1 ``time`` too)."""
    sec, nanosec = split_ns(t_ns)
    return typestore.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def make_header(typestore: Typestore, stamp_ns: int, frame_id: str) -> Any:
    """A ``std_msgs/msg/Header`` of ``typestore`` (``seq = 0`` in ROS 1)."""
    cls = typestore.types["std_msgs/msg/Header"]
    stamp = make_time(typestore, stamp_ns)
    if is_ros1_typestore(typestore):
        return cls(seq=0, stamp=stamp, frame_id=frame_id)
    return cls(stamp=stamp, frame_id=frame_id)


def stamp_seconds(stamp: Any) -> float:
    """A ``builtin_interfaces/msg/Time`` as seconds [s] (float64)."""
    return float(int(stamp.sec) + int(stamp.nanosec) * 1e-9)


def normalise_frame(frame_id: str) -> str:
    """A tf frame id without its leading slashes (``/ground`` and ``ground`` are one frame)."""
    return frame_id.lstrip("/")
