"""The entry point maps every outcome to the contract's exit codes, without tracebacks."""

from __future__ import annotations

import json

import pytest

from svcctl.cli import verify_limits
from svcctl.cli.main import main
from svcctl.core.errors import InputError, Problem, ProfileInvalid, SvcctlError


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_help_exits_0(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = run(capsys, "--help")
    assert rc == 0
    assert "verify-limits" in out


def test_unknown_command_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = run(capsys, "frobnicate")
    assert (rc, out) == (2, "")
    assert "No such command 'frobnicate'" in err
    assert "Traceback" not in err


def test_usage_errors_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = run(capsys, "verify-limits")
    assert rc == 2
    assert "Missing argument 'PROFILE'" in err
    rc, _, err = run(capsys, "verify-limits", "franka-panda", "--no-such-option")
    assert rc == 2
    assert "No such option: --no-such-option" in err
    assert "Traceback" not in err


def test_input_error_exits_2_with_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = run(capsys, "verify-limits", "no-such-robot")
    assert (rc, out) == (2, "")
    assert len(err.splitlines()) == 1
    assert err.startswith("error: no-such-robot: no bundled robot profile named 'no-such-robot'")
    assert "Traceback" not in err


def raising(exc: BaseException) -> object:
    def fail(*args: object, **kwargs: object) -> object:
        raise exc

    return fail


def test_profile_invalid_prints_one_line_per_problem(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    problems = [Problem("a", "r.toml", "jerk_max", "j1"), Problem("b", "r.toml", "name")]
    monkeypatch.setattr(
        verify_limits, "check_robot_sheet", raising(ProfileInvalid("r.toml", problems))
    )
    rc, _, err = run(capsys, "verify-limits", "franka-panda")
    assert rc == 2
    assert err.splitlines() == ["error: r.toml: joint j1: jerk_max: a", "error: r.toml: name: b"]


@pytest.mark.parametrize(
    ("exc", "code", "match"),
    [
        (InputError("bad option", field="--x"), 2, "error: --x: bad option"),
        (SvcctlError("solver gave up"), 3, "error: solver gave up"),
        (
            RuntimeError("boom"),
            3,
            "internal error: RuntimeError: boom (set SVCCTL_DEBUG=1 for a traceback)",
        ),
        # typer turns Ctrl-C into a silent Exit(130) before main() sees it.
        (KeyboardInterrupt(), 130, None),
    ],
)
def test_exceptions_map_to_exit_codes(
    exc: BaseException,
    code: int,
    match: str | None,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("SVCCTL_DEBUG", raising=False)
    monkeypatch.setattr(verify_limits, "check_robot_sheet", raising(exc))
    rc, out, err = run(capsys, "verify-limits", "franka-panda", "--json")
    assert rc == code
    assert err.splitlines() == ([] if match is None else [match])
    if match is None:
        assert out == ""
    else:  # --json: the error is one JSON document on stdout too
        (problem,) = json.loads(out)["errors"]
        assert problem["message"] in match
    assert "Traceback" not in err


def test_debug_env_shows_the_traceback_of_an_internal_error(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("SVCCTL_DEBUG", "1")
    monkeypatch.setattr(verify_limits, "check_robot_sheet", raising(RuntimeError("boom")))
    rc, _, err = run(capsys, "verify-limits", "franka-panda")
    assert rc == 3
    assert "Traceback (most recent call last)" in err
    assert err.rstrip().endswith(
        "internal error: RuntimeError: boom (set SVCCTL_DEBUG=1 for a traceback)"
    )
