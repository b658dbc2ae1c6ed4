"""Capsules fitted to a URDF's meshes and boxes contain every vertex (svcctl.core.robot.capsule_fit)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from svcctl.core.errors import InputError
from svcctl.core.robot.body import RobotBody, segment_distances
from svcctl.core.robot.capsule_fit import fit_capsule
from svcctl.core.robot.model import build_collision, build_model
from svcctl.core.robot.profile import erd_models, load_robot_profile, parse_robot_profile

#: Arms whose collision geometry is meshes (STL / DAE) and boxes, with a profile joint list.
ARMS = {
    "ur5": ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint"]
    + [f"wrist_{i}_joint" for i in (1, 2, 3)],
    "xarm7": [f"joint{i}" for i in range(1, 8)],
    "z1": [f"joint{i}" for i in range(1, 7)],
    "panda": [f"panda_joint{i}" for i in range(1, 8)],  # panda.urdf's own meshes
    "kinova": [f"j2s6s200_joint_{i}" for i in range(1, 7)],  # DAE meshes, continuous joints
}
BUNDLED = ["franka-panda", "ur5", "xarm7", "z1"]


def _vertices(g: object) -> np.ndarray | None:
    import coal

    if isinstance(g, coal.BVHModelBase):
        return np.asarray(g.vertices()).reshape(-1, 3)
    if isinstance(g, coal.Box):
        h = np.asarray(g.halfSide)
        return np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * h
    return None


def _profile(name: str, joints: list[str]) -> RobotBody:
    data = {
        "name": name,
        "source": "test",
        "model": {"urdf": f"example-robot-data:{name}", "end_effector": "base_link"},
        "joints": [
            {
                "name": j,
                "position_min": -1.0,
                "position_max": 1.0,
                "velocity_max": 1.0,
                "acceleration_max": 1.0,
                "jerk_max": 100.0,
            }
            for j in joints
        ],
    }
    return RobotBody(parse_robot_profile(data))


@pytest.mark.parametrize("name", sorted(ARMS))
def test_fitted_capsules_contain_every_vertex_posed(name: str) -> None:
    """Every mesh / box vertex, posed by pinocchio's own geometry placement at random q, lies in
    the capsule RobotBody gives for that geometry at that q (independent of the fit's code)."""
    body = _profile(name, ARMS[name])
    path = erd_models()[name]
    full = build_model(path)
    geom = build_collision(full, path)
    lock = [j for j in range(1, full.njoints) if full.names[j] not in ARMS[name]]
    model, geom = (
        pin.buildReducedModel(full, geom, lock, pin.neutral(full)) if lock else (full, geom)
    )
    data, gdata = model.createData(), geom.createData()
    rng = np.random.default_rng(5)
    checked = 0
    for _ in range(5):
        q = rng.uniform(-1.0, 1.0, len(ARMS[name]))
        qm = pin.neutral(model)
        for i, j in enumerate(ARMS[name]):
            qm[model.joints[model.getJointId(j)].idx_q] = q[i]
        pin.updateGeometryPlacements(model, data, geom, gdata, qm)
        caps = body.capsules(q)
        for k, go in enumerate(geom.geometryObjects):
            v = _vertices(go.geometry)
            if v is None:
                continue
            M = gdata.oMg[k]
            world = v @ M.rotation.T + M.translation
            c = caps.names.index(go.name)
            d = segment_distances(world, caps.a[c : c + 1], caps.b[c : c + 1])[:, 0]
            assert float(d.max()) <= caps.radius[c] + 1e-9, (name, go.name)
            checked += 1
    with_vertices = [go for go in geom.geometryObjects if _vertices(go.geometry) is not None]
    assert len(with_vertices) == body.fitted >= 2
    assert checked == 5 * body.fitted


@pytest.mark.parametrize("profile", BUNDLED)
def test_bundled_robots_bodies_load(profile: str) -> None:
    body = RobotBody(load_robot_profile(profile))
    assert len(body.names) >= body.n
    assert np.all(body.radius > 0.0)
    assert np.all(body.radius < 0.3)


def test_fit_of_a_box_is_tight() -> None:
    """A 0.2 x 0.04 x 0.04 m box: the axis is its long side, the radius its half diagonal."""
    h = np.array([0.1, 0.02, 0.02])
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * h
    a, b, r = fit_capsule(corners)
    assert r == pytest.approx(math.hypot(0.02, 0.02), rel=1e-9)
    axis = (b - a) / np.linalg.norm(b - a)
    assert abs(axis[0]) == pytest.approx(1.0, abs=1e-9)
    # the end spheres reach the corners exactly: |a - corner| = r
    assert float(np.linalg.norm(b - a)) == pytest.approx(0.2, abs=1e-9)


def test_fit_of_a_sphere_cloud_is_a_sphere() -> None:
    rng = np.random.default_rng(0)
    v = rng.normal(size=(500, 3))
    v = 0.05 * v / np.linalg.norm(v, axis=1, keepdims=True) + [0.1, 0.2, 0.3]
    a, b, r = fit_capsule(v)
    assert float(np.linalg.norm(b - a)) < 0.01
    assert r == pytest.approx(0.05, rel=0.1)
    d = segment_distances(v, a[None], b[None])[:, 0]
    assert float(d.max()) <= r + 1e-12


def test_fit_refuses_empty_or_nan() -> None:
    with pytest.raises(ValueError, match="no vertices"):
        fit_capsule(np.zeros((0, 3)))
    with pytest.raises(ValueError, match="finite"):
        fit_capsule(np.array([[0.0, 0.0, np.nan]]))


def _urdf(tmp_path: Path, geometry: str) -> Path:
    f = tmp_path / "one.urdf"
    f.write_text(
        '<robot name="one"><link name="base"/>'
        '<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>'
        '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
        f'<link name="l1"><collision><geometry>{geometry}</geometry></collision></link></robot>'
    )
    return f


def _one_joint(urdf: Path) -> RobotBody:
    data = {
        "name": "one",
        "source": "test",
        "model": {"urdf": str(urdf), "end_effector": "l1"},
        "joints": [
            {
                "name": "j1",
                "position_min": -1.0,
                "position_max": 1.0,
                "velocity_max": 1.0,
                "acceleration_max": 1.0,
                "jerk_max": 100.0,
            }
        ],
    }
    return RobotBody(parse_robot_profile(data, urdf.with_suffix(".toml")))


def test_missing_mesh_names_the_link_and_the_uri(tmp_path: Path) -> None:
    f = _urdf(tmp_path, '<mesh filename="package://nowhere/meshes/l1.stl"/>')
    with pytest.raises(InputError, match=r"link 'l1' of .*one\.urdf.*package://nowhere") as exc:
        _one_joint(f)
    assert exc.value.field == "model.urdf"


def test_scaled_mesh_is_fitted_at_its_scale(tmp_path: Path) -> None:
    stl = erd_models()["ur5"].parents[1] / "meshes" / "ur5" / "collision" / "wrist3.stl"
    one = _one_joint(_urdf(tmp_path, f'<mesh filename="{stl}"/>'))
    (tmp_path / "scaled").mkdir()
    two = _one_joint(_urdf(tmp_path / "scaled", f'<mesh filename="{stl}" scale="2 2 2"/>'))
    assert two.radius[0] == pytest.approx(2.0 * one.radius[0], rel=1e-6)


def test_unsupported_shape_is_named(tmp_path: Path) -> None:
    f = _urdf(tmp_path, '<cylinder radius="0.05" length="0.2"/>')
    assert len(_one_joint(f).names) == 1
    body = _one_joint(_urdf(tmp_path, '<box size="0.1 0.2 0.3"/>'))
    assert body.fitted == 1
