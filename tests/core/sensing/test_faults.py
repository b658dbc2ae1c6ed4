"""Point-level faults: lost points and clutter, on organized and unorganized clouds."""

from __future__ import annotations

import numpy as np
import pytest

from svcctl.core.sensing.faults import add_clutter, drop_points


def organized(h: int = 40, w: int = 50, holes: int = 300) -> np.ndarray:
    rng = np.random.default_rng(0)
    c = rng.uniform(0.5, 3.0, (h, w, 3)).astype(np.float32)
    c.reshape(-1, 3)[rng.choice(h * w, holes, replace=False)] = np.nan
    return c


@pytest.mark.parametrize("fraction", [0.0, 0.1, 0.5, 1.0])
def test_drop_points_loses_that_share_of_the_finite_points(fraction: float) -> None:
    cloud = organized()
    before = cloud.copy()
    out = drop_points(cloud, fraction, np.random.default_rng(1))
    n_valid = int(np.isfinite(cloud[..., 0]).sum())
    assert out.shape == cloud.shape
    assert np.isfinite(out[..., 0]).sum() == n_valid - round(fraction * n_valid)
    kept = np.isfinite(out[..., 0])
    np.testing.assert_array_equal(out[kept], cloud[kept])  # survivors untouched
    np.testing.assert_array_equal(cloud, before)  # input not modified


def test_drop_points_on_an_unorganized_cloud_removes_rows() -> None:
    cloud = np.arange(300, dtype=np.float64).reshape(100, 3)
    out = drop_points(cloud, 0.25, np.random.default_rng(2))
    assert out.shape == (75, 3)
    assert set(map(tuple, out)) <= set(map(tuple, cloud))


def test_drop_points_is_seeded() -> None:
    c = organized()
    a = drop_points(c, 0.3, np.random.default_rng(9))
    b = drop_points(c, 0.3, np.random.default_rng(9))
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match=r"fraction must be in \[0, 1\]"):
        drop_points(c, 1.5, np.random.default_rng(0))


def test_clutter_overwrites_that_many_pixels_with_points_in_the_box() -> None:
    cloud = organized()
    lo, hi = np.array([-1.0, -1.0, 0.5]), np.array([1.0, 1.0, 2.0])
    out = add_clutter(cloud, 120, np.random.default_rng(3), lo, hi)
    assert out.shape == cloud.shape
    assert out.dtype == cloud.dtype
    changed = ~np.all((out == cloud) | (np.isnan(out) & np.isnan(cloud)), axis=-1)
    assert changed.sum() == 120
    pts = out[changed]
    assert (pts >= lo - 1e-6).all()
    assert (pts <= hi + 1e-6).all()


def test_clutter_appends_rows_to_an_unorganized_cloud() -> None:
    cloud = np.zeros((10, 3))
    out = add_clutter(cloud, 7, np.random.default_rng(4), [0, 0, 0], [1, 2, 3])
    assert out.shape == (17, 3)
    assert (out[10:] <= [1, 2, 3]).all()


def test_clutter_refuses_bad_arguments() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="n_points must be >= 0"):
        add_clutter(np.zeros((4, 3)), -1, rng, [0, 0, 0], [1, 1, 1])
    with pytest.raises(ValueError, match="must be >= box_min"):
        add_clutter(np.zeros((4, 3)), 1, rng, [0, 0, 0], [1, -1, 1])
    with pytest.raises(ValueError, match="cannot put 7 clutter points in 6 pixels"):
        add_clutter(np.zeros((2, 3, 3)), 7, rng, [0, 0, 0], [1, 1, 1])
    with pytest.raises(ValueError, match=r"a cloud is \(H, W, 3\) or \(N, 3\)"):
        drop_points(np.zeros((4, 2)), 0.1, rng)
