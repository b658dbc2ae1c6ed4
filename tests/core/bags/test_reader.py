"""Reading the real third-party bags in every container, and every way a bag can be broken."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from svcctl.core.bags.pointcloud2 import count_valid
from svcctl.core.bags.reader import CloudFrame, open_bags, resolve_bag_path
from svcctl.core.bags.writer import pose_stamped_message, write_bag
from svcctl.core.errors import BagError

LUMINAR = [35707, 36055, 36267, 36457, 36336]  # points per /luminar_pointcloud message
OUSTER_VALID = [45716, 45809]  # of 2048 x 64 = 131,072; the rest are (0, 0, 0) "no return"

#: bag (relative to realbags) -> (topic, frame, points per message, organized shape or None)
EXPECTED = {
    "embag_luminar_test.bag": ("/luminar_pointcloud", "luminar_lidar", LUMINAR, None),
    "converted/embag_luminar_ros2_mcap": ("/luminar_pointcloud", "luminar_lidar", LUMINAR, None),
    "converted/embag_luminar_ros2_mcap/embag_luminar_ros2_mcap.mcap": (
        "/luminar_pointcloud",
        "luminar_lidar",
        LUMINAR,
        None,
    ),
    "converted/embag_luminar_ros2_sqlite3_zstd": (
        "/luminar_pointcloud",
        "luminar_lidar",
        LUMINAR,
        None,
    ),
    "converted/embag_luminar_ros2_sqlite3_zstd/embag_luminar_ros2_sqlite3_zstd.db3.zstd": (
        "/luminar_pointcloud",
        "luminar_lidar",
        LUMINAR,
        None,
    ),
    "pointcloudset_ouster_os1_points.bag": (
        "/os1_cloud_node/points",
        "os1_lidar",
        [131072, 131072],
        (64, 2048, 3),
    ),
    "jsk_pcl_ros_watercan.bag": (
        "/euclidean_cluster_indices_decomposer/output00",
        "ground",
        [13966],
        None,
    ),
    "converted/jsk_watercan_ros2_humble_mcap": (
        "/euclidean_cluster_indices_decomposer/output00",
        "ground",
        [13966],
        None,
    ),
    "cdcpd_rope_example_10_points.bag": (
        "/cdcpd/tracker_points",
        "kinect2_tripodA_rgb_optical_frame",
        [10] * 7,
        None,
    ),
    "cdcpd_rope_example_11_points.bag": (
        "/cdcpd/tracker_points",
        "kinect2_tripodA_rgb_optical_frame",
        [11] * 3,
        None,
    ),
    "converted/cdcpd_merged_ros2_sqlite3": (
        "/cdcpd/tracker_points",
        "kinect2_tripodA_rgb_optical_frame",
        [10] * 7 + [11] * 3,
        None,
    ),
    "converted/cdcpd_merged_ros2_sqlite3/cdcpd_merged_ros2_sqlite3.db3": (
        "/cdcpd/tracker_points",
        "kinect2_tripodA_rgb_optical_frame",
        [10] * 7 + [11] * 3,
        None,
    ),
    "converted/cdcpd_merged_ros2_sqlite3/metadata.yaml": (
        "/cdcpd/tracker_points",
        "kinect2_tripodA_rgb_optical_frame",
        [10] * 7 + [11] * 3,
        None,
    ),
    "ros_numpy_test.bag": ("/pointcloud", "", [100], None),
}


def clouds(paths: list[Path], topic: str | None = None) -> list[CloudFrame]:
    with open_bags(paths) as bags:
        return list(bags.iter_clouds(topic))


@pytest.mark.parametrize("bag", sorted(EXPECTED))
def test_every_real_bag_reads_with_its_point_counts(realbags: Path, bag: str) -> None:
    topic, frame, counts, organized = EXPECTED[bag]
    frames = clouds([realbags / bag], topic)
    assert [f.points.shape[:-1] for f in frames] == [
        organized[:2] if organized else (n,) for n in counts
    ]
    assert {f.frame_id for f in frames} == {frame}
    for f in frames:
        assert f.topic == topic
        assert f.points.dtype == np.float32
        assert f.points.shape[-1] == 3
    assert [f.bag_time_s for f in frames] == sorted(f.bag_time_s for f in frames)
    if organized is None:
        assert [count_valid(f.points) for f in frames] == counts  # no NaN/zero points in these


def test_every_real_bag_and_container_is_accepted_whole(realbags: Path) -> None:
    """Every file and folder of the collection opens; all its messages deserialise."""
    bags = sorted(realbags.glob("*.bag"))
    bags += sorted((realbags / "converted").iterdir())
    assert len(bags) == 10
    for bag in bags:
        with open_bags([bag]) as b:
            topics = b.topics()
            n = sum(1 for _ in b.messages())
        assert n == sum(t.count for t in topics) > 0, bag


def test_ouster_is_organized_with_no_return_zeros_as_nan(realbags: Path) -> None:
    with open_bags([realbags / "pointcloudset_ouster_os1_points.bag"]) as bags:
        raw = [m.msg for m in bags.messages(["/os1_cloud_node/points"])]
        frames = list(bags.iter_clouds())
    assert [count_valid(f.points) for f in frames] == OUSTER_VALID
    for msg, f in zip(raw, frames, strict=True):
        assert msg.is_dense  # the driver says dense ...
        xyz = np.ndarray(
            (64, 2048, 3), "<f4", msg.data, 0, (msg.row_step, msg.point_step, 4)
        )  # fields x, y, z are float32 at offsets 0, 4, 8
        zeros = (xyz == 0).all(axis=-1)
        assert 85_000 < zeros.sum() < 85_500  # ... yet ~85k points are (0, 0, 0)
        assert np.isnan(f.points[zeros]).all()
        np.testing.assert_array_equal(f.points[~zeros], xyz[~zeros])


def test_watercan_keeps_stamp_and_strips_the_frame_slash(realbags: Path) -> None:
    (f,) = clouds([realbags / "jsk_pcl_ros_watercan.bag"])
    assert f.frame_id == "ground"
    assert f.stamp_s == pytest.approx(1527240251.981, abs=1e-3)
    assert abs(f.bag_time_s - f.stamp_s) < 10


@pytest.mark.parametrize(
    ("ros1", "ros2"),
    [
        ("embag_luminar_test.bag", "converted/embag_luminar_ros2_mcap"),
        ("embag_luminar_test.bag", "converted/embag_luminar_ros2_sqlite3_zstd"),
        ("jsk_pcl_ros_watercan.bag", "converted/jsk_watercan_ros2_humble_mcap"),
    ],
)
def test_same_data_in_other_containers_is_equal(realbags: Path, ros1: str, ros2: str) -> None:
    a, b = clouds([realbags / ros1], EXPECTED[ros1][0]), clouds([realbags / ros2])
    assert len(a) == len(b)
    for fa, fb in zip(a, b, strict=True):
        assert (fa.stamp_s, fa.frame_id) == (fb.stamp_s, fb.frame_id)
        np.testing.assert_array_equal(fa.points, fb.points)


def test_several_bags_at_once_merge_by_time(realbags: Path) -> None:
    ros1 = clouds(
        [
            realbags / "cdcpd_rope_example_11_points.bag",
            realbags / "cdcpd_rope_example_10_points.bag",
        ]
    )
    merged = clouds([realbags / "converted/cdcpd_merged_ros2_sqlite3"])
    assert [f.points.shape[0] for f in ros1] == [10] * 7 + [11] * 3
    for fa, fb in zip(ros1, merged, strict=True):
        assert fa.stamp_s == fb.stamp_s
        np.testing.assert_array_equal(fa.points, fb.points)
    # ROS 1 and ROS 2 bags mixed in one set.
    with open_bags(
        [
            realbags / "cdcpd_rope_example_10_points.bag",
            realbags / "converted/embag_luminar_ros2_mcap",
        ]
    ) as bags:
        names = [t.name for t in bags.topics()]
        times = [m.t_ns for m in bags.messages()]
    assert names == ["/cdcpd/tracker_points", "/luminar_pointcloud"]
    assert times == sorted(times)
    assert len(times) == 12


def test_path_resolution(realbags: Path, tmp_path: Path) -> None:
    conv = realbags / "converted"
    assert resolve_bag_path(conv / "embag_luminar_ros2_mcap") == conv / "embag_luminar_ros2_mcap"
    zstd = conv / "embag_luminar_ros2_sqlite3_zstd"
    assert resolve_bag_path(zstd / "embag_luminar_ros2_sqlite3_zstd.db3.zstd") == zstd
    mcap = conv / "embag_luminar_ros2_mcap/embag_luminar_ros2_mcap.mcap"
    assert resolve_bag_path(mcap) == mcap.parent  # listed in its metadata.yaml
    bare = tmp_path / "bare.db3"
    shutil.copy(conv / "cdcpd_merged_ros2_sqlite3/cdcpd_merged_ros2_sqlite3.db3", bare)
    assert resolve_bag_path(bare) == bare
    assert [f.points.shape[0] for f in clouds([bare])] == [10] * 7 + [11] * 3
    # A folder with one storage file and no metadata.yaml: the file is read bare.
    loose = tmp_path / "loose"
    loose.mkdir()
    shutil.copy(conv / "embag_luminar_ros2_mcap/embag_luminar_ros2_mcap.mcap", loose / "x.mcap")
    assert resolve_bag_path(loose) == loose / "x.mcap"
    assert [f.points.shape[0] for f in clouds([loose])] == LUMINAR


# --- failures ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("bag", "match"),
    [
        (
            "edge/bwi_moveit_utils_grab_damaged_index.bag",
            r"cannot open bag: Bag index looks damaged",
        ),
        ("edge/rosbagjs_empty-file.bag", r"cannot open bag: .*seems to be empty"),
        ("edge/rosbagjs_no-messages.bag", r"bag contains no messages"),
        ("pointcloudset_test_ros1profile.mcap", r"Profile is not ros2.*ROS 1-profile MCAP"),
    ],
)
def test_broken_real_bags_are_one_line_bag_errors(realbags: Path, bag: str, match: str) -> None:
    path = realbags / bag
    with pytest.raises(BagError, match=match) as info:
        open_bags([path])
    assert str(info.value).startswith(f"{path}: ")
    assert info.value.file == str(path)
    assert info.value.lines() == [str(info.value)]
    assert "\n" not in str(info.value)


def test_a_bad_bag_among_good_ones_is_named(realbags: Path) -> None:
    bad = realbags / "edge/rosbagjs_empty-file.bag"
    with pytest.raises(BagError, match=rf"^{bad}: cannot open bag"):
        open_bags([realbags / "cdcpd_rope_example_10_points.bag", bad])


def test_paths_that_are_not_bags(tmp_path: Path) -> None:
    with pytest.raises(BagError, match=rf"^{tmp_path / 'nope.bag'}: no such file or directory$"):
        open_bags([tmp_path / "nope.bag"])
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(BagError, match=r"notes.txt: unrecognised bag format"):
        open_bags([tmp_path / "notes.txt"])
    (tmp_path / "empty_dir").mkdir()
    with pytest.raises(BagError, match=r"empty_dir: not a ROS 2 bag folder: no metadata.yaml"):
        open_bags([tmp_path / "empty_dir"])
    (tmp_path / "garbage.bag").write_bytes(b"#ROSBAG V2.0\n" + b"\x07" * 100)
    with pytest.raises(BagError, match=r"garbage.bag: cannot open bag"):
        open_bags([tmp_path / "garbage.bag"])
    with pytest.raises(BagError, match="no bag given"):
        open_bags([])


@pytest.mark.parametrize("fraction", [0.1, 0.5, 0.99])
def test_truncated_ros1_bag_fails_on_open(realbags: Path, tmp_path: Path, fraction: float) -> None:
    data = (realbags / "embag_luminar_test.bag").read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(BagError, match=rf"^{cut}: cannot open bag: Bag index looks damaged"):
        open_bags([cut])


def test_truncated_sqlite3_bag_fails_mid_iteration(realbags: Path, tmp_path: Path) -> None:
    src = realbags / "converted/cdcpd_merged_ros2_sqlite3/cdcpd_merged_ros2_sqlite3.db3"
    data = src.read_bytes()
    cut = tmp_path / "cut.db3"
    cut.write_bytes(data[: int(len(data) * 0.9)])
    bags = open_bags([cut])  # the index still reads: the damage shows only in the data
    with bags, pytest.raises(BagError, match=rf"^{cut}: cannot read messages: CorruptError"):
        list(bags.iter_clouds())


def test_damaged_lz4_chunk_fails_mid_iteration_after_good_frames(
    realbags: Path, tmp_path: Path
) -> None:
    data = bytearray((realbags / "embag_luminar_test.bag").read_bytes())
    i = len(data) // 2
    data[i : i + 2000] = b"\xff" * 2000
    bad = tmp_path / "lz4.bag"
    bad.write_bytes(bytes(data))
    with open_bags([bad]) as bags:
        frames = bags.iter_clouds("/luminar_pointcloud")
        first = next(frames)
        assert first.points.shape == (LUMINAR[0], 3)
        with pytest.raises(
            BagError, match=rf"^{bad}: cannot read messages: RuntimeError: LZ4F_decompress failed"
        ):
            list(frames)


@pytest.mark.parametrize(
    ("fraction", "match"),
    [
        (0.3, r"cannot read messages: OSError: Invalid data stream"),  # bz2, mid-iteration
        (0.5, r"cannot open bag: AssertionError"),  # a damaged connection record
    ],
)
def test_damaged_bz2_bag(realbags: Path, tmp_path: Path, fraction: float, match: str) -> None:
    data = bytearray((realbags / "pointcloudset_ouster_os1_points.bag").read_bytes())
    i = int(len(data) * fraction)
    data[i : i + 2000] = b"\xff" * 2000
    bad = tmp_path / "bz2.bag"
    bad.write_bytes(bytes(data))
    with pytest.raises(BagError, match=rf"^{bad}: {match}"), open_bags([bad]) as bags:
        list(bags.iter_clouds())


def test_missing_topic_lists_the_topics(realbags: Path) -> None:
    path = realbags / "embag_luminar_test.bag"
    with open_bags([path]) as bags:
        with pytest.raises(
            BagError,
            match=rf"^{path}: no topic '/points' \(topics: /base_pose_ground_truth \(nav_msgs/msg/Odometry\), /base_scan \(sensor_msgs/msg/LaserScan\), /luminar_pointcloud \(sensor_msgs/msg/PointCloud2\)\)$",
        ):
            list(bags.iter_clouds("/points"))
        with pytest.raises(
            BagError,
            match=r"several PointCloud2 or LaserScan topics \(/base_scan, /luminar_pointcloud\); choose one",
        ):
            list(bags.iter_clouds())
        with pytest.raises(
            BagError,
            match=r"topic /base_pose_ground_truth is nav_msgs/msg/Odometry, not a PointCloud2 or LaserScan topic",
        ):
            list(bags.iter_clouds("/base_pose_ground_truth"))
        with pytest.raises(BagError, match=r"no JointState topic \(topics: /base_pose"):
            list(bags.iter_joint_states())
        assert (
            len(list(bags.iter_clouds("luminar_pointcloud"))) == 5
        )  # the leading slash is optional


def test_bag_without_clouds(tmp_path: Path) -> None:
    out = tmp_path / "poses.bag"
    write_bag(
        out,
        "ros1",
        [
            (
                "/pose",
                "geometry_msgs/msg/PoseStamped",
                1,
                pose_stamped_message("ros1", stamp_ns=1, frame_id="map", position=[1, 2, 3]),
            )
        ],
    )
    with (
        open_bags([out]) as bags,
        pytest.raises(
            BagError,
            match=rf"^{out}: no PointCloud2 or LaserScan topic \(topics: /pose \(geometry_msgs/msg/PoseStamped\)\)$",
        ),
    ):
        list(bags.iter_clouds())


def test_malformed_cloud_message_names_file_and_topic(tmp_path: Path) -> None:
    from svcctl.core.bags.writer import pointcloud2_message

    msg = pointcloud2_message("ros2-mcap", np.ones((4, 3)), stamp_ns=1, frame_id="cam")
    msg.row_step = 8  # shorter than one point
    out = tmp_path / "bad_cloud"
    write_bag(out, "ros2-mcap", [("/cloud", "sensor_msgs/msg/PointCloud2", 1, msg)])
    with (
        open_bags([out]) as bags,
        pytest.raises(
            BagError,
            match=rf"^{out}: topic /cloud: malformed sensor_msgs/msg/PointCloud2 at bag time 0.000000 s: PointCloud2 row_step 8 is shorter",
        ),
    ):
        list(bags.iter_clouds())


def test_joint_state_with_mismatched_lengths_is_named(tmp_path: Path) -> None:
    from svcctl.core.bags.messages import make_header, typestore_for

    ts = typestore_for("ros2-sqlite3")
    msg = ts.types["sensor_msgs/msg/JointState"](
        header=make_header(ts, 1, ""),
        name=["a", "b"],
        position=np.zeros(3),
        velocity=np.zeros(0),
        effort=np.zeros(0),
    )
    out = tmp_path / "js"
    write_bag(out, "ros2-sqlite3", [("/joint_states", "sensor_msgs/msg/JointState", 1, msg)])
    with (
        open_bags([out]) as bags,
        pytest.raises(
            BagError,
            match=rf"^{out}: topic /joint_states: JointState at bag time 0.000000 s has 2 names, 3 positions, 0 velocities$",
        ),
    ):
        list(bags.iter_joint_states("/joint_states"))


@pytest.mark.parametrize("storage", ["SQLITE3", "MCAP"])
def test_message_compressed_ros2_bag_reads_from_folder_or_file(
    tmp_path: Path, storage: str
) -> None:
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

    from svcctl.core.bags.messages import typestore_for
    from svcctl.core.bags.writer import pointcloud2_message

    ts = typestore_for("ros2-mcap")
    pts = np.arange(12, dtype=np.float32).reshape(4, 3) + 1
    out = tmp_path / "zstd_messages"
    writer = Writer(out, version=9, storage_plugin=StoragePlugin[storage])
    writer.set_compression(CompressionMode.MESSAGE, CompressionFormat.ZSTD)
    with writer:
        conn = writer.add_connection("/cloud", "sensor_msgs/msg/PointCloud2", typestore=ts)
        msg = pointcloud2_message("ros2-mcap", pts, stamp_ns=5, frame_id="cam")
        writer.write(conn, 5, ts.serialize_cdr(msg, "sensor_msgs/msg/PointCloud2"))
    (file,) = [p for p in out.iterdir() if p.name != "metadata.yaml"]
    for path in (out, file, out / "metadata.yaml"):
        (frame,) = clouds([path])
        np.testing.assert_array_equal(frame.points, pts)


def test_uncompressed_ros1_bags_are_read_in_place_with_rosbags_bytes(realbags: Path) -> None:
    # The in-place reader (reader._MappedRos1) must hand out exactly what rosbags' reader does:
    # every message of every topic, same connection, receive time and bytes, also from a start.
    mapped = 0
    for bag in sorted(realbags.rglob("*.bag")):
        try:
            bags = open_bags([bag])
        except BagError:
            continue  # the broken bags of the tests above
        with bags:
            inner, fast = bags._readers[0], bags._mapped[0]
            if fast is None:
                continue
            mapped += 1
            conns = list(inner.connections)
            want = [(c.id, t, bytes(d)) for c, t, d in inner.messages(connections=conns)]
            got = [(c.id, t, bytes(d)) for c, t, d in fast.messages(conns, None)]
            assert got == want
            start = want[len(want) // 2][1]
            late = [(c.id, t) for c, t, _ in inner.messages(connections=conns[:1], start=start)]
            assert [(c.id, t) for c, t, _ in fast.messages(conns[:1], start)] == late
    assert mapped >= 3
