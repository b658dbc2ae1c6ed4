"""Issue 13, end to end: frames without data are no measurement, and the robot brakes."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mutants import MUTANTS
from support import cylinder_script

from svcctl.core.config.pipeline import ResolvedPipeline, resolve_pipeline
from svcctl.core.config.scenario import HumanSpec
from svcctl.core.report.writer import build_report
from svcctl.core.run.parts import SHIPPED, RunParts
from svcctl.core.run.simulation import RunResult, nominal_reference, simulate
from svcctl.core.sensing.human import UrdfHuman
from svcctl.core.sensing.synthetic import (
    ISO_13855_BODY_C_M,
    braking_start_distance_m,
    limb_reach_m,
    limb_reach_source,
)

WALK_IN = [(0.0, (3.5, 0.4)), (1.0, (3.5, 0.4)), (3.06, (0.84, 0.2)), (6.0, (0.84, 0.2))]


def _nan_script(tmp: Path, fraction: float) -> Path:
    """The walk-in at 1.3 m/s; from 2.5 s the sensor loses ``fraction`` of its returns."""
    p = tmp / f"nan-{fraction}.toml"
    p.write_text(
        cylinder_script("blind", 6.0, WALK_IN)
        + f"[[faults]]\nkind = 'nan_points'\nstart_s = 2.5\nend_s = 6.0\nfraction = {fraction}\n"
    )
    return p


@pytest.mark.parametrize("fraction", [1.0, 0.999])
def test_a_sensor_without_returns_is_no_measurement_and_the_robot_brakes(
    tmp_path: Path, fraction: float
) -> None:
    r = resolve_pipeline(
        None, {"scenario": str(_nan_script(tmp_path, fraction)), "report": {"plots": False}}
    )
    _, circle = nominal_reference(r)
    run = simulate(r, circle=circle)
    invalid = [e for e in run.events if e.kind == "sensor_invalid"]
    assert len(invalid) == 1
    assert 2.5 <= invalid[0].t_s <= 2.5 + 2 * r.sensor.period_s + r.sensor.t_acq_s
    assert invalid[0].detail["valid_fraction"] < 0.25
    c = run.columns
    t = c["t_s"]
    # no new measurement after the blackout began: the separation keeps ageing at v_h to 0
    late = t > 2.5 + 0.5
    age = c["measurement_age_s"][late]
    assert np.all(np.diff(age) > 0)
    qd = np.column_stack([c[f"qd_{i}"] for i in range(1, 8)])
    at_zero = np.flatnonzero(c["separation_m"] <= 0.0)
    assert at_zero.size > 0
    assert np.abs(qd[at_zero[0] :]).max() < 1e-3  # at rest when the aged separation is 0
    assert run.monitor.violations == 0
    assert build_report(r, run, None)["summary"]["compliant"]


def test_a_person_waiting_in_the_scanners_blind_sector_is_braked_for(tmp_path: Path) -> None:
    """The laser's 85 deg blind sector (behind it, away from the robot): a person waits there
    and walks in at 1.59 m/s while the task runs faster (1.0 m/s, 3 m/s^2). The blind sector is
    unobserved floor, so the robot is slowed before the person shows up: compliant."""
    p = tmp_path / "blind-sector.toml"
    p.write_text(
        cylinder_script(
            "blind-sector",
            5.0,
            [(0.0, (2.4, -0.25)), (1.0, (2.4, -0.25)), (1.93, (0.95, 0.0)), (5.0, (0.95, 0.0))],
        )
    )
    r = resolve_pipeline(
        None,
        {
            "sensor": "laser-scanner",
            "scenario": str(p),
            "trajectory": {"velocity_m_s": 1.0, "acceleration_m_s2": 3.0},
            "report": {"plots": False},
        },
    )
    _, circle = nominal_reference(r)
    run = simulate(r, circle=circle)
    first = run.columns["separation_true_m"][0]
    assert run.columns["separation_m"][500] < first  # the blind sector counts, not 4 m
    assert run.monitor.violations == 0
    assert run.assumption_violations == []


def _run_shipped(
    scenario: str, parts: RunParts = SHIPPED, **over: Any
) -> tuple[ResolvedPipeline, RunResult]:
    r = resolve_pipeline(None, {"scenario": scenario, "report": {"plots": False}, **over})
    _, circle = nominal_reference(r, parts)
    return r, simulate(r, circle=circle, parts=parts)


def test_a_person_the_camera_gets_no_return_from_is_braked_for_and_the_mutation_is_caught() -> None:
    """fault-dark-clothes: no person is ever detected; the floor the NaN pixels cover is
    unobserved, so the robot slows to a crawl. Ignoring the unobserved region fails (mutation)."""
    r, run = _run_shipped("fault-dark-clothes")
    c = run.columns
    assert np.nanmax(c["people"]) == 0  # never detected
    close = c["separation_true_m"] < 0.3
    assert close.sum() > 1000
    qd = np.column_stack([c[f"qd_{i}"] for i in range(1, 8)])
    assert np.abs(qd[close]).max() < 0.25  # slowed to a crawl while the person is close
    assert run.monitor.violations == 0
    summary = build_report(r, run, None)["summary"]
    assert {a["kind"] for a in summary["assumptions"]} == {"coverage"}  # never detected
    r2, blind = _run_shipped("fault-dark-clothes", MUTANTS["ignore-unobserved"])
    assert blind.monitor.violations > 100
    assert not build_report(r2, blind, None)["summary"]["compliant"]


@pytest.mark.parametrize("sensor", ["kinect-v2", "laser-scanner"])
def test_two_people_are_rendered_and_perceived_together(sensor: str) -> None:
    r, run = _run_shipped("two-people", sensor=sensor)
    assert len(r.scenario.people) == 2
    c = run.columns
    assert np.nanmax(c["people"]) == 2
    # the nearer person is the truth: B at the workspace at 4.6-8 s
    t = c["t_s"]
    assert c["separation_true_m"][(t > 5.0) & (t < 7.5)].max() < 0.15
    assert run.monitor.violations == 0
    assert run.assumption_violations == []
    cov = build_report(r, run, None)["summary"]["coverage"]  # issue 15: each person's
    assert [p["person"] for p in cov["people"]] == [1, 2]
    assert all(p["first_detection_s"] is not None for p in cov["people"])
    assert cov["first_detection_s"] == min(p["first_detection_s"] for p in cov["people"])


def test_the_urdf_human_walking_and_reaching_stays_inside_the_default_person_model() -> None:
    """paper-walk-in-urdf under the default pipeline: C is not set, so it comes from the
    person model (0.85 m, ISO 13855, for a person with limbs). Feet and hands close in faster
    than v_h, the trunk never does and no limb reaches beyond C: no broken assumption, no
    violation (ideal sensor here; kinect-v2 and laser-scanner in the closing note)."""
    r, run = _run_shipped("paper-walk-in-urdf", sensor="ideal")
    assert r.config.controller.limb_reach_m is None
    assert limb_reach_m(r) == ISO_13855_BODY_C_M == 0.85
    assert run.assumption_violations == []
    assert run.monitor.violations == 0
    assert run.task_completion == 1.0
    summary = build_report(r, run, None)["summary"]
    assert summary["verdict"] == "compliant"


def test_c_follows_the_person_model_unless_the_pipeline_sets_it(tmp_path: Path) -> None:
    cyl = resolve_pipeline(None, {"scenario": "paper-walk-in"})
    assert limb_reach_m(cyl) == 0.0  # rigid cylinders: no limbs
    assert "cylinder" in limb_reach_source(cyl)
    mixed = tmp_path / "mixed.toml"
    mixed.write_text(
        cylinder_script("mixed", 2.0, [(0.0, (3.0, 0.0))])
        + "[[humans]]\nmodel = 'urdf'\n[[humans.waypoints]]\nt = 0.0\nxy = [3.0, 1.0]\n"
    )
    assert limb_reach_m(resolve_pipeline(None, {"scenario": str(mixed)})) == 0.85
    nobody = tmp_path / "nobody.toml"
    nobody.write_text("name = 'nobody'\nduration_s = 1.0\n")
    # nobody scripted (a replay's people are recorded ones, with arms): ISO 13855's C
    unscripted = resolve_pipeline(None, {"scenario": str(nobody)})
    assert limb_reach_m(unscripted) == 0.85
    assert "a recording's people have limbs" in limb_reach_source(unscripted)
    set_ = resolve_pipeline(None, {"scenario": str(mixed), "controller": {"limb_reach_m": 0.3}})
    assert limb_reach_m(set_) == 0.3
    assert limb_reach_source(set_) == "controller.limb_reach_m"
    # the braking start distance perception keeps small clusters within includes C
    k = resolve_pipeline(None, {"scenario": str(mixed)})
    assert braking_start_distance_m(k, k.sensor) == pytest.approx(
        braking_start_distance_m(cyl, cyl.sensor) + 0.85
    )


def test_iso_13855_c_bounds_the_urdf_humans_reach() -> None:
    """The example-robot-data human's farthest reach beyond its trunk: a straight arm held
    horizontally (a gesture toward a point at shoulder height), toward the robot from every
    side of the body. It stays under ISO 13855's C (0.85 m): measured 0.78 m."""
    far, radius = 20.0, 1.0
    worst = 0.0
    for arm in ("left", "right"):
        for a in np.radians(np.arange(0.0, 360.0, 30.0)):
            center = far * np.array([np.cos(a), np.sin(a)])
            probe = UrdfHuman(HumanSpec(model="urdf", waypoints=[{"t": 0.0, "xy": [0.0, 0.0]}]))
            z = probe._root_height + probe._shoulder[arm][1] * probe.scale
            spec = HumanSpec(
                model="urdf",
                waypoints=[{"t": 0.0, "xy": [0.0, 0.0]}],
                gestures=[{"start_s": 0.0, "end_s": 4.0, "toward_xyz": [*center, z], "arm": arm}],
            )
            h = UrdfHuman(spec)
            t = np.array([2.0])  # the gesture at full weight
            reach = h.torso_clearance(t, center, radius) - h.body_clearance(t, center, radius)
            worst = max(worst, float(reach[0]))
    assert 0.6 < worst < ISO_13855_BODY_C_M


def test_a_reach_beyond_c_is_a_broken_assumption() -> None:
    """With C = 0.1 m the same run's limbs (reach about 0.44 m) break the person model."""
    _, run = _run_shipped("paper-walk-in-urdf", sensor="ideal", controller={"limb_reach_m": 0.1})
    assert any("beyond the person's body" in a for a in run.assumption_violations)


@pytest.mark.parametrize("mode", ["adaptive", "adaptive-links"])
def test_a_person_hidden_inside_the_circle_is_remembered_until_seen_gone(mode: str) -> None:
    """fault-hidden-inside: a person the camera gets no return from crosses the ring (its
    unobserved cells stop the robot) and stands wholly inside the workspace circle, where a
    frame alone searches nothing. The frames before say they may be there: the robot stays at
    rest until the cells they could occupy are seen free. Without that memory (sabotage
    forget-inside) the robot resumes beside them."""
    r, run = _run_shipped("fault-hidden-inside", controller={"mode": mode})
    c = run.columns
    inside = c["separation_true_m"] == 0.0
    assert inside.sum() > 2000
    assert np.nanmax(c["people"]) == 0  # never detected
    kinds = [e.kind for e in run.events]
    assert "person_may_be_inside" in kinds
    assert "inside_clear" in kinds
    qd = np.column_stack([c[f"qd_{i}"] for i in range(1, 8)])
    if mode == "adaptive":  # the circle rule: at rest (the links mode moves links far from them)
        assert np.abs(qd[inside]).max() < 0.05
    assert run.monitor.violations == 0
    summary = build_report(r, run, None)["summary"]
    assert {a["kind"] for a in summary["assumptions"]} == {"coverage"}  # never detected
    back = c["t_s"] > 10.0  # they left the circle at 6.6 s and the camera's view by 9 s
    assert np.abs(qd[back]).max() > 0.2  # working again once they were seen gone
    r2, blind = _run_shipped(
        "fault-hidden-inside", MUTANTS["forget-inside"], controller={"mode": mode}
    )
    assert blind.monitor.violations > 100
    assert not build_report(r2, blind, None)["summary"]["compliant"]


def test_ignoring_what_lies_behind_a_detected_person_is_caught_on_fault_behind_person() -> None:
    """fault-behind-person, laser: A stands between the scanner and the robot; B stands 0.04 m
    from the circle right behind A, unseen. Intact: A's body depth and the unobserved floor
    behind it keep the robot at rest (B unseen in view is a broken coverage assumption, no
    violation). A naive pipeline (sabotage no-body-depth: no body depth, the floor behind a
    detected person counted seen) takes A for all there is and works on beside B."""
    r, run = _run_shipped("fault-behind-person", sensor="laser-scanner")
    c = run.columns
    near = c["separation_true_m"] < 0.1
    assert near.sum() > 3000
    qd = np.column_stack([c[f"qd_{i}"] for i in range(1, 8)])
    assert np.abs(qd[near]).max() < 1e-3
    assert run.monitor.violations == 0
    summary = build_report(r, run, None)["summary"]
    assert {a["kind"] for a in summary["assumptions"]} == {"coverage"}  # B, hidden by A
    r2, naive = _run_shipped(
        "fault-behind-person", MUTANTS["no-body-depth"], sensor="laser-scanner"
    )
    assert naive.monitor.violations > 1000
    assert not build_report(r2, naive, None)["summary"]["compliant"]


def test_a_scenario_mounts_the_sensor_it_names_and_only_that_one() -> None:
    """fault-tripod-body-depth puts kinect-v2 on a tripod: that profile's pose, nothing else of
    it, changes; the laser keeps its own pose; the report says which pose the run used."""
    bundled = resolve_pipeline(None).sensor
    r = resolve_pipeline(None, {"scenario": "fault-tripod-body-depth"})
    assert r.sensor.name == "kinect-v2"
    assert r.sensor.extrinsic is not None
    assert bundled.extrinsic is not None
    assert r.sensor.extrinsic.xyz_m == (2.2, 0.0, 1.6)
    assert r.sensor.extrinsic.parent_frame == bundled.extrinsic.parent_frame
    assert r.sensor.model_dump(exclude={"extrinsic"}) == bundled.model_dump(exclude={"extrinsic"})
    assert r.sensor_mount == "scenario fault-tripod-body-depth [sensor_mounts.kinect-v2]"
    laser = resolve_pipeline(
        None, {"scenario": "fault-tripod-body-depth", "sensor": "laser-scanner"}
    )
    assert laser.sensor_mount is None
    assert laser.sensor == resolve_pipeline(None, {"sensor": "laser-scanner"}).sensor
    assert resolve_pipeline(None).sensor_mount is None


def test_ignoring_the_body_depth_is_caught_with_the_default_sensor_on_a_tripod() -> None:
    """fault-tripod-body-depth: the Kinect v2 (default sensor, its Z_d 0.05 m) on a tripod in
    front of the robot at 1.6 m; the person stands with their back to it, 0.03 m from the
    circle. Intact: their body depth and the floor hidden behind them bring the robot to rest
    while they are near: compliant. The naive pipeline (sabotage no-body-depth) takes the
    visible back for the whole body, works on beside them, and is caught."""
    r, run = _run_shipped("fault-tripod-body-depth")
    assert r.sensor.name == "kinect-v2"
    assert r.sensor_mount is not None
    c = run.columns
    near = c["separation_true_m"] < 0.1
    assert near.sum() > 4000  # 4.3-9.0 s at the circle
    qd = np.column_stack([c[f"qd_{i}"] for i in range(1, 8)])
    assert np.abs(qd[near]).max() < 1e-3
    assert np.abs(qd[c["t_s"] < 3.0]).max() > 0.3  # it works while the person is away
    assert run.monitor.violations == 0
    assert build_report(r, run, None)["summary"]["compliant"]
    r2, naive = _run_shipped("fault-tripod-body-depth", MUTANTS["no-body-depth"])
    assert naive.monitor.violations > 1000
    qd2 = np.column_stack([naive.columns[f"qd_{i}"] for i in range(1, 8)])
    assert np.abs(qd2[naive.columns["separation_true_m"] < 0.1]).max() > 0.01  # works on
    assert not build_report(r2, naive, None)["summary"]["compliant"]
