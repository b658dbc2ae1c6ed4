"""`svcctl schema`: the JSON Schema of report.json; every report carries schema_version."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from support import cylinder_script

from svcctl.cli.main import main
from svcctl.core.report.schema import SCHEMA_VERSION, Report, Summary


def test_schema_is_one_json_schema_document(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["schema"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert doc["title"] == "Report"
    assert {"schema_version", "summary", "stop_time", "events", "workspace", "pipeline"} <= set(
        doc["required"]
    )
    summary = doc["$defs"]["Summary"]
    assert "compliant" in summary["required"]
    assert "[m]" in summary["properties"]["min_separation_m"]["description"]


def test_a_real_report_matches_the_schema(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    script = tmp_path / "walk.toml"
    script.write_text(cylinder_script("walk", 0.5, [(0.0, (1.5, 0.3))]))
    rc = main(
        ["simulate", "--sensor", "ideal", "--scenario", str(script), "--no-plots",
         "--set", "trajectory.repeat=1", "--out", str(tmp_path / "r"), "--json"]
    )  # fmt: skip
    report = json.loads(capsys.readouterr().out)
    assert rc == 1  # 0.84 m away at most: braking not tested, inconclusive (issue 15)
    assert report["summary"]["verdict"] == "inconclusive"
    assert report["schema_version"] == SCHEMA_VERSION
    assert json.loads((tmp_path / "r" / "report.json").read_text())["schema_version"] == (
        SCHEMA_VERSION
    )
    Report.model_validate(report)  # every documented field present, with its type
    documented = set(Summary.model_fields)
    assert documented <= set(report["summary"])
    broken = {**report, "summary": {k: v for k, v in report["summary"].items() if k != "cycles"}}
    with pytest.raises(ValueError, match="cycles"):
        Report.model_validate(broken)
