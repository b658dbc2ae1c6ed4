"""Reading TOML profiles and turning pydantic errors into one Problem per field."""

from __future__ import annotations

from pathlib import Path

import pytest
from pydantic import BaseModel, ConfigDict, Field

from svcctl.core.errors import InputError, Problem, ProfileInvalid, SvcctlError
from svcctl.core.files.loading import (
    bundled_names,
    looks_like_path,
    read_toml,
    resolve_path,
    validate,
)


class _Joint(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    name: str | None = None
    jerk_max: float = Field(gt=0.0)


class _Doc(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    title: str
    joints: list[_Joint]


def test_bundled_names_lists_the_shipped_profiles() -> None:
    names = bundled_names("svcctl.profiles")
    assert {"franka-panda", "kinect-v2", "laser-scanner", "ideal"} <= set(names)
    assert names == sorted(names)


def test_resolve_path_finds_a_bundled_profile_by_name() -> None:
    p = resolve_path("franka-panda", "svcctl.profiles", "robot profile")
    assert p.name == "franka-panda.toml"
    assert p.is_file()


def test_resolve_path_returns_an_existing_path(tmp_path: Path) -> None:
    f = tmp_path / "mine.toml"
    f.write_text('name = "x"\n')
    assert resolve_path(f, "svcctl.profiles", "robot profile") == f
    assert resolve_path(str(f), "svcctl.profiles", "robot profile") == f


def test_resolve_path_missing_file_names_it(tmp_path: Path) -> None:
    missing = tmp_path / "nope.toml"
    with pytest.raises(InputError, match=r"robot profile file not found") as exc:
        resolve_path(missing, "svcctl.profiles", "robot profile")
    assert exc.value.file == str(missing)
    assert exc.value.exit_code == 2
    assert exc.value.lines()[0].startswith(
        f"{missing}: robot profile file not found (read as a path; bundled names: "
    )


def test_resolve_path_missing_file_in_a_folder(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"sensor profile file not found"):
        resolve_path(tmp_path / "sub" / "cam", "svcctl.profiles", "sensor profile")


def test_resolve_path_unknown_name_lists_the_bundled_ones() -> None:
    with pytest.raises(
        InputError,
        match=r"no bundled robot profile named 'franka-pandas' \(bundled: .*franka-panda.*\); "
        r"a file is read only when the value ends in \.toml or contains a path separator",
    ):
        resolve_path("franka-pandas", "svcctl.profiles", "robot profile")


def test_a_bundled_name_wins_over_a_folder_of_that_name(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`--sensor kinect-v2` after an earlier `--out kinect-v2`: the bundled profile."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "kinect-v2").mkdir()
    (tmp_path / "franka-panda").write_text("not a profile")
    assert resolve_path("kinect-v2", "svcctl.profiles", "sensor profile").name == "kinect-v2.toml"
    p = resolve_path("franka-panda", "svcctl.profiles", "robot profile")
    assert p.name == "franka-panda.toml"
    assert p.parent != tmp_path


def test_a_bare_name_is_never_read_as_a_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine").write_text('name = "x"\n')
    with pytest.raises(InputError, match=r"no bundled sensor profile named 'mine'.*\./mine\.toml"):
        resolve_path("mine", "svcctl.profiles", "sensor profile")
    (tmp_path / "mine.toml").write_text('name = "x"\n')
    assert resolve_path("mine.toml", "svcctl.profiles", "sensor profile") == Path("mine.toml")
    assert resolve_path("./mine", "svcctl.profiles", "sensor profile") == Path("mine")


def test_a_folder_given_as_a_path_is_named_as_such(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"sensor profile file is a folder, not a file"):
        resolve_path(str(tmp_path) + "/", "svcctl.profiles", "sensor profile")


def test_looks_like_path() -> None:
    assert not looks_like_path("kinect-v2")
    assert not looks_like_path("paper-walk-in")
    assert looks_like_path("cam.toml")
    assert looks_like_path("profiles/cam")
    assert looks_like_path(Path("cam"))


def test_read_toml_parses(tmp_path: Path) -> None:
    f = tmp_path / "ok.toml"
    f.write_text('title = "t"\n[[joints]]\njerk_max = 1.0\n')
    assert read_toml(f) == {"title": "t", "joints": [{"jerk_max": 1.0}]}


def test_read_toml_syntax_error_gives_line_and_column(tmp_path: Path) -> None:
    f = tmp_path / "bad.toml"
    f.write_text('title = "t"\n[model\nurdf = "x"\n')
    with pytest.raises(InputError, match=r"TOML syntax error: .*\(at line 2, column 7\)") as exc:
        read_toml(f)
    assert exc.value.file == str(f)
    assert exc.value.exit_code == 2


def test_read_toml_not_utf8(tmp_path: Path) -> None:
    f = tmp_path / "latin1.toml"
    f.write_bytes(b'title = "caf\xe9"\n')
    with pytest.raises(InputError, match=r"not UTF-8 text \(byte 12\)"):
        read_toml(f)


def test_read_toml_unreadable(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"cannot read: ") as exc:
        read_toml(tmp_path)  # a folder
    assert exc.value.file == str(tmp_path)


def test_validate_returns_the_model() -> None:
    doc = validate(_Doc, {"title": "t", "joints": [{"jerk_max": 2.0}]}, "f.toml")
    assert doc.joints[0].jerk_max == 2.0


def test_validate_lists_every_problem_with_joint_names() -> None:
    data = {
        "colour": "red",
        "joints": [{"name": "j1", "jerk_max": -1.0}, {"jerk_max": 1.0, "extra": 1}],
    }
    with pytest.raises(ProfileInvalid, match=r"4 problem\(s\) in f\.toml") as exc:
        validate(_Doc, data, "f.toml")
    problems = {(p.joint, p.field): p for p in exc.value.problems}
    assert set(problems) == {(None, "title"), (None, "colour"), ("j1", "jerk_max"), ("#2", "extra")}
    assert problems[None, "title"].message == "required key is missing"
    assert problems[None, "colour"].message.startswith("unknown key")
    assert problems["j1", "jerk_max"].message == "Input should be greater than 0, found -1.0"
    assert all(p.file == "f.toml" for p in exc.value.problems)
    assert "f.toml: joint j1: jerk_max: Input should be greater than 0, found -1.0" in (
        exc.value.lines()
    )


def test_problem_line_and_dict() -> None:
    p = Problem("must be positive", "r.toml", "jerk_max", "panda_joint2")
    assert p.line() == "r.toml: joint panda_joint2: jerk_max: must be positive"
    assert p.as_dict() == {
        "file": "r.toml",
        "joint": "panda_joint2",
        "field": "jerk_max",
        "message": "must be positive",
    }
    assert Problem("bare").line() == "bare"


def test_error_exit_codes() -> None:
    assert SvcctlError("x").exit_code == 3
    assert InputError("x", field="f").exit_code == 2
    assert ProfileInvalid("f", [Problem("a"), Problem("b")]).lines() == ["a", "b"]
