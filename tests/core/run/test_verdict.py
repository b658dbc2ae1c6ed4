"""The verdict rules (svcctl.core.run.verdict) as a plain function of a report summary, and the
coverage statistics (svcctl.core.run.coverage) from captures."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from svcctl.core.config.pipeline import resolve_pipeline
from svcctl.core.config.scenario import HumanSpec
from svcctl.core.run.coverage import (
    braking_start_distance_m,
    coverage,
    coverage_assumptions,
    coverage_summary,
    fence_assumptions,
    in_view,
)
from svcctl.core.run.verdict import (
    Assumption,
    add_assumption,
    combine_verdicts,
    exit_code,
    expected_verdicts,
    headline,
    verdict_of,
    verdict_reasons,
)


def _summary(**over: Any) -> dict[str, Any]:
    s: dict[str, Any] = {
        "complete": True,
        "violations": 0,
        "assumptions": [],
        "assumption_violations": [],
        "closest_approach_m": 0.1,
        "braking_start_distance_m": 0.5216,
        "task_usefulness": {"moved": True},
    }
    s.update(over)
    return s


def test_a_run_that_tested_braking_and_held_everything_is_compliant() -> None:
    assert verdict_of(_summary()) == "compliant"
    assert verdict_reasons(_summary())[1] == []
    assert exit_code("compliant") == 0


def test_violations_with_every_assumption_held_are_not_compliant() -> None:
    s = _summary(violations=3, first_violation_s=2.5)
    assert verdict_of(s) == "not_compliant"
    assert "t = 2.500 s" in verdict_reasons(s)[1][0]
    assert exit_code("not_compliant") == 1


def test_a_broken_assumption_wins_over_violations_and_over_an_untested_run() -> None:
    a = Assumption("person_speed", "person walks at 2.50 m/s", 1.0, 2.0, 2.5, 1.6, "m/s")
    for extra in ({}, {"violations": 40}, {"closest_approach_m": None}, {"complete": False}):
        s = _summary(**extra)
        assert add_assumption(s, a) == "assumptions_broken"
        assert s["verdict"] == "assumptions_broken"
        assert s["compliant"] is False
        assert s["assumptions"][0]["excess"] == pytest.approx(0.9)
        assert s["assumption_violations"] == ["person walks at 2.50 m/s"]
    # A summary that only has the strings (older reports) is judged the same way.
    assert verdict_of(_summary(assumption_violations=["x"])) == "assumptions_broken"


@pytest.mark.parametrize(
    ("over", "reason"),
    [
        ({"complete": False}, "interrupted"),
        ({"closest_approach_m": 0.6}, "braking start distance"),
        ({"closest_approach_m": None}, "nobody came"),
        ({"closest_approach_m": None, "replay_detections": 0}, "no person was ever detected"),
        ({"task_usefulness": {"moved": False}}, "never moved"),
    ],
)
def test_nothing_tested_is_inconclusive(over: dict[str, Any], reason: str) -> None:
    s = _summary(**over)
    v, reasons = verdict_reasons(s)
    assert v == "inconclusive"
    assert any(reason in r for r in reasons)
    assert exit_code(v) == 1
    assert headline(s).startswith("Verdict: INCONCLUSIVE — ")


def test_combined_verdicts_are_compliant_only_if_every_one_is() -> None:
    assert combine_verdicts(["compliant", "compliant"]) == "compliant"
    assert combine_verdicts(["compliant", "inconclusive"]) == "inconclusive"
    assert combine_verdicts(["not_compliant", "inconclusive"]) == "not_compliant"
    assert combine_verdicts(["not_compliant", "assumptions_broken"]) == "assumptions_broken"


def test_expect_clauses_name_a_verdict_per_sensor() -> None:
    e = "verdict: assumptions_broken with laser-scanner, compliant with kinect-v2 and ideal; x"
    assert expected_verdicts(e) == {
        "laser-scanner": "assumptions_broken",
        "kinect-v2": "compliant",
        "ideal": "compliant",
    }
    with pytest.raises(ValueError, match="does not start with"):
        expected_verdicts("compliant; the robot stops")
    with pytest.raises(ValueError, match="cannot read the verdict clause"):
        expected_verdicts("verdict: safe with kinect-v2")


def test_the_coverage_summary_keeps_every_person_and_the_worst_case() -> None:
    """Issue 15 with [[humans]]: one entry per person; the top level sums the unseen time,
    takes the earliest first detection and the least separation at a first detection, and is
    None there when someone was never detected."""
    t = np.arange(6) * 0.1
    true_a = np.full(6, 1.5)
    true_b = np.linspace(2.0, 0.4, 6)
    raw = np.full(6, 1.5)  # A is always detected; B never separately
    visible = np.ones(6, dtype=bool)
    a = coverage(t, raw, true_a, visible, z_d_m=0.05, period_s=0.1, person=1)
    b = coverage(t, raw, true_b, visible, z_d_m=0.05, period_s=0.1, person=2)
    # B counts as seen while A (detected) is no farther than B: the controller was as cautious
    assert b.first_detection_s == pytest.approx(0.0)
    assert b.unseen_in_view_s == pytest.approx(0.4)  # B nearer than A from 0.2 s: missed
    s = coverage_summary([a, b])
    assert s is not None
    assert [p["person"] for p in s["people"]] == [1, 2]
    assert s["unseen_in_view_s"] == pytest.approx(a.unseen_in_view_s + b.unseen_in_view_s)
    assert {e["person"] for e in s["unseen_episodes"]} == {2}
    assert s["first_detection_true_separation_m"] == pytest.approx(1.5)
    found = coverage_assumptions(b, braking_start_m=0.5216, who="person 2")
    assert found
    assert all("person 2" in f.message for f in found)
    never = coverage(t, np.full(6, np.inf), true_b, visible, z_d_m=0.05, period_s=0.1, person=2)
    both = coverage_summary([a, never])
    assert both is not None
    assert both["first_detection_true_separation_m"] is None
    one = coverage_summary([a])
    assert one is not None
    assert one["person"] == 1
    assert len(one["people"]) == 1
    assert coverage_summary([]) is None


def test_braking_start_distance_is_the_check_figure() -> None:
    assert braking_start_distance_m(resolve_pipeline()) == pytest.approx(0.5216, abs=1e-4)


def test_coverage_counts_unseen_captures_in_view_and_the_first_detection() -> None:
    t = np.arange(10) * 0.1
    true = np.linspace(2.0, 0.2, 10)
    raw = true.copy()
    raw[:3] = np.inf  # out of view, unseen: not counted
    raw[5:7] = np.inf  # in view, unseen: an episode
    raw[8] = true[8] + 0.2  # over the truth by more than Z_d = 0.15: unseen
    visible = np.arange(10) >= 3
    cov = coverage(t, raw, true, visible, z_d_m=0.15, period_s=0.1)
    assert cov.first_detection_s == pytest.approx(0.3)
    assert cov.first_detection_separation_m == pytest.approx(true[3])
    assert cov.unseen_in_view_s == pytest.approx(0.3)
    assert [(a, b) for a, b, _ in cov.episodes] == [
        (pytest.approx(0.5), pytest.approx(0.7)),
        (pytest.approx(0.8), pytest.approx(0.9)),
    ]
    found = coverage_assumptions(cov, braking_start_m=0.5216)
    assert [a.kind for a in found] == ["coverage", "coverage"]  # first detection was far out
    late = coverage(t, raw, true, visible, z_d_m=0.15, period_s=0.1)
    found = coverage_assumptions(late, braking_start_m=1.5)
    assert "first detected" in found[-1].message
    # Seen from the very first capture (the robot starts at rest): no first-detection flag.
    start = coverage(t, true, true, visible, z_d_m=0.0, period_s=0.1)
    assert start.seen_from_start
    assert coverage_assumptions(start, braking_start_m=5.0) == []


def test_in_view_follows_the_field_of_view_and_range() -> None:
    r = resolve_pipeline()  # the Kinect on its tripod at (2.2, 1.6, 1.6) m, looking at the robot

    def seen(xy: tuple[float, float]) -> bool:
        spec = HumanSpec(model="cylinder", waypoints=[{"t": 0.0, "xy": xy}])  # type: ignore[list-item]
        return bool(in_view(r, spec, np.array([0.0]))[0])

    assert seen((0.8, 0.0))  # in front of the robot, facing the camera
    assert not seen((3.5, 0.4))  # the default script's start: beside the camera
    assert not seen((0.0, 3.0))  # behind the camera's side
    ideal = resolve_pipeline(None, {"sensor": "ideal"})
    spec = HumanSpec(model="cylinder", waypoints=[{"t": 0.0, "xy": (9.0, 9.0)}])  # type: ignore[list-item]
    assert in_view(ideal, spec, np.array([0.0, 1.0])).all()


def test_a_person_inside_a_fenced_region_is_a_broken_assumption() -> None:
    r = resolve_pipeline()  # the paper's cell: a wall behind the robot, x < -0.15 m
    assert r.cell.fences
    inside = HumanSpec(
        model="cylinder",
        waypoints=[{"t": 0.0, "xy": (1.5, 0.4)}, {"t": 1.0, "xy": (-1.0, 0.4)}],  # type: ignore[list-item]
    )  # beside the robot's base plate (the cell's other fence), into the wall
    found = fence_assumptions(r, inside, np.linspace(0.0, 1.0, 101))
    assert [a.kind for a in found] == ["fence"]
    assert found[0].start_s == pytest.approx(0.66, abs=0.011)  # x crosses -0.15 m at 0.66 s
    assert found[0].end_s == pytest.approx(1.0)
    outside = HumanSpec(model="cylinder", waypoints=[{"t": 0.0, "xy": (1.5, 0.0)}])  # type: ignore[list-item]
    assert fence_assumptions(r, outside, np.linspace(0.0, 1.0, 11)) == []
