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
    timings = (doc["plain_step_us"], doc["minimal_step_us"], doc["loop_period_us"])
    for timing in (*timings, doc["perception_ms"], *doc["solvers"].values()):
        assert set(timing) == {"median", "p99"}
        assert timing["median"] > 0
        assert timing["p99"] >= timing["median"]
    assert doc["speedup_vs_plain"] > 0
    assert doc["case_s"] > 0
    assert set(doc["simulate_realtime_factor"]) == {"ideal", "kinect-v2"}
    assert "replay_realtime_factor" in doc
    for key in ("cpu", "cores", "python", "numpy", "solvers"):
        assert key in doc["machine"]


def test_the_plain_baseline_solves_the_real_qp() -> None:
    """The baseline is a real controller period, not a stand-in: its piqp solution is the
    optimum of Eq. 10 (checked with quadprog) inside the braking bounds, on recorded periods."""
    import numpy as np
    import qpsolvers

    from svcctl.core.commands.bench import PlainStep, recorded_states
    from svcctl.core.config.pipeline import resolve_pipeline

    resolved = resolve_pipeline(None)
    states = recorded_states(resolved, 4000)
    plain = PlainStep(resolved)
    for i in range(0, 4000, 500):
        P, c, lo, hi, x = plain.step(
            states.q[i], states.qd[i], states.qdd[i], float(states.separation_m[i]),
            float(states.tau[i]),
        )  # fmt: skip
        ref = qpsolvers.solve_qp(P, c, lb=lo, ub=hi, solver="quadprog")
        assert ref is not None
        assert np.all(x >= lo - 1e-7)
        assert np.all(x <= hi + 1e-7)
        cost_x, cost_ref = (0.5 * v @ P @ v + c @ v for v in (x, ref))
        assert cost_x <= cost_ref + 1e-9 * max(1.0, abs(cost_ref))
        assert np.allclose(x, ref, atol=1e-4)  # J^T J is ill-conditioned; the cost decides
