"""The background reference (issue 22): learning per beam, the static / candidate / beyond /
lost check, the view-changed verdict, the file, and the real leg_tracker recordings."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from svcctl.core.bags.laserscan import NO_RETURN_FACTOR
from svcctl.core.bags.reader import CloudFrame, open_bags
from svcctl.core.commands.reference import learn_from_bags
from svcctl.core.errors import InputError
from svcctl.core.perception.background import (
    BackgroundReference,
    CheckSettings,
    learn_reference,
    load_reference,
    save_reference,
)

DATA = Path(__file__).resolve().parents[2] / "data"
DEMO = DATA / "realpeople" / "demo_stationary_simple_environment.bag"
DERIVED = DATA / "realpeople-derived"

N = 120
A0, DA = -1.0, 2.0 / (N - 1)
RANGE_MAX = 10.0


def scan(
    ranges: np.ndarray, frame: str = "laser", angles: tuple[float, float] = (A0, DA)
) -> CloudFrame:
    """A LaserScan frame as the reader delivers it: one row of rays (+inf: no return, the ray
    just beyond range_max = 10 m; NaN: invalid) and the ranges, NaN where no return."""
    r = np.asarray(ranges, dtype=np.float64)
    theta = angles[0] + np.arange(r.size) * angles[1]
    ray = np.where(
        np.isposinf(r), RANGE_MAX * NO_RETURN_FACTOR, np.where(np.isfinite(r), r, np.nan)
    )
    pts = np.zeros((1, r.size, 3), dtype=np.float32)
    pts[0, :, 0] = ray * np.cos(theta)
    pts[0, :, 1] = ray * np.sin(theta)
    pts[0, np.isnan(ray), 2] = np.nan
    ranges_m = np.where(np.isfinite(r), r, np.nan).astype(np.float32)
    return CloudFrame(
        "/scan", 1.0, 1.0, frame, pts, scan_ranges_m=ranges_m, scan_angles_rad=angles,
        scan_range_max_m=RANGE_MAX,
    )  # fmt: skip


def wall() -> np.ndarray:
    """A wall 3 m away over beams 0-89; beams 90-119 see open space (no return, REP 117 +inf)."""
    r = np.full(N, np.inf)
    r[:90] = 3.0
    return r


def populated(frames: int = 100) -> list[CloudFrame]:
    """The wall, with a person at 1.5 m over beams 40-45 in 30 % of the frames and noise."""
    rng = np.random.default_rng(1)
    out = []
    for k in range(frames):
        r = wall() + rng.normal(0.0, 0.01, N)
        if k % 10 < 3:
            r[40:46] = 1.5
        if k % 10 == 5:
            r[100:104] = 2.0  # people cross the open side too
        out.append(scan(r))
    return out


@pytest.fixture(scope="module")
def ref() -> BackgroundReference:
    return learn_reference(populated(), sensor="test")


def test_percentile_learns_the_wall_behind_the_person_and_leaves_open_space_open(
    ref: BackgroundReference,
) -> None:
    assert ref.referenced[:90].all()
    assert np.allclose(ref.ranges_m[:90], 3.0, atol=0.03)  # the person's beams too
    assert not ref.referenced[90:].any()  # never a return there, or only passing people
    assert ref.solid[:90].all()


def test_check_static_candidate_beyond_lost(ref: BackgroundReference) -> None:
    r = wall()
    r[60:64] = 2.0  # a person in front of the wall
    r[100:103] = 1.0  # a person in the open side
    c = ref.check(scan(r))
    assert np.flatnonzero(c.candidate).tolist() == [60, 61, 62, 63, 100, 101, 102]
    assert c.static[:90].sum() == 86
    assert not c.beyond.any()
    assert not c.lost.any()
    assert not c.view_changed
    assert c.candidates.shape == (1, N)  # over the frame's row of rays, in beam order
    assert np.flatnonzero(c.candidates).tolist() == [60, 61, 62, 63, 100, 101, 102]
    r2 = wall()
    r2[10:12] = 3.5  # beyond the wall: a candidate and counted
    r2[20:23] = np.nan  # lost
    c2 = ref.check(scan(r2))
    assert np.flatnonzero(c2.beyond).tolist() == [10, 11]
    assert np.flatnonzero(c2.lost).tolist() == [20, 21, 22]
    assert c2.candidate[10:12].all()
    assert c2.changed_share == pytest.approx(5 / 90)


def test_a_surface_returning_sometimes_and_invalid_otherwise_is_learned_a_doorway_not() -> None:
    """Invalid readings observe nothing: agreement counts the frames with information only.
    A grazing wall (beams 90-104) returns at 3.2 m in 20 % of the frames and is invalid (NaN)
    otherwise; a doorway (beams 105-119) returns only when a person crosses it, at 3.2 m in
    20 % of the frames, and nothing within range (+inf) otherwise."""
    rng = np.random.default_rng(3)
    frames = []
    for k in range(100):
        r = wall()
        r[90:105] = np.where(rng.random(15) < 0.2, 3.2, np.nan)
        r[105:120] = 3.2 if k % 5 == 0 else np.inf
        frames.append(scan(r + rng.normal(0.0, 0.01, N)))
    ref = learn_reference(frames, sensor="test")
    assert ref.referenced[90:105].all()
    assert np.allclose(ref.ranges_m[90:105], 3.2, atol=0.03)
    assert not ref.solid[90:105].any()  # returning in 20 % of the frames: never "lost"
    assert not ref.referenced[105:].any()  # the doorway stays open: a person there is one
    r = wall()
    r[90:120] = 3.2
    c = ref.check(scan(r))
    assert c.static[90:105].all()
    assert c.candidate[106:119].all()


def test_edge_jitter_matches_the_neighbouring_beams_reference() -> None:
    r = np.full(N, 4.0)
    r[:50] = 1.0  # a near object over beams 0-49, the wall beyond
    ref = learn_reference([scan(r)] * 20, sensor="test")
    jitter = r.copy()
    jitter[49] = 4.0  # the edge beam sees the wall now
    jitter[50] = 1.0  # and its neighbour the object
    c = ref.check(scan(jitter))
    assert c.static.all()
    assert not c.beyond.any()


@pytest.mark.parametrize(
    ("edit", "why"),
    [
        (lambda r: np.concatenate([np.full(15, np.nan), r[:-15]]), "turned"),
        (lambda r: np.where(np.arange(N) < 60, np.nan, r), "covered"),
        (lambda r: r + 0.5, "moved back"),
        # covered by something that returns nothing: REP 117's +inf ("no return") on the wall's
        # beams is free space to the unobserved-floor rule, but lost against the reference
        (lambda r: np.where(np.arange(N) < 60, np.inf, r), "covered, +inf"),
    ],
)
def test_a_changed_view_fails_closed(ref: BackgroundReference, edit: object, why: str) -> None:
    r = wall()
    r[0:90] = np.linspace(2.0, 4.0, 90)  # a slanted wall: a turn moves every range
    ref2 = learn_reference([scan(r)] * 20, sensor="test")
    c = ref2.check(scan(edit(r)))  # type: ignore[operator]
    assert c.view_changed, why
    st = ref2.settings
    assert c.changed_share > st.changed_share_max or c.matched_share < st.matched_share_min
    if not why.startswith("covered"):
        assert c.matched_share < 0.2  # nothing of the wall is where it was


def test_only_passing_people_give_no_reference_and_a_still_object_seen_through_none() -> None:
    frames = []
    for k in range(60):
        r = wall()
        r[20:30] = 1.0 if k not in (10, 40) else 3.0  # stands still, seen through twice
        r[70] = 2.0 if k not in (11, 41) else 3.0  # one beam flickering, no neighbours
        frames.append(scan(r))
    ref = learn_reference(frames, sensor="test")
    assert not ref.referenced[22:28].any()  # what it learned moved: open
    # its two edge beams on each side keep the object's range: seen through, they return at
    # their neighbour's reference, which is static
    assert ref.referenced[20:22].all()
    assert ref.ranges_m[70] == pytest.approx(2.0)  # a single beam is not "seen through"
    once = learn_reference(frames[:30], sensor="test")  # seen through once only
    assert once.referenced[22:28].all()


def test_the_receding_end_of_a_long_surface_keeps_its_reference() -> None:
    """A door leaf's edge that is not there in a few frames is no person who walked away
    (positive_2/3 of leg_tracker: a door casing at 1.04 m whose edge recedes by 7 beams)."""
    frames = []
    for k in range(60):
        r = np.full(N, 5.0)
        r[:60] = 2.0  # a surface 2 m wide (60 beams at 2 m), the room beyond
        if k in (10, 11, 40):
            r[55:60] = 5.0  # its edge recedes by five beams
        frames.append(scan(r))
    ref = learn_reference(frames, sensor="test")
    assert ref.referenced[:60].all()
    assert np.allclose(ref.ranges_m[:60], 2.0)
    c = ref.check(frames[10])
    # counted, not static (beam 59 is within its neighbour's band: the room's range)
    assert np.flatnonzero(c.beyond).tolist() == [55, 56, 57, 58]
    assert not c.view_changed
    # the same edge on a segment no wider than a person walks away: no reference
    narrow = CheckSettings(movable_width_max_m=2.5)
    assert not learn_reference(frames, sensor="t", settings=narrow).referenced[56:58].any()


def test_empty_method_is_the_median(ref: BackgroundReference) -> None:
    frames = [scan(np.full(N, 2.0 + 0.01 * (k % 5))) for k in range(50)]
    empty = learn_reference(frames, sensor="t", method="empty", percentile=99.0)
    assert np.allclose(empty.ranges_m, 2.02)
    assert empty.doc.learned["percentile"] == 50.0


def test_file_round_trip_and_errors(ref: BackgroundReference, tmp_path: Path) -> None:
    path = tmp_path / "ref.json"
    save_reference(ref, path)
    back = load_reference(path)
    assert back.path == str(path)
    assert np.array_equal(np.isnan(back.ranges_m), np.isnan(ref.ranges_m))
    assert np.allclose(back.ranges_m[ref.referenced], ref.ranges_m[ref.referenced], atol=1e-4)
    doc = json.loads(path.read_text())
    doc["settings"]["tolerance_m"] = -1.0
    doc["ranges_m"] = doc["ranges_m"][:-1]
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(InputError) as info:
        load_reference(tmp_path / "bad.json")
    lines = "\n".join(info.value.lines())
    assert "bad.json" in lines
    assert "tolerance_m" in lines
    (tmp_path / "nojson.json").write_text("{")
    with pytest.raises(InputError, match="not a JSON"):
        load_reference(tmp_path / "nojson.json")
    with pytest.raises(InputError, match="no such"):
        load_reference(tmp_path / "missing.json")


def test_a_frame_of_another_sensor_is_an_input_error(ref: BackgroundReference) -> None:
    with pytest.raises(InputError, match="frame 'other'"):
        ref.check(scan(wall(), frame="other"))
    with pytest.raises(InputError, match="beams"):
        ref.check(scan(np.full(N + 1, 3.0)))
    with pytest.raises(InputError, match="angle_min"):
        ref.check(scan(wall(), angles=(A0 + 0.1, DA)))


def test_organized_cloud_per_pixel() -> None:
    h, w = 6, 8
    depth = np.full((h, w), 2.0)
    pts = np.zeros((h, w, 3), dtype=np.float32)
    pts[..., 2] = depth
    frames = [CloudFrame("/c", 1.0, 1.0, "cam", pts.copy()) for _ in range(10)]
    ref = learn_reference(frames, sensor="cam")
    assert ref.shape == (h, w)
    person = pts.copy()
    person[2:4, 3:5, 2] = 1.0
    c = ref.check(CloudFrame("/c", 1.0, 1.0, "cam", person))
    assert c.candidate.sum() == 4
    assert c.candidates.shape == (h, w)
    assert not c.candidates[0, 0]
    assert c.candidates[2, 3]
    unorganized = CloudFrame("/c", 1.0, 1.0, "cam", pts.reshape(-1, 3))
    with pytest.raises(InputError, match="unorganized"):
        ref.check(unorganized)


# --- the real recordings -----------------------------------------------------------------


@pytest.fixture(scope="module")
def demo_ref() -> BackgroundReference:
    return learn_from_bags([DEMO], sensor="laser-scanner")


def test_demo_reference_keeps_its_own_view_and_marks_the_room_static(
    demo_ref: BackgroundReference,
) -> None:
    assert demo_ref.doc.frame_id == "laser"
    assert demo_ref.doc.learned["frames"] == 317  # every 4th of 1,265 scans
    static = returns = 0
    with open_bags([DEMO]) as bags:
        for f in bags.iter_clouds("/scan"):
            c = demo_ref.check(f)
            assert not c.view_changed
            static += int(c.static.sum())
            returns += int(np.isfinite(f.scan_ranges_m).sum())  # type: ignore[arg-type]
    assert 0.75 < static / returns < 0.95  # the README's "about 80 % static background"


@pytest.mark.parametrize("name", ["demo_turned_at_5s.bag", "demo_covered_at_5s.bag"])
def test_demo_turned_or_covered_half_way_changes_the_view(
    demo_ref: BackgroundReference, name: str
) -> None:
    with open_bags([DERIVED / name]) as bags:
        changed = [demo_ref.check(f).view_changed for f in bags.iter_clouds("/scan")]
    assert changed == [False] * 50 + [True] * 50


def test_learning_a_pointcloud_topic_needs_organized_clouds(tmp_path: Path) -> None:
    frames = [CloudFrame("/c", 1.0, 1.0, "cam", np.zeros((5, 3), dtype=np.float32))]
    with pytest.raises(InputError, match="unorganized"):
        learn_reference(frames, sensor="cam")
    with pytest.raises(InputError, match="no frames"):
        learn_reference([], sensor="cam")
    assert math.isfinite(CheckSettings().tolerance_m)


def test_the_labelled_bags_grazing_wall_is_learned_from_its_returns_only() -> None:
    """positive_2 of leg_tracker: the upper wall at 2.85-3.05 m (beams 714-727) returns in
    15-30 % of the scans and reads invalid otherwise (never beyond, never "no return"); it was
    a "person" in up to 27 % of the scans of one 0.25 m cell while it stayed open."""
    bag = DATA / "realpeople" / "positive_2_extracted.bag"
    ref = learn_from_bags([bag], "/training_scan", sensor="laser-scanner")
    wall_beams = slice(714, 728)
    assert (ref.return_share[wall_beams] < 0.31).all()
    assert ref.referenced[wall_beams].all()
    assert np.allclose(ref.ranges_m[wall_beams], np.linspace(2.86, 3.05, 14), atol=0.03)
    assert not ref.solid[wall_beams].any()
