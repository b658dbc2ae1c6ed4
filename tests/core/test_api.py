"""The documented Python API: svcctl.simulate / replay / compare / verify_limits."""

from __future__ import annotations

import contextlib
import io
import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

import svcctl
from svcctl.cli.main import main
from svcctl.core.errors import InputError

REPO = Path(__file__).resolve().parents[2]
QUICK = {"trajectory.repeat": 1}


def readme_example() -> str:
    text = (REPO / "README.md").read_text(encoding="utf-8")
    m = re.search(
        r"<!-- python-api-example: run by tests/core/test_api.py -->\n```python\n(.*?)```",
        text,
        re.S,
    )
    assert m, "README lost its Python API example"
    return m.group(1)


def test_the_readme_example_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(readme_example(), "README.md", "exec"), {})
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("True ")
    assert int(lines[1].split()[0]) >= 1  # the robot braked at least once
    assert lines[2] == "True panda_joint2 0.295"
    assert list(tmp_path.iterdir()) == []  # nothing written without out=


def test_simulate_returns_the_cli_json_summary(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], short_script: str
) -> None:
    run = svcctl.simulate(sensor="kinect-v2", scenario=short_script, set=QUICK)
    rc = main(
        ["simulate", "--sensor", "kinect-v2", "--scenario", short_script,
         "--set", "trajectory.repeat=1", "--no-plots",
         "--out", str(tmp_path / "cli"), "--json"]
    )  # fmt: skip
    cli = json.loads(capsys.readouterr().out)
    assert rc == (0 if run.compliant else 1)
    assert run.summary == cli["summary"]
    assert run.events == cli["events"]
    assert run.report["schema_version"] == cli["schema_version"]
    # The timeseries are the CSV's columns, as numpy arrays.
    header = (tmp_path / "cli" / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert list(run.timeseries) == header
    assert run.timeseries["t_s"].shape == (run.summary["cycles"],)
    assert run.timeseries["separation_m"].dtype == np.float64


def test_to_pandas_and_without_pandas(monkeypatch: pytest.MonkeyPatch, short_script: str) -> None:
    run = svcctl.simulate(
        sensor="ideal", scenario=short_script, set={**QUICK, "report.timeseries": False}
    )
    df = run.to_pandas()
    assert df.index.name == "t_s"
    assert len(df) == run.summary["cycles"]
    np.testing.assert_array_equal(df["separation_m"].to_numpy(), run.timeseries["separation_m"])
    monkeypatch.setitem(sys.modules, "pandas", None)
    with pytest.raises(ImportError, match=r"to_pandas\(\) needs pandas.*pip install pandas"):
        run.to_pandas()


def test_bad_overrides_name_the_argument() -> None:
    with pytest.raises(InputError) as exc:
        svcctl.simulate(set={"controller.v_h_m_s": -1.0})
    assert exc.value.lines()[0].startswith(
        "set['controller.v_h_m_s']=-1.0: controller.v_h_m_s: Input should be greater than 0"
    )
    with pytest.raises(InputError, match=r"mode='fast': controller.mode: Input should be"):
        svcctl.simulate(mode="fast")
    with pytest.raises(InputError, match=r"sensor='sonar': no bundled sensor profile"):
        svcctl.simulate(sensor="sonar")
    with pytest.raises(InputError, match=r"expected KEY=VALUE"):
        svcctl.simulate(set=["trajectory.repeat"])


def test_compare_and_replay(short_script: str) -> None:
    result = svcctl.compare(
        modes=["adaptive", "zones"], sensor="ideal", scenario=short_script, set=QUICK
    )
    assert list(result.runs) == ["adaptive", "zones"]
    assert list(result.document["modes"]) == ["adaptive", "zones"]
    assert result.runs["zones"].resolved.config.controller.mode == "zones"
    assert result.compliant == all(r.compliant for r in result.runs.values())
    bag = REPO / "recordings" / "paper-walk-in-laser.bag"
    replayed = svcctl.replay(bag, sensor="laser-scanner", set=QUICK)
    assert replayed.report["replay"]["clouds_used"] > 0
    # The clouds hold the recorded robot: its returns are removed at its recorded joint states.
    assert replayed.report["replay"]["self_filter"] == (
        "the robot at its latest joint state of /joint_states"
    )
    assert replayed.summary["cycles"] == replayed.timeseries["t_s"].size


def test_verify_limits_is_the_cli_check() -> None:
    report = svcctl.verify_limits("franka-panda", sensors=["kinect-v2"])
    assert report.valid
    assert report.limiting_joint == "panda_joint2"
    assert report.worst_case_stop_time_s == pytest.approx(0.295, abs=5e-4)
    assert [s.name for s in report.sensors] == ["kinect-v2"]
