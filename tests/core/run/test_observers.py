"""Observers of a run (core/run/observers.py): they see every period and capture as the loop
makes them, and watching changes nothing about the run."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
from support import cylinder_script

from svcctl.core.config.pipeline import resolve_pipeline
from svcctl.core.run.observers import Measurement
from svcctl.core.run.simulation import RunResult, nominal_reference, simulate


class Log:
    """Keeps what it is shown: (k, t, q, qd) per period, (k, captured, delivered, cloud) per capture."""

    def __init__(self) -> None:
        self.periods: list[tuple[int, float, np.ndarray, np.ndarray]] = []
        self.captures: list[tuple[int, float, float, bool]] = []

    def on_period(
        self, k: int, t_s: float, q: np.ndarray, qd: np.ndarray, captured: Sequence[Measurement]
    ) -> None:
        self.periods.append((k, t_s, q.copy(), qd.copy()))
        self.captures += [(k, c.captured_s, c.delivered_s, c.cloud is not None) for c in captured]


def _same(a: RunResult, b: RunResult) -> None:
    assert a.columns.keys() == b.columns.keys()
    for name in a.columns:
        np.testing.assert_array_equal(a.columns[name], b.columns[name], err_msg=name)
    np.testing.assert_array_equal(a.measurements, b.measurements)
    assert [e.as_dict() for e in a.events] == [e.as_dict() for e in b.events]
    assert a.assumption_violations == b.assumption_violations


@pytest.mark.parametrize("sensor", ["ideal", "laser-scanner"])
def test_an_observer_sees_every_period_and_capture_and_changes_nothing(
    tmp_path: Path, sensor: str
) -> None:
    script = tmp_path / "walk.toml"
    script.write_text(cylinder_script("walk", 1.0, [(0.0, (1.6, 0.3)), (1.0, (0.9, 0.3))]))
    resolved = resolve_pipeline(None, {"scenario": str(script), "sensor": sensor})
    _, circle = nominal_reference(resolved)
    alone = simulate(resolved, circle=circle)  # compiled periods, the ideal schedule ahead
    log = Log()
    watched = simulate(resolved, circle=circle, observers=[log])
    _same(alone, watched)
    c = watched.columns
    assert [p[0] for p in log.periods] == list(range(watched.cycles))
    assert [p[1] for p in log.periods] == c["t_s"].tolist()
    q = np.column_stack([c[f"q_{i}"] for i in range(1, 8)])
    qd = np.column_stack([c[f"qd_{i}"] for i in range(1, 8)])
    np.testing.assert_array_equal(np.array([p[2] for p in log.periods]), q)
    np.testing.assert_array_equal(np.array([p[3] for p in log.periods]), qd)
    # each capture shown in the period that took it, with its cloud if one was rendered
    used = watched.measurements
    seen = np.array([[cap, dlv] for _, cap, dlv, _ in log.captures])
    np.testing.assert_array_equal(seen[: len(used)], used[:, :2])
    dt = resolved.config.controller.dt_s
    for k, cap, _, _ in log.captures:  # due at k, not before
        assert cap <= k * dt + 1e-12
        assert k == 0 or cap > (k - 1) * dt + 1e-12
    assert {cloud for *_, cloud in log.captures} == {sensor != "ideal"}
