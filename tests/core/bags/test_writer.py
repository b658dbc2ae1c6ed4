"""write_bag in all three formats, read back; atomic, refuses to overwrite, clean on failure."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from svcctl.core.bags.laserscan import NO_RETURN_FACTOR
from svcctl.core.bags.messages import BAG_FORMATS, BagFormat
from svcctl.core.bags.reader import open_bags
from svcctl.core.bags.tf import transform_matrix
from svcctl.core.bags.writer import (
    BagItem,
    BagWriter,
    FrameTransform,
    joint_state_message,
    laserscan_message,
    pointcloud2_message,
    pose_stamped_message,
    tf_message,
    write_bag,
)
from svcctl.core.errors import BagError

NAMES = {"ros1": "rec.bag", "ros2-sqlite3": "rec_sqlite3", "ros2-mcap": "rec_mcap"}
T_BASE_CAM = transform_matrix([0.5, -0.2, 1.2], [0.0, 0.3826834, 0.0, 0.9238795])


def recording(fmt: BagFormat, n: int = 3) -> Iterator[BagItem]:
    """A small synthetic session: a static camera mount, clouds, joint states, poses, a scan."""
    yield (
        "/tf_static",
        "tf2_msgs/msg/TFMessage",
        0,
        tf_message(fmt, [FrameTransform("panda_link0", "camera", T_BASE_CAM)], stamp_ns=0),
    )
    rng = np.random.default_rng(7)
    for k in range(n):
        t = 1_000_000_000 + k * 33_333_333
        pts = rng.normal(size=(4, 5, 3)).astype(np.float32)
        pts[0, 0] = np.nan
        yield (
            "/camera/points",
            "sensor_msgs/msg/PointCloud2",
            t,
            pointcloud2_message(fmt, pts, stamp_ns=t, frame_id="camera"),
        )
        yield (
            "/joint_states",
            "sensor_msgs/msg/JointState",
            t + 1,
            joint_state_message(
                fmt,
                stamp_ns=t,
                names=[f"panda_joint{i}" for i in range(1, 8)],
                position=np.full(7, 0.1 * k),
                velocity=np.full(7, -0.2 * k),
            ),
        )
        yield (
            "/human/pose",
            "geometry_msgs/msg/PoseStamped",
            t + 2,
            pose_stamped_message(fmt, stamp_ns=t, frame_id="panda_link0", position=[k, 2, 0]),
        )
    yield (
        "/scan",
        "sensor_msgs/msg/LaserScan",
        2_000_000_000,
        laserscan_message(
            fmt,
            [1.0, np.inf, 2.0],
            stamp_ns=2_000_000_000,
            frame_id="laser",
            angle_min=0.0,
            angle_increment=np.pi / 2,
            range_min=0.05,
            range_max=10.0,
        ),
    )


@pytest.mark.parametrize("fmt", BAG_FORMATS)
def test_write_then_read_back(tmp_path: Path, fmt: BagFormat) -> None:
    out = tmp_path / NAMES[fmt]
    written = write_bag(out, fmt, recording(fmt))
    assert written.message_count == 11
    assert written.topics == {
        "/tf_static": 1,
        "/camera/points": 3,
        "/joint_states": 3,
        "/human/pose": 3,
        "/scan": 1,
    }
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]  # nothing left beside it
    expected = [item[3] for item in recording(fmt) if item[0] == "/camera/points"]
    with open_bags([out]) as bags:
        assert {t.name: t.count for t in bags.topics()} == written.topics
        frames = list(bags.iter_clouds("/camera/points"))
        assert [f.frame_id for f in frames] == ["camera"] * 3
        assert [f.stamp_s for f in frames] == pytest.approx(
            [1.0 + k * 0.033333333 for k in range(3)]
        )
        for f, msg in zip(frames, expected, strict=True):
            assert f.points.shape == (4, 5, 3)
            src = np.frombuffer(msg.data.tobytes(), "<f4").reshape(4, 5, 4)[..., :3]
            np.testing.assert_array_equal(f.points, src)
        js = list(bags.iter_joint_states())
        assert js[2].names[0] == "panda_joint1"
        np.testing.assert_allclose(js[2].position, 0.2)
        np.testing.assert_allclose(js[2].velocity, -0.4)
        (scan,) = list(bags.iter_clouds("/scan"))
        # every beam a ray; the no-return beam (+inf) just beyond range_max (REP 117)
        far = 10.0 * NO_RETURN_FACTOR
        np.testing.assert_allclose(scan.points, [[[1, 0, 0], [0, far, 0], [-2, 0, 0]]], atol=1e-5)
        assert scan.scan_range_max_m == 10.0
        np.testing.assert_allclose(
            bags.tf_tree().lookup("panda_link0", "camera"), T_BASE_CAM, atol=1e-6
        )


def test_same_data_in_all_formats_reads_equal(tmp_path: Path) -> None:
    read = []
    for fmt in BAG_FORMATS:
        out = write_bag(tmp_path / NAMES[fmt], fmt, recording(fmt)).path
        with open_bags([out]) as bags:
            read.append([(f.stamp_s, f.points) for f in bags.iter_clouds("/camera/points")])
    for other in read[1:]:
        for (ta, pa), (tb, pb) in zip(read[0], other, strict=True):
            assert ta == tb
            np.testing.assert_array_equal(pa, pb)


@pytest.mark.parametrize("fmt", BAG_FORMATS)
def test_refuses_to_overwrite_unless_forced(tmp_path: Path, fmt: BagFormat) -> None:
    out = tmp_path / NAMES[fmt]
    write_bag(out, fmt, recording(fmt, n=1))
    with pytest.raises(BagError, match=rf"^{out}: exists already; not overwriting \(use --force"):
        write_bag(out, fmt, recording(fmt, n=2))
    with open_bags([out]) as bags:
        assert len(list(bags.iter_clouds("/camera/points"))) == 1  # untouched
    write_bag(out, fmt, recording(fmt, n=2), force=True)
    with open_bags([out]) as bags:
        assert len(list(bags.iter_clouds("/camera/points"))) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]


@pytest.mark.parametrize("fmt", BAG_FORMATS)
@pytest.mark.parametrize("existing", [False, True])
def test_failure_midway_leaves_nothing_behind(
    tmp_path: Path, fmt: BagFormat, existing: bool
) -> None:
    out = tmp_path / NAMES[fmt]
    if existing:
        write_bag(out, fmt, recording(fmt, n=1))

    def dies() -> Iterator[BagItem]:
        yield from recording(fmt, n=2)
        raise RuntimeError("simulator crashed")

    with pytest.raises(RuntimeError, match="simulator crashed"):
        write_bag(out, fmt, dies(), force=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ([out.name] if existing else [])
    if existing:  # the old bag survives intact
        with open_bags([out]) as bags:
            assert len(list(bags.iter_clouds("/camera/points"))) == 1


@pytest.mark.parametrize("fmt", BAG_FORMATS)
def test_a_bag_written_message_by_message_appears_once_committed(
    tmp_path: Path, fmt: BagFormat
) -> None:
    out = tmp_path / NAMES[fmt]
    with BagWriter(out, fmt) as bag:
        for item in recording(fmt, n=2):
            bag.write(*item)
            assert not out.exists()  # staged beside it until the commit
        written = bag.commit()
    assert written.topics == {
        "/tf_static": 1, "/camera/points": 2, "/joint_states": 2, "/human/pose": 2, "/scan": 1,
    }  # fmt: skip
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]
    with open_bags([out]) as bags:
        assert len(list(bags.iter_clouds("/camera/points"))) == 2
    with BagWriter(tmp_path / ("left.bag" if fmt == "ros1" else "left"), fmt) as bag:
        for item in recording(fmt, n=1):
            bag.write(*item)
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]  # no commit: nothing


def test_message_from_the_wrong_typestore_is_named(tmp_path: Path) -> None:
    out = tmp_path / "mixed.bag"
    ros2_msg = pose_stamped_message("ros2-mcap", stamp_ns=1, frame_id="map", position=[0, 0, 0])
    with pytest.raises(
        BagError,
        match=rf"^{out}: message 0 on /pose cannot be serialised as ros1 geometry_msgs/msg/PoseStamped .*typestore_for\('ros1'\)",
    ):
        write_bag(out, "ros1", [("/pose", "geometry_msgs/msg/PoseStamped", 1, ros2_msg)])
    assert list(tmp_path.iterdir()) == []


def test_bad_items_are_named(tmp_path: Path) -> None:
    pose = pose_stamped_message("ros2-mcap", stamp_ns=1, frame_id="map", position=[0, 0, 0])
    out = tmp_path / "b"
    with pytest.raises(
        BagError,
        match=r"message 0 on /pose is geometry_msgs/msg/PoseStamped, not sensor_msgs/msg/JointState",
    ):
        write_bag(out, "ros2-mcap", [("/pose", "sensor_msgs/msg/JointState", 1, pose)])
    with pytest.raises(
        BagError, match=r"message 0 on /pose: time -5 is not a nanosecond count >= 0"
    ):
        write_bag(out, "ros2-mcap", [("/pose", "geometry_msgs/msg/PoseStamped", -5, pose)])
    assert list(tmp_path.iterdir()) == []


def test_bad_targets(tmp_path: Path) -> None:
    with pytest.raises(BagError, match=r"a ROS 1 bag must be named \*.bag"):
        write_bag(tmp_path / "rec.db3", "ros1", [])
    with pytest.raises(BagError, match=r"a ROS 2 bag folder must not be named \*.bag"):
        write_bag(tmp_path / "rec.bag", "ros2-mcap", [])
    with pytest.raises(BagError, match=r"unknown bag format 'ros3'"):
        write_bag(tmp_path / "rec", "ros3", [])  # type: ignore[arg-type]
    with pytest.raises(BagError, match=rf"folder {tmp_path / 'missing'} does not exist"):
        write_bag(tmp_path / "missing" / "rec.bag", "ros1", [])


def test_builders_check_their_inputs() -> None:
    with pytest.raises(ValueError, match="velocity has 2 values for 3 joint names"):
        joint_state_message(
            "ros1", stamp_ns=0, names=["a", "b", "c"], position=[1, 2, 3], velocity=[1, 2]
        )
    with pytest.raises(ValueError, match=r"transform a -> b is \(3, 3\), not 4x4"):
        tf_message("ros1", [FrameTransform("a", "b", np.eye(3))], stamp_ns=0)
