"""inspect_bags: per topic and type, counts, frames, time span and points per message."""

from __future__ import annotations

from pathlib import Path

import pytest

from svcctl.core.bags.inspect import PointStats, inspect_bags
from svcctl.core.errors import BagError


def test_luminar_report(realbags: Path) -> None:
    path = realbags / "embag_luminar_test.bag"
    report = inspect_bags([path])
    (bag,) = report.bags
    assert (bag.file, bag.storage, bag.compression) == (str(path), "rosbag1", "lz4")
    assert bag.size_bytes == path.stat().st_size
    assert bag.message_count == 15
    assert bag.start == "2020-11-04T18:39:50.231374+00:00"
    assert bag.start_ns is not None
    assert bag.end_ns is not None
    assert bag.duration_s == pytest.approx((bag.end_ns - bag.start_ns) * 1e-9)
    assert 7.5 < bag.duration_s < 7.7
    by_name = {t.name: t for t in bag.topics}
    assert list(by_name) == ["/base_pose_ground_truth", "/base_scan", "/luminar_pointcloud"]
    cloud = by_name["/luminar_pointcloud"]
    assert cloud.msgtype == "sensor_msgs/msg/PointCloud2"
    assert cloud.count == 5
    assert cloud.frame_ids == ["luminar_lidar"]
    assert cloud.points == PointStats(min=35707, max=36457, valid_min=35707, valid_max=36457)
    assert cloud.start_s is not None
    assert cloud.end_s is not None
    assert 0.3 < cloud.end_s - cloud.start_s < 0.4
    assert by_name["/base_scan"].points == PointStats(min=90, max=90, valid_min=90, valid_max=90)
    assert by_name["/base_pose_ground_truth"].points is None
    assert cloud.rate_hz == pytest.approx(4 / (cloud.end_s - cloud.start_s))
    doc = report.json_doc()
    assert list(doc) == ["bags"]
    (bag_doc,) = doc["bags"]
    assert bag_doc["file"] == str(path)
    assert bag_doc["compression"] == "lz4"
    assert "points" not in bag_doc["topics"][0]
    assert bag_doc["topics"][2]["points"] == {
        "min": 35707,
        "max": 36457,
        "valid_min": 35707,
        "valid_max": 36457,
    }


def test_ouster_counts_its_no_return_points(realbags: Path) -> None:
    (bag,) = inspect_bags([realbags / "pointcloudset_ouster_os1_points.bag"]).bags
    (cloud,) = [t for t in bag.topics if t.points is not None]
    assert cloud.points == PointStats(min=131072, max=131072, valid_min=45716, valid_max=45809)
    (tf,) = [t for t in bag.topics if t.name == "/tf_static"]
    assert tf.frame_ids == ["os1_imu", "os1_lidar", "os1_sensor"]


def test_jsk_reports_each_tf_type_with_frames_as_recorded(realbags: Path) -> None:
    (bag,) = inspect_bags([realbags / "jsk_pcl_ros_watercan.bag"]).bags
    tf = {t.msgtype: t for t in bag.topics if t.name == "/tf"}
    assert sorted(tf) == ["tf/msg/tfMessage", "tf2_msgs/msg/TFMessage"]
    assert tf["tf/msg/tfMessage"].count == 333
    assert tf["tf2_msgs/msg/TFMessage"].count == 3199
    (cloud,) = [t for t in bag.topics if t.points is not None]
    assert cloud.frame_ids == ["/ground"]
    assert cloud.points == PointStats(min=13966, max=13966, valid_min=13966, valid_max=13966)


def test_several_bags_give_one_report_each(realbags: Path) -> None:
    """Two unrelated recordings: two sections, each with its own span (never merged)."""
    paths = [realbags / "ros_numpy_test.bag", realbags / "converted/cdcpd_merged_ros2_sqlite3"]
    first, second = inspect_bags(paths).bags
    assert [first.file, second.file] == [str(p) for p in paths]
    assert (first.storage, second.storage) == ("rosbag1", "sqlite3")
    for bag in (first, second):
        assert bag.start_ns is not None
        assert bag.end_ns is not None
        assert bag.duration_s == pytest.approx((bag.end_ns - bag.start_ns) * 1e-9)
        assert bag.message_count == sum(t.count for t in bag.topics)
    assert first.start_ns != second.start_ns
    by_name = {t.name: t for t in first.topics}
    assert by_name["/pointcloud"].frame_ids == [""]
    assert by_name["/pointcloud"].points == PointStats(
        min=100, max=100, valid_min=100, valid_max=100
    )
    assert by_name["/vector3"].frame_ids == []
    assert "/cdcpd/tracker_points" not in by_name
    tracker = {t.name: t for t in second.topics}["/cdcpd/tracker_points"]
    assert tracker.points == PointStats(min=10, max=11, valid_min=10, valid_max=11)
    assert tracker.count == 10


def test_compression_and_storage_as_stored(realbags: Path) -> None:
    (mcap,) = inspect_bags([realbags / "converted/jsk_watercan_ros2_humble_mcap"]).bags
    assert (mcap.storage, mcap.compression) == ("mcap", "zstd (chunks)")
    (zstd,) = inspect_bags([realbags / "converted/embag_luminar_ros2_sqlite3_zstd"]).bags
    assert zstd.storage == "sqlite3"
    assert zstd.compression.startswith("zstd (")


def test_an_empty_valid_bag_reports_zero_messages(realbags: Path) -> None:
    (bag,) = inspect_bags([realbags / "edge/rosbagjs_no-messages.bag"]).bags
    assert bag.message_count == 0
    assert bag.duration_s == 0.0
    assert bag.start is None
    assert all(t.count == 0 for t in bag.topics)


def test_damaged_bag_fails_like_a_replay(realbags: Path, tmp_path: Path) -> None:
    data = bytearray((realbags / "embag_luminar_test.bag").read_bytes())
    i = len(data) // 2
    data[i : i + 2000] = b"\xff" * 2000
    bad = tmp_path / "lz4.bag"
    bad.write_bytes(bytes(data))
    with pytest.raises(BagError, match=rf"^{bad}: cannot read messages: RuntimeError"):
        inspect_bags([bad])


def test_malformed_cloud_is_named(tmp_path: Path) -> None:
    import numpy as np

    from svcctl.core.bags.writer import pointcloud2_message, write_bag

    msg = pointcloud2_message("ros1", np.ones((3, 3)), stamp_ns=2_000_000_000, frame_id="cam")
    msg.fields = msg.fields[:2]  # no z
    out = tmp_path / "no_z.bag"
    write_bag(out, "ros1", [("/cloud", "sensor_msgs/msg/PointCloud2", 2_000_000_000, msg)])
    with pytest.raises(
        BagError,
        match=rf"^{out}: topic /cloud: malformed sensor_msgs/msg/PointCloud2 at bag time 2.000000 s: PointCloud2 has no field z \(fields: x, y\)$",
    ):
        inspect_bags([out])
