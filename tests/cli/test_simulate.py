"""`svcctl simulate` on the command line: one JSON document, report files, exit codes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from support import cylinder_script

from svcctl.cli.main import main

SHORT_SCRIPT = cylinder_script(
    "short-walk-in", 7.0, [(0.0, (3.0, 0.3)), (2.0, (3.0, 0.3)), (4.5, (0.8, 0.2))]
)


def _pipeline(tmp_path: Path, extra: str = "") -> Path:
    (tmp_path / "short.toml").write_text(SHORT_SCRIPT)
    p = tmp_path / "pipe.toml"
    p.write_text(
        'name = "short"\nsensor = "ideal"\nscenario = "short.toml"\n'
        '[trajectory]\nrepeat = 1\n[workspace]\nmode = "fixed"\n'
        "center_xy_m = [0.28, 0.0]\nradius_m = 0.56\n" + extra
    )
    return p


def test_simulate_json_is_one_document_and_writes_the_report(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    rc = main(["simulate", str(_pipeline(tmp_path)), "--out", str(out), "--json"])
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert rc == 0
    assert doc["summary"]["compliant"] is True
    for key in ("summary", "stop_time", "events", "workspace", "timeseries"):
        assert key in doc
    assert doc["stop_time"]["limiting_joint"] == "panda_joint2"
    assert doc["workspace"] == {"center_xy": [0.28, 0.0], "radius_m": 0.56}
    for name in ("report.json", "timeseries.csv", "summary.md", "fig5.png", "fig6.png"):
        assert (out / name).is_file()
    assert json.loads((out / "report.json").read_text()) == doc
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    for col in (
        "t_s",
        "separation_m",
        "separation_true_m",
        "t_col_s",
        "t_stop_available_s",
        "t_stop_s",
        "qd_1",
        "qd_7",
        "qd_brake_1",
        "qd_brake_7",
        "tracking_error_m",
        "time_scale",
    ):
        assert col in header


def test_a_run_that_is_not_compliant_exits_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A person who runs in at 2.4 m/s (faster than v_h = 1.6 m/s) reaches the robot before
    it can stop: violations, the assumption named, not compliant."""
    p = _pipeline(tmp_path, "[report]\nplots = false\n")
    fast = cylinder_script(
        "fast-walk-in", 7.0, [(0.0, (3.0, 0.3)), (2.0, (3.0, 0.3)), (2.9, (0.8, 0.2))]
    )
    (tmp_path / "short.toml").write_text(fast)
    rc = main(["simulate", str(p), "--out", str(tmp_path / "o"), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 1
    assert doc["summary"]["compliant"] is False
    assert doc["summary"]["violations"] > 0
    assert any("faster than v_h" in a for a in doc["summary"]["assumption_violations"])


def test_bad_pipeline_is_exit_2_naming_the_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = _pipeline(tmp_path, '[controller]\nv_h_m_s = -1.0\nbogus = 3\nsabotage = "ignore-bounds"\n')
    rc = main(["simulate", str(p), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2
    assert "controller.v_h_m_s" in err
    assert "controller.bogus: unknown key" in err
    # no pipeline can switch a safety rule off (issue 17: mutation tests build broken parts)
    assert "controller.sabotage: not a setting: a pipeline cannot switch a safety rule off" in err
    assert err.count("\n") == 3  # one line per problem
    assert "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_missing_pipeline_file_is_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = main(["simulate", str(tmp_path / "nope.toml")])
    assert rc == 2
    assert "nope.toml" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("mount", "message"),
    [
        ("quat_xyzw = [0.0, 0.0, 0.0, 2.0]", "sensor_mounts.kinect-v2: quat_xyzw must be a unit"),
        ("quat_xyzw = [nan, 0.0, 0.0, 1.0]", "sensor_mounts.kinect-v2.quat_xyzw.0: Input should"),
        ("quatxyzw = [0.0, 0.0, 0.0, 1.0]", "sensor_mounts.kinect-v2.quatxyzw: unknown key"),
    ],
)
def test_a_bad_sensor_mount_is_exit_2_naming_the_file_and_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], mount: str, message: str
) -> None:
    script = tmp_path / "mounted.toml"
    script.write_text(
        SHORT_SCRIPT + f"[sensor_mounts.kinect-v2]\nxyz_m = [2.2, 1.6, 1.6]\n{mount}\n"
    )
    rc = main(["simulate", "--scenario", str(script), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2
    assert "Traceback" not in err
    assert str(script) in err
    assert message in err


@pytest.mark.parametrize("sensor", ["kinect-v2", "laser-scanner"])
def test_a_mount_under_a_name_no_sensor_has_is_exit_2_not_ignored(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], sensor: str
) -> None:
    """A misspelt mount would leave the sensor at its profile's pose while the scenario's
    author believes it moved: refused, naming the mount, whichever sensor the run uses."""
    script = tmp_path / "typo.toml"
    script.write_text(
        SHORT_SCRIPT + "[sensor_mounts.kinectv2]\nxyz_m = [2.2, 0.0, 1.6]\n"
        "quat_xyzw = [0.624631, 0.624631, -0.331415, -0.331415]\n"
    )
    out = tmp_path / "o"
    rc = main(["simulate", "--scenario", str(script), "--sensor", sensor, "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert "Traceback" not in err
    assert str(script) in err
    assert "sensor_mounts.kinectv2: no sensor profile is named 'kinectv2'" in err
    assert f"this run's sensor: '{sensor}'" in err
    assert not out.exists()
