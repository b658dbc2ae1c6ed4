"""The perception pipeline on analytic depth images (conftest.py's renderer)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray
from pydantic import ValidationError

from svcctl.core.config.pipeline import PerceptionSettings
from svcctl.core.perception import (
    Circle,
    Perception,
    PerceptionConfig,
    ellipse_circle_distance,
    min_area_enclosing_ellipse,
)
from svcctl.core.robot.body import RobotBody
from svcctl.core.robot.profile import load_robot_profile

FloatArray = NDArray[np.float64]
Render = Callable[..., FloatArray]
WS = Circle((0.0, 0.0), 0.94)


def perception(camera: Any, z_d: float = 0.0, **cfg: Any) -> Perception:
    """The pipeline on every pixel with footprints as seen (no body depth), unless a test
    sets otherwise: these tests check the geometry of what the camera shows."""
    raw = {"decimation": 1, "body_depth_m": 0.0}
    return Perception(PerceptionConfig(**(raw | cfg)), camera.base_T_sensor(), WS, z_d)


def to_base(camera: Any, cloud: FloatArray) -> FloatArray:
    T = camera.base_T_sensor()
    p = cloud.reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    out: FloatArray = p @ T[:3, :3].T + T[:3, 3]
    return out


def test_two_people_give_two_ellipses_and_the_nearer_distance(
    camera: Any, renderer: Render, make_person: Callable[..., Any]
) -> None:
    cloud = renderer(camera, make_person(1.3, -0.7) + make_person(0.9, 1.6), None)
    res = perception(camera).process(cloud, None)
    assert len(res.people) == 2
    pts = to_base(camera, cloud)
    pts = pts[pts[:, 2] > 0.05]
    for person in res.people:
        assert np.all(person.ellipse.semi_axes < 0.5)  # a person's footprint, not both
    near = pts[pts[:, 1] < 0.5]  # the first person's points
    # independent: the same ellipse refitted, its exact distance; and the point-wise bound
    ell = min_area_enclosing_ellipse(near[:, :2])
    expected = ellipse_circle_distance(ell, WS).distance_m
    assert res.raw_separation_m == pytest.approx(expected, abs=1e-9)
    assert res.raw_separation_m <= np.min(np.hypot(near[:, 0], near[:, 1])) - WS.radius_m
    assert res.nearest is not None
    assert res.people[res.nearest].distance_m == res.raw_separation_m
    assert res.people[res.nearest].centroid_xyz_m[1] < 0.0
    assert math.hypot(*res.people[res.nearest].closest_point_xy) - WS.radius_m == pytest.approx(
        res.raw_separation_m, abs=1e-9
    )


def test_robot_points_are_removed(camera: Any, renderer: Render, body: RobotBody) -> None:
    arrays = load_robot_profile("franka-panda").arrays()
    rng = np.random.default_rng(2)
    for _ in range(3):
        q = rng.uniform(arrays.q_min, arrays.q_max)
        caps = body.capsules(q)
        cloud = renderer(camera, [], caps, noise_std_m=0.002, seed=1)
        per = perception(camera)
        res = per.process(cloud, caps)
        assert res.people == ()
        assert res.separation_m == math.inf
        assert res.nearest is None
        assert res.n_valid > 0
        without = per.process(cloud, None)  # the filter is what removed them
        assert len(without.people) >= 1


def test_nan_inf_zeros_and_range_are_dropped(camera: Any) -> None:
    rng = np.random.default_rng(0)
    T = camera.base_T_sensor()
    blob_base = rng.normal([1.5, -0.5, 1.0], [0.1, 0.1, 0.3], size=(500, 3))
    blob = (blob_base - T[:3, 3]) @ T[:3, :3]  # to the sensor frame
    junk = np.array(
        [
            [np.nan, 0.0, 1.0],
            [0.0, np.inf, 1.0],
            [-np.inf, 0.0, 1.0],
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 50.0],  # beyond range_max_m
        ]
    )
    per = perception(camera)
    clean = per.process(blob, None)
    dirty = per.process(np.vstack([junk, blob, junk]).astype(np.float32), None)
    assert dirty.n_input == 512
    assert dirty.n_valid == 500
    assert dirty.raw_separation_m == pytest.approx(clean.raw_separation_m, abs=1e-5)  # float32
    assert clean.n_after_filters == 500


def test_floor_is_removed(camera: Any, renderer: Render) -> None:
    floor_only = renderer(camera, [], None, noise_std_m=0.005)
    res = perception(camera).process(floor_only, None)
    assert res.n_valid > 50_000
    assert res.n_after_filters == 0
    assert res.separation_m == math.inf
    lifted = perception(camera, floor_height_m=-0.3).process(floor_only, None)
    assert lifted.n_after_filters > 0  # the same points count when the floor is declared lower


def test_position_uncertainty_is_subtracted(
    camera: Any, renderer: Render, make_person: Callable[..., Any]
) -> None:
    cloud = renderer(camera, make_person(1.3, -0.7), None)
    base = perception(camera).process(cloud, None)
    shrunk = perception(camera, z_d=0.1).process(cloud, None)
    assert shrunk.raw_separation_m == base.raw_separation_m
    assert shrunk.separation_m == pytest.approx(base.raw_separation_m - 0.1)
    floored = perception(camera, z_d=5.0).process(cloud, None)
    assert floored.separation_m == 0.0


def test_decimation_keeps_the_separation(
    camera: Any, renderer: Render, make_person: Callable[..., Any], body: RobotBody
) -> None:
    caps = body.capsules(np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]))
    cloud = renderer(
        camera, make_person(1.3, -0.5), caps, nan_fraction=0.3, noise_std_m=0.004
    ).astype(np.float32)
    full = perception(camera).process(cloud, caps)
    for k in (2, 3):
        dec = perception(camera, decimation=k).process(cloud, caps)
        assert dec.n_examined == math.ceil(424 / k) * math.ceil(512 / k)
        assert len(dec.people) == 1
        assert dec.separation_m == pytest.approx(full.separation_m, abs=0.01)
        assert dec.separation_m >= full.separation_m - 0.01


def test_a_cloud_without_returns_is_no_measurement(camera: Any) -> None:
    """Issue 13: no data is not "nobody": an empty or all-NaN cloud, or one with too few
    returns, is invalid; enough returns with nobody among them is a valid "nobody"."""
    per = perception(camera)
    nan = np.full((4, 5, 3), np.nan, dtype=np.float32)
    mostly_nan = nan.copy()
    mostly_nan[0, :4] = (0.0, 0.0, 2.0)  # 4 of 20 returns: 20% < 25%
    for cloud in (np.zeros((0, 3)), nan, mostly_nan, np.zeros((4, 5, 3))):
        res = per.process(cloud, None)
        assert not res.valid
        assert res.separation_m == 0.0
        assert res.people == ()
    enough = nan.copy()
    enough[0, :] = (0.0, 0.0, 2.0)  # 5 of 20: 25%, one spot on the floor: nobody
    res = per.process(enough, None)
    assert res.valid
    assert res.valid_fraction == pytest.approx(0.25)
    assert res.separation_m == math.inf
    assert res.people == ()


@pytest.mark.parametrize(
    ("cloud", "match"),
    [
        (np.zeros((10, 3), dtype=np.int32), "float32 or float64, got dtype int32"),
        (np.zeros((10, 2)), r"shape \(N, 3\) or organized \(H, W, 3\), got \(10, 2\)"),
        (np.zeros((4, 4, 4)), r"got \(4, 4, 4\)"),
        (np.zeros(3), r"got \(3,\)"),
        ([[0.0, 0.0, 1.0]], "must be a numpy array"),
    ],
)
def test_nonsense_input_raises(camera: Any, cloud: Any, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        perception(camera).process(cloud, None)


def test_config_validation(camera: Any) -> None:
    with pytest.raises(ValidationError, match="Extra inputs are not permitted"):
        PerceptionConfig(voxel=0.1)  # type: ignore[call-arg]
    with pytest.raises(ValidationError, match=r"roi_min_xyz_m.z \(3.0\) must be below"):
        PerceptionConfig(roi_min_xyz_m=(-1, -1, 3), roi_max_xyz_m=(1, 1, 2))
    with pytest.raises(ValidationError, match="greater than or equal to 1"):
        PerceptionConfig(decimation=0)
    with pytest.raises(ValueError, match="proper rotation"):
        Perception(PerceptionConfig(), np.diag([1.0, 1.0, -1.0, 1.0]), WS, 0.0)
    with pytest.raises(ValueError, match="position_uncertainty_m must be finite"):
        Perception(PerceptionConfig(), np.eye(4), WS, -0.1)


def test_voxel_thinning_keeps_measured_points(
    camera: Any, renderer: Render, make_person: Callable[..., Any]
) -> None:
    cloud = renderer(camera, make_person(1.3, -0.7), None)
    full = perception(camera).process(cloud, None)
    thin = perception(camera, voxel_size_m=0.03).process(cloud, None)
    assert thin.n_after_filters < full.n_after_filters
    # one measured point per 3 cm voxel: the footprint changes by about a voxel at most
    assert thin.raw_separation_m == pytest.approx(full.raw_separation_m, abs=0.03)


def test_the_component_takes_the_pipeline_tables_defaults() -> None:
    """PerceptionConfig (the resolved component) and the pipeline's [perception] table
    (PerceptionSettings) share their fields' defaults: a library user's PerceptionConfig()
    filters and clusters as a pipeline file without a [perception] table does."""
    shared = set(PerceptionConfig.model_fields) & set(PerceptionSettings.model_fields)
    assert len(shared) >= 10  # roi, floor, self-filter, voxel, clustering, validity, depth
    component, table = PerceptionConfig(), PerceptionSettings()
    assert {n: getattr(component, n) for n in shared} == {n: getattr(table, n) for n in shared}
