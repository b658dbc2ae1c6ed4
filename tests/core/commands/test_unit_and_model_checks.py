"""verify-limits: unit mistakes, round-off against the URDF, and what simulate needs (issue 16)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from svcctl.cli.main import main
from svcctl.core.commands.unit_checks import (
    ACCELERATION_DEG_SUSPECT,
    JERK_DEG_SUSPECT,
    T_ACQ_MS_SUSPECT_S,
)
from svcctl.core.commands.verify_limits import check_robot_sheet

PROFILES = Path(__file__).parents[3] / "profiles"


def _edit(tmp_path: Path, src: str, *edits: tuple[str, str], name: str | None = None) -> Path:
    text = (PROFILES / src).read_text()
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new)
    f = tmp_path / (name or src)
    f.write_text(text)
    return f


def _drop_home(tmp_path: Path, robot: str) -> Path:
    text = (PROFILES / f"{robot}.toml").read_text()
    f = tmp_path / f"{robot}-nohome.toml"
    f.write_text("\n".join(ln for ln in text.splitlines() if not ln.startswith("home_rad")) + "\n")
    return f


@pytest.mark.parametrize("robot", ["franka-panda", "ur5", "xarm7", "z1"])
def test_bundled_sheets_are_valid_and_report_their_model(robot: str) -> None:
    r = check_robot_sheet(robot, ["kinect-v2"])
    assert r.valid, [p.line() for p in r.problems]
    assert r.model.capsules is not None
    assert r.model.capsules >= 6
    assert r.model.home_rad is not None
    assert r.model.home_min_singular_value is not None
    assert r.model.home_min_singular_value > 0.05
    doc = r.as_dict()
    assert doc["collision_capsules"] == r.model.capsules
    assert doc["fitted_capsules"] == r.model.fitted_capsules


def test_panda_uses_its_hand_made_capsules_and_ur5_fits_its_meshes() -> None:
    assert check_robot_sheet("franka-panda", []).model.fitted_capsules == 0
    ur5 = check_robot_sheet("ur5", []).model
    assert ur5.fitted_capsules == ur5.capsules == 8  # 7 STL meshes and the ee_link box


def test_degree_sheet_names_the_field_and_the_unit(tmp_path: Path) -> None:
    f = _edit(
        tmp_path,
        "franka-panda.toml",
        ("acceleration_max = 15.0", f"acceleration_max = {math.degrees(15.0)!r}"),
        ("jerk_max = 5000.0", f"jerk_max = {math.degrees(5000.0)!r}"),
        ("velocity_max = 2.61", f"velocity_max = {math.degrees(2.61)!r}"),
    )
    r = check_robot_sheet(f, [])
    assert not r.valid
    got = {(p.joint, p.field) for p in r.problems}
    assert ("panda_joint1", "acceleration_max") in got
    assert ("panda_joint3", "jerk_max") in got
    assert ("panda_joint5", "velocity_max") in got
    acc = next(p for p in r.problems if p.field == "acceleration_max")
    assert "deg/s^2" in acc.message
    assert "(15 rad/s^2)" in acc.message
    jerk = next(p for p in r.problems if p.field == "jerk_max")
    assert "deg/s^3 (5000 rad/s^3)" in jerk.message
    assert main(["verify-limits", str(f)]) == 1


def test_thresholds_leave_real_sheets_alone() -> None:
    """Every bundled arm's limits are well inside the thresholds (no false alarms)."""
    for robot in ("franka-panda", "ur5", "xarm7", "z1"):
        for j in check_robot_sheet(robot, []).joints:
            assert j.acceleration_max < ACCELERATION_DEG_SUSPECT / 5
            assert j.jerk_max < JERK_DEG_SUSPECT / 5


@pytest.mark.parametrize(
    ("edit", "field", "unit"),
    [
        (("t_acq_s = 0.03", "t_acq_s = 30"), "t_acq_s", "milliseconds (0.03 s)"),
        (
            ("fov_horizontal_deg = 70.6", "fov_horizontal_deg = 1.2322"),
            "camera.fov_horizontal_deg",
            "radians (70.6 deg)",
        ),
        (("range_max_m = 4.5", "range_max_m = 4500.0"), "camera.range_max_m", "millimetres"),
    ],
)
def test_sensor_unit_mistakes(
    tmp_path: Path, edit: tuple[str, str], field: str, unit: str, capsys: pytest.CaptureFixture[str]
) -> None:
    f = _edit(tmp_path, "kinect-v2.toml", edit)
    r = check_robot_sheet("franka-panda", [f])
    (p,) = r.problems
    assert (p.file, p.field) == (str(f), field)
    assert unit in p.message
    assert main(["verify-limits", "franka-panda", "--sensor", str(f)]) == 1
    assert f"problem: {f}: {field}:" in capsys.readouterr().err
    assert T_ACQ_MS_SUSPECT_S == 1.0


def test_scanner_in_radians(tmp_path: Path) -> None:
    text = (PROFILES / "laser-scanner.toml").read_text()
    lines = []
    for ln in text.splitlines():
        if ln.startswith("angle_min_deg"):
            ln = "angle_min_deg = -2.3562"
        elif ln.startswith("angle_max_deg"):
            ln = "angle_max_deg = 2.3562"
        elif ln.startswith("angle_increment_deg"):
            ln = "angle_increment_deg = 0.0087"
        lines.append(ln)
    f = tmp_path / "scan.toml"
    f.write_text("\n".join(lines) + "\n")
    (p,) = check_robot_sheet("franka-panda", [f]).problems
    assert p.field == "scanner.angle_max_deg"
    assert "radians" in p.message


def test_urdf_limits_copied_to_5_decimals_are_valid(tmp_path: Path) -> None:
    f = _edit(
        tmp_path,
        "ur5.toml",
        ("6.28318530718", "6.28319"),
        ("3.14159265359", "3.14159"),
        name="ur5-5dec.toml",
    )
    r = check_robot_sheet(f, [])
    assert r.valid, [p.line() for p in r.problems]
    # past the round-off it is a problem, and the URDF figure printed reads back exactly
    f = _edit(tmp_path, "ur5.toml", ("position_max = 6.28318530718", "position_max = 6.2833"))
    r = check_robot_sheet(f, [])
    msgs = [p.message for p in r.problems]
    assert msgs
    assert all("above the URDF's upper limit 6.28318530718 rad" in m for m in msgs)
    assert all(m.startswith("6.2833 rad") for m in msgs)
    assert float("6.28318530718") == 6.28318530718


def test_home_problems(tmp_path: Path) -> None:
    (p,) = check_robot_sheet(_drop_home(tmp_path, "ur5"), []).problems
    assert p.field == "model.home_rad"
    assert "set [model] home_rad" in p.message
    (p,) = check_robot_sheet(_drop_home(tmp_path, "xarm7"), []).problems
    assert p.field == "model.home_rad"
    assert "singular" in p.message
    assert "xarm7.srdf" in p.message
    (p,) = check_robot_sheet(_drop_home(tmp_path, "z1"), []).problems
    assert "waypoint 0" in p.message
    assert "out of reach" in p.message
    f = _edit(tmp_path, "ur5.toml", ("home_rad = [0.0,", "home_rad = [7.0,"), name="far.toml")
    (p,) = check_robot_sheet(f, []).problems
    assert (p.field, p.joint) == ("model.home_rad", "shoulder_pan_joint")
    assert "outside the joint's range" in p.message


def test_bad_models_are_problems_not_crashes(tmp_path: Path) -> None:
    f = _edit(tmp_path, "ur5.toml", ('end_effector = "tool0"', 'end_effector = "tool9"'))
    r = check_robot_sheet(f, [])
    assert [p.field for p in r.problems] == ["model.end_effector"]
    urdf = tmp_path / "ur5_robot.urdf"
    from svcctl.core.robot.profile import erd_models

    urdf.write_text(erd_models()["ur5"].read_text().replace("collision/upperarm.stl", "x.stl"))
    f = _edit(tmp_path, "ur5.toml", ('urdf = "example-robot-data:ur5"', f'urdf = "{urdf}"'))
    (p,) = check_robot_sheet(f, []).problems
    assert p.field == "model.urdf"
    assert "link 'upper_arm_link'" in p.message
    assert "x.stl" in p.message
    # simulate with it: exit 2 naming the file and the link, never 3
    assert main(["simulate", "--robot", str(f), "--sensor", "ideal", "--no-plots"]) == 2


def test_simulate_on_bad_models_exits_2_naming_file_and_element(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = _edit(tmp_path, "ur5.toml", ('end_effector = "tool0"', 'end_effector = "tool9"'))
    assert main(["simulate", "--robot", str(f), "--sensor", "ideal", "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert f"error: {f}: model.end_effector: end-effector frame 'tool9' is not in the URDF" in err
    assert "tool0" in err  # the frames there are listed
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='x'><link name='a'/><joint")
    f = _edit(tmp_path, "ur5.toml", ('urdf = "example-robot-data:ur5"', f'urdf = "{broken}"'))
    assert main(["simulate", "--robot", str(f), "--sensor", "ideal", "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert f"error: {f}: model.urdf: pinocchio cannot load the URDF: {broken}" in err
    f = _edit(tmp_path, "ur5.toml", ('"example-robot-data:ur5"', '"example-robot-data:ur55"'))
    assert main(["simulate", "--robot", str(f), "--sensor", "ideal", "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert "unknown example-robot-data model 'ur55'" in err
    assert "ur5_robot" in err


def test_continuous_joints_load_as_revolute_ones() -> None:
    """The Kinova's joints 1, 4, 6 are continuous: one coordinate each, bounded by the sheet."""
    from svcctl.core.robot.kinematics import Kinematics
    from svcctl.core.robot.profile import load_robot_profile

    sheet = Path(__file__).parents[2] / "data" / "robots" / "kinova.toml"
    r = check_robot_sheet(sheet, [])
    assert r.valid, [p.line() for p in r.problems]
    assert r.model.fitted_capsules == r.model.capsules == 11  # DAE meshes
    kin = Kinematics(load_robot_profile(sheet))
    assert kin.model.nq == kin.model.nv == 6
