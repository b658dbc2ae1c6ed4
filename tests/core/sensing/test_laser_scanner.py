"""The synthetic 2D laser scanner: ranges to capsule cross-sections, limits, noise."""

from __future__ import annotations

import numpy as np
import pytest

from svcctl.core.config.sensor_profile import ScannerSpec, SensorProfile
from svcctl.core.errors import InputError
from svcctl.core.sensing.capsules import ray_capsule_distance
from svcctl.core.sensing.laser_scanner import LaserScanner


def vertical_cylinder(sc: LaserScanner, xy_sensor: tuple[float, float], r: float) -> tuple:
    """A vertical capsule through the scan plane at ``xy_sensor`` (sensor frame) [m]."""
    lo = sc.to_base(np.array([xy_sensor[0], xy_sensor[1], -0.5]))
    hi = sc.to_base(np.array([xy_sensor[0], xy_sensor[1], 0.5]))
    return lo[None], hi[None], np.array([r])


def test_scan_of_a_cylinder_gives_the_right_range(scanner_profile: SensorProfile) -> None:
    sc = LaserScanner(scanner_profile, seed=0)
    D, r = 2.0, 0.15
    ranges = sc.scan(*vertical_cylinder(sc, (D, 0.0), r), noise=False)
    k = int(np.argmin(np.abs(sc.angles)))  # the beam along +x
    assert ranges[k] == pytest.approx(D - r, abs=1e-9)
    # Beams hit exactly within the cylinder's angular half-width asin(r / D).
    hit = np.isfinite(ranges)
    half = np.arcsin(r / D)
    assert hit[np.abs(sc.angles) < half - 1e-9].all()
    assert not hit[np.abs(sc.angles) > half + 1e-9].any()
    # Every point lies on the cylinder's circle.
    pts = sc.to_points(ranges)
    assert pts.shape == (hit.sum(), 3)
    np.testing.assert_allclose(np.hypot(pts[:, 0] - D, pts[:, 1]), r, atol=1e-9)
    assert (pts[:, 2] == 0.0).all()
    np.testing.assert_array_equal(
        sc.scan_points(*vertical_cylinder(sc, (D, 0.0), r), noise=False), pts
    )


def test_scan_matches_the_reference_intersection(scanner_profile: SensorProfile) -> None:
    sc = LaserScanner(scanner_profile, seed=0)
    rng = np.random.default_rng(5)
    a_s = rng.uniform([-4, -4, -0.6], [4, 4, 0.6], (25, 3))
    b_s = a_s + rng.normal(0.0, 0.5, (25, 3))
    r = rng.uniform(0.05, 0.3, 25)
    a, b = sc.to_base(a_s), sc.to_base(b_s)
    ranges = sc.scan(a, b, r, noise=False, floor=False)
    ref = ray_capsule_distance(np.zeros(3), sc.directions, a_s, b_s, r).min(axis=1)
    # REP 117: beyond the range +inf (nothing within range), nearer than range_min -inf
    ref = np.where(ref < 0.05, -np.inf, np.where(ref <= 9.0, ref, np.inf))
    assert np.isfinite(ref).sum() > 100
    np.testing.assert_allclose(ranges, ref, atol=1e-9)


def test_capsules_off_the_scan_plane_and_beyond_range_give_no_return(
    scanner_profile: SensorProfile,
) -> None:
    sc = LaserScanner(scanner_profile, seed=0)
    above_a = sc.to_base(np.array([[1.0, 0.0, 0.3]]))
    above_b = sc.to_base(np.array([[1.0, 0.0, 1.0]]))
    assert np.isinf(sc.scan(above_a, above_b, [0.2], noise=False)).all()
    far = sc.scan(*vertical_cylinder(sc, (9.5, 0.0), 0.2), noise=False)
    assert np.isinf(far).all()  # 9.3 m: beyond the 9 m range
    assert sc.to_points(far).shape == (0, 3)


def test_range_noise_has_the_stated_sigma(scanner_profile: SensorProfile) -> None:
    sc = LaserScanner(scanner_profile, seed=3)
    # A wall: a long horizontal capsule 2 m in front, across the +x half-plane.
    wall_a = sc.to_base(np.array([[2.0, -30.0, 0.0]]))
    wall_b = sc.to_base(np.array([[2.0, 30.0, 0.0]]))
    clean = sc.scan(wall_a, wall_b, [0.05], noise=False)
    hit = np.isfinite(clean)
    errs = np.concatenate([sc.scan(wall_a, wall_b, [0.05])[hit] - clean[hit] for _ in range(20)])
    assert errs.size > 20_000
    assert float(errs.std()) == pytest.approx(0.01, rel=0.03)
    assert abs(float(errs.mean())) < 5e-4


def test_a_profile_without_scanner_is_refused(kinect: SensorProfile) -> None:
    with pytest.raises(InputError, match="is a depth_camera, not a laser scanner"):
        LaserScanner(kinect)
    sc = LaserScanner(
        kinect.model_copy(
            update={
                "kind": "laser_scanner",
                "scanner": ScannerSpec(
                    angle_min_deg=-10,
                    angle_max_deg=10,
                    angle_increment_deg=1,
                    range_min_m=0.1,
                    range_max_m=5,
                ),
            }
        )
    )
    with pytest.raises(ValueError, match="expected 21 ranges"):
        sc.to_points(np.zeros(3))


def test_a_surface_nearer_than_range_min_is_too_close_not_free(
    scanner_profile: SensorProfile,
) -> None:
    """Someone standing against the scanner (REP 117): -inf, which observes nothing; +inf would
    say "nothing within range" and the floor behind them would read as seen free."""
    sc = LaserScanner(scanner_profile, seed=0)
    ranges = sc.scan(*vertical_cylinder(sc, (0.2, 0.0), 0.18), noise=False, floor=False)
    assert np.isneginf(ranges).sum() > 100
    rays = sc.scan_rays(*vertical_cylinder(sc, (0.2, 0.0), 0.18), noise=False, floor=False)
    blocked = ~np.all(np.isfinite(rays[0]), axis=1)
    assert blocked.sum() == np.isneginf(ranges).sum()
