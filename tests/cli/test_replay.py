"""`svcctl replay` on the command line: report files, one JSON document, exit codes 0/1/2,
``--topic`` optional with one cloud topic, ``--audit``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from svcctl.cli.main import main
from svcctl.core.bags.writer import BagItem, joint_state_message, pointcloud2_message, write_bag

REALBAGS = Path(__file__).resolve().parents[1] / "data" / "realbags"
NAMES = [f"panda_joint{i}" for i in range(1, 8)]
Q0 = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]
#: The body disc of a lone leg (laser-scanner's [legs], svcctl.core.perception.legs), as fitted.
BODY_R = 0.20 / math.cos(math.pi / 12)


def _pipeline(tmp: Path) -> Path:
    (tmp / "nobody.toml").write_text('name = "nobody"\nduration_s = 1.0\n')
    p = tmp / "pipe.toml"
    p.write_text(
        'name = "replay"\nsensor = "laser-scanner"\nscenario = "nobody.toml"\n'
        f"[trajectory]\nrepeat = 1\nq_init_rad = {Q0}\n"
        '[workspace]\nmode = "fixed"\ncenter_xy_m = [0.28, 0.0]\nradius_m = 0.56\n'
        # the clouds are the person's ring alone (no scan of the room): the whole scene
        "[perception]\nunobserved_region = false\n"
        # a rigid ring, no limbs (a replay's default C is ISO 13855's 0.85 m: real people)
        "[controller]\nlimb_reach_m = 0.0\n"
        "[report]\nplots = false\n"
    )
    return p


def _bag(path: Path, x0: float, planted_qd: float | None = None, seconds: float = 1.0) -> Path:
    """Clouds at 25 Hz (a ring of points at x0, frame panda_link0), joint states at 100 Hz."""
    a = np.linspace(0.0, 2 * math.pi, 40, endpoint=False)
    ring = np.stack([x0 + 0.15 * np.cos(a), 0.15 * np.sin(a), np.full_like(a, 0.3)], axis=1)
    items: list[BagItem] = []
    base = 20_000_000_000
    for j in range(round(seconds * 25)):
        s = base + j * 40_000_000
        msg = pointcloud2_message("ros1", ring, stamp_ns=s, frame_id="panda_link0")
        items.append(("/scan_points", "sensor_msgs/msg/PointCloud2", s + 40_000_000, msg))
    for k in range(round(seconds * 100)):
        s = base + 40_000_000 + k * 10_000_000
        qd = np.zeros(7)
        if planted_qd is not None and k == 50:
            qd[1] = planted_qd
        js = joint_state_message("ros1", stamp_ns=s, names=NAMES, position=Q0, velocity=qd)
        items.append(("/joint_states", "sensor_msgs/msg/JointState", s, js))
    items.sort(key=lambda it: it[2])
    write_bag(path, "ros1", items)
    return path


def test_replay_writes_the_report_and_prints_one_json_document(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pipe = _pipeline(tmp_path)
    bag = _bag(tmp_path / "far.bag", 3.0)
    out = tmp_path / "out"
    rc = main(["replay", str(bag), "--pipeline", str(pipe), "--out", str(out), "--json"])
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    # A person seen 2 m away the whole time: braking was never tested, so nothing is proven.
    assert rc == 1
    assert doc["summary"]["verdict"] == "inconclusive"
    assert "braking start distance" in doc["summary"]["verdict_reasons"][0]
    assert captured.err.startswith("Verdict: INCONCLUSIVE")
    assert doc["pipeline"]["scenario"] is None  # the bag is the scenario
    assert doc["replay"]["sensor"] == "laser-scanner"
    assert "base frame" in doc["replay"]["sensor_choice"]
    summary_md = (out / "summary.md").read_text()
    assert summary_md.startswith("# Verdict: INCONCLUSIVE")
    assert "Scenario" not in summary_md
    assert str(bag) in summary_md
    assert "/scan_points" in summary_md
    assert doc["replay"]["topic"] == "/scan_points"  # the only cloud topic
    assert doc["replay"]["clouds_used"] == 25
    assert doc["summary"]["min_separation_m"] is None  # no ground truth in a replay
    assert json.loads((out / "report.json").read_text()) == doc
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert "separation_true_m" in header


def test_audit_exits_1_with_the_planted_violation_and_0_without(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pipe = _pipeline(tmp_path)
    # a person 0.1 m + Z_d (0.15 m, the laser scanner's) from the circle (r 0.56 m): joint 2
    # at 2 rad/s. The scanner's leg pairing gives the ring (one leg-sized cluster) the body disc of
    # BODY_R around its centre: that is the footprint's radius.
    x0 = 0.28 + 0.56 + 0.15 + 0.1 + BODY_R
    bad = _bag(tmp_path / "bad.bag", x0, planted_qd=2.0)
    args = ["replay", "--audit", "--pipeline", str(pipe), "--joint-states-topic", "/joint_states"]
    rc = main([*args, str(bad), "--out", str(tmp_path / "a"), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 1
    # At 0.5 s the band and the roll-out; at 0.51 s the joint is back at 0 rad/s but still
    # decelerating at its limit (the last interval's mean, held at -qdd_max): the discrete robot
    # needs 3 periods to release that, and the aged separation there is 0 (25 Hz clouds).
    found = {(v["t_s"], v["joint"], v["kind"]) for v in doc["violations"]}
    assert found == {
        (0.5, "panda_joint2", "eq5_band"),
        (0.5, "panda_joint2", "braking_rollout"),
        (0.51, "panda_joint2", "braking_rollout"),
    }
    late = next(v for v in doc["violations"] if v["t_s"] == 0.51)
    assert (late["value"], late["limit"]) == (pytest.approx(0.003), 0.0)
    assert json.loads((tmp_path / "a" / "report.json").read_text()) == doc
    # a person 0.4 m + Z_d away (inside the 0.54 m braking start distance), joint 2 moving at
    # 0.05 rad/s, well inside its band: compliant
    ok = _bag(tmp_path / "ok.bag", 0.28 + 0.56 + 0.15 + BODY_R + 0.4, planted_qd=0.05)
    assert main([*args, str(ok), "--out", str(tmp_path / "b"), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)["summary"]
    assert (s["violations"], s["verdict"]) == (0, "compliant")
    # a robot at rest the whole recording tests nothing
    rest = _bag(tmp_path / "rest.bag", 0.28 + 0.56 + 0.15 + 0.25)
    assert main([*args, str(rest), "--out", str(tmp_path / "c"), "--json"]) == 1
    s = json.loads(capsys.readouterr().out)["summary"]
    assert (s["violations"], s["verdict"]) == (0, "inconclusive")
    assert any("never moved" in r for r in s["verdict_reasons"])


def test_a_replay_in_which_nobody_is_ever_detected_is_inconclusive(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pipe = _pipeline(tmp_path)
    bag = _bag(tmp_path / "empty.bag", 30.0)  # beyond the scanner's 9 m: no valid return
    out = tmp_path / "out"
    rc = main(["replay", str(bag), "--pipeline", str(pipe), "--out", str(out), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 1
    s = doc["summary"]
    assert (s["verdict"], s["violations"], s["replay_detections"]) == ("inconclusive", 0, 0)
    assert s["closest_approach_m"] is None
    assert "no person was ever detected" in s["verdict_reasons"][0]


def test_a_cloud_frame_of_another_sensor_picks_its_bundled_profile_and_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The default pipeline's sensor is the Kinect; the shipped laser recording's clouds are
    in frame 'laser': the laser-scanner profile (its t_acq, rate, range) is used, and named."""
    bag = Path(__file__).resolve().parents[2] / "recordings" / "paper-walk-in-laser.bag"
    out = tmp_path / "out"
    rc = main(["replay", str(bag), "--out", str(out), "--no-plots", "--json"])
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert rc in (0, 1)
    assert doc["replay"]["sensor"] == "laser-scanner"
    assert doc["pipeline"]["t_acq_s"] == 0.04
    assert doc["replay"]["sensor_choice"].startswith("laser-scanner (picked: its frame_id 'laser'")
    assert "sensor profile: laser-scanner (picked" in " ".join(captured.err.split())
    assert "laser-scanner" in (out / "summary.md").read_text()


def test_a_real_bag_replays_with_a_sensor_extrinsic_and_an_unplaced_frame_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pipe = _pipeline(tmp_path)
    sensor = tmp_path / "rope.toml"
    sensor.write_text(
        'name = "rope-kinect"\nkind = "depth_camera"\nsource = "test"\nrate_hz = 30.0\n'
        't_acq_s = 0.03\nframe_id = "kinect2_tripodA_rgb_optical_frame"\n'
        "[camera]\nwidth_px = 512\nheight_px = 424\nfov_horizontal_deg = 70.0\n"
        "fov_vertical_deg = 60.0\nrange_min_m = 0.05\nrange_max_m = 5.0\n"
        "[extrinsic]\nxyz_m = [2.0, 0.0, 0.5]\nquat_xyzw = [0.0, 0.0, 1.0, 0.0]\n"
    )
    bag = (REALBAGS / "cdcpd_rope_example_11_points.bag").resolve()
    rc = main(["replay", str(bag), "--pipeline", str(pipe), "--sensor", str(sensor),
               "--out", str(tmp_path / "o"), "--json"])  # fmt: skip
    doc = json.loads(capsys.readouterr().out)
    assert rc in (0, 1)
    assert doc["replay"]["clouds_used"] == 3
    assert doc["replay"]["frames"] == {"kinect2_tripodA_rgb_optical_frame": "sensor extrinsic"}
    # Without --sensor: the pipeline's laser scanner does not describe that frame, and no
    # bundled profile does: the replay asks for the recording's own sensor profile.
    rc = main(["replay", str(bag), "--pipeline", str(pipe), "--out", str(tmp_path / "p")])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "the clouds are in frame 'kinect2_tripodA_rgb_optical_frame'" in err[0]
    assert "with --sensor" in err[0]


def test_a_missing_topic_and_a_bag_without_clouds_exit_2_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pipe = _pipeline(tmp_path)
    bag = _bag(tmp_path / "b.bag", 3.0)
    assert main(["replay", str(bag), "--topic", "/nope", "--pipeline", str(pipe)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "no topic '/nope' (topics: /joint_states" in err[0]
    js = joint_state_message("ros1", stamp_ns=1, names=NAMES, position=Q0)
    only_js = tmp_path / "js.bag"
    write_bag(only_js, "ros1", [("/joint_states", "sensor_msgs/msg/JointState", 1, js)])
    assert main(["replay", str(only_js), "--pipeline", str(pipe)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "no PointCloud2 or LaserScan topic" in err[0]
    assert main(["replay", str(tmp_path / "missing.bag"), "--pipeline", str(pipe)]) == 2
    assert "no such file or directory" in capsys.readouterr().err
