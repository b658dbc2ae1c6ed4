"""`detect` on the project's own synthetic laser recording: the robot's own returns are removed
with the recorded joint states, and the one person found is where /person/pose says (issue 22)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from svcctl.core.bags.reader import open_bags
from svcctl.core.commands.detect import detect_bags

BAG = Path(__file__).resolve().parents[3] / "recordings" / "paper-walk-in-laser.bag"


def test_self_filter_from_joint_states_and_the_person_where_the_truth_is() -> None:
    out = detect_bags([BAG], sensor="laser-scanner")
    doc = out.doc
    assert doc["self_filter"] == "the robot at its latest joint state of /joint_states"
    assert doc["placed"] == {"laser": "tf"}
    truth: dict[float, np.ndarray] = {}
    with open_bags([BAG]) as bags:
        for m in bags.messages(["/person/pose"]):
            stamp = m.msg.header.stamp.sec + m.msg.header.stamp.nanosec * 1e-9
            truth[round(stamp, 6)] = np.array([m.msg.pose.position.x, m.msg.pose.position.y])
    counts = [len(f["people"]) for f in doc["frames"]]
    assert len(counts) == 201
    assert set(counts) == {0, 1}  # never the robot as well
    # The scanner on its post faces the robot: the person is seen once in front of it.
    assert counts.count(1) >= 100
    first = counts.index(1)
    assert counts[first:] == [1] * (201 - first)  # and from then on in every scan
    for f in doc["frames"][first:]:
        (p,) = f["people"]
        true_xy = truth[round(f["stamp_s"], 6)]
        # the scanner sees the legs' near side: the footprint's centre within a leg's reach
        assert np.linalg.norm(np.array(p["base"]["center_xy_m"]) - true_xy) < 0.35
