"""Mutation check (issue #7): every broken controller is caught on a shipped scenario.

Each mutant of tests/mutants.py (a run built from a broken part, :mod:`svcctl.core.run.parts`)
breaks one rule on purpose; the independent monitor must then call the run non-compliant,
while the intact controller passes the same run.

Where each mutant is caught, and why not elsewhere (measured with seed 0):

- ``ignore-bounds``: the QP box loses Eq. 5-6, but the time scaling still slows the task's
  feed-forward by Eq. 5's band, so the robot still slows; it is caught when the person reaches
  the circle (``fault-vh-straight-in``, ``paper-walk-in``), where feedback and regularisation
  keep it moving. A person who stops 0.06 m short (``fault-dropout``, ``fault-latency``) does
  not expose it.
- ``misprinted-eq5`` (the seed's ``2.5 / j``, clipped naively): the band is 4 ms of
  deceleration too wide and the joints overshoot it while building up deceleration. With the
  bundled robots (a/j = 2 ms) the Kinect's Z_d = 0.05 m (31 ms at v_h) covers that on every
  approach within the assumptions, so there it is caught only with the ideal sensor and a
  person reaching the circle at exactly v_h (``fault-vh-straight-in``, written for this); with
  the Kinect it still shows in the timeseries (the actual velocity leaves Eq. 5's band by far
  more than one period's shrink). On a sheet with a long a/j (jerk_max = 500, the misprint's
  lost margin 70 ms) the Kinect catches it on ``fault-vh-straight-in`` too.
- ``no-t-acq`` (separation not aged, neither by t_acq nor between frames): the ideal sensor
  measures every 1 ms with t_acq = 0, so ageing changes nothing there, except when the sensor
  goes silent: ``fault-dropout`` catches it with either sensor (the stale value is believed
  while the person walks in). With the Kinect a person walking in at v_h
  (``fault-vh-straight-in``) catches it without any sensor fault: a frame is 30-63 ms old when
  used, 48-101 mm at v_h, more than Z_d = 0.05 m covers.
- ``half-v-h`` (the controller assumes people walk at 0.8 m/s; the monitor keeps 1.6 m/s): its
  time to collision is twice the real one, so it brakes too late for anyone walking in faster
  than 0.8 m/s: caught with the Kinect on ``fault-vh-straight-in`` and ``paper-walk-in``.
"""

from __future__ import annotations

import functools
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mutants import MUTANTS
from support import BUNDLED_PANDA

from svcctl.core.config.pipeline import ResolvedPipeline, resolve_pipeline
from svcctl.core.config.scenario import load_approach_script
from svcctl.core.files.loading import bundled_names
from svcctl.core.report.writer import build_report
from svcctl.core.robot.workspace import Circle
from svcctl.core.run.parts import SHIPPED, RunParts
from svcctl.core.run.simulation import RunResult, nominal_reference, run_pipeline, simulate

N = 7


@functools.cache
def _circle() -> Circle:
    """The workspace circle run_pipeline uses: the nominal task's (the same for every script)."""
    return nominal_reference(resolve_pipeline(None, {"sensor": "ideal"}))[1]


def _parts(mutant: str) -> RunParts:
    return SHIPPED if mutant == "none" else MUTANTS[mutant]


@functools.cache
def _run(scenario: str, sensor: str, mutant: str) -> tuple[ResolvedPipeline, RunResult]:
    over: dict[str, Any] = {"scenario": scenario, "sensor": sensor}
    r = resolve_pipeline(None, over)
    return r, simulate(r, circle=_circle(), parts=_parts(mutant))


def _compliant(r: ResolvedPipeline, run: RunResult) -> bool:
    return bool(build_report(r, run, None)["summary"]["compliant"])


CAUGHT = [
    ("ignore-bounds", "fault-vh-straight-in", "ideal"),
    ("ignore-bounds", "fault-vh-straight-in", "kinect-v2"),
    ("misprinted-eq5", "fault-vh-straight-in", "ideal"),
    ("no-t-acq", "fault-dropout", "ideal"),
    ("no-t-acq", "fault-dropout", "kinect-v2"),
    ("no-t-acq", "fault-vh-straight-in", "kinect-v2"),
    ("half-v-h", "fault-vh-straight-in", "kinect-v2"),
]


@pytest.mark.parametrize(("mutant", "scenario", "sensor"), CAUGHT)
def test_each_mutant_is_caught_where_the_intact_controller_passes(
    mutant: str, scenario: str, sensor: str
) -> None:
    r0, intact = _run(scenario, sensor, "none")
    assert intact.monitor.violations == 0
    assert _compliant(r0, intact)
    r, broken = _run(scenario, sensor, mutant)
    assert broken.complete
    assert broken.monitor.violations > 0, f"{mutant} not caught on {scenario} ({sensor})"
    assert not _compliant(r, broken)
    assert any(e.kind == "violation" for e in broken.events)
    assert broken.assumption_violations == []  # the run's assumptions held: the controller failed


def test_a_report_names_the_parts_that_are_not_shipped(tmp_path: Path) -> None:
    """A run built from other parts says so in its report (pipeline.parts, and summary.md's
    table): a verdict on a mutant never reads as the shipped controller's. The shipped run's
    report has no such key."""
    from svcctl.core.report.plots import write_summary_markdown
    from svcctl.core.run.parts import non_shipped

    r0, intact = _run("fault-vh-straight-in", "ideal", "none")
    assert "parts" not in build_report(r0, intact, None)["pipeline"]
    assert non_shipped(SHIPPED) == {}
    r, broken = _run("fault-vh-straight-in", "ideal", "ignore-bounds")
    doc = build_report(r, broken, None)
    assert doc["pipeline"]["parts"] == {"controller": "mutants.IgnoreBounds"}
    for name, parts in MUTANTS.items():  # every mutant is named by the role it breaks
        assert non_shipped(parts), name
    md = tmp_path / "summary.md"
    write_summary_markdown(doc, md, [])
    assert "NOT SHIPPED: controller" in md.read_text()


_NAME = r"[a-z0-9]+(?:-[a-z0-9]+)+"  # a mutant's name has a hyphen ("that sabotage is" no)


def _named_in_recordings() -> dict[str, str]:
    """Every mutant a shipped script's ``expect`` names ("sabotage NAME"), with the script."""
    named: dict[str, str] = {}
    for script in bundled_names("svcctl.recordings"):
        expect = load_approach_script(script).expect
        for m in re.finditer(rf"sabotages? ({_NAME}(?: and {_NAME})*)", expect):
            for name in m.group(1).split(" and "):
                named[name] = script
    return named


def test_every_mutant_is_caught_here_or_where_a_shipped_script_says() -> None:
    """The sets come from the code: the mutants of tests/mutants.py, the scripts' texts."""
    named = _named_in_recordings()
    assert set(named) <= set(MUTANTS), {k: v for k, v in named.items() if k not in MUTANTS}
    assert set(MUTANTS) == {c[0] for c in CAUGHT} | set(named)
    assert set(named) >= {"no-body-depth", "ignore-link-travel", "forget-inside"}  # read right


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


def test_the_kinect_catches_the_misprint_on_a_sheet_where_it_matters(tmp_path: Path) -> None:
    """The misprint drops 2.5 (a_i - 1) / j_i of Eq. 5's margin: under 5 ms for every bundled
    robot (a/j = 2 ms), which the Kinect's Z_d (0.05 m, 31 ms at v_h) covers on any approach
    within the assumptions (fault-vh-straight-in: 0 violations). With jerk_max = 500 rad/s^3 on
    every joint (the issue's sheet, accepted by verify-limits) it is 70 ms: the person walking in
    at v_h catches it under the Kinect (measured: 7 violation periods, 67 braking fallbacks),
    while the intact controller passes the same run."""
    text = re.sub(r"(?m)^jerk_max = .*$", "jerk_max = 500.0", BUNDLED_PANDA.read_text())
    robot = tmp_path / "panda-jerk500.toml"
    robot.write_text(text)
    verdicts = {}
    for mutant in ("none", "misprinted-eq5"):
        r = resolve_pipeline(
            None,
            {"robot": str(robot), "sensor": "kinect-v2", "scenario": "fault-vh-straight-in"},
        )
        run = run_pipeline(r, parts=_parts(mutant)).run
        verdicts[mutant] = (run.monitor.violations, _compliant(r, run), run.assumption_violations)
    assert verdicts["none"] == (0, True, [])
    violations, compliant, assumptions = verdicts["misprinted-eq5"]
    assert violations > 0
    assert not compliant
    assert assumptions == []
