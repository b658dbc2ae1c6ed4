"""Persistence (issue 22): a person seen walking into the static band of a reference is held
there, aged at v_h, until the band is the bare background again."""

from __future__ import annotations

import math

import numpy as np
import pytest

from svcctl.core.bags.reader import CloudFrame
from svcctl.core.perception.background import (
    BackgroundReference,
    learn_reference,
    on_background,
    on_bare_background,
)
from svcctl.core.perception.ellipse import Ellipse
from svcctl.core.perception.legs import LegSettings
from svcctl.core.perception.persistence import (
    Persistence,
    invert_planar,
    move_ellipse,
    with_held,
)
from svcctl.core.perception.pipeline import Perception, PerceptionConfig
from svcctl.core.robot.workspace import Circle

N = 400
A0, DA = -0.5, 0.0025  # [rad]: 2.5 mrad, 5 mm between beams at the 2 m wall
WALL_M = 2.0
LEG_R = 0.05
V_H = 1.6
DT = 0.1


def ranges(legs: list[tuple[float, float]], noise: float = 0.0, seed: int = 0) -> np.ndarray:
    """An arc of wall at 2 m, and legs (discs of radius 5 cm at the given xy) in front of it."""
    theta = A0 + DA * np.arange(N)
    u = np.column_stack([np.cos(theta), np.sin(theta)])
    r = np.full(N, WALL_M)
    for c in legs:
        b = u @ np.array(c)
        disc = b * b - (float(np.dot(c, c)) - LEG_R**2)
        hit = (disc >= 0.0) & (b > 0.0)
        r[hit] = np.minimum(r[hit], b[hit] - np.sqrt(disc[hit]))
    return r + np.random.default_rng(seed).normal(0.0, noise, N)


def frame(r: np.ndarray) -> CloudFrame:
    theta = A0 + DA * np.arange(N)
    pts = np.zeros((1, N, 3), dtype=np.float32)
    pts[0, :, 0] = r * np.cos(theta)
    pts[0, :, 1] = r * np.sin(theta)
    return CloudFrame(
        "/scan", 1.0, 1.0, "laser", pts, scan_ranges_m=r.astype(np.float32),
        scan_angles_rad=(A0, DA), scan_range_max_m=10.0,
    )  # fmt: skip


def person(x: float, y: float = 0.0) -> list[tuple[float, float]]:
    """Two legs 0.3 m apart across the beams, at range x."""
    return [(x, y - 0.15), (x, y + 0.15)]


@pytest.fixture(scope="module")
def reference() -> BackgroundReference:
    empty = [frame(ranges([], 0.005, seed=k)) for k in range(20)]
    return learn_reference(empty, sensor="test", method="empty")


def perception() -> Perception:
    cfg = PerceptionConfig(
        roi_min_xyz_m=(-5.0, -5.0, -1.0), roi_max_xyz_m=(5.0, 5.0, 1.0), floor_height_m=-1.0,
        floor_margin_m=0.0, min_cluster_points=3, legs=LegSettings(),
    )  # fmt: skip
    return Perception(cfg, np.eye(4), Circle((0.0, 0.0), 0.01), 0.0)


def run(
    reference: BackgroundReference, scans: list[np.ndarray], hold: bool = True
) -> list[tuple[list[Ellipse], list[Ellipse]]]:
    """(detected, held) footprints per frame, 10 Hz."""
    p = perception()
    persistence = Persistence(reference, V_H)
    out = []
    for k, r in enumerate(scans):
        f = frame(r)
        check = reference.check(f)
        assert not check.view_changed
        people = [q.ellipse for q in p.process(f.points, None, check.candidates).people]
        held = persistence.step(k * DT, r, check, people) if hold else []
        out.append((people, [h.ellipse for h in held]))
    return out


def inside(e: Ellipse, xy: list[tuple[float, float]]) -> bool:
    d = np.array(xy) - e.center
    return bool((np.einsum("ij,jk,ik->i", d, e.shape, d) <= 1.0 + 1e-9).all())


# walking in at 1.5 m/s, legs touching the wall (their fronts 0.10 m before it: inside the
# 0.12 m band), standing there 0.5 s, then gone
WALK = [1.34, 1.49, 1.64, 1.79]
AT_WALL = WALL_M - LEG_R


def test_a_person_walking_into_the_band_is_held_until_the_band_is_bare(
    reference: BackgroundReference,
) -> None:
    scans = [ranges(person(x), 0.005, seed=k) for k, x in enumerate(WALK)]
    scans += [ranges(person(AT_WALL), 0.005, seed=10 + k) for k in range(6)]
    scans += [ranges([], 0.005, seed=20 + k) for k in range(3)]
    frames = run(reference, scans)
    for people, held in frames[:4]:
        assert len(people) == 1
        assert held == []
    seen = frames[3][0][0]
    for k, (people, held) in enumerate(frames[4:10], start=4):
        assert people == []  # static to the reference: the tolerance's cost
        assert len(held) == 1
        (h,) = held
        assert inside(h, person(AT_WALL))  # both legs in the held footprint
        assert np.allclose(h.center, seen.center)
        age = (k - 3) * DT
        assert h.semi_axes[0] == pytest.approx(seen.semi_axes.max() + V_H * age)
    for people, held in frames[10:]:
        assert people == []
        assert held == []  # the band is the bare wall: observed free, released
    # without persistence the person vanishes at the wall (the fail-open this prevents)
    assert all(people == [] and held == [] for people, held in run(reference, scans, False)[4:])


def test_a_person_leaving_through_free_space_is_not_held(
    reference: BackgroundReference,
) -> None:
    # walking sideways out of the field of view, 0.8 m before the wall
    ys = [-0.3, 0.0, 0.3, 0.6, 5.0]
    scans = [ranges(person(1.2, y) if y < 5.0 else [], 0.005, seed=k) for k, y in enumerate(ys)]
    frames = run(reference, scans)
    assert [len(p) for p, _ in frames] == [1, 1, 1, 1, 0]
    assert all(held == [] for _, held in frames)


def test_a_leg_against_the_wall_is_on_the_background_but_not_on_the_bare_background(
    reference: BackgroundReference,
) -> None:
    at = np.array([[AT_WALL, -0.15], [WALL_M, 0.4]])  # a leg's centre; a bare part of the wall
    r = ranges(person(AT_WALL)[:1], 0.005, seed=1)
    check = reference.check(frame(r))
    assert on_background(reference, at, check).tolist() == [True, True]
    assert on_bare_background(reference, at, check, r).tolist() == [False, True]


def test_held_people_set_the_separation(reference: BackgroundReference) -> None:
    p = perception()
    f = frame(ranges([]))
    result = p.process(f.points, None, reference.check(f).candidates)
    assert result.people == ()
    assert math.isinf(result.separation_m)
    circle = Circle((0.0, 0.0), 0.5)
    disc = Ellipse.from_axes(np.array([1.5, 0.0]), np.array([0.3, 0.3]), 0.0)
    out = with_held(result, [disc], circle, 0.15)
    assert len(out.people) == 1
    assert out.people[0].n_points == 0
    assert out.raw_separation_m == pytest.approx(0.7)
    assert out.separation_m == pytest.approx(0.55)


def test_a_planar_placement_round_trips_footprints() -> None:
    yaw = 0.7
    T = np.eye(4)
    T[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    T[:3, 3] = [1.0, -2.0, 0.3]
    e = Ellipse.from_axes(np.array([0.4, 0.2]), np.array([0.5, 0.2]), 0.1)
    back = move_ellipse(move_ellipse(e, T), invert_planar(T))
    assert np.allclose(back.center, e.center)
    assert np.allclose(back.shape, e.shape)


def test_persistence_needs_a_scan_reference_and_a_speed(reference: BackgroundReference) -> None:
    with pytest.raises(ValueError, match="v_h_m_s must be positive"):
        Persistence(reference, 0.0)
    pts = np.ones((4, 5, 3), dtype=np.float32)  # an organized cloud: pixels, no scan plane
    organized = learn_reference([CloudFrame("/c", 1.0, 1.0, "cam", pts)] * 3, sensor="test")
    with pytest.raises(ValueError, match="needs a scan reference"):
        Persistence(organized, V_H)
