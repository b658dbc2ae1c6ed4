"""The separation as the tightest bound over all measurements (issue 14, sensor noise)."""

from __future__ import annotations

import pytest

from svcctl.core.run.separation import SeparationEstimate

V_H = 1.6


def test_a_noisy_frame_closer_than_the_aged_bound_does_not_step_it_down() -> None:
    est = SeparationEstimate(V_H, 3.0, z_d_m=0.1)
    est.update(1.0, 0.0)
    est.update(0.92, 1 / 30)  # 2.7 cm closer than the aged bound, within 2 Z_d
    aged = 1.0 - V_H / 30
    assert est.at(1 / 30) == pytest.approx(aged)  # the older bound is the tighter one
    assert est.contradictions == 0
    # it shrinks at exactly v_h per second: a rate the robot can follow
    assert est.at(1 / 30 + 0.001) == pytest.approx(aged - V_H * 0.001)
    assert est.age_s(1 / 30) == pytest.approx(0.0)  # staleness counts from the latest frame


def test_a_frame_farther_than_the_aged_bound_becomes_the_bound() -> None:
    est = SeparationEstimate(V_H, 3.0, z_d_m=0.1)
    est.update(1.0, 0.0)
    est.update(1.5, 0.1)  # the person walked away
    assert est.at(0.1) == pytest.approx(1.5)


def test_a_frame_that_contradicts_the_assumptions_fails_closed() -> None:
    est = SeparationEstimate(V_H, 3.0, z_d_m=0.1)
    est.update(1.0, 0.0)
    est.update(0.5, 0.1)  # 0.34 m closer than v_h allows, beyond 2 Z_d: believed
    assert est.at(0.1) == pytest.approx(0.5)
    assert est.contradictions == 1
    ideal = SeparationEstimate(V_H, 3.0)  # Z_d = 0: any closer frame is a contradiction
    ideal.update(1.0, 0.0)
    ideal.update(0.9, 0.001)
    assert ideal.at(0.001) == pytest.approx(0.9)


def test_no_data_and_stale_data_still_brake() -> None:
    est = SeparationEstimate(V_H, 3.0, z_d_m=0.1)
    assert est.at(0.0) == 0.0
    est.update(float("nan"), 0.0)
    assert est.at(0.0) == 0.0
    est.update(2.0, 0.1)
    assert est.at(0.1 + 2.0 / V_H) == 0.0


def test_the_unobserved_floor_bounds_below_only_and_never_contradicts() -> None:
    """A shadow that suddenly covers the floor up to the circle (someone passing in front of a
    laser scanner) is no person seen closing in: the anchor stays the tighter bound."""
    est = SeparationEstimate(V_H, 3.0, z_d_m=0.15)
    est.update(0.62, 0.0)
    est.update(0.0, 0.08, bounded=False)
    assert est.at(0.08) == pytest.approx(0.62 - V_H * 0.08)
    assert est.contradictions == 0
    person = SeparationEstimate(V_H, 3.0, z_d_m=0.15)  # the same values from a detected person
    person.update(0.62, 0.0)
    person.update(0.0, 0.08)
    assert person.at(0.08) == 0.0
    assert person.contradictions == 1
