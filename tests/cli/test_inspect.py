"""``svcctl inspect`` through ``main``: the table, the JSON document, and one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from svcctl.cli.main import main

REALBAGS = (Path(__file__).resolve().parents[1] / "data" / "realbags").resolve()
KEYS = ["name", "msgtype", "count", "frame_ids", "start_s", "end_s", "rate_hz"]
BAG_KEYS = [
    "file", "storage", "compression", "size_bytes", "start", "end", "start_ns", "end_ns",
    "start_s", "end_s", "duration_s", "message_count", "topics",
]  # fmt: skip


def test_json_on_a_real_bag_has_the_contract_keys(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["inspect", str(REALBAGS / "embag_luminar_test.bag"), "--json"]) == 0
    out, err = capsys.readouterr()
    doc = json.loads(out)  # exactly one document
    assert list(doc) == ["bags"]
    (bag,) = doc["bags"]
    assert list(bag) == BAG_KEYS
    assert bag["file"] == str(REALBAGS / "embag_luminar_test.bag")
    assert (bag["storage"], bag["compression"], bag["message_count"]) == ("rosbag1", "lz4", 15)
    assert bag["start"] == "2020-11-04T18:39:50.231374+00:00"
    for t in bag["topics"]:
        is_cloud = t["msgtype"] in ("sensor_msgs/msg/PointCloud2", "sensor_msgs/msg/LaserScan")
        assert list(t) == KEYS + (["points"] if is_cloud else [])
    cloud = next(t for t in bag["topics"] if t["name"] == "/luminar_pointcloud")
    assert cloud["count"] == 5
    assert cloud["frame_ids"] == ["luminar_lidar"]
    assert cloud["points"] == {"min": 35707, "max": 36457, "valid_min": 35707, "valid_max": 36457}
    assert isinstance(cloud["start_s"], float)
    assert cloud["start_s"] <= cloud["end_s"]
    assert err == ""


def test_table_goes_to_stderr_one_section_per_bag(capsys: pytest.CaptureFixture[str]) -> None:
    bags = [
        REALBAGS / "pointcloudset_ouster_os1_points.bag",
        REALBAGS / "converted/jsk_watercan_ros2_humble_mcap",
    ]
    assert main(["inspect", *map(str, bags)]) == 0
    out, err = capsys.readouterr()
    assert out == ""
    first, second = err.split("\n\n")
    assert first.startswith(f"Files:       {bags[0]}\nStorage:     rosbag1\n")
    assert second.startswith(f"Files:       {bags[1]}\nStorage:     mcap\n")
    assert "Compression: zstd (chunks)" in second
    assert "/os1_cloud_node/points" in first
    assert "131072" in first
    assert "45716-45809" in first
    assert "/euclidean_cluster_indices_decomposer/output00" in second  # whole, not cut off
    assert "13966" in second
    durations = [line for line in err.splitlines() if line.startswith("Duration:")]
    assert len(durations) == 2
    assert "Start:       2018-05-25T09:24:17.632650+00:00 (1527240257.632650" in second


def test_json_two_bags_each_with_its_own_duration(capsys: pytest.CaptureFixture[str]) -> None:
    bags = [REALBAGS / "embag_luminar_test.bag", REALBAGS / "jsk_pcl_ros_watercan.bag"]
    assert main(["inspect", *map(str, bags), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [b["file"] for b in doc["bags"]] == [str(b) for b in bags]
    for b in doc["bags"]:
        assert b["duration_s"] == pytest.approx((b["end_ns"] - b["start_ns"]) * 1e-9)
        assert b["duration_s"] < 100  # each bag's own span, not the gap between them
        assert b["message_count"] == sum(t["count"] for t in b["topics"])


@pytest.mark.parametrize("as_json", [False, True])
def test_a_valid_bag_without_messages_is_exit_0(
    capsys: pytest.CaptureFixture[str], as_json: bool
) -> None:
    path = REALBAGS / "edge/rosbagjs_no-messages.bag"
    assert main(["inspect", str(path), *(["--json"] if as_json else [])]) == 0
    out, err = capsys.readouterr()
    if as_json:
        (bag,) = json.loads(out)["bags"]
        assert (bag["message_count"], bag["duration_s"], bag["start"]) == (0, 0.0, None)
    else:
        assert "Messages:    0" in err


@pytest.mark.parametrize(
    ("bag", "what"),
    [
        (
            "edge/bwi_moveit_utils_grab_damaged_index.bag",
            "cannot open bag: Bag index looks damaged",
        ),
        ("edge/rosbagjs_empty-file.bag", "cannot open bag: File"),
        ("pointcloudset_test_ros1profile.mcap", "cannot open bag: Profile is not ros2."),
        ("does_not_exist.bag", "no such file or directory"),
    ],
)
@pytest.mark.parametrize("as_json", [False, True])
def test_broken_bags_exit_2_with_one_line(
    capsys: pytest.CaptureFixture[str], bag: str, what: str, as_json: bool
) -> None:
    path = REALBAGS / bag
    assert main(["inspect", str(path), *(["--json"] if as_json else [])]) == 2
    out, err = capsys.readouterr()
    if as_json:  # one JSON document on stdout as well: the same problem, file and message
        (problem,) = json.loads(out)["errors"]
        assert problem["file"] == str(path)
        assert problem["message"].startswith(what)
    else:
        assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1
    assert lines[0].startswith(f"error: {path}: {what}")
    assert "Traceback" not in err


def test_truncated_copy_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = (REALBAGS / "cdcpd_rope_example_10_points.bag").read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: len(data) // 2])
    assert main(["inspect", str(cut)]) == 2
    err = capsys.readouterr().err
    assert err.splitlines() == [
        f"error: {cut}: cannot open bag: Bag index looks damaged: ('Header could not be read from file.',)"
    ]


def test_damage_found_mid_read_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = bytearray((REALBAGS / "embag_luminar_test.bag").read_bytes())
    i = len(data) // 2
    data[i : i + 2000] = b"\xff" * 2000
    bad = tmp_path / "lz4.bag"
    bad.write_bytes(bytes(data))
    assert main(["inspect", str(bad), "--json"]) == 2
    out, err = capsys.readouterr()
    assert [p["file"] for p in json.loads(out)["errors"]] == [str(bad)]
    assert err.splitlines() == [
        f"error: {bad}: cannot read messages: RuntimeError: LZ4F_decompress failed with code: ERROR_decompressionFailed"
    ]


def test_no_bag_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["inspect"]) == 2
