"""Robot limit sheets: loading by name and path, and every way a sheet can be wrong."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from svcctl.core.errors import InputError, ProfileInvalid
from svcctl.core.files.loading import read_toml
from svcctl.core.robot.profile import (
    JointArrays,
    erd_models,
    erd_share_dir,
    load_robot_profile,
    parse_robot_profile,
    resolve_urdf,
)

PANDA = Path(str(load_robot_profile("franka-panda").urdf_path()))


def bundled_text() -> str:
    return (Path(__file__).parents[3] / "profiles" / "franka-panda.toml").read_text()


def write(tmp_path: Path, text: str, name: str = "robot.toml") -> Path:
    f = tmp_path / name
    f.write_text(text)
    return f


def test_load_by_name_gives_table_i() -> None:
    p = load_robot_profile("franka-panda")
    assert p.name == "franka-panda"
    assert p.n == 7
    assert p.joint_names == [f"panda_joint{i}" for i in range(1, 8)]
    assert p.model.end_effector == "panda_hand_tcp"
    lim = p.arrays()
    assert isinstance(lim, JointArrays)
    assert lim.n == 7
    assert lim.qd_max == pytest.approx([2.175] * 4 + [2.61] * 3)
    assert lim.qdd_max == pytest.approx([15, 7.5, 10, 12.5, 15, 20, 20])
    assert lim.qddd_max == pytest.approx([7500, 3750, 5000, 6250, 7500, 10000, 10000])
    assert lim.q_min[3] == pytest.approx(-3.0718)
    assert lim.q_max[3] == pytest.approx(-0.0698)
    with pytest.raises(ValueError, match="read-only"):
        lim.qd_max[0] = 1.0


def test_bundled_urdf_and_collision_urdf_exist() -> None:
    p = load_robot_profile("franka-panda")
    assert p.urdf_path().name == "panda.urdf"
    assert p.urdf_path().is_file()
    assert p.collision_urdf_path().name == "panda_collision.urdf"


def test_load_by_path_equals_by_name(tmp_path: Path) -> None:
    f = write(tmp_path, bundled_text())
    by_path = load_robot_profile(f)
    by_name = load_robot_profile("franka-panda")
    assert by_path.joints == by_name.joints
    assert by_path.urdf_path() == by_name.urdf_path()
    assert load_robot_profile(str(f)).joints == by_name.joints


def test_relative_urdf_is_resolved_beside_the_profile(tmp_path: Path) -> None:
    shutil.copy(PANDA, tmp_path / "my.urdf")
    text = bundled_text().replace('urdf = "example-robot-data:panda"', 'urdf = "my.urdf"')
    p = load_robot_profile(write(tmp_path, text))
    assert p.urdf_path() == (tmp_path / "my.urdf").resolve()
    # the bundled sheet's collision_urdf override still names example-robot-data's capsules
    assert p.collision_urdf_path().name == "panda_collision.urdf"
    text = "\n".join(ln for ln in text.splitlines() if not ln.startswith("collision_urdf"))
    p = load_robot_profile(write(tmp_path, text))
    assert p.collision_urdf_path() == p.urdf_path()  # no override: the URDF's own geometry


def test_resolve_urdf_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"unknown example-robot-data model 'ur6'") as exc:
        resolve_urdf("example-robot-data:ur6", None)
    # the error lists what the installed example-robot-data ships, read from its robots/ folder
    shipped = sorted(erd_share_dir().glob("example-robot-data/robots/*/**/*.urdf"))
    assert len(shipped) > 50
    listed = str(exc.value).split("ships: ", 1)[1].split(", ")
    for urdf in shipped:
        assert urdf.stem in listed or any(n.endswith("/" + urdf.stem) for n in listed)
    with pytest.raises(InputError, match=r"URDF not found: .*missing\.urdf") as exc:
        resolve_urdf("missing.urdf", tmp_path)
    assert exc.value.field == "model.urdf"


def test_every_example_robot_data_urdf_has_a_name() -> None:
    models = erd_models()
    shipped = sorted(erd_share_dir().glob("example-robot-data/robots/*/**/*.urdf"))
    assert set(models.values()) == set(shipped)
    assert models["ur5"].name == "ur5_robot.urdf"  # '_robot' dropped when the name is free
    assert models["ur5_robot"] == models["ur5"]
    assert models["ur3"].name == "ur3.urdf"  # ur3.urdf exists: ur3_robot keeps its suffix
    assert models["xarm7"].name == "xarm7.urdf"
    assert models["panda"].name == "panda.urdf"
    # a stem two descriptions ship is known only by DESCRIPTION/STEM
    assert "anymal" not in models
    assert models["anymal_c_simple_description/anymal"].parts[-3] == "anymal_c_simple_description"
    for name in ("ur5", "xarm7", "z1", "kinova", "human"):
        assert resolve_urdf(f"example-robot-data:{name}", None) == models[name]


def test_unknown_key_is_reported_with_the_joint(tmp_path: Path) -> None:
    text = bundled_text().replace('name = "panda_joint3"', 'name = "panda_joint3"\ncolour = 1')
    with pytest.raises(ProfileInvalid, match=r"1 problem\(s\)") as exc:
        load_robot_profile(write(tmp_path, text))
    (p,) = exc.value.problems
    assert (p.joint, p.field) == ("panda_joint3", "colour")
    assert p.message.startswith("unknown key")
    assert p.file == str(tmp_path / "robot.toml")


def test_unknown_top_level_key(tmp_path: Path) -> None:
    with pytest.raises(ProfileInvalid, match=r"problem") as exc:
        load_robot_profile(write(tmp_path, "vendor = 'x'\n" + bundled_text()))
    assert [(p.joint, p.field) for p in exc.value.problems] == [(None, "vendor")]


def test_swapped_min_max_names_the_joint(tmp_path: Path) -> None:
    text = bundled_text().replace(
        "position_min = -1.7628\nposition_max = 1.7628",
        "position_min = 1.7628\nposition_max = -1.7628",
    )
    with pytest.raises(ProfileInvalid, match=r"1 problem\(s\)") as exc:
        load_robot_profile(write(tmp_path, text))
    (p,) = exc.value.problems
    assert p.joint == "panda_joint2"
    assert p.message == (
        "position_min (1.7628) must be below position_max (-1.7628); are they swapped?"
    )


def test_negative_jerk_names_the_joint(tmp_path: Path) -> None:
    text = bundled_text().replace("jerk_max = 5000.0", "jerk_max = -5000.0")
    with pytest.raises(ProfileInvalid, match=r"1 problem\(s\)") as exc:
        load_robot_profile(write(tmp_path, text))
    assert [p.line() for p in exc.value.problems] == [
        f"{tmp_path / 'robot.toml'}: joint panda_joint3: jerk_max: "
        "Input should be greater than 0, found -5000.0"
    ]


def test_every_problem_is_reported_at_once(tmp_path: Path) -> None:
    text = (
        bundled_text()
        .replace("jerk_max = 5000.0", "jerk_max = -5000.0")
        .replace("velocity_max = 2.61\nacceleration_max = 20.0", "acceleration_max = 20.0", 1)
        .replace('source = "', 'colour = "red"\nsource = "', 1)
    )
    with pytest.raises(ProfileInvalid, match=r"3 problem\(s\)") as exc:
        load_robot_profile(write(tmp_path, text))
    got = {(p.joint, p.field, p.message.split(" (")[0]) for p in exc.value.problems}
    assert got == {
        ("panda_joint3", "jerk_max", "Input should be greater than 0, found -5000.0"),
        ("panda_joint6", "velocity_max", "required key is missing"),
        (None, "colour", "unknown key"),
    }


def test_repeated_joint_names(tmp_path: Path) -> None:
    text = bundled_text().replace('name = "panda_joint7"', 'name = "panda_joint6"')
    with pytest.raises(ProfileInvalid, match=r"1 problem") as exc:
        load_robot_profile(write(tmp_path, text))
    assert exc.value.problems[0].message == "joint names must be unique, repeated: panda_joint6"


def test_non_finite_and_non_numeric_limits(tmp_path: Path) -> None:
    text = bundled_text().replace("velocity_max = 2.175", "velocity_max = inf", 1)
    text = text.replace("acceleration_max = 7.5", 'acceleration_max = "fast"')
    with pytest.raises(ProfileInvalid, match=r"2 problem\(s\)") as exc:
        load_robot_profile(write(tmp_path, text))
    assert {(p.joint, p.field) for p in exc.value.problems} == {
        ("panda_joint1", "velocity_max"),
        ("panda_joint2", "acceleration_max"),
    }


def test_no_joints(tmp_path: Path) -> None:
    text = bundled_text().split("[[joints]]")[0]
    with pytest.raises(ProfileInvalid, match=r"1 problem") as exc:
        load_robot_profile(write(tmp_path, text))
    assert exc.value.problems[0].field == "joints"


def test_toml_syntax_error_gives_line_and_column(tmp_path: Path) -> None:
    f = write(tmp_path, bundled_text().replace("[model]", "[model", 1))
    line = bundled_text().splitlines().index("[model]") + 1
    with pytest.raises(InputError, match=rf"TOML syntax error: .*\(at line {line}, column 7\)"):
        load_robot_profile(f)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"robot profile file not found"):
        load_robot_profile(tmp_path / "absent.toml")


def test_unknown_bundled_name_lists_known_ones() -> None:
    with pytest.raises(InputError, match=r"no bundled robot profile named 'kuka'.*franka-panda"):
        load_robot_profile("kuka")


def test_parse_without_a_file() -> None:
    data = read_toml(Path(__file__).parents[3] / "profiles" / "franka-panda.toml")
    p = parse_robot_profile(data)
    assert p.n == 7
    assert np.isclose(p.arrays().qdd_max[1], 7.5)
