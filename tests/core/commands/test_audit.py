"""`replay --audit`: planted joint-state violations are all found (time and joint), none in a
compliant recording; the robot's joints must be in the joint states."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from svcctl.core.bags.writer import (
    BagItem,
    joint_state_message,
    pointcloud2_message,
    write_bag,
)
from svcctl.core.commands.audit import audit_bags
from svcctl.core.errors import BagError

NAMES = [f"panda_joint{i}" for i in range(1, 8)]
Q0 = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]
T0_NS = 50_000_000_000  # stamps start at 50 s

SENSOR = """
name = "audit-scanner"
kind = "laser_scanner"
source = "test: 100 Hz, t_acq 10 ms, no Z_d"
rate_hz = 100.0
t_acq_s = 0.01
frame_id = "laser"
position_uncertainty_m = 0.0
[scanner]
angle_min_deg = -90.0
angle_max_deg = 90.0
angle_increment_deg = 1.0
range_min_m = 0.05
range_max_m = 9.0
"""


def write_inputs(tmp: Path) -> Path:
    """A fixed-workspace pipeline with the 100 Hz scanner profile; returns the pipeline."""
    (tmp / "scanner.toml").write_text(SENSOR)
    (tmp / "script.toml").write_text(
        'name = "nobody"\nduration_s = 1.0\n'  # the nominal run only
    )
    p = tmp / "pipe.toml"
    p.write_text(
        'name = "audit"\nsensor = "scanner.toml"\nscenario = "script.toml"\n'
        f"[trajectory]\nrepeat = 1\nq_init_rad = {Q0}\n"
        '[workspace]\nmode = "fixed"\ncenter_xy_m = [0.28, 0.0]\nradius_m = 0.56\n'
        # the clouds are the person's ring alone (no scan of the room): the whole scene
        "[perception]\nunobserved_region = false\n"
        # a rigid ring, no limbs (a replay's default C is ISO 13855's 0.85 m: real people)
        "[controller]\nlimb_reach_m = 0.0\n"
    )
    return p


def person_ring(x0: float, radius: float = 0.15) -> np.ndarray:
    """A ring of points (a torso seen by a scanner) around (x0, 0) at z = 0.3, base frame."""
    a = np.linspace(0.0, 2 * math.pi, 60, endpoint=False)
    return np.stack([x0 + radius * np.cos(a), radius * np.sin(a), np.full_like(a, 0.3)], axis=1)


def audit_bag(
    path: Path,
    planted: dict[float, dict[int, float]],
    *,
    duration_s: float = 3.0,
    separation_m: float = 0.1,
    velocities: bool = True,
) -> Path:
    """Clouds at 100 Hz of a person ``separation_m`` from the circle (frame panda_link0) and
    joint states at 100 Hz at rest, except ``planted`` {t: {joint index: qd}}."""
    items: list[BagItem] = []
    cloud = person_ring(0.28 + 0.56 + 0.15 + separation_m)
    for j in range(round(duration_s * 100)):
        stamp = T0_NS + j * 10_000_000
        msg = pointcloud2_message("ros1", cloud, stamp_ns=stamp, frame_id="panda_link0")
        items.append(("/scan_points", "sensor_msgs/msg/PointCloud2", stamp + 10_000_000, msg))
    # run time t = stamp - (first capture + t_acq) = stamp - 50.01 s
    for k in range(1, round(duration_s * 100)):
        t = round(k * 0.01, 6)
        qd = np.zeros(7)
        for i, v in planted.get(t, {}).items():
            qd[i] = v
        stamp = T0_NS + 10_000_000 + k * 10_000_000
        msg = joint_state_message(
            "ros1", stamp_ns=stamp, names=NAMES, position=Q0, velocity=qd if velocities else None
        )
        items.append(("/joint_states", "sensor_msgs/msg/JointState", stamp, msg))
    items.sort(key=lambda it: it[2])
    write_bag(path, "ros1", items)
    return path


PLANTED = {0.5: {0: 1.5}, 1.25: {2: 2.0, 4: 1.9}, 2.0: {5: 2.5}}


def test_every_planted_violation_is_found_at_its_time_and_joint(tmp_path: Path) -> None:
    pipe = write_inputs(tmp_path)
    bag = audit_bag(tmp_path / "planted.bag", PLANTED)
    out = audit_bags([bag], pipeline=pipe)
    found = {(round(v.t_s, 6), v.joint) for v in out.result.violations if v.kind == "eq5_band"}
    expected = {(t, NAMES[i]) for t, joints in PLANTED.items() for i in joints}
    assert found == expected
    # nothing elsewhere: the braking roll-out fails only where the band does
    assert {(round(v.t_s, 6), v.joint) for v in out.result.violations} == expected
    s = out.report["summary"]
    assert s["compliant"] is False
    assert s["violating_joint_states"] == len(PLANTED)
    assert s["first_violation_s"] == pytest.approx(0.5)
    band = next(v for v in out.report["violations"] if v["kind"] == "eq5_band")
    assert band["unit"] == "rad/s"
    # Eq. 5 at the aged separation: |qd_brake| = (t_col - dt - 2.5 a / j) a, a = 15 (joint 1)
    t_col = band["separation_m"] / 1.6
    assert band["limit"] == pytest.approx((t_col - 0.001 - 2.5 * 15 / 7500) * 15, abs=1e-9)
    assert 0.1 - 1.6 * 0.02 - 1e-9 <= band["separation_m"] <= 0.1 + 1e-6


def test_a_compliant_recording_has_no_violation(tmp_path: Path) -> None:
    pipe = write_inputs(tmp_path)
    out = audit_bags([audit_bag(tmp_path / "ok.bag", {})], pipeline=pipe)
    assert out.result.violations == []
    # The recorded robot never moves: no violation, and nothing tested (inconclusive).
    assert out.report["summary"]["verdict"] == "inconclusive"
    assert out.report["summary"]["task_usefulness"]["moved"] is False
    assert out.report["summary"]["joint_states"] == 299
    assert out.report["summary"]["clouds_used"] == 300


def test_velocities_left_out_are_derived_from_positions(tmp_path: Path) -> None:
    pipe = write_inputs(tmp_path)
    bag = audit_bag(tmp_path / "nov.bag", {}, velocities=False)
    assert audit_bags([bag], pipeline=pipe).result.violations == []


def test_joint_states_without_the_robots_joints_are_an_input_error(tmp_path: Path) -> None:
    pipe = write_inputs(tmp_path)
    stamp = T0_NS
    cloud = pointcloud2_message("ros1", person_ring(1.2), stamp_ns=stamp, frame_id="panda_link0")
    js = joint_state_message("ros1", stamp_ns=stamp, names=["a", "b"], position=[0.0, 0.0])
    bag = tmp_path / "other.bag"
    write_bag(
        bag,
        "ros1",
        [
            ("/c", "sensor_msgs/msg/PointCloud2", stamp, cloud),
            ("/joint_states", "sensor_msgs/msg/JointState", stamp, js),
        ],
    )
    with pytest.raises(
        BagError, match=r"lack the robot's joints panda_joint1, .*\(they name a, b\)"
    ):
        audit_bags([bag], pipeline=pipe)


def test_a_bag_without_joint_states_is_an_input_error(tmp_path: Path) -> None:
    pipe = write_inputs(tmp_path)
    stamp = T0_NS
    cloud = pointcloud2_message("ros1", person_ring(1.2), stamp_ns=stamp, frame_id="panda_link0")
    bag = tmp_path / "nojs.bag"
    write_bag(bag, "ros1", [("/c", "sensor_msgs/msg/PointCloud2", stamp, cloud)])
    with pytest.raises(BagError, match="no JointState topic"):
        audit_bags([bag], pipeline=pipe)


def test_a_cloud_older_than_the_last_one_used_is_skipped_and_listed_at_its_capture(
    tmp_path: Path,
) -> None:
    """Clouds go through the replay's measurement stream: cloud 50, stamped 1 ms before cloud
    48 and received after 49, is no measurement; it is counted and listed once."""
    pipe = write_inputs(tmp_path)
    cloud = person_ring(0.28 + 0.56 + 0.15 + 0.5)
    stamps = [T0_NS + j * 10_000_000 for j in range(100)]
    stamps[50] = stamps[48] - 1_000_000
    items: list[BagItem] = [
        (
            "/scan_points",
            "sensor_msgs/msg/PointCloud2",
            T0_NS + (j + 1) * 10_000_000,
            pointcloud2_message("ros1", cloud, stamp_ns=s, frame_id="panda_link0"),
        )
        for j, s in enumerate(stamps)
    ]
    for k in range(1, 100):
        stamp = T0_NS + (k + 1) * 10_000_000
        msg = joint_state_message("ros1", stamp_ns=stamp, names=NAMES, position=Q0)
        items.append(("/joint_states", "sensor_msgs/msg/JointState", stamp, msg))
    items.sort(key=lambda it: it[2])
    write_bag(tmp_path / "late.bag", "ros1", items)
    out = audit_bags([tmp_path / "late.bag"], pipeline=pipe)
    s = out.report["summary"]
    assert (s["clouds_used"], s["out_of_order_skipped"]) == (99, 1)
    listed = [e for e in out.report["events"] if e["kind"] == "message_out_of_order"]
    # run time: its stamp after the first cloud's (0.479 s) minus t_acq (0.01 s)
    assert listed == [{"t_s": 0.469, "kind": "message_out_of_order", "captured_s": 0.469}]
    assert out.result.violations == []
