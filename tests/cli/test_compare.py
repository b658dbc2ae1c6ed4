"""`svcctl compare` on the command line: one JSON document, the files, exit codes."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import pytest
from support import cylinder_script

from svcctl.cli.main import main

# A short walk-in that stops 0.3 m from the circle (the baselines' protective stop holds).
SHORT_SCRIPT = cylinder_script(
    "short-walk-in", 6.0, [(0.0, (3.0, 0.3)), (1.0, (3.0, 0.3)), (3.0, (1.2, 0.2))]
)


def _pipeline(tmp_path: Path) -> Path:
    (tmp_path / "short.toml").write_text(SHORT_SCRIPT)
    p = tmp_path / "pipe.toml"
    p.write_text(
        'name = "short"\nsensor = "ideal"\nscenario = "short.toml"\n'
        '[trajectory]\nrepeat = 1\n[workspace]\nmode = "fixed"\n'
        "center_xy_m = [0.28, 0.0]\nradius_m = 0.56\n"
    )
    return p


@pytest.fixture(scope="module")
def ran(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, dict[str, object], str, Path]:
    tmp = tmp_path_factory.mktemp("compare")
    out = tmp / "out"
    stdout, stderr = io.StringIO(), io.StringIO()  # capsys is function-scoped
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        rc = main(["compare", str(_pipeline(tmp)), "--out", str(out), "--json"])
    return rc, json.loads(stdout.getvalue()), stderr.getvalue(), out


def test_compare_json_has_every_mode_summary(ran: tuple[int, dict[str, object], str, Path]) -> None:
    rc, doc, _, _ = ran
    assert rc == 0
    modes = doc["modes"]
    assert isinstance(modes, dict)
    assert list(modes) == ["adaptive", "adaptive-links", "zones", "iso-ssm"]
    for summary in modes.values():
        assert summary["compliant"] is True
        for key in ("time_at_rest_s", "mean_speed", "task_time_s", "min_separation_m"):
            assert key in summary
        done = summary["task_time_s"]
        assert summary["efficiency"] == (
            None if done is None else pytest.approx(summary["nominal_task_time_s"] / done)
        )
        for key in ("monitor_criterion",):
            assert key in summary
    assert doc["compliant"] is True


def test_compare_writes_the_overlay_and_each_mode_report(
    ran: tuple[int, dict[str, object], str, Path],
) -> None:
    _, doc, err, out = ran
    assert (out / "compare.png").stat().st_size > 0
    assert json.loads((out / "compare.json").read_text()) == doc
    for mode in ("adaptive", "adaptive-links", "zones", "iso-ssm"):
        for name in ("fig5.png", "fig6.png", "report.json"):
            assert (out / mode / name).is_file()
        report = json.loads((out / mode / "report.json").read_text())
        assert report["pipeline"]["mode"] == mode
    assert "zones" in err  # the table goes to stderr
    assert "iso-ssm" in err


def test_compare_one_mode_and_bad_modes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["compare", str(_pipeline(tmp_path)), "--modes", "adaptive,warp", "--json"])
    captured = capsys.readouterr()
    assert rc == 2
    (problem,) = json.loads(captured.out)["errors"]  # --json: the error as a document too
    assert problem["field"] == "--modes"
    assert (
        "--modes: unknown controller mode 'warp'; known: adaptive, adaptive-links, zones, iso-ssm"
        in captured.err
    )
    rc = main(["compare", str(_pipeline(tmp_path)), "--modes", "zones,zones"])
    assert rc == 2
    assert "listed twice" in capsys.readouterr().err


def test_compare_exits_1_when_a_mode_is_not_compliant(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = _pipeline(tmp_path)
    # A stop radius far too small: the zones' protective stop comes too late.
    p.write_text(p.read_text() + "[controller]\nzone_stop_m = 0.05\nzone_reduced_m = 0.1\n")
    out = tmp_path / "out"
    script = (tmp_path / "short.toml").read_text().replace("xy = [1.2, 0.2]", "xy = [0.8, 0.2]")
    (tmp_path / "short.toml").write_text(script)
    rc = main(["compare", str(p), "--modes", "zones", "--out", str(out), "--json", "--no-plots"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 1
    assert doc["modes"]["zones"]["compliant"] is False
    assert doc["modes"]["zones"]["violations"] > 0
    assert not (out / "compare.png").exists()
