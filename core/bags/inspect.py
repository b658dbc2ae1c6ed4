"""What is in a set of bags: per topic and type, counts, frames, time span, points per cloud.

Every message is read (streamed) and deserialised, so a damaged bag fails here as it would in
a replay, with the same one-line :class:`BagError`. Frame ids are reported as recorded
(``/ground`` keeps its slash); for tf topics they are the parent and child frames.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from svcctl.core.bags.laserscan import scan_valid_mask
from svcctl.core.bags.messages import CLOUD_TYPES, POINTCLOUD2, TF_TYPES
from svcctl.core.bags.pointcloud2 import count_valid, decode_xyz
from svcctl.core.bags.reader import BagMessage, decode_message, open_bags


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
    points: PointStats | None = Field(description="PointCloud2 and LaserScan topics only")


class InspectReport(BaseModel):
    """Every topic of the inspected bags, sorted by name then type."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    files: list[str]
    topics: list[TopicReport]

    def json_doc(self) -> dict[str, Any]:
        """The ``svcctl inspect --json`` document: ``{"topics": [...]}``; ``points`` only on
        cloud and scan topics."""
        topics = []
        for t in self.topics:
            doc = t.model_dump(exclude={"points"})
            if t.points is not None:
                doc["points"] = t.points.model_dump()
            topics.append(doc)
        return {"topics": topics}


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


def inspect_bags(paths: Sequence[Path]) -> InspectReport:
    """Read every message of ``paths`` and summarise each topic and type.

    Raises:
        BagError: a bag that cannot be opened, has no messages, or fails mid-read.
    """
    tallies: dict[tuple[str, str], _Tally] = {}
    with open_bags(paths) as bags:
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
        files = [str(f) for f in bags.files]
    topics = [
        TopicReport(
            name=name,
            msgtype=msgtype,
            count=t.count,
            frame_ids=sorted(t.frames),
            start_s=None if t.start_ns is None else t.start_ns * 1e-9,
            end_s=None if t.end_ns is None else t.end_ns * 1e-9,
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
    return InspectReport(files=files, topics=topics)
