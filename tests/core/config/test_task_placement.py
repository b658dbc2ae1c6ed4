"""Home configurations and home-relative tasks: the paper experiment on any arm that can reach it."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from svcctl.core.config.pipeline import resolve_pipeline
from svcctl.core.control.trajectory import build_trajectory
from svcctl.core.errors import InputError, ProfileInvalid
from svcctl.core.robot.kinematics import Kinematics, rpy_matrix
from svcctl.core.robot.model import home_configuration
from svcctl.core.robot.profile import load_robot_profile
from svcctl.core.run.simulation import simulate

PROFILES = Path(__file__).parents[3] / "profiles"


def _without_home(tmp_path: Path, robot: str) -> Path:
    text = (PROFILES / f"{robot}.toml").read_text()
    text = "\n".join(ln for ln in text.splitlines() if not ln.startswith("home_rad"))
    f = tmp_path / f"{robot}-nohome.toml"
    f.write_text(text + "\n")
    return f


def test_panda_task_is_the_papers_geometry() -> None:
    """The bundled pipeline is home-relative; on the Panda it is the paper's task unchanged."""
    r = resolve_pipeline()
    t = r.config.trajectory
    assert t.relative_to == "base"
    np.testing.assert_allclose(t.start_xyz_m, (0.45, -0.3, 0.4), atol=1e-9)
    np.testing.assert_allclose(t.segments[0].to_xyz_m, (0.45, 0.3, 0.4), atol=1e-9)
    assert t.orientation_rpy_rad is not None
    np.testing.assert_allclose(
        rpy_matrix(t.orientation_rpy_rad), rpy_matrix((math.pi, 0.0, 0.0)), atol=1e-8
    )
    assert r.placement is not None
    assert r.placement["home_source"] == "model.home_rad"
    assert build_trajectory(t).path_length_m == pytest.approx(8 * 0.6)


def test_srdf_home_state_is_used_without_home_rad(tmp_path: Path) -> None:
    prof = load_robot_profile(_without_home(tmp_path, "xarm7"))
    home = home_configuration(prof)
    assert "xarm7.srdf" in home.source
    assert "'home'" in home.source
    np.testing.assert_array_equal(home.q, np.zeros(7))
    prof = load_robot_profile(_without_home(tmp_path, "franka-panda"))
    home = home_configuration(prof)  # the Panda's SRDF names it 'default'
    assert "'default'" in home.source
    assert home.q[3] == pytest.approx(-2.35619)


def test_no_home_is_an_error_naming_the_key(tmp_path: Path) -> None:
    f = _without_home(tmp_path, "ur5")  # ur5.srdf has no group state
    with pytest.raises(InputError, match=r"set \[model\] home_rad = \[\.\.\.\] \(6 values") as exc:
        home_configuration(load_robot_profile(f))
    assert exc.value.field == "model.home_rad"
    assert exc.value.file == str(f)
    assert "ur5.srdf has no group state 'home' or 'default'" in str(exc.value)
    with pytest.raises(InputError) as exc:
        resolve_pipeline(overrides={"robot": str(f)})
    assert exc.value.field == "model.home_rad"


def test_home_rad_length_and_range_are_checked(tmp_path: Path) -> None:
    text = (PROFILES / "ur5.toml").read_text()
    f = tmp_path / "short.toml"
    f.write_text(text.replace("home_rad = [0.0, ", "home_rad = ["))
    with pytest.raises(ProfileInvalid) as exc:
        load_robot_profile(f)
    assert "model.home_rad has 5 values, the profile has 6 joints" in str(exc.value.problems[0])
    f.write_text(text.replace("home_rad = [0.0, -1.5707963268, ", "home_rad = [0.0, -7.0, "))
    with pytest.raises(InputError, match="outside the joint's range") as exc2:
        resolve_pipeline(overrides={"robot": str(f)})
    assert (exc2.value.field, exc2.value.joint) == ("model.home_rad", "shoulder_lift_joint")


def test_unreachable_task_names_the_waypoint(tmp_path: Path) -> None:
    # the Z1's SRDF home is its folded rest pose: the task's first waypoint is out of reach
    with pytest.raises(InputError, match=r"waypoint 0 \(0\.0382, -0\.3000, 0\.1605\) m") as exc:
        resolve_pipeline(overrides={"robot": str(_without_home(tmp_path, "z1"))})
    assert exc.value.field == "trajectory.start_xyz_m"
    # a segment ending 3 m away from the UR5's home
    with pytest.raises(InputError, match=r"waypoint 1 .* out of reach of ur5") as exc:
        resolve_pipeline(
            overrides={"robot": "ur5", "trajectory": {"segments": [{"to_xyz_m": [3.0, 0.0, 0.0]}]}}
        )
    assert exc.value.field == "trajectory.segments[0].to_xyz_m"


def test_base_relative_task_keeps_its_coordinates() -> None:
    r = resolve_pipeline(
        overrides={
            "trajectory": {
                "relative_to": "base",
                "start_xyz_m": [0.45, -0.3, 0.4],
                "segments": [{"to_xyz_m": [0.45, 0.3, 0.4]}],
                "q_init_rad": [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785],
            }
        }
    )
    t = r.config.trajectory
    assert t.start_xyz_m == (0.45, -0.3, 0.4)
    assert t.orientation_rpy_rad == (math.pi, 0.0, 0.0)
    assert r.placement is None


@pytest.mark.parametrize("robot", ["ur5", "xarm7"])
def test_other_arms_run_the_paper_experiment(robot: str) -> None:
    """The bundled experiment with the ideal sensor on a 6- and a 7-joint arm: compliant, the
    task done; and the robot starts at the task's start, posed by its own kinematics."""
    r = resolve_pipeline(overrides={"robot": robot, "sensor": "ideal", "report": {"plots": False}})
    kin = Kinematics(r.robot)
    home = home_configuration(r.robot)
    assert r.placement is not None
    np.testing.assert_allclose(
        r.placement["home_end_effector_xyz_m"], kin.forward(home.q).p, atol=1e-12
    )
    res = simulate(r)
    assert res.monitor.violations == 0
    assert res.task_completion == pytest.approx(1.0)
    assert res.task_time_s is not None
    q0 = np.array([res.columns[f"q_{i + 1}"][0] for i in range(r.robot.n)])
    start = np.array(r.config.trajectory.start_xyz_m)
    assert float(np.linalg.norm(kin.forward(q0).p - start)) < 2e-3
