"""Replay with a background reference and a recording slower than its profile, and what a
real scanner's beams without return say (issue 22)."""

from __future__ import annotations

from itertools import islice
from pathlib import Path

import numpy as np
import pytest

from svcctl.core.bags.reader import CloudFrame, open_bags
from svcctl.core.commands.reference import learn_from_bags
from svcctl.core.commands.replay import (
    CloudSpan,
    FramePlacer,
    measured_rate,
    overrides_with_sensor,
    perception_config,
    replay_bags,
)
from svcctl.core.config.pipeline import resolve_pipeline
from svcctl.core.config.sensor_profile import load_sensor_profile
from svcctl.core.perception.background import BackgroundReference
from svcctl.core.perception.pipeline import Perception
from svcctl.core.robot.workspace import Circle

DATA = Path(__file__).resolve().parents[2] / "data"
DEMO = DATA / "realpeople" / "demo_stationary_simple_environment.bag"
TURNED = DATA / "realpeople-derived" / "demo_turned_at_5s.bag"
NO_PLOTS = {"report": {"plots": False}}


@pytest.fixture(scope="module")
def reference() -> BackgroundReference:
    return learn_from_bags([DEMO], sensor="laser-scanner")


def test_measured_rate_names_a_slow_recording_once() -> None:
    sensor = load_sensor_profile("laser-scanner")
    slow = measured_rate(CloudSpan("/scan", 101, 0.0, 10.0), sensor)
    assert slow.measured_hz == pytest.approx(10.0)
    assert slow.period_s == pytest.approx(0.1)
    assert slow.assumption is not None
    assert "10.00 Hz" in slow.assumption
    assert "25 Hz" in slow.assumption
    fast = measured_rate(CloudSpan("/scan", 251, 0.0, 10.0), sensor)
    assert fast.assumption is None
    assert fast.period_s is None  # the profile's period
    assert measured_rate(CloudSpan("/scan", 1, 0.0, 0.0), sensor).measured_hz is None


def test_turned_scanner_fails_closed_with_one_event(reference: BackgroundReference) -> None:
    out = replay_bags([TURNED], sensor="laser-scanner", reference=reference, overrides=NO_PLOTS)
    events = out.report["events"]
    kinds = [e["kind"] for e in events]
    assert kinds.count("view_changed") == 1
    changed = next(e for e in events if e["kind"] == "view_changed")
    assert changed["captured_s"] == pytest.approx(5.0, abs=0.06)
    assert changed["matched_share"] < 0.5 or changed["changed_share"] > 0.2
    # the first 50 scans are measurements, the other 50 none: the estimate ages, the robot stops
    assert out.stats.used == 50
    assert out.stats.view_changed == 50
    assert kinds.count("sensor_stale") == 1  # after the turn only: not one per 10 Hz scan
    stale = next(e for e in events if e["kind"] == "sensor_stale")
    assert stale["t_s"] > changed["t_s"]
    rest = [k for k in kinds if k in ("stopped", "resumed")]
    assert rest
    assert rest[-1] == "stopped"  # at rest when the recording ends, never resumed after the turn
    problems = out.report["summary"]["assumption_violations"]
    assert sum("Hz" in a for a in problems) == 1  # 10 Hz against 25 Hz, named once
    assert any("view changed in 50 of 100 clouds" in a for a in problems)
    rep = out.report["replay"]
    assert rep["rate"]["measured_hz"] == pytest.approx(10.0, abs=0.1)
    assert rep["reference"]["view_changed_clouds"] == 50


CELL = Path(__file__).resolve().parents[3] / "recordings" / "cells" / "leg-tracker-demo-cell.toml"


def _demo_perception(frame: CloudFrame) -> Perception:
    resolved = resolve_pipeline(None, overrides_with_sensor(None, str(CELL)))
    with open_bags([DEMO]) as bags:
        placer = FramePlacer(bags.tf_tree(), resolved.robot, resolved.sensor, bags.source, "/scan")
        T = placer.place(frame.frame_id, frame.stamp_s)
    cfg = perception_config(resolved, frame.points.shape, frame.scan_range_max_m)
    return Perception(cfg, T, Circle((0.28, 0.0), 0.46), resolved.sensor.position_uncertainty_m)


def test_a_no_return_beam_observes_free_floor_and_an_invalid_one_nothing() -> None:
    """REP 117 on the real demo scanner: +inf (no return within 5.6 m, 2/3 of its beams) is
    free space up to range_max; the same beams as NaN (invalid) or covered (range 0) observe
    nothing, and the unobserved floor then reaches the workspace circle."""
    with open_bags([DEMO]) as bags:
        frame = next(bags.iter_clouds("/scan"))
    assert frame.scan_range_max_m == pytest.approx(5.6)
    assert frame.points.shape == (1, 512, 3)
    r = frame.scan_ranges_m
    assert r is not None
    no_return = ~np.isfinite(r) & np.isfinite(frame.points[0, :, 0])
    assert no_return.sum() > 300  # +inf in the message: rays just beyond 5.6 m
    p = _demo_perception(frame)
    clear = p.process(frame.points, None)
    assert clear.valid
    assert clear.unobserved_separation_m > 0.3  # the floor along the +inf beams is observed
    # only returns are points perception may cluster, no ray just beyond range_max: the
    # recorded ones and the few single invalid beams bridged to a neighbour's return
    rho = np.linalg.norm(frame.points[0], axis=1)
    within = np.isfinite(rho) & (rho < 5.6)
    assert clear.n_valid == int(within.sum())
    assert np.isfinite(r).sum() <= within.sum() <= np.isfinite(r).sum() + 6
    invalid = frame.points.copy()
    invalid[0, no_return] = np.nan  # the same beams reported as NaN: no information
    blind = p.process(invalid, None)
    assert blind.valid_fraction < clear.valid_fraction
    assert blind.unobserved_separation_m == 0.0  # unobserved floor at the circle: fail closed


def test_single_dropped_beams_open_no_hiding_strip_into_the_room() -> None:
    """The demo scanner drops ~3.5 single beams per scan (NaN between two +inf, 6.9 cm apart at
    5.6 m: no leg fits through). Unbridged, each was a strip of unobserved floor reaching
    0.43 m from the circle in 9 of these 15 scans; bridged, the nearest unobserved floor is
    the room beyond the scanner's range, >= 0.7 m away, in every one."""
    with open_bags([DEMO]) as bags:
        frames = list(islice(bags.iter_clouds("/scan"), 15))
    p = _demo_perception(frames[0])
    d_u = [p.process(f.points, None).unobserved_separation_m for f in frames]
    assert min(d_u) >= 0.7, d_u
