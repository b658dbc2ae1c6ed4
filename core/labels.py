"""Annotated positions against detected footprints: ``svcctl detect --labels TOPIC``.

A labels topic holds ``geometry_msgs/PoseArray`` messages of annotated positions (e.g. the leg
clusters of the leg_tracker training bags) in the cloud's frame. Each message belongs to one
cloud: the cloud with the same header stamp (within :data:`STAMP_MATCH_S`) when the message
is stamped, else the cloud nearest in bag time (the leg_tracker bags record each PoseArray
0.01-0.1 ms before its scan, the previous scan about 1 ms earlier). A position counts as
*inside* when it lies in (or on) the footprint ellipse of some person detected in that cloud.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from svcctl.core.bags.failures import bag_error
from svcctl.core.bags.messages import normalise_frame, stamp_seconds
from svcctl.core.bags.reader import BagSet
from svcctl.core.perception.ellipse import Ellipse

FloatArray = NDArray[np.float64]

POSEARRAY = "geometry_msgs/msg/PoseArray"
#: A stamped label belongs to the cloud stamped within this much of it [s].
STAMP_MATCH_S = 1e-3


@dataclass(frozen=True)
class LabelMessage:
    """One PoseArray: its header stamp (0: none) and bag time [s], frame, positions (K, 2) [m]."""

    stamp_s: float
    bag_time_s: float
    frame_id: str
    xy: FloatArray


def read_labels(bags: BagSet, topic: str) -> list[LabelMessage]:
    """Every PoseArray of ``topic``.

    Raises:
        BagError: no such topic, or not a PoseArray topic.
    """
    infos = {t.name: t for t in bags.topics()}
    name = topic if topic.startswith("/") or topic in infos else "/" + topic
    info = infos.get(name)
    if info is None or POSEARRAY not in info.msgtypes:
        what = "no such topic" if info is None else f"a {' | '.join(info.msgtypes)} topic"
        raise bag_error(bags.source, f"--labels {topic}: {what}, not geometry_msgs/PoseArray")
    out = []
    for m in bags.messages([name], [POSEARRAY]):
        xy = np.array([[p.position.x, p.position.y] for p in m.msg.poses], dtype=np.float64)
        out.append(
            LabelMessage(
                stamp_seconds(m.msg.header.stamp),
                m.bag_time_s,
                normalise_frame(str(m.msg.header.frame_id)),
                xy.reshape(-1, 2),
            )
        )
    return out


def assign_labels(
    labels: Sequence[LabelMessage], stamps_s: FloatArray, bag_times_s: FloatArray
) -> list[list[LabelMessage]]:
    """For each cloud (its header stamps and bag times [s], in order), the labels it owns."""
    owned: list[list[LabelMessage]] = [[] for _ in range(len(stamps_s))]
    if len(stamps_s) == 0:
        return owned
    for lab in labels:
        if lab.stamp_s > 0.0:
            k = int(np.argmin(np.abs(stamps_s - lab.stamp_s)))
            if abs(stamps_s[k] - lab.stamp_s) > STAMP_MATCH_S:
                continue
        else:
            k = int(np.argmin(np.abs(bag_times_s - lab.bag_time_s)))
        owned[k].append(lab)
    return owned


def inside_any(xy: FloatArray, ellipses: Sequence[Ellipse]) -> NDArray[np.bool_]:
    """Which positions (K, 2) lie in one of the ellipses (boundary included, 1e-9 slack)."""
    hit = np.zeros(xy.shape[0], dtype=bool)
    for e in ellipses:
        d = xy - e.center
        hit |= np.einsum("ij,jk,ik->i", d, e.shape, d) <= 1.0 + 1e-9
    return hit


def score(
    owned: Sequence[Sequence[LabelMessage]],
    ellipses: Sequence[Sequence[Ellipse]],
    people: Sequence[int],
    topic: str,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """(summary, per-frame entries) of the labels against the detections of each frame."""
    total = hit = labelled = 0
    per_frame: list[dict[str, Any]] = []
    n_labels: list[int] = []
    n_people: list[int] = []
    for labs, ells, n in zip(owned, ellipses, people, strict=True):
        if not labs:
            per_frame.append({"labels": None, "labels_inside": None})
            continue
        xy = np.vstack([lab.xy for lab in labs])
        inside = inside_any(xy, ells)
        total += xy.shape[0]
        hit += int(inside.sum())
        labelled += 1
        n_labels.append(xy.shape[0])
        n_people.append(n)
        per_frame.append({"labels": np.round(xy, 4).tolist(), "labels_inside": inside.tolist()})
    summary = {
        "topic": topic,
        "frames_labelled": labelled,
        "positions": total,
        "inside": hit,
        "share_inside": hit / total if total else None,
        "labels_per_labelled_frame": float(np.mean(n_labels)) if n_labels else None,
        "people_per_labelled_frame": float(np.mean(n_people)) if n_people else None,
        "rule": "a position is inside when it lies in the footprint ellipse of a person "
        "detected in its cloud",
    }
    return summary, per_frame
