"""The synthetic depth camera: geometry, z-buffer, floor, range limits, noise, real bodies."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from svcctl.core.config.scenario import HumanSpec, Waypoint
from svcctl.core.config.sensor_profile import Extrinsic, SensorProfile
from svcctl.core.errors import InputError
from svcctl.core.robot.body import RobotBody, segment_distances
from svcctl.core.robot.profile import load_robot_profile
from svcctl.core.sensing.capsules import ray_capsule_distance
from svcctl.core.sensing.depth_camera import DepthCamera
from svcctl.core.sensing.human import UrdfHuman

MakeCamera = Callable[..., SensorProfile]

NONE = (np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))


def sphere_ahead(cam: DepthCamera, depth: float, r: float, up: float = 0.0) -> tuple:
    """A sphere on the optical axis at ``depth`` [m] (given in the base frame)."""
    c = cam.to_base(np.array([0.0, -up, depth]))
    return c[None], c[None], np.array([r])


def test_sphere_renders_at_its_depth_with_its_angular_footprint(
    small_camera: SensorProfile,
) -> None:
    cam = DepthCamera(small_camera, seed=0)
    D, r = 3.0, 0.25
    depth = cam.render_depth(*sphere_ahead(cam, D, r), floor=False)
    # The rays through the image center hit the front of the sphere.
    i, j = cam.height // 2, cam.width // 2
    u, v = (j - cam.cx) / cam.fx, (i - cam.cy) / cam.fy
    expected = ray_capsule_distance(
        np.zeros(3), np.array([[u, v, 1.0]]), [[0, 0, D]], [[0, 0, D]], [r]
    )[0, 0]
    assert depth[i, j] == pytest.approx(expected, abs=1e-5)
    assert expected == pytest.approx(D - r, abs=2e-3)
    # Exactly the pixels whose ray is within asin(r / D) of the center direction see it.
    rays = cam.rays().astype(np.float64)
    cos_angle = rays[..., 2] / np.linalg.norm(rays, axis=-1)
    alpha = np.arcsin(r / D)
    inside = cos_angle > np.cos(alpha) + 1e-6
    outside = cos_angle < np.cos(alpha) - 1e-6
    assert np.isfinite(depth[inside]).all()
    assert np.isinf(depth[outside]).all()
    # ... which is a disk of radius f tan(alpha) pixels.
    area = np.pi * cam.fx * cam.fy * np.tan(alpha) ** 2
    assert np.isfinite(depth).sum() == pytest.approx(area, rel=0.03)


def test_whole_image_matches_the_reference_intersection(kinect: SensorProfile) -> None:
    cam = DepthCamera(kinect, seed=0)
    rng = np.random.default_rng(3)
    K = 30
    center = np.array([1.0, 0.2, 0.0])
    a = center + rng.uniform([-0.5, -0.5, 0.1], [0.5, 0.5, 1.6], (K, 3))
    b = a + rng.normal(0.0, 0.2, (K, 3))
    r = rng.uniform(0.03, 0.15, K)
    depth = cam.render_depth(a, b, r, floor=False)[::3, ::3]  # every 9th pixel is checked
    rays = cam.rays()[::3, ::3]
    ref = (
        ray_capsule_distance(
            np.zeros(3), rays.reshape(-1, 3), cam.to_sensor(a), cam.to_sensor(b), r
        )
        .min(axis=1)
        .reshape(depth.shape)
    )
    hit, hit_ref = np.isfinite(depth), np.isfinite(ref)
    assert hit_ref.sum() > 1_000
    # float32 arithmetic: a few grazing silhouette pixels may flip, depths agree to ~1 mm.
    assert (hit != hit_ref).sum() <= 3
    both = hit & hit_ref
    err = np.abs(depth[both] - ref[both])
    assert np.percentile(err, 99) < 1e-4
    assert err.max() < 2e-3


def test_zbuffer_keeps_the_nearer_of_two_overlapping_capsules(
    small_camera: SensorProfile,
) -> None:
    cam = DepthCamera(small_camera, seed=0)
    near = cam.to_base(np.array([[-0.2, 0.0, 2.0], [0.2, 0.0, 2.0]]))  # horizontal, 2 m
    far = cam.to_base(np.array([[0.0, -0.5, 3.0], [0.0, 0.5, 3.0]]))  # vertical, 3 m
    a = np.stack([far[0], near[0]])
    b = np.stack([far[1], near[1]])
    r = np.array([0.1, 0.1])
    for order in ([0, 1], [1, 0]):
        depth = cam.render_depth(a[order], b[order], r[order], floor=False)
        i, j = cam.height // 2, cam.width // 2
        assert depth[i, j] == pytest.approx(1.9, abs=1e-3)  # the near one, in front
        top = int(cam.cy - cam.fy * 0.4 / 3.0)  # on the far one, above the near one
        assert depth[top, j] == pytest.approx(2.9, abs=0.01)


def test_camera_inside_the_axis_line_of_a_capsule_still_sees_its_cap(
    small_camera: SensorProfile,
) -> None:
    cam = DepthCamera(small_camera, seed=0)
    # A capsule pointing straight at the camera: the camera is inside its infinite cylinder.
    a, b = cam.to_base(np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 3.0]]))
    depth = cam.render_depth(a[None], b[None], np.array([0.2]), floor=False)
    assert depth[cam.height // 2, cam.width // 2] == pytest.approx(1.8, abs=1e-3)


def test_capsule_crossing_the_camera_plane_is_clipped_correctly(
    small_camera: SensorProfile,
) -> None:
    cam = DepthCamera(small_camera, seed=0)
    # From 1 m behind the camera to 2 m in front, 0.5 m to the right.
    a, b = cam.to_base(np.array([[0.5, 0.0, -1.0], [0.5, 0.0, 2.0]]))
    r = np.array([0.1])
    depth = cam.render_depth(a[None], b[None], r, floor=False)
    ref = (
        ray_capsule_distance(
            np.zeros(3),
            cam.rays().reshape(-1, 3),
            cam.to_sensor(a[None]),
            cam.to_sensor(b[None]),
            r,
        )
        .min(axis=1)
        .reshape(depth.shape)
    )
    assert np.isfinite(ref).sum() > 100
    assert (np.isfinite(depth) != np.isfinite(ref)).sum() <= 2
    both = np.isfinite(depth) & np.isfinite(ref)
    assert np.abs(depth[both] - ref[both]).max() < 2e-3


def test_points_beyond_range_or_too_close_are_nan(make_camera: MakeCamera) -> None:
    cam = DepthCamera(make_camera(range_max_m=6.0, range_min_m=0.5), seed=0)
    far = cam.render(*sphere_ahead(cam, 6.5, 0.3), floor=False, noise=False)
    assert np.isnan(far).all()
    close = cam.render(*sphere_ahead(cam, 0.6, 0.3), floor=False, noise=False)
    i, j = cam.height // 2, cam.width // 2
    assert np.isnan(close[i, j]).all()  # 0.3 m away: closer than range_min, and it occludes
    # Nothing hit: NaN. Floor: NaN beyond 6 m (it starts at 4.7 m).
    sky = cam.render(*NONE, floor=False, noise=False)
    assert np.isnan(sky).all()
    floor = cam.render(*NONE, floor=True, noise=False)
    z = floor[..., 2]
    assert np.nanmax(z) <= 6.0
    assert np.isfinite(z).any()


def test_floor_lies_on_the_base_plane(kinect: SensorProfile) -> None:
    cam = DepthCamera(kinect, seed=0)
    cloud = cam.render(*NONE, floor=True, noise=False)
    pts = cloud.reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    assert pts.shape[0] > 0.3 * cam.width * cam.height
    base = cam.to_base(pts)
    assert np.abs(base[:, 2]).max() < 1e-4
    # The camera looks down: every floor point lies below its optical center.
    assert (base[:, 2] < kinect.extrinsic.xyz_m[2]).all()  # type: ignore[union-attr]


def test_depth_noise_has_the_stated_sigma_along_the_ray(make_camera: MakeCamera) -> None:
    prof = make_camera(noise_std_m=0.01, noise_growth_per_m=0.004, range_max_m=20.0)
    cam = DepthCamera(prof, seed=7)
    clean = cam.render(*NONE, floor=True, noise=False)
    noisy = cam.render(*NONE, floor=True, noise=True)
    z0, z1 = clean[..., 2], noisy[..., 2]
    ok = np.isfinite(z0)
    assert ok.sum() > 5000
    sigma = 0.01 + 0.004 * (z0[ok] - 1.0)
    e = (z1[ok] - z0[ok]) / sigma
    assert abs(float(e.mean())) < 0.05
    assert float(e.std()) == pytest.approx(1.0, abs=0.03)
    # Along the ray: x / z and y / z are those of the pixel.
    np.testing.assert_allclose(noisy[ok][:, 0] / z1[ok], clean[ok][:, 0] / z0[ok], atol=1e-5)
    assert cam.sigma(3.0) == pytest.approx(0.018)
    # Seeded: the same seed gives the same frames, consecutive frames differ.
    again = DepthCamera(prof, seed=7)
    again.render(*NONE, noise=False)
    np.testing.assert_array_equal(again.render(*NONE), noisy)
    assert not np.array_equal(cam.render(*NONE)[ok], noisy[ok])


def test_a_profile_without_camera_or_pose_is_refused(
    scanner_profile: SensorProfile, small_camera: SensorProfile
) -> None:
    with pytest.raises(InputError, match="is a laser_scanner, not a depth camera"):
        DepthCamera(scanner_profile)
    posed = small_camera.model_copy(update={"extrinsic": None})
    with pytest.raises(InputError, match="has no \\[extrinsic\\]"):
        DepthCamera(posed)


def test_cloud_shape_dtype_and_organization(kinect: SensorProfile) -> None:
    cam = DepthCamera(kinect, seed=0)
    cloud = cam.render(*NONE)
    assert cloud.shape == (424, 512, 3)
    assert cloud.dtype == np.float32
    ok = np.isfinite(cloud[..., 2])
    px = cam.project(cloud[ok].astype(np.float64))
    rows, cols = np.nonzero(ok)
    np.testing.assert_allclose(px[:, 0], cols, atol=1e-2)
    np.testing.assert_allclose(px[:, 1], rows, atol=1e-2)


def test_person_occludes_the_floor_and_shows_at_their_place(kinect: SensorProfile) -> None:
    cam = DepthCamera(kinect, seed=0)
    spec = HumanSpec(waypoints=[Waypoint(t=0.0, xy=(1.2, 0.6))])
    body = UrdfHuman(spec).capsules(0.0)
    cloud = cam.render_bodies(body, noise=False)
    base = cam.to_base(cloud.reshape(-1, 3))
    base = base[np.isfinite(base).all(axis=1)]
    on_body = base[base[:, 2] > 0.05]
    assert on_body.shape[0] > 2000
    center = np.median(on_body[:, :2], axis=0)
    assert np.linalg.norm(center - [1.2, 0.6]) < 0.25
    assert on_body[:, 2].max() == pytest.approx(spec.height_m, abs=0.1)


def test_the_person_occludes_the_real_panda(kinect: SensorProfile) -> None:
    # on a tripod beside the path (the bundled pose before issue 13), where a person can hide it
    tripod = Extrinsic(xyz_m=(2.2, 1.6, 1.6), quat_xyzw=(0.284957, 0.758398, -0.548744, -0.206183))
    cam = DepthCamera(kinect.model_copy(update={"extrinsic": tripod}), seed=0)
    robot = RobotBody(load_robot_profile("franka-panda")).capsules(
        np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])
    )
    floor = cam.render_depth(*NONE)
    alone = cam.render_depth(robot.a, robot.b, robot.radius)
    on_robot = alone < floor - 1e-3
    assert on_robot.sum() > 1000
    # The robot's points lie on its capsules' surfaces.
    pts = cam.to_base(cam.render(robot.a, robot.b, robot.radius, noise=False)[on_robot])
    gap = segment_distances(pts, robot.a, robot.b) - robot.radius[None, :]
    assert np.abs(gap.min(axis=1)).max() < 2e-3
    # A person halfway between the camera and the robot hides part of it, not all of it.
    person = UrdfHuman(HumanSpec(waypoints=[Waypoint(t=0.0, xy=(1.1, 1.0))])).capsules(0.0)
    both = cam.render_depth(
        np.concatenate([robot.a, person.a]),
        np.concatenate([robot.b, person.b]),
        np.concatenate([robot.radius, person.radius]),
    )
    hidden = on_robot & (both < alone - 0.05)
    assert hidden.sum() > 100
    assert (on_robot & (both == alone)).sum() > 100
    np.testing.assert_array_equal(
        cam.render_bodies(robot, person, noise=False)[..., 2][hidden], both[hidden]
    )


def test_a_body_part_right_in_front_of_the_lens_blanks_what_it_hides(
    small_camera: SensorProfile,
) -> None:
    cam = DepthCamera(small_camera, seed=0)
    # A wall-like capsule at 3 m, and a bar 0.2 m from the lens (closer than range_min 0.3 m),
    # from behind the camera plane to the front, crossing the view horizontally.
    wall = cam.to_base(np.array([[-3.0, 0.0, 3.0], [3.0, 0.0, 3.0]]))
    bar = cam.to_base(np.array([[-0.3, 0.0, -0.1], [0.3, 0.0, 0.2]]))
    a, b = np.stack([wall[0], bar[0]]), np.stack([wall[1], bar[1]])
    r = np.array([1.0, 0.03])
    depth = cam.render_depth(a, b, r, floor=False)
    ref = ray_capsule_distance(
        np.zeros(3), cam.rays().reshape(-1, 3), cam.to_sensor(a), cam.to_sensor(b), r
    ).min(axis=1)
    np.testing.assert_allclose(depth.reshape(-1), ref, atol=2e-3)
    cloud = cam.render(a, b, r, floor=False, noise=False)
    blank = np.isnan(cloud[..., 2])
    assert blank.sum() > 200  # the bar hides the wall and returns nothing
    assert (depth[blank] < 0.3).all()


def test_render_agrees_with_range_limiting_the_plain_depth_image(
    make_camera: MakeCamera,
) -> None:
    # render() applies the range limits while casting; cloud_from_depth() after the fact.
    cam = DepthCamera(make_camera(range_min_m=0.5, range_max_m=5.5), seed=0)
    pts = cam.to_base(
        np.array(
            [
                [-0.4, 0.3, 0.45],  # a bar nearer than range_min
                [0.4, 0.3, 0.45],
                [-2.0, 0.5, 6.0],  # a bar beyond range_max, in front of the floor's far part
                [2.0, 0.5, 6.0],
                [0.0, -0.5, 3.0],  # a vertical post in range
                [0.0, 1.5, 3.0],
            ]
        )
    )
    a, b, r = pts[0::2], pts[1::2], np.array([0.05, 0.3, 0.1])
    fast = cam.render(a, b, r, noise=False)
    slow = cam.cloud_from_depth(cam.render_depth(a, b, r), noise=False)
    np.testing.assert_array_equal(np.isnan(fast), np.isnan(slow))
    np.testing.assert_array_equal(fast[~np.isnan(fast)], slow[~np.isnan(slow)])
    assert np.isnan(fast[..., 2]).sum() > 100


@pytest.mark.parametrize("t", [0.0, 0.4, 0.5, 0.6, 1.0])
def test_a_person_brushing_past_the_lens_renders_exactly(
    small_camera: SensorProfile, t: float
) -> None:
    # Camera 2 m up at the base origin looking along +x; the person passes 0.3 m in front of
    # it, from its left side (y = +1.2) to its right: beside, crossing the lens, beside.
    cam = DepthCamera(small_camera, seed=0)
    spec = HumanSpec(
        height_m=2.2, waypoints=[Waypoint(t=0.0, xy=(0.3, 1.2)), Waypoint(t=1.0, xy=(0.3, -1.2))]
    )
    c = UrdfHuman(spec).capsules(t)
    depth = cam.render_depth(c.a, c.b, c.radius)
    ref = ray_capsule_distance(
        np.zeros(3), cam.rays().reshape(-1, 3), cam.to_sensor(c.a), cam.to_sensor(c.b), c.radius
    ).min(axis=1)
    ref = np.minimum(ref.reshape(depth.shape), cam.render_depth(*NONE))
    np.testing.assert_array_equal(np.isfinite(depth), np.isfinite(ref))
    ok = np.isfinite(ref)
    np.testing.assert_allclose(depth[ok], ref[ok], atol=2e-3)
    if t == 0.0:  # entirely beside the camera: culled by the frustum, nothing cast
        assert cam.last_rects is not None
        assert cam.last_rects.pixels == 0
