"""Baseline modes (zones, ISO/TS 15066 SSM): the override rules, and the three modes compared
on every shipped scenario with a person (compliance, task time lost)."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from svcctl.core.commands.compare import Comparison, compare_modes
from svcctl.core.config.pipeline import resolve_pipeline
from svcctl.core.control.baselines import (
    IsoSsmParameters,
    iso_ssm_override,
    iso_ssm_scale,
    protective_separation,
    speed_override_for,
    zone_radii,
    zone_radii_for,
    zones_override,
)
from svcctl.core.errors import InputError
from svcctl.core.robot.profile import load_robot_profile
from svcctl.core.robot.workspace import Circle
from svcctl.core.run.verdict import expected_verdicts

RECORDINGS = Path(__file__).resolve().parents[3] / "recordings"
LIM = load_robot_profile("franka-panda").arrays()
V_H, DT, T_ACQ = 1.6, 0.001, 0.03


def _compliant_scenarios() -> list[Path]:
    """Shipped scripts with a person whose ``expect`` states the verdict ``compliant`` with the
    default sensor (the others break an assumption on purpose, or test nothing)."""
    out = []
    default_sensor = resolve_pipeline(None).sensor.name
    for p in sorted(RECORDINGS.glob("*.toml")):
        doc = tomllib.loads(p.read_text())
        expect = str(doc.get("expect", ""))
        stated = expected_verdicts(expect) if expect.startswith("verdict:") else {}
        if "human" in doc and stated.get(default_sensor) == "compliant":
            out.append(p)
    return out


# ------------------------------------------------------------------------------------ zones


def test_zone_radii_from_the_worst_case_stop() -> None:
    r = zone_radii(LIM, v_h_m_s=V_H, dt_s=DT, t_acq_s=T_ACQ, speed_factor=0.3)
    assert r.t_stop_worst_s == pytest.approx(0.295)  # DESIGN.md's check figure, joint 2
    assert r.stop_m == pytest.approx(1.6 * (0.295 + 0.001 + 0.03) + 1.6 * 0.002)
    # Joint 2 (a = 7.5, j = 3750, qd_max = 2.175): full -> 0.3 full, then 0.3 full -> rest,
    # each the worst-case roll-out |dv| / a + 2.5 a / j (above a^2 / (2 j)).
    t_slow = 0.7 * 2.175 / 7.5 + 2.5 * 7.5 / 3750
    t_red = 0.3 * 2.175 / 7.5 + 2.5 * 7.5 / 3750
    assert r.t_slow_s == pytest.approx(t_slow)
    assert r.reduced_m == pytest.approx(r.stop_m + 1.6 * (t_slow + t_red))
    assert r.derived


def test_zones_speed_factor_in_each_zone() -> None:
    r = zone_radii(LIM, v_h_m_s=V_H, dt_s=DT, t_acq_s=T_ACQ, speed_factor=0.3)
    s = zones_override(r, v_h_m_s=V_H, t_acq_s=T_ACQ)
    qd = np.zeros(7)
    back = V_H * T_ACQ  # the aged separation already lost t_acq at v_h
    assert s(r.reduced_m + 0.5, qd) == 1.0
    assert s(r.reduced_m - back + 1e-9, qd) == 1.0
    assert s(r.reduced_m - back - 1e-6, qd) == 0.3
    assert s(r.stop_m - back + 1e-9, qd) == 0.3
    assert s(r.stop_m - back - 1e-6, qd) == 0.0
    assert s(0.0, qd) == 0.0
    assert s(math.nan, qd) == 0.0  # unknown: protective stop


def test_explicit_zone_radii_and_their_check() -> None:
    r = zone_radii(
        LIM, v_h_m_s=V_H, dt_s=DT, t_acq_s=T_ACQ, speed_factor=0.5, stop_m=0.8, reduced_m=1.5
    )
    assert (r.stop_m, r.reduced_m, r.derived) == (0.8, 1.5, False)
    with pytest.raises(InputError, match=r"zone_reduced_m = 0\.5 m is inside the stop zone"):
        zone_radii(
            LIM, v_h_m_s=V_H, dt_s=DT, t_acq_s=T_ACQ, speed_factor=0.5, stop_m=0.8, reduced_m=0.5
        )
    resolved = resolve_pipeline(
        "paper-zones", {"controller": {"zone_stop_m": 0.7, "zone_reduced_m": 1.2}}
    )
    assert zone_radii_for(resolved).stop_m == 0.7


# ---------------------------------------------------------------------------------- iso-ssm


def test_protective_separation_by_hand() -> None:
    # v_h = 1.6, v_r = 0.5, T_r = 0.031, T_s = 0.2, C = 0.1, Z_d = 0.1, Z_r = 0.02:
    # S_h = 1.6 * 0.231 = 0.3696, S_r = 0.0155, S_s = 0.05, total 0.6551.
    p = protective_separation(
        v_h_m_s=1.6, v_r_m_s=0.5, t_r_s=0.031, t_s_s=0.2, c_m=0.1, z_d_m=0.1, z_r_m=0.02
    )
    assert (p.s_h_m, p.s_r_m, p.s_s_m) == pytest.approx((0.3696, 0.0155, 0.05))
    assert p.total_m == pytest.approx(0.6551)


def _params() -> IsoSsmParameters:
    return IsoSsmParameters(
        v_h_m_s=V_H,
        dt_s=DT,
        t_acq_s=T_ACQ,
        v_r_m_s=0.6,
        qd_full=np.array([0.6, 0.6, 1.0, 0.6, 0.3, 0.05, 1.4]),
        c_m=0.05,
        z_d_m=0.1,
        z_r_m=0.01,
    )


def _sp_at(s: float, p: IsoSsmParameters) -> float:
    """S_p at speed s, by hand: T_s = max_i (s qd_i / a_i + 2.5 a_i / j_i) + dt."""
    t_s = max(
        s * p.qd_full[i] / LIM.qdd_max[i] + 2.5 * LIM.qdd_max[i] / LIM.qddd_max[i] for i in range(7)
    )
    t_s += p.dt_s
    t_r = p.dt_s + p.t_acq_s
    v_r = s * p.v_r_m_s
    return p.v_h_m_s * (t_r + t_s) + v_r * t_r + v_r * t_s / 2 + p.c_m + p.z_d_m + p.z_r_m


def test_iso_ssm_scale_solves_sp_equal_to_the_separation() -> None:
    p = _params()
    rest = np.zeros(7)
    assert iso_ssm_scale(_sp_at(1.0, p) + 1e-6, rest, p, LIM) == 1.0
    assert iso_ssm_scale(_sp_at(0.0, p) - 1e-6, rest, p, LIM) == 0.0
    for d in (0.25, 0.3, 0.35):
        s = iso_ssm_scale(d, rest, p, LIM)
        assert 0.0 < s < 1.0
        assert _sp_at(s, p) == pytest.approx(d, abs=1e-9)


def test_iso_ssm_stops_when_the_current_state_needs_more_room() -> None:
    p = _params()
    d = 0.25
    assert iso_ssm_scale(d, np.zeros(7), p, LIM) > 0.0
    fast = p.qd_full.copy()  # at full task speed, S_p(1) > 0.25 m: protective stop
    assert _sp_at(1.0, p) > d
    assert iso_ssm_scale(d, fast, p, LIM) == 0.0
    assert iso_ssm_scale(math.nan, np.zeros(7), p, LIM) == 0.0


def test_iso_ssm_override_adds_back_t_acq_and_z_d_once() -> None:
    p = _params()
    s = iso_ssm_override(p, LIM)
    d_eq = 0.3
    aged = d_eq - V_H * T_ACQ - p.z_d_m  # what the controller's separation is
    assert s(aged, np.zeros(7)) == pytest.approx(iso_ssm_scale(d_eq, np.zeros(7), p, LIM))


def test_speed_override_for_each_mode() -> None:
    circle = Circle((0.0, 0.0), 0.5)
    assert speed_override_for(resolve_pipeline(None), circle) is None
    for name in ("paper-zones", "paper-iso-ssm"):
        rule = speed_override_for(resolve_pipeline(name), circle)
        assert rule is not None
        assert rule(10.0, np.zeros(7)) == 1.0
        assert rule(0.0, np.zeros(7)) == 0.0


# --------------------------------------------------------------- the modes on the scenarios


@pytest.fixture(scope="module")
def default_comparison() -> Comparison:
    return compare_modes(resolve_pipeline(None, {"report": {"plots": False}}))


def test_every_mode_is_compliant_on_the_default(default_comparison: Comparison) -> None:
    for mode, r in default_comparison.runs.items():
        s = r.report["summary"]
        assert (mode, s["violations"], s["compliant"]) == (mode, 0, True)
        assert s["task_completion"] == 1.0


@pytest.mark.parametrize("script", _compliant_scenarios(), ids=lambda p: p.stem)
def test_every_mode_is_compliant_on_every_shipped_scenario(
    script: Path, default_comparison: Comparison
) -> None:
    assert len(_compliant_scenarios()) >= 1
    if script.stem == resolve_pipeline(None).scenario.name:
        comparison = default_comparison
    else:
        comparison = compare_modes(
            resolve_pipeline(None, {"scenario": str(script), "report": {"plots": False}})
        )
    assert {m: r.report["summary"]["violations"] for m, r in comparison.runs.items()} == {
        "adaptive": 0,
        "adaptive-links": 0,
        "zones": 0,
        "iso-ssm": 0,
    }


def test_adaptive_loses_less_task_time_than_both_baselines(
    default_comparison: Comparison,
) -> None:
    lost = {m: r.report["summary"]["task_time_lost_s"] for m, r in default_comparison.runs.items()}
    assert all(v is not None and v >= 0.0 for v in lost.values()), lost
    assert lost["adaptive"] < lost["iso-ssm"], lost
    assert lost["adaptive"] < lost["zones"], lost
    s = {m: r.report["summary"] for m, r in default_comparison.runs.items()}
    assert s["adaptive"]["mean_speed"] > max(s["zones"]["mean_speed"], s["iso-ssm"]["mean_speed"])
    assert s["zones"]["time_at_rest_s"] > s["adaptive"]["time_at_rest_s"]
