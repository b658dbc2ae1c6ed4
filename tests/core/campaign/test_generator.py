"""The person generator: a case is a pure function of spec and index, inside the spec's ranges,
and written back as TOML it reads back identical."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from svcctl.core.campaign import toml_out
from svcctl.core.campaign.cases import campaign_job, case_script, verdict_of
from svcctl.core.campaign.generator import DIM, approach_script, unit_draw, within_assumptions
from svcctl.core.campaign.spec import PATHS, CampaignSpec, load_campaign_spec
from svcctl.core.config.scenario import max_human_speed, parse_approach_script
from svcctl.core.errors import ProfileInvalid
from svcctl.core.files.loading import validate

V_H = 1.6


def _spec(**kw: object) -> CampaignSpec:
    base: dict[str, object] = {
        "name": "g",
        "cases": 50,
        "faults": {"dropout": 0.3, "latency": 0.3, "nan_points": 0.3, "clutter": 0.3},
        "people": {"beyond_v_h_share": 0.2, "urdf_share": 0.2},
    }
    base.update(kw)
    return CampaignSpec.model_validate(base)


def test_a_case_is_a_pure_function_of_spec_and_index() -> None:
    spec = _spec()
    a = [approach_script(np.array(campaign_job(spec, i).u), spec, V_H, "x")[0] for i in range(20)]
    b = [approach_script(np.array(campaign_job(spec, i).u), spec, V_H, "x")[0] for i in range(20)]
    assert a == b
    assert len({s.model_dump_json() for s in a}) == 20  # different people
    # the same seed gives the same draws, another seed other ones
    assert np.array_equal(unit_draw(0, 7), unit_draw(0, 7))
    assert not np.array_equal(unit_draw(0, 7), unit_draw(1, 7))


def test_people_cycle_through_every_combination_with_the_same_person() -> None:
    spec = _spec(sensors=["ideal", "laser-scanner"], modes=["adaptive", "zones"])
    jobs = [campaign_job(spec, i) for i in range(8)]
    assert [(j.sensor, j.mode) for j in jobs[:4]] == [
        ("ideal", "adaptive"), ("ideal", "zones"), ("laser-scanner", "adaptive"),
        ("laser-scanner", "zones"),
    ]  # fmt: skip
    assert len({j.u for j in jobs[:4]}) == 1
    assert jobs[4].u != jobs[0].u
    assert [j.person for j in jobs] == [0, 0, 0, 0, 1, 1, 1, 1]


def test_every_path_speed_and_fault_stays_in_the_spec() -> None:
    spec = _spec()
    p = spec.people
    seen_paths, beyond = set(), 0
    for person in range(400):
        u = unit_draw(spec.seed, person)
        script, pp = approach_script(u, spec, V_H, "x")
        seen_paths.add(pp.path)
        assert script.human is not None
        v = max_human_speed(script.human)
        if pp.beyond_v_h:
            beyond += 1
            assert V_H < v <= p.beyond_v_h_max_m_s + 1e-9
        else:
            assert p.speed_min_m_s - 1e-9 <= v <= V_H + 1e-9
        start = script.human.waypoints[0].xy
        assert p.start_distance_m[0] - 1e-9 <= math.hypot(*start) <= p.start_distance_m[1] + 1e-9
        closest = min(math.hypot(*w.xy) for w in script.human.waypoints)
        # zig-zag corners and chords lie outside the closest point; nothing comes nearer
        assert closest == pytest.approx(pp.closest_m, abs=1e-9)
        kinds = {f.kind for f in script.faults}
        assert kinds == {k for k, on in (("dropout", pp.dropout), ("latency", pp.latency),
                                         ("nan_points", pp.nan_points), ("clutter", pp.clutter)) if on}  # fmt: skip
        for f in script.faults:
            assert 0.0 <= f.start_s < f.end_s <= script.duration_s + 1e-9
        assert (script.human.model == "urdf") == (pp.model == "urdf")
        assert not script.human.gestures or pp.model == "urdf"
    assert seen_paths == set(PATHS)
    assert 0.1 * 400 < beyond < 0.3 * 400  # the stated share (0.2), drawn


def test_within_assumptions_removes_what_breaks_them() -> None:
    spec = within_assumptions(_spec())
    for person in range(200):
        script, pp = approach_script(unit_draw(0, person), spec, V_H, "x")
        assert not pp.beyond_v_h
        assert not pp.latency
        assert pp.model == "cylinder"
        assert script.human is not None
        assert max_human_speed(script.human) <= V_H + 1e-12


def test_scripts_read_back_identical_from_toml() -> None:
    spec = _spec()
    for person in range(100):
        script, _ = approach_script(unit_draw(3, person), spec, V_H, f"case-{person}")
        text = toml_out.dumps(script.model_dump(mode="json"))
        assert parse_approach_script(tomllib.loads(text)) == script


def test_the_path_weights_choose_the_shapes() -> None:
    spec = _spec(
        people={
            "paths": {
                "straight": 0,
                "diagonal": 0,
                "zigzag": 1,
                "circle_then_dive": 0,
                "stop_and_go": 0,
            }
        }
    )
    assert {approach_script(unit_draw(0, k), spec, V_H, "x")[1].path for k in range(50)} == {
        "zigzag"
    }


def test_bad_specs_name_the_field() -> None:
    data = {"name": "x", "people": {"closest_m": [1.0, 0.5]}, "cases": 0, "typo": 1}
    with pytest.raises(ProfileInvalid) as exc:
        validate(CampaignSpec, data, "spec.toml")
    lines = "\n".join(exc.value.lines())
    assert "spec.toml: cases: Input should be greater than or equal to 1" in lines
    assert "people: closest_m: lower bound 1.0 above upper bound 0.5" in lines
    assert "spec.toml: typo: unknown key" in lines


def test_the_bundled_spec_loads_and_its_case_resolves() -> None:
    spec, path = load_campaign_spec("paper-randomized")
    assert path.name == "paper-randomized.toml"
    assert spec.cases == 1000
    assert len(spec.combos) == 9
    resolved, script, _ = case_script(spec, campaign_job(spec, 0))
    assert resolved.scenario == script
    assert resolved.config.trajectory.repeat == 2


def test_verdict_from_the_summary_fields() -> None:
    ok = {"compliant": True, "complete": True, "assumption_violations": []}
    assert verdict_of(ok) == "compliant"
    assert verdict_of({**ok, "compliant": False}) == "not_compliant"
    assert (
        verdict_of({**ok, "compliant": False, "assumption_violations": ["fast"]})
        == "assumptions_broken"
    )
    assert verdict_of({**ok, "complete": False}) == "inconclusive"
    assert verdict_of({**ok, "verdict": "inconclusive"}) == "inconclusive"  # issue 15's field wins
    assert len(unit_draw(0, 0)) == DIM


def test_several_people_each_drawn_on_their_own_and_one_person_unchanged() -> None:
    one = _spec()
    three = _spec(people={"count": 3, "beyond_v_h_share": 0.2, "urdf_share": 0.2})
    # One person per case: exactly the draws of before (the stream's first DIM numbers).
    u1 = unit_draw(0, 7)
    assert u1.shape == (DIM,)
    np.testing.assert_array_equal(unit_draw(0, 7, count=3)[:DIM], u1)
    assert campaign_job(three, 0).u[:DIM] == campaign_job(one, 0).u
    beyond_any = 0
    for person in range(60):
        u = unit_draw(0, person, count=3)
        script, pp = approach_script(u, three, V_H, f"case-{person}")
        assert len(script.people) == 3
        assert script.human is not None
        assert len(script.humans) == 2
        alone, _ = approach_script(u[:DIM], one, V_H, f"case-{person}")
        assert script.human == alone.human  # person 1 is the one-person case's person
        assert script.faults == alone.faults  # the faults come from person 1's draw
        assert len({h.model_dump_json() for h in script.people}) == 3
        everyone = [approach_script(u[k * DIM : (k + 1) * DIM], one, V_H, "x")[1] for k in range(3)]
        assert pp.beyond_v_h == any(p.beyond_v_h for p in everyone)
        beyond_any += pp.beyond_v_h
        text = toml_out.dumps(script.model_dump(mode="json"))  # [[humans]] round trip
        assert parse_approach_script(tomllib.loads(text)) == script
    assert beyond_any > 0
    with pytest.raises(ValueError, match="3 people needs"):
        approach_script(u1, three, V_H, "x")


def test_a_case_count_beyond_the_limit_names_the_field() -> None:
    with pytest.raises(ProfileInvalid) as exc:
        validate(CampaignSpec, {"name": "x", "people": {"count": 99}}, "spec.toml")
    assert (
        "spec.toml: people.count: Input should be less than or equal to 6, found 99"
        in "\n".join(exc.value.lines())
    )


def test_people_walk_only_where_the_cell_lets_them() -> None:
    """The bundled spec's cell fences off the wall behind the robot (x < -0.15 m): no generated
    route enters it (the circle-then-dive of 180 deg or more included), the bearings cover the
    open side in both quadrants, and the same draw without fences is the plain mapping."""
    from svcctl.core.run.coverage import fence_assumptions

    spec, _ = load_campaign_spec("paper-randomized")
    seen_paths: set[str] = set()
    bearings = []
    for i in range(0, 2400, 8):
        job = campaign_job(spec, i)
        resolved, script, pp = case_script(spec, job)
        assert resolved.cell.fences  # the test means something only with a fence
        t = np.arange(0.0, script.duration_s, 0.01)
        for human in [script.human, *script.humans]:
            assert fence_assumptions(resolved, human, t) == []
            assert min(w.xy[0] for w in human.waypoints) >= -0.15 + 0.25 - 1e-9
        seen_paths.add(pp.path)
        bearings.append(pp.direction_deg)
        plain = approach_script(np.array(job.u), spec, V_H, script.name)[1]
        assert plain.path == pp.path
        assert plain.speed_m_s == pp.speed_m_s
    assert seen_paths == set(PATHS)
    b = np.array(bearings)
    assert (b > 45).sum() > 40
    assert (b < -45).sum() > 40
    assert (np.abs(b) < 45).sum() > 40
    assert np.all(np.abs(b) < 120)  # nothing from behind the wall
