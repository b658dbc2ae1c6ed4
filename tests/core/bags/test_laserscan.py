"""LaserScan to points in the scan plane: the returns only, or every beam as a ray (REP 117)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from svcctl.core.bags.laserscan import (
    LEG_WIDTH_M,
    NO_RETURN_FACTOR,
    bridge_invalid_runs,
    encode_laserscan,
    scan_to_points,
    scan_to_rays,
    scan_valid_mask,
)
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


def test_rays_say_no_return_is_free_to_range_max_and_invalid_is_nothing() -> None:
    """REP 117: +inf = no return within range; NaN, -inf, 0, below range_min and finite
    values beyond range_max observe nothing (all-NaN)."""
    ranges = [np.nan, np.inf, -np.inf, 0.0, 0.05, 5.5, 1.0, 0.1, 5.0]
    n = len(ranges)
    msg = encode_laserscan(
        ranges,
        typestore=typestore_for("ros1"),
        stamp_ns=1,
        frame_id="laser",
        angle_min=0.0,
        angle_increment=0.1,
        range_min=0.1,
        range_max=5.0,
    )
    rays = scan_to_rays(msg)
    assert rays.shape == (1, n, 3)
    assert rays.dtype == np.float32
    nan = np.isnan(rays[0]).all(axis=1)
    assert nan.tolist() == [True, False, True, True, True, True, False, False, False]
    r = np.linalg.norm(rays[0, ~nan], axis=1)
    np.testing.assert_allclose(r, [5.0 * NO_RETURN_FACTOR, 1.0, 0.1, 5.0], rtol=1e-7)
    assert r[0] > np.float32(5.0)  # beyond the range in float32 too: never a return
    theta = 0.1 * np.arange(n)[~nan]
    np.testing.assert_allclose(np.arctan2(rays[0, ~nan, 1], rays[0, ~nan, 0]), theta, atol=1e-6)
    assert (rays[0, ~nan, 2] == 0).all()


def test_an_invalid_beam_no_leg_fits_beside_takes_its_nearer_neighbours_reading() -> None:
    da = 0.006  # rad: 3 cm between beams at 5 m
    nan, inf = np.nan, np.inf
    r = np.array([nan, 4.0, nan, inf, nan, inf, 2.0, nan, 2.1, inf, nan, nan, nan, inf, nan])
    far = np.isposinf(r)
    out, out_far = bridge_invalid_runs(np.where(far, nan, r), far, da, 5.0)
    # the ends stay invalid; between two no-returns: no return; beside a return: that return
    assert np.isnan(out[0])
    assert np.isnan(out[-1])
    assert out_far[4]
    assert not out_far[7]
    assert out[7] == 2.0
    assert out[2] == 4.0  # between 4.0 and +inf: observed up to the return at 4 m
    # three beams between two no-returns: 4 * 0.006 * 5 m = 0.12 m > a leg: unobserved
    assert np.isnan(out[10:13]).all()
    assert not out_far[10:13].any()
    # a single beam is bridged only where its neighbours are less than a leg apart
    coarse, coarse_far = bridge_invalid_runs(
        np.array([nan, nan, nan]), np.array([True, False, True]), LEG_WIDTH_M / 8.0, 5.0
    )
    assert not coarse_far[1]  # 2 * (0.07 / 8) * 5 m = 0.0875 m > 0.07 m
    assert np.isnan(coarse[1])


def test_a_covered_half_stays_invalid() -> None:
    ranges = np.r_[np.full(50, 0.0), np.full(50, np.inf)]  # covered: range 0 (error)
    ranges[10] = 1.0  # one return inside the cover does not bridge the rest
    msg = encode_laserscan(
        ranges, typestore=typestore_for("ros1"), stamp_ns=1, frame_id="laser",
        angle_min=0.0, angle_increment=0.006, range_min=0.05, range_max=5.0,
    )  # fmt: skip
    rays = scan_to_rays(msg)[0]
    assert np.isnan(rays[:10]).all()
    assert np.isnan(rays[11:50]).all()
    assert np.isfinite(rays[50:]).all()


def test_encoder_rejects_a_grid_of_ranges() -> None:
    with pytest.raises(ValueError, match=r"one-dimensional, not shape \(2, 2\)"):
        scan([[1.0, 2.0], [3.0, 4.0]])  # type: ignore[list-item]


def test_real_scan_of_the_luminar_bag(realbags: Path) -> None:
    with open_bags([realbags / "embag_luminar_test.bag"]) as bags:
        frames = list(bags.iter_clouds("/base_scan"))
    assert len(frames) == 5
    for f in frames:
        assert f.frame_id == "base_laser_link"
        assert f.points.shape == (1, 90, 3)  # every beam a ray
        assert f.scan_ranges_m is not None
        returned = np.isfinite(f.scan_ranges_m)
        assert np.isfinite(f.points[0, returned]).all()
        assert (f.points[0, returned, 2] == 0).all()
