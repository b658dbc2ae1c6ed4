"""Leg pairing (issue 22): leg clusters within a step are one person whose footprint holds
both legs and the body between them; the labelled leg_tracker scans."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from svcctl.core.bags.reader import open_bags
from svcctl.core.commands.detect import detect_bags
from svcctl.core.commands.reference import learn_from_bags
from svcctl.core.perception.ellipse import Ellipse
from svcctl.core.perception.legs import LegSettings
from svcctl.core.perception.pipeline import Perception, PerceptionConfig
from svcctl.core.robot.workspace import Circle

DATA = Path(__file__).resolve().parents[2] / "data" / "realpeople"
POSITIVE = [DATA / f"positive_{i}_extracted.bag" for i in (1, 2, 3)]


def leg(center: tuple[float, float], n: int = 8, r: float = 0.06) -> np.ndarray:
    """The front arc of a shin of radius r seen from the origin, n points, z = 0.3."""
    c = np.array(center)
    facing = np.arctan2(-c[1], -c[0])
    a = facing + np.linspace(-1.2, 1.2, n)
    return np.column_stack([c[0] + r * np.cos(a), c[1] + r * np.sin(a), np.full(n, 0.3)])


DEFAULT_LEGS = LegSettings()


def perceive(points: np.ndarray, legs: LegSettings | None = DEFAULT_LEGS) -> list:
    cfg = PerceptionConfig(min_cluster_points=3, cluster_tolerance_m=0.15, legs=legs)
    p = Perception(cfg, np.eye(4), Circle((0.0, 0.0), 0.1), 0.0)
    return list(p.process(points.astype(np.float32), None).people)


def inside(e: Ellipse, xy: np.ndarray) -> np.ndarray:
    d = np.atleast_2d(xy) - e.center
    return np.einsum("ij,jk,ik->i", d, e.shape, d) <= 1.0 + 1e-9


def test_two_legs_within_a_step_are_one_person_holding_both_and_the_body() -> None:
    a, b = leg((2.0, -0.25)), leg((2.1, 0.35))  # 0.61 m apart: a walking stride
    people = perceive(np.vstack([a, b]))
    assert len(people) == 1
    p = people[0]
    assert p.legs == 2
    assert p.n_points == 16
    assert inside(p.ellipse, np.vstack([a, b])[:, :2]).all()
    middle = 0.5 * (a[:, :2].mean(axis=0) + b[:, :2].mean(axis=0))
    ring = middle + 0.2 * np.column_stack([np.cos(np.arange(36) / 36 * 2 * np.pi),
                                           np.sin(np.arange(36) / 36 * 2 * np.pi)])  # fmt: skip
    assert inside(p.ellipse, ring).all()  # the body disc between the legs
    # without pairing: two people, each only around its leg
    assert len(perceive(np.vstack([a, b]), legs=None)) == 2


def test_legs_further_apart_than_a_step_are_two_people() -> None:
    people = perceive(np.vstack([leg((2.0, -0.5)), leg((2.0, 0.5))]))  # 1.0 m
    assert [p.legs for p in people] == [1, 1]
    for p in people:  # a single leg gets the body disc around it
        assert p.ellipse.semi_axes.min() >= 0.2


def test_a_wide_cluster_is_no_leg_and_pairs_greedily_by_distance() -> None:
    wall = np.column_stack([np.full(30, 3.0), np.linspace(-0.5, 0.5, 30), np.full(30, 0.3)])
    l1, l2, l3 = leg((2.0, 0.9)), leg((2.0, 1.3)), leg((2.0, 1.85))
    people = perceive(np.vstack([wall, l1, l2, l3]))
    by_legs = sorted((p.legs, p.n_points) for p in people)
    # the wall stays alone (0 legs); l1-l2 (0.4 m) pair before l2-l3 (0.55 m); l3 alone
    assert by_legs == [(0, 30), (1, 8), (2, 16)]


def _annotations(bag: Path) -> list[np.ndarray]:
    """Per /training_scan, its annotated leg positions: the PoseArray recorded just before."""
    legs: list[np.ndarray] = []
    pending = np.zeros((0, 2))
    with open_bags([bag]) as bags:
        for m in bags.messages(["/training_scan", "/leg_cluster_positions"]):
            if m.topic == "/leg_cluster_positions":
                pending = np.array([[p.position.x, p.position.y] for p in m.msg.poses])
            else:
                legs.append(pending.reshape(-1, 2))
                pending = np.zeros((0, 2))
    return legs


@pytest.mark.parametrize("bag", POSITIVE, ids=lambda p: p.name)
def test_annotated_legs_lie_inside_a_detected_footprint(bag: Path) -> None:
    """The acceptance command on each labelled bag: the reference learned from that same
    recording (people moving, the 90th percentile), then detect --labels."""
    reference = learn_from_bags([bag], "/training_scan", sensor="laser-scanner")
    out = detect_bags(
        [bag], "/training_scan", sensor="laser-scanner", reference=reference,
        labels="/leg_cluster_positions",
    )  # fmt: skip
    frames = out.doc["frames"]
    legs = _annotations(bag)
    assert len(frames) == len(legs)
    with open_bags([bag]) as bags:
        scans = list(bags.iter_clouds("/training_scan"))
    hit = total = hit_off = off = 0
    for f, annotated, scan in zip(frames, legs, scans, strict=True):
        ells = [
            Ellipse.from_axes(np.array(p["center_xy_m"]), np.array(p["axes_m"]), p["angle_rad"])
            for p in f["people"]
        ]
        check = reference.check(scan)
        static_xy = scan.points[0, check.static, :2]
        for xy, on_bg in zip(annotated, f["labels_on_background"] or [], strict=True):
            got = any(bool(inside(e, xy)[0]) for e in ells)
            total += 1
            hit += got
            if on_bg:  # a static return of this scan within 3 cm, on the door casing
                assert np.hypot(*(static_xy - xy).T).min() <= 0.03
                assert 1.0 <= xy[0] <= 1.05, xy
                assert 0.08 <= xy[1] <= 0.27, xy
            else:
                off += 1
                hit_off += got
    assert total > 100
    lab = out.doc["labels"]
    assert (lab["inside"], lab["positions"]) == (hit, total)
    assert (lab["inside_off_background"], lab["positions"] - lab["on_background"]) == (
        hit_off,
        off,
    )
    # every annotated leg off the static background is in a footprint; all over, >= 98 %:
    # the others are annotated on the door casing at x = 1.01-1.04 m, within 1 cm of it
    assert hit_off == off
    assert hit / total >= 0.98
    assert 0 < lab["on_background"] <= 6
    # and each of them on the bare wall: nothing 3 cm in front of it within 7 cm (a 70 mm leg
    # against the wall would show 35 mm): the wall, not a person at it
    assert lab["on_bare_background"] == lab["on_background"]
    assert lab["share_inside_off_bare_background"] == 1.0
    assert out.doc["summary"]["held_people"] == 0  # nobody walked into the static band
    # static structure: no place holds a detected person in more than 30 % of the scans
    # (the door casing did in 66 % of positive_3's before a receding edge kept its reference)
    cells: dict[tuple[int, int], int] = {}
    for f in frames:
        for key in {
            tuple(np.floor(np.array(p["center_xy_m"]) / 0.25).astype(int)) for p in f["people"]
        }:
            cells[key] = cells.get(key, 0) + 1
    assert max(cells.values()) <= 0.3 * len(frames)
