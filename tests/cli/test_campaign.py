"""`svcctl campaign` on the command line: one JSON document, resume, search, exit codes."""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from svcctl.cli.main import main
from svcctl.core.campaign.engines import EngineConfig, Session

SPEC = """\
name = "cli-small"
cases = 2
seed = 1
sensors = ["ideal"]
modes = ["adaptive"]
chunk_cases = 1
[overrides]
trajectory = { repeat = 1 }
# the generator places people all around the robot; the paper cell's wall behind it is fenced,
# and a person inside a fence is a broken assumption (issue 15): an open floor here
cell = "open-floor"
[people]
duration_s = 3.0
start_distance_m = [1.6, 2.0]
closest_m = [0.6, 1.0]
delay_s = [0.0, 0.1]
dwell_s = [0.0, 0.3]
beyond_v_h_share = 0.0
[search]
budget = 4
population = 2
"""


def _spec(tmp_path: Path, text: str = SPEC) -> Path:
    p = tmp_path / "spec.toml"
    p.write_text(text)
    return p


def test_campaign_json_table_and_resume(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec, out = _spec(tmp_path), tmp_path / "out"
    rc = main(["campaign", str(spec), "--out", str(out), "--workers", "1", "--json", "--no-plots"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0, doc
    assert doc["cases"] == 2
    assert doc["errors"] == 0
    assert doc["run"]["cases_run"] == 2
    assert doc["adaptive_violations_with_assumptions_held"]["cases"] == 0
    first = pq.read_table(out / "results.parquet")
    # a second run into the same folder needs --resume, which then runs nothing
    assert main(["campaign", str(spec), "--out", str(out), "--workers", "1"]) == 2
    assert "pass --resume" in capsys.readouterr().err
    rc = main(["campaign", str(spec), "--out", str(out), "--resume", "--json", "--no-plots"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert doc["run"]["cases_run"] == 0
    assert doc["run"]["cases_skipped"] == 2
    assert pq.read_table(out / "results.parquet").equals(first)


def test_search_saves_the_worst_approach(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "s"
    rc = main(["campaign", str(_spec(tmp_path)), "--search", "--out", str(out), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0, doc
    assert doc["cases"] == 4
    assert len(doc["generations"]) == 2
    assert doc["assumptions_broken"] == 0  # the search stays within the assumptions
    worst = doc["worst_case"]
    assert (Path(worst["folder"]) / "scenario.toml").is_file()
    assert doc["worst_moving_margin_s"] <= doc["random_generation_worst_moving_margin_s"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--engine", "ray"], "unknown engine 'ray'"),
        (["--scheduler", "tcp://127.0.0.1:1"], "--scheduler needs --engine dask"),
        (["--workers", "0"], "--workers must be >= 1"),
        (["--cases", "0"], "--cases must be >= 1"),
    ],
)
def test_bad_options_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    assert main(["campaign", str(_spec(tmp_path)), "--out", str(tmp_path / "o"), *args]) == 2
    err = capsys.readouterr().err
    assert message in err
    assert "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_bad_spec_names_file_and_field(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = _spec(tmp_path, SPEC.replace("cases = 2", "cases = 2\nsensors_typo = 1"))
    assert main(["campaign", str(spec), "--out", str(tmp_path / "o")]) == 2
    assert f"error: {spec}: sensors_typo: unknown key" in capsys.readouterr().err
    assert main(["campaign", "no-such-spec"]) == 2
    assert "no bundled campaign spec named 'no-such-spec'" in capsys.readouterr().err


def test_the_local_dask_cluster_listens_on_loopback_only() -> None:
    with Session(EngineConfig("dask", 1)) as session:
        info = session._dask().scheduler_info()
        addresses = [info["address"], *info["workers"]]
        assert addresses
        assert all(a.startswith("tcp://127.0.0.1:") for a in addresses)
        nannies = [w["nanny"] for w in info["workers"].values()]
        assert all(a.startswith("tcp://127.0.0.1:") for a in nannies)
        assert session._cluster.dashboard_link.startswith("http://127.0.0.1:")
