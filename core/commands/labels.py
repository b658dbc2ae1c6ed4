"""Annotated positions against detected footprints: ``svcctl detect --labels TOPIC``.

A labels topic holds ``geometry_msgs/PoseArray`` messages of annotated positions (e.g. the leg
clusters of the leg_tracker training bags) in the cloud's frame. Each message belongs to one
cloud: the cloud with the same header stamp (within :data:`STAMP_MATCH_S`) when the message
is stamped, else the cloud nearest in bag time (the leg_tracker bags record each PoseArray
0.01-0.1 ms before its scan, the previous scan about 1 ms earlier). A position counts as
*inside* when it lies in (or on) the footprint ellipse of some person detected in that cloud.

With a background reference, a position is *on the background* when its scan returned static
structure there (:func:`svcctl.core.perception.background.on_background`: the beam toward it
is at its reference and the position within the reference's tolerance of that range): no
detector that keeps static structure out of the people can find a leg there, so the summary
gives the share both over all positions and over those off the background, and counts them.
A position on the *bare* background
(:func:`svcctl.core.perception.background.on_bare_background`) is one where the scan shows
the background itself, with nothing 3 cm or more in front of it within 0.07 m: a leg of a
safety scanner's 70 mm test object standing there would show at least 35 mm, so nobody stands
there (an annotation on the wall, not a person at it); the summary counts them too.

People: the annotated positions of a frame are grouped into people by the legs' pairing rule
(:func:`svcctl.core.perception.legs.pair_legs`, within ``step_length_max_m``), to compare
with the people detected; a detected person *holds a label* when some annotated position lies
in its footprint.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..bags.failures import bag_error
from ..bags.messages import normalise_frame, stamp_seconds
from ..bags.reader import BagSet
from ..config.sensor_profile import LegSettings
from ..perception.ellipse import Ellipse
from ..perception.legs import pair_legs

FloatArray = NDArray[np.float64]

POSEARRAY = "geometry_msgs/msg/PoseArray"
#: A stamped label belongs to the cloud stamped within this much of it [s].
STAMP_MATCH_S = 1e-3
#: Annotated positions within this much [m] of each other pair into one person (the sensor
#: profile's ``[legs]`` step length when it has one).
DEFAULT_STEP_M = LegSettings().step_length_max_m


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


def annotated_people(xy: FloatArray, step_length_m: float) -> int:
    """How many people the positions (K, 2) of one frame are, paired as legs are."""
    if xy.shape[0] == 0:
        return 0
    return len(pair_legs(xy, np.ones(xy.shape[0], dtype=bool), step_length_m))


def score(
    owned: Sequence[Sequence[LabelMessage]],
    ellipses: Sequence[Sequence[Ellipse]],
    people: Sequence[int],
    topic: str,
    on_background: Callable[[int, FloatArray], NDArray[np.bool_]] | None = None,
    step_length_m: float = DEFAULT_STEP_M,
    on_bare: Callable[[int, FloatArray], NDArray[np.bool_]] | None = None,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """(summary, per-frame entries) of the labels against the detections of each frame.

    ``on_background(frame index, positions (K, 2))`` -> which lie on that frame's static
    background (module docstring); None: none do. ``on_bare`` likewise: which lie on its bare
    background (no leg can stand there); None: none do.
    """
    total = hit = labelled = bg = bg_hit = bare = bare_hit = 0
    per_frame: list[dict[str, Any]] = []
    n_labels: list[int] = []
    n_people: list[int] = []
    n_annotated: list[int] = []
    n_holding: list[int] = []
    for i, (labs, ells, n) in enumerate(zip(owned, ellipses, people, strict=True)):
        if not labs:
            per_frame.append({"labels": None, "labels_inside": None})
            continue
        xy = np.vstack([lab.xy for lab in labs])
        inside = inside_any(xy, ells)
        static = (
            on_background(i, xy) if on_background is not None else np.zeros(len(xy), dtype=bool)
        )
        naked = on_bare(i, xy) if on_bare is not None else np.zeros(len(xy), dtype=bool)
        bare += int(naked.sum())
        bare_hit += int((inside & naked).sum())
        total += xy.shape[0]
        hit += int(inside.sum())
        bg += int(static.sum())
        bg_hit += int((inside & static).sum())
        labelled += 1
        n_labels.append(xy.shape[0])
        n_people.append(n)
        n_annotated.append(annotated_people(xy, step_length_m))
        n_holding.append(sum(bool(inside_any(xy, [e]).any()) for e in ells))
        entry: dict[str, Any] = {
            "labels": np.round(xy, 4).tolist(),
            "labels_inside": inside.tolist(),
        }
        if on_background is not None:
            entry["labels_on_background"] = static.tolist()
        if on_bare is not None:
            entry["labels_on_bare_background"] = naked.tolist()
        per_frame.append(entry)
    off = total - bg

    def mean(v: list[int]) -> float | None:
        return float(np.mean(v)) if v else None

    summary = {
        "topic": topic,
        "frames_labelled": labelled,
        "positions": total,
        "inside": hit,
        "share_inside": hit / total if total else None,
        "on_background": bg if on_background is not None else None,
        "inside_off_background": hit - bg_hit if on_background is not None else None,
        "share_inside_off_background": (hit - bg_hit) / off
        if on_background is not None and off
        else None,
        "on_bare_background": bare if on_bare is not None else None,
        "share_inside_off_bare_background": (hit - bare_hit) / (total - bare)
        if on_bare is not None and total > bare
        else None,
        "labels_per_labelled_frame": mean(n_labels),
        "annotated_people_per_labelled_frame": mean(n_annotated),
        "people_per_labelled_frame": mean(n_people),
        "people_holding_a_label_per_labelled_frame": mean(n_holding),
        "rule": "a position is inside when it lies in the footprint ellipse of a person "
        "detected in its cloud; on the background when its scan returned static structure "
        "there (the beam toward it at its reference, the position within the tolerance); on "
        "the bare background when also no return within 0.07 m of it lies 3 cm or more in "
        "front of the reference (a 70 mm leg there would show 35 mm); "
        f"annotated people: positions paired within {step_length_m} m as legs are",
    }
    return summary, per_frame
