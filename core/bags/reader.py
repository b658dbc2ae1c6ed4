"""Streaming reads of ROS 1 and ROS 2 bags: clouds, scans, joint states and the tf tree.

:func:`open_bags` opens every path with its own rosbags ``AnyReader`` (so an error names the
one file at fault, and ROS 1 and ROS 2 bags can be mixed) and returns a :class:`BagSet` that
merges their messages by receive time. Messages are read one at a time: a bag is never loaded
whole. Accepted paths:

- a ROS 1 ``.bag`` file;
- a ROS 2 bag folder (with ``metadata.yaml``; sqlite3 or mcap storage, file- or
  message-level zstd compression), or its ``metadata.yaml``, or a compressed storage file
  (``*.db3.zstd``) inside it;
- a ROS 2 ``.db3`` or ``.mcap`` storage file: its folder is read if the ``metadata.yaml``
  beside it lists it, else the bare file; or a folder holding exactly one such file and no
  ``metadata.yaml``.

Every failure, on open or mid-iteration, is a :class:`BagError` naming the file.
"""

from __future__ import annotations

import heapq
import mmap
import struct
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Literal, Self, TypeVar

import numpy as np
import numpy.typing as npt
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from .failures import READ_ERRORS, bag_error, describe
from .laserscan import scan_ranges, scan_to_rays
from .messages import (
    CLOUD_TYPES,
    JOINTSTATE,
    LASERSCAN,
    POINTCLOUD2,
    TF_TYPES,
    normalise_frame,
    stamp_seconds,
)
from .pointcloud2 import CloudLayoutError, decode_xyz
from .tf import TfTree

if TYPE_CHECKING:
    from rosbags.interfaces import Connection

ROS2_STORAGE_SUFFIXES = (".db3", ".mcap")


@dataclass(frozen=True)
class TopicInfo:
    """One topic across the bag set: its message type(s), message count and files."""

    name: str
    msgtypes: tuple[str, ...]
    count: int
    files: tuple[str, ...]


@dataclass(frozen=True)
class BagMessage:
    """One deserialised message: where it came from, when it was recorded, and the message."""

    file: str
    topic: str
    msgtype: str
    t_ns: int
    msg: Any

    @property
    def bag_time_s(self) -> float:
        """Receive time in the bag [s]."""
        return self.t_ns * 1e-9


@dataclass(frozen=True)
class CloudFrame:
    """One cloud or scan: its stamps [s], sensor frame and points [m] in that frame.

    ``points`` is float32 ``(N, 3)``, or ``(H, W, 3)`` for an organized PointCloud2; points
    without a return are all-NaN rows. ``stride`` k > 1: only every k-th row and column of the
    organized cloud was decoded (``points`` is then ``(ceil(H / k), ceil(W / k), 3)``);
    ``n_recorded`` is the message's point count ``H * W`` (or N) whatever the stride.
    A LaserScan is one organized row ``(1, n_beams, 3)`` of rays
    (:func:`~svcctl.core.bags.laserscan.scan_to_rays`, REP 117: a no-return beam is the point
    just beyond ``scan_range_max_m``, an invalid one all-NaN) and keeps its beams:
    ``scan_ranges_m`` float32 ``(n_beams,)``, NaN where the beam has no return,
    ``scan_angles_rad`` = (angle_min, angle_increment) [rad] and the message's ``range_max``
    ``scan_range_max_m`` [m] (perception's range limit for it is at most this:
    :func:`~svcctl.core.commands.replay.perception_config`).
    """

    topic: str
    stamp_s: float
    bag_time_s: float
    frame_id: str
    points: npt.NDArray[np.float32]
    stride: int = 1
    n_recorded: int = -1
    scan_ranges_m: npt.NDArray[np.float32] | None = None
    scan_angles_rad: tuple[float, float] | None = None
    scan_range_max_m: float | None = None

    def __post_init__(self) -> None:
        if self.n_recorded < 0:
            object.__setattr__(self, "n_recorded", int(np.prod(self.points.shape[:-1])))


@dataclass(frozen=True)
class JointStateFrame:
    """One ``sensor_msgs/JointState``: joint names, positions [rad] and velocities [rad/s].

    ``velocity`` is empty when the publisher left it out (allowed by the message).
    """

    stamp_s: float
    bag_time_s: float
    names: tuple[str, ...]
    position: npt.NDArray[np.float64]
    velocity: npt.NDArray[np.float64]


def _listed_in_metadata(storage: Path) -> bool:
    """Whether ``storage`` is one of the files the ``metadata.yaml`` beside it lists."""
    try:
        text = (storage.parent / "metadata.yaml").read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return False
    return storage.name in text


def resolve_bag_path(path: Path) -> Path:
    """The path rosbags' ``AnyReader`` can open for ``path`` (see the module docstring).

    Raises:
        BagError: the path does not exist or is not a bag rosbags can read.
    """
    if not path.exists():
        raise bag_error(path, "no such file or directory")
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return path
        storage = sorted(p for p in path.iterdir() if p.suffix in ROS2_STORAGE_SUFFIXES)
        if len(storage) == 1:
            return storage[0]
        raise bag_error(
            path,
            "not a ROS 2 bag folder: no metadata.yaml"
            + (f" and {len(storage)} storage files" if storage else " and no .db3/.mcap file"),
        )
    if path.suffix == ".bag":
        return path
    if path.suffix in ROS2_STORAGE_SUFFIXES:
        # Inside its bag folder the folder is read: metadata.yaml may say the messages are
        # zstd-compressed, which the bare file cannot tell.
        return path.parent if _listed_in_metadata(path) else path
    if (path.parent / "metadata.yaml").is_file():
        return path.parent  # metadata.yaml itself, or compressed storage (*.db3.zstd)
    raise bag_error(
        path, "unrecognised bag format: expected a .bag, .db3 or .mcap file or a ROS 2 bag folder"
    )


def _open_reader(path: Path) -> AnyReader:
    """An open ``AnyReader`` on one resolved path, or a BagError saying why it cannot be."""
    store = Stores.ROS1_NOETIC if path.suffix == ".bag" else Stores.ROS2_HUMBLE
    try:
        reader = AnyReader([path], default_typestore=get_typestore(store))
        reader.open()
    except READ_ERRORS as exc:
        what = describe(exc).replace(f" {str(path)!r}", "").replace(f" {path}", "")
        if "Profile is not ros2" in what:
            what += " (a ROS 1-profile MCAP; rosbags reads only ROS 2 MCAP)"
        raise bag_error(path, f"cannot open bag: {what}") from exc
    return reader


_Raw = tuple[int, int, "Connection", bytes | memoryview]

_U32 = struct.Struct("<I")
_OP_MSGDATA, _OP_CONNECTION = 2, 7


class _MappedRos1:
    """A ROS 1 bag whose chunks are all uncompressed, read in place: each message is a
    ``memoryview`` of the memory-mapped file (rosbags' own reader copies every message twice,
    5 MB per 2.6 MB Kinect cloud), found through the index rosbags already read. The map is
    never closed explicitly: arrays deserialised from it (a PointCloud2's ``data``) keep it
    alive as long as they live."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        with open(inner.path, "rb") as f:
            self.view = memoryview(mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ))
        self.conns = {c.id: c for c in inner.connections}

    @staticmethod
    def usable(reader: AnyReader) -> bool:
        """Whether ``reader`` is one ROS 1 bag with only uncompressed chunks."""
        from rosbags.rosbag1.reader import Compression, decompressors

        if reader.is2 or len(reader.readers) != 1:
            return False
        none = decompressors[Compression.NONE.value]
        chunks: dict[int, Any] = getattr(reader.readers[0], "chunks", None) or {}
        return bool(chunks) and all(c.decompressor is none for c in chunks.values())

    def _header(self, pos: int) -> tuple[dict[str, bytes], int]:
        """The record header at ``pos`` (field name -> value bytes), and where its data starts."""
        view = self.view
        (size,) = _U32.unpack_from(view, pos)
        fields: dict[str, bytes] = {}
        p, end = pos + 4, pos + 4 + size
        if end > len(view):
            raise struct.error("record header runs past the end of the file")
        while p < end:
            (n,) = _U32.unpack_from(view, p)
            name, sep, value = bytes(view[p + 4 : p + 4 + n]).partition(b"=")
            if not sep or p + 4 + n > end:
                raise struct.error("malformed record header field")
            fields[name.decode()] = value
            p += 4 + n
        return fields, end

    def messages(
        self, connections: list[Connection], start_ns: int | None
    ) -> Iterator[tuple[Connection, int, memoryview]]:
        """(connection, receive time [ns], message bytes) in receive order, as rosbags'
        ``Reader.messages`` yields them."""
        inner, view = self.inner, self.view
        by_id = {c.id: c for c in connections}
        indexes = [inner.indexes[c.id] for c in connections]
        for entry in heapq.merge(*indexes):
            if start_ns is not None and entry.time < start_ns:
                continue
            pos = inner.chunks[entry.chunk_pos].datapos + entry.offset
            while True:  # connection records may precede the message in the chunk
                fields, pos = self._header(pos)
                (size,) = _U32.unpack_from(view, pos)
                pos += 4
                op = fields["op"][0]
                if op != _OP_CONNECTION:
                    break
                pos += size
            if op != _OP_MSGDATA or pos + size > len(view):
                raise struct.error("expected message data at an index entry")
            (conn,) = _U32.unpack(fields["conn"])
            yield by_id.get(conn, self.conns[conn]), entry.time, view[pos : pos + size]


T = TypeVar("T")


def decode_message(m: BagMessage, decode: Callable[[Any], T]) -> T:
    """``decode(m.msg)``; a malformed message becomes a BagError naming file and topic."""
    try:
        return decode(m.msg)
    except (ValueError, TypeError) as exc:
        why = str(exc) if isinstance(exc, CloudLayoutError) else describe(exc)
        raise bag_error(
            m.file,
            f"topic {m.topic}: malformed {m.msgtype} at bag time {m.bag_time_s:.6f} s: {why}",
        ) from exc


def bag_size_bytes(path: Path) -> int:
    """Bytes on disk of a bag: the file, or every file in a ROS 2 bag folder."""
    path = Path(path)
    if path.is_dir():
        return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    return path.stat().st_size if path.exists() else 0


@dataclass(frozen=True)
class StorageInfo:
    """How one bag is stored, as ``ros2 bag info`` shows it."""

    storage: str  # "rosbag1", "sqlite3" or "mcap"
    compression: str  # "none", or e.g. "lz4", "bz2", "zstd (message)", "zstd (chunks)"
    size_bytes: int


def _ros1_chunk_compressions(reader: Any) -> set[str]:
    """The compression names in a ROS 1 bag's chunk records (read from their headers)."""
    from rosbags.rosbag1.reader import Header, RecordType

    out: set[str] = set()
    bio = reader.bio
    if bio is None:
        return out
    here = bio.tell()
    try:
        for info in reader.chunk_infos:
            bio.seek(info.pos)
            out.add(Header.read(bio, RecordType.CHUNK).get_string("compression"))
    finally:
        bio.seek(here)
    return out


def storage_info(file: Path, reader: AnyReader) -> StorageInfo:
    """Storage plugin and compression of the one bag ``reader`` has open (read from its
    headers, not guessed from the name)."""
    size = bag_size_bytes(file)
    inner: Any = reader.readers[0]
    if not reader.is2:
        names = _ros1_chunk_compressions(inner) - {"none"}
        return StorageInfo("rosbag1", ", ".join(sorted(names)) or "none", size)
    parts = [inner.storage, *getattr(inner.storage, "storages", [])]
    kind = "mcap" if any("mcap" in type(p).__name__.lower() for p in parts) else "sqlite3"
    mode, fmt = inner.compression_mode, inner.compression_format
    if mode:
        return StorageInfo(kind, f"{fmt} ({mode})", size)
    chunks = {
        c.compression
        for s in getattr(inner.storage, "storages", [])
        for c in getattr(s, "chunks", [])
        if c.compression
    }
    return StorageInfo(kind, ", ".join(f"{c} (chunks)" for c in sorted(chunks)) or "none", size)


class BagSet:
    """Several open bags read as one, messages merged by receive time. Use as a context manager.

    ``files`` are the paths as given (used in error messages); every method streams.
    """

    def __init__(self, paths: Sequence[Path], *, allow_empty: bool = False) -> None:
        if not paths:
            raise bag_error(None, "no bag given")
        self.files: tuple[Path, ...] = tuple(Path(p) for p in paths)
        self._readers: list[AnyReader] = []
        #: per reader: its messages read in place (:class:`_MappedRos1`), or None
        self._mapped: list[_MappedRos1 | None] = []
        try:
            for file in self.files:
                reader = _open_reader(resolve_bag_path(file))
                self._readers.append(reader)
                if reader.message_count == 0 and not allow_empty:
                    raise bag_error(file, "bag contains no messages")
                self._mapped.append(self._map(file, reader))
        except BaseException:
            self.close()
            raise

    @staticmethod
    def _map(file: Path, reader: AnyReader) -> _MappedRos1 | None:
        """The in-place reader of an uncompressed ROS 1 bag (None: rosbags reads it)."""
        if not _MappedRos1.usable(reader):
            return None
        try:
            return _MappedRos1(reader.readers[0])
        except (OSError, ValueError) as exc:
            raise bag_error(file, f"cannot map the bag: {describe(exc)}") from exc

    def storage(self) -> list[StorageInfo]:
        """Storage and compression of each bag, in the order of ``files``."""
        return [storage_info(f, r) for f, r in zip(self.files, self._readers, strict=True)]

    @property
    def source(self) -> str:
        """The files, comma-separated, as error messages name them."""
        return ", ".join(str(f) for f in self.files)

    def close(self) -> None:
        """Close every reader (idempotent)."""
        readers, self._readers = self._readers, []
        self._mapped = []
        for reader in readers:
            reader.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> Literal[False]:
        self.close()
        return False

    # --- topics -------------------------------------------------------------------------

    def topics(self) -> list[TopicInfo]:
        """Every topic in the set, sorted by name (counts from the bags' indexes)."""
        types: dict[str, set[str]] = {}
        counts: dict[str, int] = {}
        files: dict[str, list[str]] = {}
        for file, reader in zip(self.files, self._readers, strict=True):
            for c in reader.connections:
                types.setdefault(c.topic, set()).add(c.msgtype)
                counts[c.topic] = counts.get(c.topic, 0) + max(c.msgcount, 0)
                if str(file) not in files.setdefault(c.topic, []):
                    files[c.topic].append(str(file))
        return [
            TopicInfo(name, tuple(sorted(types[name])), counts[name], tuple(files[name]))
            for name in sorted(types)
        ]

    def _topic_listing(self) -> str:
        listing = ", ".join(f"{t.name} ({' | '.join(t.msgtypes)})" for t in self.topics())
        return listing or "none"

    def _pick_topic(self, topic: str | None, wanted: frozenset[str], what: str) -> str:
        """The topic to read: ``topic`` if it has a ``wanted`` type, else the only such topic."""
        infos = {t.name: t for t in self.topics()}
        if topic is None:
            found = [t.name for t in infos.values() if wanted & set(t.msgtypes)]
            if len(found) == 1:
                return found[0]
            if not found:
                raise bag_error(self.source, f"no {what} topic (topics: {self._topic_listing()})")
            raise bag_error(
                self.source, f"several {what} topics ({', '.join(found)}); choose one of them"
            )
        name = topic if topic.startswith("/") or topic in infos else "/" + topic
        info = infos.get(name)
        if info is None:
            raise bag_error(self.source, f"no topic {topic!r} (topics: {self._topic_listing()})")
        if not wanted & set(info.msgtypes):
            raise bag_error(
                self.source,
                f"topic {name} is {' | '.join(info.msgtypes)}, not a {what} topic",
            )
        return name

    # --- messages -----------------------------------------------------------------------

    def _raw_stream(
        self, index: int, connections: list[Connection], start_ns: int | None = None
    ) -> Iterator[_Raw]:
        """One reader's raw messages (from ``start_ns`` on); read errors become BagError."""
        file, reader = self.files[index], self._readers[index]
        mapped = self._mapped[index] if index < len(self._mapped) else None
        stream: Iterator[tuple[Connection, int, bytes | memoryview]] = (
            mapped.messages(connections, start_ns)
            if mapped is not None
            else reader.messages(connections=connections, start=start_ns)
        )
        while True:
            try:
                connection, t_ns, raw = next(stream)
            except StopIteration:
                return
            except READ_ERRORS as exc:
                raise bag_error(file, f"cannot read messages: {describe(exc)}") from exc
            yield t_ns, index, connection, raw

    def _deserialize(
        self, t_ns: int, index: int, connection: Connection, raw: bytes | memoryview
    ) -> BagMessage:
        file = self.files[index]
        try:
            # rosbags' ROS 1 deserialiser reads any buffer (its signature says bytes)
            msg = self._readers[index].deserialize(raw, connection.msgtype)  # type: ignore[arg-type]
        except READ_ERRORS as exc:
            raise bag_error(
                file,
                f"topic {connection.topic}: cannot decode {connection.msgtype} at bag time "
                f"{t_ns * 1e-9:.6f} s: {describe(exc)}",
            ) from exc
        return BagMessage(str(file), connection.topic, connection.msgtype, t_ns, msg)

    def _connections(
        self, index: int, topics: set[str] | None, msgtypes: set[str] | None
    ) -> list[Connection]:
        return [
            c
            for c in self._readers[index].connections
            if (topics is None or c.topic in topics) and (msgtypes is None or c.msgtype in msgtypes)
        ]

    def messages(
        self,
        topics: Iterable[str] | None = None,
        msgtypes: Iterable[str] | None = None,
    ) -> Iterator[BagMessage]:
        """Deserialised messages of ``topics`` (all if None) with ``msgtypes`` (all if None).

        Merged across bags by receive time; streamed one message at a time.

        Raises:
            BagError: a message that cannot be read or deserialised (names file and topic).
        """
        topic_set = set(topics) if topics is not None else None
        type_set = set(msgtypes) if msgtypes is not None else None
        streams: list[Iterator[_Raw]] = []
        for index in range(len(self._readers)):
            conns = self._connections(index, topic_set, type_set)
            if conns:
                streams.append(self._raw_stream(index, conns))
        for item in heapq.merge(*streams, key=lambda item: item[0]):
            yield self._deserialize(*item)

    def last_messages(
        self, topic: str, msgtypes: Iterable[str], window_s: float = 0.25
    ) -> list[BagMessage]:
        """The messages of ``topic`` received in the last ``window_s`` [s] before each bag's
        end (widened x4 until the topic has one), in receive order; read from the bags' indexes.

        Raises:
            BagError: a message that cannot be read or deserialised.
        """
        type_set = set(msgtypes)
        raws: list[_Raw] = []
        for index, reader in enumerate(self._readers):
            conns = self._connections(index, {topic}, type_set)
            if not conns:
                continue
            start, end = int(reader.start_time), int(reader.end_time)
            window = max(1, round(window_s * 1e9))
            while True:
                tail = list(self._raw_stream(index, conns, max(start, end - window)))
                if tail or end - window <= start:
                    break
                window *= 4
            raws.extend(tail)
        raws.sort(key=lambda item: (item[0], item[1]))
        return [self._deserialize(*item) for item in raws]

    def iter_clouds(
        self, topic: str | None = None, stride: Callable[[int, int], int] | None = None
    ) -> Iterator[CloudFrame]:
        """The clouds of a PointCloud2 or LaserScan ``topic`` (the only such topic if None).

        ``stride(height, width)`` -> k: decode only every k-th row and column of an organized
        PointCloud2 (``height > 1``) of that size (:func:`decode_xyz`'s ``stride``); None: all.

        Raises:
            BagError: no such topic (lists the topics), not a cloud topic, no cloud topic at
                all, or a message that cannot be read or decoded.
        """
        name = self._pick_topic(topic, CLOUD_TYPES, "PointCloud2 or LaserScan")
        for m in self.messages([name], CLOUD_TYPES):
            k, n_recorded = 1, -1
            decode: Callable[[Any], npt.NDArray[np.float32]] = scan_to_rays
            ranges, angles, range_max = None, None, None
            if m.msgtype == LASERSCAN:
                ranges = decode_message(m, scan_ranges)
                angles = (float(m.msg.angle_min), float(m.msg.angle_increment))
                range_max = float(m.msg.range_max)
            if m.msgtype == POINTCLOUD2:
                h, w = int(m.msg.height), int(m.msg.width)
                k = max(1, stride(h, w)) if stride is not None and h > 1 else 1
                n_recorded = h * w
                decode = partial(decode_xyz, stride=k)
            points = decode_message(m, decode)
            yield CloudFrame(
                topic=m.topic,
                stamp_s=stamp_seconds(m.msg.header.stamp),
                bag_time_s=m.bag_time_s,
                frame_id=normalise_frame(str(m.msg.header.frame_id)),
                points=points,
                stride=k,
                n_recorded=n_recorded,
                scan_ranges_m=ranges,
                scan_angles_rad=angles,
                scan_range_max_m=range_max,
            )

    def iter_joint_states(self, topic: str | None = None) -> Iterator[JointStateFrame]:
        """The ``sensor_msgs/JointState`` messages of ``topic`` (the only such topic if None).

        Raises:
            BagError: no such topic, not a JointState topic, position and name lengths that
                differ, or a message that cannot be read.
        """
        name = self._pick_topic(topic, frozenset({JOINTSTATE}), "JointState")
        for m in self.messages([name], [JOINTSTATE]):
            names = tuple(str(n) for n in m.msg.name)
            position = np.asarray(m.msg.position, dtype=np.float64)
            velocity = np.asarray(m.msg.velocity, dtype=np.float64)
            if position.shape != (len(names),) or velocity.size not in (0, len(names)):
                raise bag_error(
                    m.file,
                    f"topic {m.topic}: JointState at bag time {m.bag_time_s:.6f} s has "
                    f"{len(names)} names, {position.size} positions, {velocity.size} velocities",
                )
            yield JointStateFrame(
                stamp_s=stamp_seconds(m.msg.header.stamp),
                bag_time_s=m.bag_time_s,
                names=names,
                position=position,
                velocity=velocity,
            )

    def tf_tree(self) -> TfTree:
        """The tf tree of ``/tf_static`` and ``/tf`` (``tf2_msgs/TFMessage`` or legacy
        ``tf/tfMessage``); empty if the bags have neither.

        Raises:
            BagError: a transform that cannot be read, or with a zero quaternion.
        """
        tree = TfTree(self.source)
        for m in self.messages(["/tf_static", "/tf"], TF_TYPES):
            try:
                tree.add_message(m.msg, static=m.topic == "/tf_static")
            except ValueError as exc:
                raise bag_error(
                    m.file,
                    f"topic {m.topic}: bad transform at bag time {m.bag_time_s:.6f} s: {exc}",
                ) from exc
        return tree


def open_bags(paths: Sequence[Path], *, allow_empty: bool = False) -> BagSet:
    """Open ``paths`` (ROS 1 / ROS 2, any mix) as one :class:`BagSet`; use it in ``with``.

    Raises:
        BagError: a path that does not exist, cannot be opened, or (unless ``allow_empty``)
            holds no messages.
    """
    return BagSet(paths, allow_empty=allow_empty)


__all__ = [
    "LASERSCAN",
    "POINTCLOUD2",
    "BagMessage",
    "BagSet",
    "CloudFrame",
    "JointStateFrame",
    "StorageInfo",
    "TopicInfo",
    "bag_size_bytes",
    "open_bags",
    "resolve_bag_path",
]
