"""The tf tree: quaternions, chained lookups, static and dynamic edges, and its errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from svcctl.core.bags.reader import open_bags
from svcctl.core.bags.tf import TfTree, invert_transform, matrix_to_quaternion, transform_matrix
from svcctl.core.errors import BagError

quaternions = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
    lambda q: float(np.linalg.norm(q)) > 1e-3
)


def rot_z(angle: float, t: tuple[float, float, float] = (0, 0, 0)) -> np.ndarray:
    return transform_matrix(t, [0, 0, np.sin(angle / 2), np.cos(angle / 2)])


@settings(max_examples=200, deadline=None)
@given(quaternions)
def test_quaternion_matrix_round_trip(q: list[float]) -> None:
    T = transform_matrix([0.1, 0.2, 0.3], q)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
    np.testing.assert_allclose(transform_matrix(T[:3, 3], matrix_to_quaternion(T)), T, atol=1e-12)
    np.testing.assert_allclose(invert_transform(T) @ T, np.eye(4), atol=1e-12)


def test_zero_quaternion_is_rejected() -> None:
    with pytest.raises(ValueError, match="quaternion"):
        transform_matrix([0, 0, 0], [0, 0, 0, 0])


def test_lookup_chains_through_parents_and_normalises_slashes() -> None:
    tree = TfTree("test.bag")
    tree.add("/world", "base", rot_z(np.pi / 2, (1, 0, 0)), t_s=0.0, static=True)
    tree.add("base", "/cam", rot_z(0.0, (0, 2, 0)), t_s=0.0, static=True)
    tree.add("world", "other", rot_z(0.0, (0, 0, 5)), t_s=0.0, static=True)
    T = tree.lookup("world", "/cam")
    np.testing.assert_allclose(T @ [0, 0, 0, 1], [1 - 2, 0, 0, 1], atol=1e-12)
    # Across branches: other <- world -> base -> cam.
    np.testing.assert_allclose(
        tree.lookup("other", "cam") @ [0, 0, 0, 1], [-1, 0, -5, 1], atol=1e-12
    )
    np.testing.assert_allclose(tree.lookup("cam", "world"), invert_transform(T), atol=1e-12)
    np.testing.assert_array_equal(tree.lookup("cam", "/cam"), np.eye(4))
    assert tree.frames() == ["base", "cam", "other", "world"]


def test_dynamic_edges_use_the_latest_sample_at_or_before_t() -> None:
    tree = TfTree("test.bag")
    for t in (2.0, 1.0, 3.0):  # out of order on purpose
        tree.add("odom", "base", rot_z(0.0, (t, 0, 0)), t_s=t, static=False)
    assert tree.lookup("odom", "base")[0, 3] == 3.0
    assert tree.lookup("odom", "base", t_s=2.5)[0, 3] == 2.0
    assert tree.lookup("odom", "base", t_s=1.0)[0, 3] == 1.0
    with pytest.raises(BagError, match=r"test.bag: no transform odom -> base at or before t = 0.5"):
        tree.lookup("odom", "base", t_s=0.5)


def test_unconnected_and_unknown_frames_list_the_known_ones() -> None:
    tree = TfTree("a.bag")
    tree.add("map", "odom", np.eye(4), t_s=0.0, static=True)
    tree.add("sensor_mount", "lidar", np.eye(4), t_s=0.0, static=True)
    with pytest.raises(
        BagError,
        match=r"a.bag: frames 'map' and 'lidar' are not connected.*known frames: lidar, map, odom, sensor_mount",
    ):
        tree.lookup("map", "lidar")
    with pytest.raises(
        BagError, match=r"a.bag: frame 'base' is not in the tf tree \(known frames: lidar, map"
    ):
        tree.lookup("map", "base")
    with pytest.raises(BagError, match=r"no /tf or /tf_static transforms"):
        TfTree("b.bag").lookup("map", "base")


def test_a_loop_is_reported() -> None:
    tree = TfTree("loop.bag")
    tree.add("a", "b", np.eye(4), t_s=0.0, static=True)
    tree.add("b", "a", np.eye(4), t_s=0.0, static=True)
    tree.add("c", "d", np.eye(4), t_s=0.0, static=True)
    with pytest.raises(BagError, match=r"loop.bag: tf frames form a loop"):
        tree.lookup("a", "d")


def test_ouster_tf_static(realbags: Path) -> None:
    with open_bags([realbags / "pointcloudset_ouster_os1_points.bag"]) as bags:
        tree = bags.tf_tree()
    assert tree.frames() == ["os1_imu", "os1_lidar", "os1_sensor"]
    T = tree.lookup("os1_sensor", "os1_lidar")  # z = 0.03618 m, yawed by pi (q = 0, 0, 1, 0)
    np.testing.assert_allclose(T, rot_z(np.pi, (0, 0, 0.03618)), atol=1e-12)
    np.testing.assert_allclose(
        tree.lookup("os1_imu", "os1_lidar"),
        invert_transform(tree.lookup("os1_sensor", "os1_imu")) @ T,
        atol=1e-12,
    )


@pytest.mark.parametrize(
    "bag", ["jsk_pcl_ros_watercan.bag", "converted/jsk_watercan_ros2_humble_mcap"]
)
def test_jsk_tf_mixes_tf2_and_legacy_tf_with_leading_slashes(realbags: Path, bag: str) -> None:
    with open_bags([realbags / bag]) as bags:
        tree = bags.tf_tree()
        (cloud,) = list(bags.iter_clouds())
    frames = tree.frames()
    assert len(frames) == 84
    assert not any(f.startswith("/") for f in frames)
    assert {"ground", "map", "biped_odom_particle", "odom_init"} <= set(frames)  # legacy tf ones
    T = tree.lookup("map", cloud.frame_id, t_s=cloud.stamp_s + 10.0)
    assert T.shape == (4, 4)
    np.testing.assert_allclose(T[3], [0, 0, 0, 1])
