"""CLI conventions: --version, completion, listed choices, plain labels, --set, option errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from svcctl import __version__
from svcctl.cli.main import main
from svcctl.cli.options import SOLVERS, ModeChoice, SolverChoice
from svcctl.core.config.catalog import bundled_profiles
from svcctl.core.config.pipeline import CONTROLLER_MODES, build_overrides, resolve_pipeline


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    assert run(capsys, "--version") == (0, f"svcctl {__version__}\n", "")


def test_shell_completion_completes_commands_and_choices(tmp_path: Path) -> None:
    env = {**os.environ, "_SVCCTL_COMPLETE": "complete_bash", "COMP_CWORD": "3"}
    env["COMP_WORDS"] = "svcctl simulate --mode "
    code = "from svcctl.cli.main import main; main()"
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=False
    )
    assert done.stdout.split() == ["adaptive", "adaptive-links", "zones", "iso-ssm"]
    env.update(COMP_WORDS="svcctl pro", COMP_CWORD="1")
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=False
    )
    assert done.stdout.split() == ["profiles"]


def test_choices_match_the_core() -> None:
    assert tuple(m.value for m in ModeChoice) == CONTROLLER_MODES
    assert tuple(s.value for s in SolverChoice) == SOLVERS
    assert "piqp" in SOLVERS


@pytest.mark.parametrize(
    ("command", "listed"),
    [
        ("simulate", ["<adaptive|adaptive-links|zones|iso-ssm>", "piqp"]),
        ("replay", ["<adaptive|adaptive-links|zones|iso-ssm>", "piqp"]),
        ("compare", ["piqp", "--robot", "--sensor", "--set KEY=VALUE"]),
        ("record", ["<ros1|ros2-sqlite3|ros2-mcap>", "<none|lz4|bz2|zstd>", "--set KEY=VALUE"]),
    ],
)
def test_help_lists_choices_with_plain_labels(
    capsys: pytest.CaptureFixture[str], command: str, listed: list[str]
) -> None:
    rc, out, _ = run(capsys, command, "--help")
    assert rc == 0
    for text in listed:
        assert text in out
    assert "<str>" not in out
    assert "<list[" not in out


def test_a_bad_choice_names_the_option(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = run(capsys, "simulate", "--mode", "adaptiv")
    assert (rc, out) == (2, "")
    assert "Invalid value for '--mode'" in err
    assert "'adaptiv' is not one of 'adaptive', 'adaptive-links', 'zones', 'iso-ssm'" in err
    assert "paper-experiment.toml" not in err


def test_a_bad_set_value_names_the_option(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = run(capsys, "simulate", "--set", "controller.mode=adaptiv")
    assert (rc, out) == (2, "")
    assert err.startswith("error: --set controller.mode=adaptiv: controller.mode: Input should be")
    rc, _, err = run(capsys, "compare", "--set", "controller.v_h_m_s=-1")
    assert rc == 2
    assert err.startswith("error: --set controller.v_h_m_s=-1: controller.v_h_m_s: ")
    rc, _, err = run(capsys, "simulate", "--set", "controller.nope=1")
    assert rc == 2
    assert "error: --set controller.nope=1: controller.nope: unknown key" in err
    rc, _, err = run(capsys, "simulate", "--set", "trajectory.repeat")
    assert rc == 2
    assert err.startswith("error: --set: expected KEY=VALUE")


def test_a_missing_profile_names_the_option(capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = run(capsys, "compare", "--sensor", "sonar")
    assert rc == 2
    assert err.startswith("error: --sensor sonar: no bundled sensor profile named 'sonar'")


def test_set_overrides_are_typed_and_nested() -> None:
    over = build_overrides(
        {"mode": "zones"},
        ["controller.v_h_m_s=2.0", "trajectory.repeat=1", "controller.solver=daqp",
         "perception.roi_min_xyz_m=[-1, -1, 0]", "report.plots=false"],
    )  # fmt: skip
    assert over.values["controller"] == {"mode": "zones", "v_h_m_s": 2.0, "solver": "daqp"}
    resolved = resolve_pipeline(None, over)
    cfg = resolved.config
    assert cfg.controller.v_h_m_s == 2.0
    assert cfg.trajectory.repeat == 1
    assert cfg.perception.roi_min_xyz_m == (-1.0, -1.0, 0.0)
    assert cfg.report.plots is False
    assert over.sources["controller.mode"] == "--mode zones"


def test_profiles_lists_every_kind(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = run(capsys, "profiles", "--json")
    assert rc == 0
    doc = json.loads(out)
    assert {"robots", "sensors", "pipelines", "scenarios"} <= set(doc)
    names = {k: [p["name"] for p in v] for k, v in doc.items()}
    assert "franka-panda" in names["robots"]
    assert {"kinect-v2", "laser-scanner", "ideal"} <= set(names["sensors"])
    assert "paper-experiment" in names["pipelines"]
    assert "paper-walk-in" in names["scenarios"]
    assert "kinect-v2" not in names["robots"]
    for items in doc.values():
        for p in items:
            assert Path(p["file"]).is_file()
            assert len(p["summary"]) <= 90
    rc, out, err = run(capsys, "profiles")
    assert (rc, out) == (0, "")
    assert "paper-walk-in" in err


def test_campaigns_are_listed_when_their_folder_exists(monkeypatch: pytest.MonkeyPatch) -> None:
    from svcctl.core.config import catalog

    monkeypatch.setattr(catalog, "CAMPAIGN_PACKAGES", ("svcctl.no_such_package",))
    assert "campaigns" not in bundled_profiles()
    monkeypatch.setattr(catalog, "CAMPAIGN_PACKAGES", ("svcctl.recordings",))
    assert "paper-walk-in" in [p.name for p in bundled_profiles()["campaigns"]]


def test_a_bundled_sensor_name_wins_over_an_output_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The acceptance case: `--sensor kinect-v2 --out kinect-v2` twice in a row."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "kinect-v2").mkdir()
    (tmp_path / "kinect-v2" / "report.json").write_text("{}")
    over = build_overrides({"sensor": "kinect-v2"}, ["trajectory.repeat=1"])
    assert resolve_pipeline(None, over).sensor.name == "kinect-v2"
