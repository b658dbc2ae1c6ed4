"""Mutation check (issue #7): every sabotaged controller is caught on a shipped scenario.

``ControllerConfig.sabotage`` breaks the controller on purpose; the independent monitor must
then call the run non-compliant, while the intact controller passes the same run.

Where each sabotage is caught, and why not elsewhere (measured with seed 0):

- ``ignore-bounds``: the QP box loses Eq. 5-6, but the time scaling still slows the task's
  feed-forward by Eq. 5's band, so the robot still slows; it is caught when the person reaches
  the circle (``fault-vh-straight-in``, ``paper-walk-in``), where feedback and regularisation
  keep it moving. A person who stops 0.06 m short (``fault-dropout``, ``fault-latency``) does
  not expose it.
- ``misprinted-eq5`` (the seed's ``2.5 / j``, clipped naively): the band is 4 ms of
  deceleration too wide and the joints overshoot it while building up deceleration. The
  Kinect's Z_d = 0.10 m (62 ms at v_h) covers that on every scenario, so it is caught only with
  the ideal sensor and a person reaching the circle at exactly v_h
  (``fault-vh-straight-in``, written for this). With the Kinect it still shows in the
  timeseries: the actual velocity leaves Eq. 5's band by far more than one period's shrink.
- ``no-t-acq`` (separation not aged): the ideal sensor measures every 1 ms with t_acq = 0, so
  ageing changes nothing there, except when the sensor goes silent: ``fault-dropout`` catches
  it with either sensor (the stale value is believed while the person walks in).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import pytest

from svcctl.core.perception.workspace import Circle
from svcctl.core.pipeline import ResolvedPipeline, resolve_pipeline
from svcctl.core.report import build_report
from svcctl.core.simulation import RunResult, nominal_reference, simulate

N = 7


@functools.cache
def _circle() -> Circle:
    """The workspace circle run_pipeline uses: the nominal task's (the same for every script)."""
    return nominal_reference(resolve_pipeline(None, {"sensor": "ideal"}))[1]


@functools.cache
def _run(scenario: str, sensor: str, sabotage: str) -> tuple[ResolvedPipeline, RunResult]:
    over: dict[str, Any] = {
        "scenario": scenario,
        "sensor": sensor,
        "controller": {"sabotage": sabotage},
    }
    r = resolve_pipeline(None, over)
    return r, simulate(r, circle=_circle())


def _compliant(r: ResolvedPipeline, run: RunResult) -> bool:
    return bool(build_report(r, run, None)["summary"]["compliant"])


CAUGHT = [
    ("ignore-bounds", "fault-vh-straight-in", "ideal"),
    ("ignore-bounds", "fault-vh-straight-in", "kinect-v2"),
    ("misprinted-eq5", "fault-vh-straight-in", "ideal"),
    ("no-t-acq", "fault-dropout", "ideal"),
    ("no-t-acq", "fault-dropout", "kinect-v2"),
]


@pytest.mark.parametrize(("sabotage", "scenario", "sensor"), CAUGHT)
def test_each_sabotage_is_caught_where_the_intact_controller_passes(
    sabotage: str, scenario: str, sensor: str
) -> None:
    r0, intact = _run(scenario, sensor, "none")
    assert intact.monitor.violations == 0
    assert _compliant(r0, intact)
    r, broken = _run(scenario, sensor, sabotage)
    assert broken.complete
    assert broken.monitor.violations > 0, f"{sabotage} not caught on {scenario} ({sensor})"
    assert not _compliant(r, broken)
    assert any(e.kind == "violation" for e in broken.events)
    assert broken.assumption_violations == []  # the run's assumptions held: the controller failed


def test_every_sabotage_mode_is_covered() -> None:
    modes = {"ignore-bounds", "misprinted-eq5", "no-t-acq"}
    assert {c[0] for c in CAUGHT} == modes


def _band_excess(r: ResolvedPipeline, run: RunResult) -> float:
    """How far |qd| leaves Eq. 5's band beyond one period's shrink (a_i dt) [rad/s]."""
    c = run.columns
    qd = np.abs(np.column_stack([c[f"qd_{i}"] for i in range(1, N + 1)]))
    band = np.column_stack([c[f"qd_brake_{i}"] for i in range(1, N + 1)])
    # qd at row k follows the command of row k - 1, computed against the band one period wider.
    slack = r.robot.arrays().qdd_max * r.config.controller.dt_s
    return float((qd - band - slack).max())


def test_the_kinect_margin_hides_the_misprint_from_the_monitor_but_not_from_eq5() -> None:
    r0, intact = _run("fault-vh-straight-in", "kinect-v2", "none")
    r, broken = _run("fault-vh-straight-in", "kinect-v2", "misprinted-eq5")
    assert broken.monitor.violations == 0  # Z_d = 0.10 m covers the misprint's 4 ms
    assert _band_excess(r0, intact) <= 1e-9
    assert _band_excess(r, broken) > 0.05
