"""``svcctl verify-limits``: in-process through ``main`` and as the installed console script."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from support import BUNDLED_PANDA as BUNDLED
from support import sheet

from svcctl.cli.main import main


def svcctl_script() -> str:
    """The ``svcctl`` console script of the interpreter running the tests."""
    beside = Path(sys.executable).parent / "svcctl"
    found = str(beside) if beside.is_file() else shutil.which("svcctl")
    assert found, "the svcctl console script is not installed beside the test interpreter"
    return found


def several_mistakes(tmp_path: Path) -> Path:
    return sheet(
        tmp_path,
        (
            "position_min = -2.8973\nposition_max = 2.8973",
            "position_min = 2.8973\nposition_max = -2.8973",
        ),
        ("jerk_max = 3750.0", "jerk_max = -3750.0"),
        ('name = "panda_joint3"', 'name = "panda_joint3"\ncolour = "red"'),
        ('name = "panda_joint7"', 'name = "panda_joint9"'),
        name="mistakes.toml",
    )


def syntax_error(tmp_path: Path) -> Path:
    f = tmp_path / "syntax.toml"
    f.write_text('name = "x"\n[model\nurdf = "example-robot-data:panda"\n')
    return f


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def check_panda_json(doc: dict[str, Any]) -> None:
    assert doc["valid"] is True
    assert doc["problems"] == []
    assert doc["worst_case_stop_time_s"] == pytest.approx(0.295, abs=1e-12)
    assert doc["limiting_joint"] == "panda_joint2"
    assert doc["braking_start_distance_m"] == {
        "kinect-v2": pytest.approx(0.5216, abs=1e-12),
        "laser-scanner": pytest.approx(0.5376, abs=1e-12),
        "ideal": pytest.approx(0.4736, abs=1e-12),
    }
    joints = {j["name"]: j for j in doc["joints"]}
    assert list(joints) == [f"panda_joint{i}" for i in range(1, 8)]
    j2 = joints["panda_joint2"]
    assert j2["worst_case_stop_time_s"] == pytest.approx(0.295)
    assert j2["braking_travel_rad"] == pytest.approx(0.32409625, abs=1e-9)
    assert (j2["position_min"], j2["position_max"]) == (-1.7628, 1.7628)
    assert (j2["velocity_max"], j2["acceleration_max"], j2["jerk_max"]) == (2.175, 7.5, 3750.0)
    assert (j2["torque_max"], j2["torque_rate_max"]) == (87.0, 1000.0)
    assert max(j["worst_case_stop_time_s"] for j in doc["joints"]) == j2["worst_case_stop_time_s"]


def test_franka_panda_json(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = run(capsys, "verify-limits", "franka-panda", "--json")
    assert rc == 0
    check_panda_json(json.loads(out))  # exactly one document on stdout
    assert "panda_joint2 *" in err
    assert "worst-case stop time 0.2950 s on panda_joint2" in err
    assert "kinect-v2 (t_acq 0.03 s): braking from full speed must begin 0.5216 m" in err
    assert "limit sheet valid" in err


def test_franka_panda_table_only(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = run(capsys, "verify-limits", "franka-panda")
    assert (rc, out) == (0, "")
    for i in range(1, 8):
        assert f"panda_joint{i}" in err
    assert "0.2950" in err


def test_sensor_options_and_v_h(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    slow = tmp_path / "slow.toml"
    slow.write_text(
        'name = "slow-cam"\nkind = "ideal"\nsource = "test"\nrate_hz = 10.0\n'
        't_acq_s = 0.1\nframe_id = "panda_link0"\n'
    )
    rc, out, _ = run(
        capsys,
        "verify-limits",
        str(BUNDLED),
        "--sensor",
        "kinect-v2",
        "--sensor",
        str(slow),
        "--v-h",
        "2.0",
        "--dt",
        "0.002",
        "--json",
    )
    assert rc == 0
    assert json.loads(out)["braking_start_distance_m"] == {
        "kinect-v2": pytest.approx(2.0 * (0.295 + 0.002 + 0.03)),
        "slow-cam": pytest.approx(2.0 * (0.295 + 0.002 + 0.1)),
    }


def test_several_mistakes_exit_1_naming_each(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = several_mistakes(tmp_path)
    rc, out, err = run(capsys, "verify-limits", str(f), "--json")
    assert rc == 1
    doc = json.loads(out)
    assert doc["valid"] is False
    assert doc["worst_case_stop_time_s"] is None
    assert {(p["joint"], p["field"]) for p in doc["problems"]} == {
        ("panda_joint1", None),
        ("panda_joint2", "jerk_max"),
        ("panda_joint3", "colour"),
        ("panda_joint9", "name"),
    }
    lines = [ln for ln in err.splitlines() if ln.startswith("problem: ")]
    assert lines == [
        f"problem: {f}: joint panda_joint1: position_min (2.8973) must be below position_max "
        "(-2.8973); are they swapped?",
        f"problem: {f}: joint panda_joint2: jerk_max: Input should be greater than 0, "
        "found -3750.0",
        f"problem: {f}: joint panda_joint3: colour: unknown key (not part of this profile's "
        "format)",
        f"problem: {f}: joint panda_joint9: name: no joint of that name in panda.urdf (its "
        "joints: panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, "
        "panda_joint6, panda_joint7, panda_finger_joint1, panda_finger_joint2)",
    ]
    assert "limit sheet INVALID: 4 problem(s)" in err
    assert "Traceback" not in err


def test_syntax_error_exits_2_with_line_and_column(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = syntax_error(tmp_path)
    rc, out, err = run(capsys, "verify-limits", str(f), "--json")
    assert rc == 2
    assert json.loads(out)["errors"] == [  # --json: the error as one JSON document too
        {
            "file": str(f),
            "joint": None,
            "field": None,
            "message": "TOML syntax error: Expected ']' at the end of a table declaration "
            "(at line 2, column 7)",
        }
    ]
    assert err.splitlines() == [
        f"error: {f}: TOML syntax error: Expected ']' at the end of a table declaration "
        "(at line 2, column 7)"
    ]


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (
            ["verify-limits", "absent.toml"],
            r"^error: absent\.toml: robot profile file not found \(read as a path",
        ),
        (["verify-limits", "ur10"], r"^error: ur10: no bundled robot profile named 'ur10'"),
        (
            ["verify-limits", "franka-panda", "--sensor", "sonar"],
            r"^error: sonar: no bundled sensor profile named 'sonar'",
        ),
        (
            ["verify-limits", "franka-panda", "--v-h", "0"],
            r"^error: v_h: must be a positive speed \[m/s\], got 0\.0$",
        ),
        (["verify-limits", "franka-panda", "--dt", "x"], r"Invalid value for '--dt'"),
        (["verify-limits"], r"Missing argument 'PROFILE'"),
    ],
)
def test_unreadable_input_or_bad_option_exits_2(
    argv: list[str],
    match: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)
    rc, out, err = run(capsys, *argv)
    assert (rc, out) == (2, "")
    assert re.search(match, err, re.MULTILINE), err
    assert "Traceback" not in err


def test_console_script(tmp_path: Path) -> None:
    """The installed ``svcctl`` script, run from a folder that is not the repository."""
    exe = svcctl_script()
    ok = subprocess.run(
        [exe, "verify-limits", "franka-panda", "--json"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert ok.returncode == 0, ok.stderr
    check_panda_json(json.loads(ok.stdout))

    bad = subprocess.run(
        [exe, "verify-limits", str(several_mistakes(tmp_path))],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert (bad.returncode, bad.stdout) == (1, "")
    for joint in ("panda_joint1", "panda_joint2", "panda_joint3", "panda_joint9"):
        assert f"joint {joint}: " in bad.stderr
    assert "Traceback" not in bad.stderr

    syn = subprocess.run(
        [exe, "verify-limits", str(syntax_error(tmp_path)), "--json"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert syn.returncode == 2
    assert "(at line 2, column 7)" in json.loads(syn.stdout)["errors"][0]["message"]
    assert "(at line 2, column 7)" in syn.stderr
    assert "Traceback" not in syn.stderr
