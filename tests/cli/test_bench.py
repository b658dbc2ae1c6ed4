"""`svcctl bench --json --quick` runs and reports every key of the contract (no timing asserts)."""

from __future__ import annotations

import json

import pytest

from svcctl.cli.main import main


def test_bench_json_has_every_key(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["bench", "--json", "--quick", "--solver", "piqp", "--solver", "daqp"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert set(doc["controller_step_us"]) == {"median", "p99", "solver"}
    assert doc["controller_step_us"]["solver"] == "piqp"
    assert set(doc["solvers"]) == {"piqp", "daqp"}
    for timing in (doc["naive_step_us"], doc["perception_ms"], *doc["solvers"].values()):
        assert set(timing) == {"median", "p99"}
        assert timing["median"] > 0
        assert timing["p99"] >= timing["median"]
    assert doc["speedup_vs_naive"] > 0
    assert set(doc["simulate_realtime_factor"]) == {"ideal", "kinect-v2"}
    assert "replay_realtime_factor" in doc
    for key in ("cpu", "cores", "python", "numpy", "solvers"):
        assert key in doc["machine"]
