"""Issue 13: the unobserved floor, fences, body depth and the noise rule (perception)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from mutants import NoBodyDepth

from svcctl.core.config.pipeline import ResolvedPipeline, resolve_pipeline
from svcctl.core.config.scenario import HumanSpec, Waypoint
from svcctl.core.perception.pipeline import Perception, PerceptionConfig
from svcctl.core.perception.visibility import (
    Fence,
    FreeSpaceGrid,
    VisibilityConfig,
    extend_by_body_depth,
)
from svcctl.core.robot.workspace import Circle
from svcctl.core.sensing.depth_camera import DepthCamera
from svcctl.core.sensing.human import CylinderHuman, UrdfHuman
from svcctl.core.sensing.laser_scanner import LaserScanner
from svcctl.core.sensing.synthetic import GroundTruth, RenderedSource, braking_start_distance_m

WS = Circle((0.28, 0.0), 0.46)
Q = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])


def test_with_no_ray_the_floor_at_the_circle_may_hold_a_person() -> None:
    grid = FreeSpaceGrid(VisibilityConfig(), WS)
    grid.reset()
    assert grid.nearest_unobserved_m() == 0.0


def test_a_fence_is_no_hiding_place() -> None:
    """Fences around everything but a strip 1 m beyond the circle: that strip is the nearest."""
    far = 0.28 + 0.46 + 1.0
    fence = Fence(polygon_xy_m=[(-9.0, -9.0), (far, -9.0), (far, 9.0), (-9.0, 9.0)])
    grid = FreeSpaceGrid(VisibilityConfig(fences=(fence,)), WS)
    grid.reset()
    d_u = grid.nearest_unobserved_m()
    cell_diag = 0.05 * math.sqrt(2.0)
    assert 1.0 - 2 * cell_diag <= d_u <= 1.0


def test_the_overhead_camera_sees_up_to_its_field_of_view() -> None:
    """Floor only: the nearest unobserved floor is the field of view's edge at the bottom of the
    person band (image rows along base y: 60 deg), a cell diagonal or two nearer, never farther."""
    r = resolve_pipeline(None)
    cam = DepthCamera(r.sensor)
    T = r.sensor.extrinsic.matrix() if r.sensor.extrinsic is not None else np.eye(4)
    p = Perception(PerceptionConfig(visibility=VisibilityConfig()), T, WS, 0.0)
    res = p.process(cam.render(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)), None)
    assert res.valid
    assert res.people == ()
    height = T[2, 3] - 0.1
    edge = height * math.tan(math.radians(30.0)) - WS.radius_m  # along y, the narrow side
    assert edge - 0.2 <= res.raw_separation_m <= edge


def test_a_person_hides_the_floor_behind_them_from_a_scanner() -> None:
    """Between the scanner and the robot a person's shadow reaches the circle: d_u is at most
    the true distance of the person (nobody can be assumed absent behind them)."""
    r = resolve_pipeline(None, {"sensor": "laser-scanner"})
    human = CylinderHuman(HumanSpec(model="cylinder", waypoints=[Waypoint(t=0.0, xy=(1.2, -0.1))]))
    src = RenderedSource(r, human, WS, 0)
    reading = src.read(0.0, Q)
    truth = GroundTruth(human, WS, np.array([0.0])).samples[0]
    assert reading.extra["people"] >= 1
    assert reading.extra["unobserved_separation_m"] <= truth
    assert reading.extra["raw_separation_m"] <= truth


def test_body_depth_moves_points_along_their_viewing_ray() -> None:
    o = np.array([0.0, 0.0, 1.0])
    p = np.array([[3.0, 4.0, 1.0], [0.0, 0.0, 0.0]])
    out = extend_by_body_depth(p, o, 0.5)
    np.testing.assert_allclose(out, [[3.3, 4.4, 1.0], [0.0, 0.0, -0.5]])


def test_the_footprint_includes_the_body_behind_its_visible_side() -> None:
    """A scanner sees the front half of a cylinder person standing between it and the robot; the
    ellipse with a 0.35 m body depth reaches beyond the hidden back (toward the robot)."""
    r = resolve_pipeline(None, {"sensor": "laser-scanner"})
    scanner = LaserScanner(r.sensor)
    spec = HumanSpec(model="cylinder", waypoints=[Waypoint(t=0.0, xy=(1.1, -0.12))])
    human = CylinderHuman(spec)
    cap = human.capsules(0.0)
    rays = scanner.scan_rays(cap.a, cap.b, cap.radius, noise=False)
    T = scanner.base_T_sensor
    truth = GroundTruth(human, WS, np.array([0.0])).samples[0]
    seen = {}
    for depth in (0.0, 0.35):
        cfg = PerceptionConfig(min_cluster_points=3, body_depth_m=depth)
        seen[depth] = Perception(cfg, T, WS, 0.0).process(rays, None).raw_separation_m
    assert seen[0.0] > truth + 0.15  # the visible side alone: the back is 0.2-0.45 m nearer
    assert seen[0.35] <= truth + 0.02


def test_small_clusters_are_noise_only_beyond_the_braking_start_distance() -> None:
    """Two 3-point specks, 0.3 m and 2.0 m beyond the circle, with min_cluster_points 10 and
    the braking start distance 0.52 m: the near one is a person, the far one noise."""
    cfg = PerceptionConfig(
        min_cluster_points=10, keep_small_clusters_within_m=0.52, body_depth_m=0.0
    )  # footprints as seen: the distance is the specks' own
    p = Perception(cfg, np.eye(4), WS, 0.0)
    near = np.array([[0.28 + 0.46 + 0.3, 0.0, 1.0]] * 3) + np.array(
        [[0, 0, 0], [0.01, 0, 0], [0, 0.01, 0]]
    )
    far = near + np.array([1.7, 0.0, 0.0])
    res = p.process(np.concatenate([near, far]), None)
    assert len(res.people) == 1
    assert res.raw_separation_m == pytest.approx(0.3, abs=0.02)
    alone = p.process(far, None)
    assert alone.people == ()


def test_the_braking_start_distance_is_the_design_check_figure() -> None:
    r = resolve_pipeline(None)
    d = braking_start_distance_m(r, r.sensor) - r.sensor.position_uncertainty_m
    assert d == pytest.approx(1.6 * (0.295 + 0.001 + 0.03), abs=1e-3)


def _worst_overstatement(
    r: ResolvedPipeline, source: type[RenderedSource] = RenderedSource
) -> float:
    """A person (cylinder and URDF human) facing the robot from every direction the cell
    allows (12 bearings, 3 distances; behind the wall is fenced): the most that perception's
    raw separation exceeds the truth [m]."""
    worst = -math.inf
    src = source(r, None, WS, 0)
    for model in ("cylinder", "urdf"):
        for bearing in range(0, 360, 30):
            u = np.array([math.cos(math.radians(bearing)), math.sin(math.radians(bearing))])
            for gap in (0.05, 0.3, 0.8):
                xy = np.array(WS.center_xy) + u * (WS.radius_m + gap + 0.25)
                if xy[0] - 0.3 < -0.15:
                    continue  # behind the wall of the cell
                spec = HumanSpec(
                    model=model,
                    waypoints=[
                        Waypoint(t=0.0, xy=tuple(xy + 0.05 * u)),
                        Waypoint(t=1.0, xy=tuple(xy)),
                    ],
                )
                human = CylinderHuman(spec) if model == "cylinder" else UrdfHuman(spec)
                src.human = human
                reading = src.read(1.0, Q)
                truth = GroundTruth(human, WS, np.array([1.0])).samples[0]
                worst = max(worst, reading.extra["raw_separation_m"] - truth)
    return worst


@pytest.mark.parametrize(
    ("sensor", "scenario"),
    [("kinect-v2", None), ("laser-scanner", None), ("kinect-v2", "fault-tripod-body-depth")],
)
def test_worst_overstatement_is_below_z_d_from_every_direction(
    sensor: str, scenario: str | None
) -> None:
    """Each bundled sensor, and the Kinect on the tripod a shipped scenario mounts it on:
    what perception measures never exceeds the truth by Z_d or more."""
    over: dict[str, Any] = {"sensor": sensor}
    if scenario is not None:
        over["scenario"] = scenario
    r = resolve_pipeline(None, over)
    assert (r.sensor_mount is None) is (scenario is None)
    z_d = r.sensor.position_uncertainty_m
    worst = _worst_overstatement(r)
    assert worst < z_d, (sensor, scenario, worst, z_d)


def test_from_a_tripod_a_person_hides_their_depth_and_from_the_ceiling_they_cannot() -> None:
    """The naive pipeline (no body depth, the floor behind a person counted seen): with the
    Kinect on the tripod of fault-tripod-body-depth it overstates by far more than Z_d (the
    person's back faces the camera, their front the robot); from the ceiling it does not
    (every hidden part of a body points away from the robot)."""
    tripod = resolve_pipeline(None, {"scenario": "fault-tripod-body-depth"})
    ceiling = resolve_pipeline(None)
    z_d = tripod.sensor.position_uncertainty_m
    assert z_d == ceiling.sensor.position_uncertainty_m == 0.05
    assert _worst_overstatement(tripod, NoBodyDepth) > z_d + 0.05
    assert _worst_overstatement(ceiling, NoBodyDepth) < z_d
