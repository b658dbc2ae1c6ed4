"""What is in each bag, like ``ros2 bag info``: file, storage, compression, size, start and end
(ISO 8601, UTC), duration, and per topic and type the count, rate, frames, time span and points
per cloud. Several bags give one report each (never merged: unrelated recordings have unrelated
clocks).

Every message is read (streamed) and deserialised, so a damaged bag fails here as it would in
a replay, with the same one-line :class:`BagError`. Frame ids are reported as recorded
(``/ground`` keeps its slash); for tf topics they are the parent and child frames.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from .failures import bag_error
from .laserscan import scan_valid_mask
from .messages import CLOUD_TYPES, POINTCLOUD2, TF_TYPES
from .pointcloud2 import count_valid, decode_xyz
from .reader import BagMessage, decode_message, open_bags


class PointStats(BaseModel):
    """Points per message of a cloud or scan topic: all of them, and real returns only."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    min: int = Field(description="fewest points in one message (height x width, or beams)")
    max: int = Field(description="most points in one message")
    valid_min: int = Field(description="fewest real returns in one message (finite, not 0,0,0)")
    valid_max: int = Field(description="most real returns in one message")


class TopicReport(BaseModel):
    """One topic and message type of the bags."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    msgtype: str = Field(description="ROS 2 style type name, e.g. sensor_msgs/msg/PointCloud2")
    count: int = Field(description="messages read")
    frame_ids: list[str] = Field(description="header frame ids seen, sorted, as recorded")
    start_s: float | None = Field(description="receive time of the first message [s]")
    end_s: float | None = Field(description="receive time of the last message [s]")
    rate_hz: float | None = Field(
        description="mean message rate (count - 1) / span [Hz]; None below two messages"
    )
    points: PointStats | None = Field(description="PointCloud2 and LaserScan topics only")


class BagReport(BaseModel):
    """One bag, as ``ros2 bag info`` shows it; topics sorted by name then type."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    file: str = Field(description="the path as given")
    storage: str = Field(description="rosbag1, sqlite3 or mcap")
    compression: str = Field(description="none, lz4, bz2, zstd (message), zstd (chunks), ...")
    size_bytes: int = Field(description="bytes on disk (every file of a ROS 2 bag folder)")
    start: str | None = Field(description="receive time of the first message, ISO 8601 UTC")
    end: str | None = Field(description="receive time of the last message, ISO 8601 UTC")
    start_ns: int | None = Field(description="the same as nanoseconds since the epoch [ns]")
    end_ns: int | None = Field(description="[ns]")
    start_s: float | None = Field(description="the same as seconds since the epoch [s]")
    end_s: float | None = Field(description="[s]")
    duration_s: float = Field(description="end - start [s]; 0 for an empty bag")
    message_count: int
    topics: list[TopicReport]

    def json_doc(self) -> dict[str, Any]:
        """This bag in ``svcctl inspect --json``; ``points`` only on cloud and scan topics."""
        doc = self.model_dump(exclude={"topics"})
        topics = []
        for t in self.topics:
            d = t.model_dump(exclude={"points"})
            if t.points is not None:
                d["points"] = t.points.model_dump()
            topics.append(d)
        doc["topics"] = topics
        return doc


class InspectReport(BaseModel):
    """One :class:`BagReport` per bag, in the order given."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    bags: list[BagReport]

    def json_doc(self) -> dict[str, Any]:
        """The ``svcctl inspect --json`` document: ``{"bags": [{"file": ..., "topics": [...]}]}``."""
        return {"bags": [b.json_doc() for b in self.bags]}


@dataclass
class _Tally:
    count: int = 0
    frames: set[str] = field(default_factory=set)
    start_ns: int | None = None
    end_ns: int | None = None
    totals: list[int] = field(default_factory=list)
    valids: list[int] = field(default_factory=list)


def _cloud_counts(msg: Any) -> tuple[int, int]:
    return int(msg.height) * int(msg.width), count_valid(decode_xyz(msg))


def _scan_counts(msg: Any) -> tuple[int, int]:
    mask = scan_valid_mask(msg)
    return int(mask.size), int(mask.sum())


def _points_in(m: BagMessage) -> tuple[int, int]:
    """(points, real returns) of one PointCloud2 or LaserScan message."""
    return decode_message(m, _cloud_counts if m.msgtype == POINTCLOUD2 else _scan_counts)


def _frames_of(m: BagMessage) -> set[str]:
    if m.msgtype in TF_TYPES:
        out: set[str] = set()
        for ts in m.msg.transforms:
            out.update((str(ts.header.frame_id), str(ts.child_frame_id)))
        return out
    header = getattr(m.msg, "header", None)
    frame = getattr(header, "frame_id", None)
    return {str(frame)} if isinstance(frame, str) else set()


def iso_utc(t_ns: int | None) -> str | None:
    """A receive time [ns since the epoch] as ISO 8601 in UTC, to the microsecond (truncated)."""
    if t_ns is None:
        return None
    day = datetime.fromtimestamp(t_ns // 10**9, tz=UTC)
    return day.replace(microsecond=(t_ns % 10**9) // 1000).isoformat(timespec="microseconds")


def _rate_hz(t: _Tally) -> float | None:
    if t.count < 2 or t.start_ns is None or t.end_ns is None or t.end_ns <= t.start_ns:
        return None
    return (t.count - 1) / ((t.end_ns - t.start_ns) * 1e-9)


def inspect_bag(path: Path) -> BagReport:
    """Read every message of one bag and summarise it and each of its topics and types.

    A valid bag without messages is a report with 0 messages (as ``ros2 bag info`` says).

    Raises:
        BagError: a bag that cannot be opened or fails mid-read.
    """
    tallies: dict[tuple[str, str], _Tally] = {}
    with open_bags([path], allow_empty=True) as bags:
        (storage,) = bags.storage()
        for info in bags.topics():
            for msgtype in info.msgtypes:
                tallies[(info.name, msgtype)] = _Tally()
        for m in bags.messages():
            tally = tallies.setdefault((m.topic, m.msgtype), _Tally())
            tally.count += 1
            tally.frames |= _frames_of(m)
            tally.start_ns = m.t_ns if tally.start_ns is None else min(tally.start_ns, m.t_ns)
            tally.end_ns = m.t_ns if tally.end_ns is None else max(tally.end_ns, m.t_ns)
            if m.msgtype in CLOUD_TYPES:
                total, valid = _points_in(m)
                tally.totals.append(total)
                tally.valids.append(valid)
    topics = [
        TopicReport(
            name=name,
            msgtype=msgtype,
            count=t.count,
            frame_ids=sorted(t.frames),
            start_s=None if t.start_ns is None else t.start_ns * 1e-9,
            end_s=None if t.end_ns is None else t.end_ns * 1e-9,
            rate_hz=_rate_hz(t),
            points=(
                PointStats(
                    min=min(t.totals),
                    max=max(t.totals),
                    valid_min=min(t.valids),
                    valid_max=max(t.valids),
                )
                if msgtype in CLOUD_TYPES and t.totals
                else None
            ),
        )
        for (name, msgtype), t in sorted(tallies.items())
    ]
    starts = [t.start_ns for t in tallies.values() if t.start_ns is not None]
    ends = [t.end_ns for t in tallies.values() if t.end_ns is not None]
    start_ns = min(starts) if starts else None
    end_ns = max(ends) if ends else None
    return BagReport(
        file=str(path),
        storage=storage.storage,
        compression=storage.compression,
        size_bytes=storage.size_bytes,
        start=iso_utc(start_ns),
        end=iso_utc(end_ns),
        start_ns=start_ns,
        end_ns=end_ns,
        start_s=None if start_ns is None else start_ns * 1e-9,
        end_s=None if end_ns is None else end_ns * 1e-9,
        duration_s=0.0 if start_ns is None or end_ns is None else (end_ns - start_ns) * 1e-9,
        message_count=sum(t.count for t in tallies.values()),
        topics=topics,
    )


def inspect_bags(paths: Sequence[Path]) -> InspectReport:
    """:func:`inspect_bag` of each of ``paths``, in order (a first bad bag stops the rest).

    Raises:
        BagError: no bag given, or a bag that cannot be opened or fails mid-read.
    """
    if not paths:
        raise bag_error(None, "no bag given")
    return InspectReport(bags=[inspect_bag(Path(p)) for p in paths])
