"""LaserScan to points in the scan plane, dropping beams without a valid return."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from svcctl.core.bags.laserscan import encode_laserscan, scan_to_points, scan_valid_mask
from svcctl.core.bags.messages import typestore_for
from svcctl.core.bags.reader import open_bags


def scan(ranges: list[float], fmt: str = "ros2-mcap") -> object:
    return encode_laserscan(
        ranges,
        typestore=typestore_for(fmt),  # type: ignore[arg-type]
        stamp_ns=1,
        frame_id="laser",
        angle_min=-np.pi / 2,
        angle_increment=np.pi / 2,
        range_min=0.1,
        range_max=5.0,
    )


@pytest.mark.parametrize("fmt", ["ros1", "ros2-sqlite3"])
def test_beams_become_points_in_the_scan_plane(fmt: str) -> None:
    msg = scan([1.0, 2.0, 3.0], fmt)
    np.testing.assert_allclose(scan_to_points(msg), [[0, -1, 0], [2, 0, 0], [0, 3, 0]], atol=1e-6)
    assert msg.angle_max == pytest.approx(np.pi / 2)


def test_invalid_beams_are_dropped() -> None:
    msg = scan([np.nan, np.inf, -np.inf, 0.05, 5.5, 1.0, 0.1, 5.0])
    assert scan_valid_mask(msg).tolist() == [False] * 5 + [True] * 3
    pts = scan_to_points(msg)
    assert pts.shape == (3, 3)
    np.testing.assert_allclose(np.linalg.norm(pts, axis=1), [1.0, 0.1, 5.0], rtol=1e-6)


def test_encoder_rejects_a_grid_of_ranges() -> None:
    with pytest.raises(ValueError, match=r"one-dimensional, not shape \(2, 2\)"):
        scan([[1.0, 2.0], [3.0, 4.0]])  # type: ignore[list-item]


def test_real_scan_of_the_luminar_bag(realbags: Path) -> None:
    with open_bags([realbags / "embag_luminar_test.bag"]) as bags:
        frames = list(bags.iter_clouds("/base_scan"))
    assert len(frames) == 5
    for f in frames:
        assert f.frame_id == "base_laser_link"
        assert f.points.shape == (90, 3)
        assert np.isfinite(f.points).all()
        assert (f.points[:, 2] == 0).all()
