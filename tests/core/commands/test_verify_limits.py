"""Auditing a robot limit sheet: schema, URDF physics, unit heuristics and braking figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from support import sheet

from svcctl.core.braking.capability import worst_case_rollout
from svcctl.core.commands.verify_limits import LimitReport, check_robot_sheet
from svcctl.core.errors import InputError
from svcctl.core.robot.profile import load_robot_profile

SENSORS: list[str | Path] = ["kinect-v2", "laser-scanner", "ideal"]


def found(report: LimitReport) -> set[tuple[str | None, str | None]]:
    return {(p.joint, p.field) for p in report.problems}


def messages(report: LimitReport, joint: str | None, field: str | None) -> list[str]:
    return [p.message for p in report.problems if (p.joint, p.field) == (joint, field)]


def message(report: LimitReport, joint: str | None, field: str | None) -> str:
    (m,) = messages(report, joint, field)
    return m


def test_franka_panda_is_valid_with_the_design_check_figures() -> None:
    r = check_robot_sheet("franka-panda", SENSORS)
    assert r.valid
    assert r.problems == ()
    assert r.robot == "franka-panda"
    assert [j.name for j in r.joints] == [f"panda_joint{i}" for i in range(1, 8)]
    assert r.worst_case_stop_time_s == pytest.approx(0.295, abs=1e-12)
    assert r.limiting_joint == "panda_joint2"
    d = {s.name: s.braking_start_distance_m for s in r.sensors}
    assert d["kinect-v2"] == pytest.approx(1.6 * (0.295 + 0.001 + 0.03), abs=1e-12)
    assert d["kinect-v2"] == pytest.approx(0.5216, abs=1e-12)
    assert d["laser-scanner"] == pytest.approx(1.6 * (0.295 + 0.001 + 0.04), abs=1e-12)
    assert d["ideal"] == pytest.approx(1.6 * 0.296, abs=1e-12)
    j2 = r.joints[1]
    assert j2.worst_case_stop_time_s == pytest.approx(2.175 / 7.5 + 2.5 * 7.5 / 3750)
    panda = load_robot_profile("franka-panda")
    assert j2.braking_travel_rad == worst_case_rollout(1, panda).travel_rad
    assert j2.braking_travel_rad == pytest.approx(0.32409625, abs=1e-9)
    assert (j2.velocity_max, j2.acceleration_max, j2.jerk_max, j2.torque_max) == (
        2.175,
        7.5,
        3750.0,
        87.0,
    )


def test_report_as_dict_is_the_json_contract() -> None:
    d = check_robot_sheet("franka-panda", ["kinect-v2"]).as_dict()
    assert {
        "valid",
        "problems",
        "joints",
        "worst_case_stop_time_s",
        "limiting_joint",
        "braking_start_distance_m",
    } <= set(d)
    assert d["braking_start_distance_m"] == {"kinect-v2": pytest.approx(0.5216)}
    assert {"name", "worst_case_stop_time_s", "braking_travel_rad", "velocity_max"} <= set(
        d["joints"][0]
    )


def test_v_h_and_dt_enter_the_braking_distance() -> None:
    r = check_robot_sheet("franka-panda", ["kinect-v2"], v_h=2.0, dt=0.004)
    assert r.sensors[0].braking_start_distance_m == pytest.approx(2.0 * (0.295 + 0.004 + 0.03))


def test_a_sheet_by_path_is_checked_against_its_urdf(tmp_path: Path) -> None:
    r = check_robot_sheet(sheet(tmp_path), [])
    assert r.valid
    assert r.sensors == ()
    assert r.file == str(tmp_path / "robot.toml")


def test_several_mistakes_are_all_named(tmp_path: Path) -> None:
    f = sheet(
        tmp_path,
        (
            "position_min = -2.8973\nposition_max = 2.8973",
            "position_min = 2.8973\nposition_max = -2.8973",
        ),
        ("jerk_max = 3750.0", "jerk_max = -3750.0"),
        ('name = "panda_joint3"', 'name = "panda_joint3"\ncolour = "red"'),
        ('name = "panda_joint7"', 'name = "panda_joint9"'),
    )
    r = check_robot_sheet(f, SENSORS)
    assert not r.valid
    assert found(r) == {
        ("panda_joint1", None),
        ("panda_joint2", "jerk_max"),
        ("panda_joint3", "colour"),
        ("panda_joint9", "name"),
    }
    assert "are they swapped?" in message(r, "panda_joint1", None)
    assert message(r, "panda_joint2", "jerk_max") == "Input should be greater than 0, found -3750.0"
    assert message(r, "panda_joint3", "colour").startswith("unknown key")
    assert message(r, "panda_joint9", "name").startswith("no joint of that name in panda.urdf")
    assert all(p.file == str(f) for p in r.problems)
    # Joints in file order; the stop time is not given over only the readable joints.
    assert [p.joint for p in r.problems] == [
        "panda_joint1",
        "panda_joint2",
        "panda_joint3",
        "panda_joint9",
    ]
    assert [j.name for j in r.joints] == [f"panda_joint{i}" for i in (4, 5, 6, 9)]
    assert (r.worst_case_stop_time_s, r.limiting_joint, r.sensors) == (None, None, ())


def test_urdf_checks_run_even_when_the_schema_fails(tmp_path: Path) -> None:
    f = sheet(
        tmp_path,
        ('name = "franka-panda"', ""),  # a required key missing: the schema fails
        ("velocity_max = 2.61", "velocity_max = 3.0"),
    )
    r = check_robot_sheet(f, [])
    assert found(r) == {(None, "name"), ("panda_joint5", "velocity_max")}
    assert message(r, "panda_joint5", "velocity_max") == (
        "3 rad/s is above the URDF's velocity limit 2.61 rad/s"
    )


def test_limits_beyond_the_urdf(tmp_path: Path) -> None:
    f = sheet(
        tmp_path,
        ("position_min = -1.7628", "position_min = -1.9"),
        ("position_max = -0.0698", "position_max = 0.1"),
        ("torque_max = 12.0", "torque_max = 40.0"),
    )
    r = check_robot_sheet(f, ["kinect-v2"])
    assert not r.valid
    assert found(r) == {
        ("panda_joint2", "position_min"),
        ("panda_joint4", "position_max"),
        ("panda_joint5", "torque_max"),
    }
    assert message(r, "panda_joint2", "position_min") == (
        "-1.9 rad is below the URDF's lower limit -1.7628 rad"
    )
    assert message(r, "panda_joint4", "position_max") == (
        "0.1 rad is above the URDF's upper limit -0.0698 rad"
    )
    assert message(r, "panda_joint5", "torque_max") == (
        "40 N m is above the URDF's effort limit 12 N m"
    )
    # The braking figures are still there: every joint entry is readable.
    assert r.worst_case_stop_time_s == pytest.approx(0.295)


def test_a_tighter_sheet_than_the_urdf_is_fine(tmp_path: Path) -> None:
    f = sheet(
        tmp_path,
        (
            "position_min = -2.8973\nposition_max = 2.8973",
            "position_min = -2.0\nposition_max = 2.0",
        ),
        ("velocity_max = 2.175", "velocity_max = 1.0"),
        ("torque_max = 87.0", "torque_max = 50.0"),
    )
    assert check_robot_sheet(f, []).valid


def test_unit_mistakes(tmp_path: Path) -> None:
    f = sheet(
        tmp_path,
        (
            "position_min = -2.8973\nposition_max = 2.8973",
            "position_min = -166.0\nposition_max = 166.0",
        ),
        ("velocity_max = 2.61", "velocity_max = 149.5"),
        (
            "acceleration_max = 20.0\njerk_max = 10000.0",
            "acceleration_max = 10000.0\njerk_max = 20.0",
        ),
    )
    r = check_robot_sheet(f, [])
    assert messages(r, "panda_joint1", "position_min") == [
        "-166 rad is more than a full turn; is it in degrees (-2.897 rad)?",
        "-166 rad is below the URDF's lower limit -2.8973 rad",
    ]
    assert messages(r, "panda_joint1", "position_max") == [
        "166 rad is more than a full turn; is it in degrees (2.897 rad)?",
        "166 rad is above the URDF's upper limit 2.8973 rad",
    ]
    assert messages(r, "panda_joint5", "velocity_max") == [
        "149.5 rad/s is above 20 rad/s; is it in deg/s (2.609 rad/s)?",
        "149.5 rad/s is above the URDF's velocity limit 2.61 rad/s",
    ]
    assert message(r, "panda_joint6", "jerk_max") == (
        "jerk_max (20 rad/s^3) is below acceleration_max (10000 rad/s^2): the jerk ramp a/j "
        "would take 500 s (Eq. 2); are the two swapped or in other units?"
    )


def test_end_effector_and_fixed_joint_not_in_the_urdf(tmp_path: Path) -> None:
    f = sheet(
        tmp_path,
        ('end_effector = "panda_hand_tcp"', 'end_effector = "tool0"'),
        ('name = "panda_joint7"', 'name = "panda_joint8"'),
    )
    r = check_robot_sheet(f, [])
    assert found(r) == {(None, "model.end_effector"), ("panda_joint8", "name")}
    assert message(r, None, "model.end_effector") == "no frame 'tool0' in panda.urdf"
    assert message(r, "panda_joint8", "name") == "is a fixed joint in panda.urdf, it cannot move"


def test_missing_urdf_is_a_problem_of_the_sheet(tmp_path: Path) -> None:
    f = sheet(tmp_path, ('urdf = "example-robot-data:panda"', 'urdf = "nowhere.urdf"'))
    r = check_robot_sheet(f, ["kinect-v2"])
    assert found(r) == {(None, "model.urdf")}
    assert message(r, None, "model.urdf") == f"URDF not found: {tmp_path / 'nowhere.urdf'}"


def test_unparseable_urdf_is_a_problem_of_the_sheet(tmp_path: Path) -> None:
    (tmp_path / "broken.urdf").write_text("<robot name='x'><link name='a'/><joint")
    f = sheet(tmp_path, ('urdf = "example-robot-data:panda"', 'urdf = "broken.urdf"'))
    r = check_robot_sheet(f, [])
    assert found(r) == {(None, "model.urdf")}
    assert message(r, None, "model.urdf").startswith("pinocchio cannot load the URDF: ")


def test_toml_syntax_error_raises_with_line_and_column(tmp_path: Path) -> None:
    f = tmp_path / "bad.toml"
    f.write_text('name = "x"\n[model\n')
    with pytest.raises(InputError, match=r"TOML syntax error: .*\(at line 2, column 7\)") as exc:
        check_robot_sheet(f, SENSORS)
    assert exc.value.exit_code == 2


def test_unreadable_inputs_raise(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"robot profile file not found"):
        check_robot_sheet(tmp_path / "absent.toml", [])
    with pytest.raises(InputError, match=r"no bundled robot profile named 'ur10'"):
        check_robot_sheet("ur10", [])
    with pytest.raises(InputError, match=r"no bundled sensor profile named 'sonar'"):
        check_robot_sheet("franka-panda", ["sonar"])


@pytest.mark.parametrize(
    ("v_h", "dt", "match"),
    [
        (0.0, 0.001, r"must be a positive speed \[m/s\], got 0.0"),
        (float("nan"), 0.001, r"must be a positive speed"),
        (1.6, -0.001, r"must be a non-negative period \[s\], got -0.001"),
    ],
)
def test_bad_v_h_or_dt(v_h: float, dt: float, match: str) -> None:
    with pytest.raises(InputError, match=match):
        check_robot_sheet("franka-panda", [], v_h=v_h, dt=dt)


def test_a_sheet_whose_1khz_stop_outlasts_eq3_is_refused(tmp_path: Path) -> None:
    """Issue 14: with a / j far below the 1 ms period the rate-limited joint's stop from Eq. 3's
    worst state takes longer than Eq. 3 (here 0.875 ms longer): invalid, naming joint and field.
    The same joint with a / j of a few periods (Table I, or jerk_max = 500) is accepted."""
    edits = (
        "acceleration_max = 15.0\njerk_max = 7500.0",
        "acceleration_max = 1.0\njerk_max = 20000.0",
    )
    r = check_robot_sheet(sheet(tmp_path, edits), SENSORS)
    assert not r.valid
    assert found(r) == {("panda_joint1", "jerk_max")}
    m = message(r, "panda_joint1", "jerk_max")
    assert "Eq. 3" in m
    assert "1 ms" in m
    assert check_robot_sheet(
        sheet(tmp_path, (edits[0], edits[0].replace("7500.0", "500.0"))), SENSORS
    ).valid
    assert check_robot_sheet("franka-panda", SENSORS, dt=0.0).valid  # no period, no discrete stop


def test_the_discrete_stop_check_is_the_supremum_over_speeds() -> None:
    """discrete_worst_stop_s against the stop count on a grid of speeds and accelerations: no
    state of the sheet stops slower than the returned supremum says."""
    from svcctl.core.braking.discrete import discrete_worst_stop_s, stop_periods_1

    for A, J in ((15.0, 7500.0), (1.0, 20000.0), (3.0, 20000.0), (30.0, 100.0)):
        excess, _ = discrete_worst_stop_s(2.0, A, J, 1e-3)
        worst = max(
            stop_periods_1(v, a, A, J, 1e-3) * 1e-3 - (v / A + 2.5 * A / J)
            for v in np.linspace(1e-6, 2.0, 200)
            for a in np.linspace(-A, A, 11)
        )
        assert worst <= excess + 1e-12
        assert worst >= excess - (2.0 / 199) / A - 1e-12  # the grid comes within one step
