"""--mcap: the run as an MCAP file Foxglove opens; read back with mcap + mcap-ros2-support
(an independent CDR decoder) to check channels, schemas and contents."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

import svcctl
from svcctl.cli.main import main
from svcctl.core.config.scenario import load_approach_script
from svcctl.core.report.mcap import CHANNELS, MAX_CLOUD_POINTS, PERCEPTION_CHANNELS, SIGNALS
from svcctl.core.sensing.human import UrdfHuman
from svcctl.core.sensing.synthetic import make_people

REPO = Path(__file__).resolve().parents[3]
LINKS = [f"panda_link{i}" for i in range(1, 9)] + [
    "panda_hand", "panda_leftfinger", "panda_rightfinger", "panda_hand_tcp",
]  # fmt: skip


def read_back(path: Path) -> tuple[dict[str, tuple[str, int]], dict[str, list[Any]]]:
    """{topic: (schema name, message count)} and every decoded message per topic."""
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        assert reader.get_header().profile == "ros2"
        stats = summary.statistics
        assert stats is not None
        channels = {
            c.topic: (summary.schemas[c.schema_id].name, stats.channel_message_counts[c.id])
            for c in summary.channels.values()
        }
        for c in summary.channels.values():
            assert c.message_encoding == "cdr"
            assert summary.schemas[c.schema_id].encoding == "ros2msg"
        decoded: dict[str, list[Any]] = {}
        for _, channel, _, msg in reader.iter_decoded_messages():
            decoded.setdefault(channel.topic, []).append(msg)
    return channels, decoded


def test_simulate_mcap_channels_schemas_and_contents(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], short_script: str
) -> None:
    path = tmp_path / "run.mcap"
    rc = main(
        ["simulate", "--sensor", "ideal", "--scenario", short_script, "--no-plots",
         "--set", "trajectory.repeat=1", "--out", str(tmp_path / "r"), "--mcap", str(path),
         "--json"]
    )  # fmt: skip
    report = json.loads(capsys.readouterr().out)
    assert rc in (0, 1)
    channels, msgs = read_back(path)
    expected = {
        t: ty.replace("/msg/", "/") for t, ty in CHANNELS.items() if t not in PERCEPTION_CHANNELS
    }  # the ideal sensor renders no frames
    expected.update({f"/svcctl/signals/{s}": "std_msgs/Float64" for s in SIGNALS})
    assert {t: s for t, (s, _) in channels.items()} == expected
    n = report["summary"]["cycles"] // 10  # 100 Hz of 1 kHz
    assert channels["/robot_description"][1] == 1
    for topic in ("/tf", "/joint_states", "/svcctl/markers", "/svcctl/signals/t_col_s"):
        assert channels[topic][1] == n
    urdf = msgs["/robot_description"][0].data
    assert "<robot" in urdf
    assert "package://" not in urdf
    mesh = urdf.split('filename="file://', 1)[1].split('"', 1)[0]
    assert Path(mesh).is_file()
    tf = msgs["/tf"][0]
    assert {t.header.frame_id for t in tf.transforms} == {"panda_link0"}
    assert [t.child_frame_id for t in tf.transforms] == LINKS
    js = msgs["/joint_states"][5]
    assert list(js.name) == [f"panda_joint{i}" for i in range(1, 8)]
    assert len(js.position) == len(js.velocity) == 7
    markers = msgs["/svcctl/markers"][0].markers
    assert [m.ns for m in markers] == ["workspace", "person", "footprint_ellipse"]
    assert markers[0].scale.x == pytest.approx(2 * report["workspace"]["radius_m"])
    assert (markers[1].pose.position.x, markers[1].pose.position.y) == pytest.approx((1.2, 0.3))
    # The signals are the timeseries, sampled every 10th period.
    csv = np.genfromtxt(tmp_path / "r" / "timeseries.csv", delimiter=",", names=True)
    sep = np.array([m.data for m in msgs["/svcctl/signals/separation_m"]])
    np.testing.assert_allclose(sep, csv["separation_m"][::10], rtol=1e-8, equal_nan=True)


def test_a_depth_camera_run_has_its_clouds_and_fitted_ellipses(
    tmp_path: Path, short_script: str
) -> None:
    path = tmp_path / "kinect.mcap"
    run = svcctl.simulate(
        sensor="kinect-v2", scenario=short_script, set={"trajectory.repeat": 1}, mcap=path
    )
    channels, msgs = read_back(path)
    assert channels["/svcctl/person_points"][0] == "sensor_msgs/PointCloud2"
    assert channels["/svcctl/ellipses"][0] == "visualization_msgs/MarkerArray"
    # One of each per capture: at j / 30 Hz - t_acq for every j up to the end of the run.
    period, t_acq = 1 / 30, 0.03
    end = run.summary["cycles"] * 0.001
    captures = sum(1 for j in range(1000) if j * period - t_acq <= end - 0.001 + 1e-12)
    assert channels["/svcctl/person_points"][1] == captures
    assert channels["/svcctl/ellipses"][1] == captures
    seen = 0
    for markers, cloud in zip(msgs["/svcctl/ellipses"], msgs["/svcctl/person_points"], strict=True):
        assert markers.markers[0].action == 3  # DELETEALL: no ellipse outlives its frame
        assert cloud.header.frame_id == "panda_link0"
        assert cloud.width * cloud.height <= MAX_CLOUD_POINTS
        people = markers.markers[1:]
        if people:
            seen += 1
            p = people[0].pose.position
            # The person walks from (1.2, 0.3) to (0.9, 0.3); the camera sees its near side.
            assert 0.7 < p.x < 1.4
            assert 0.0 < p.y < 0.6
            assert 0.1 < people[0].scale.y <= people[0].scale.x < 1.0
    assert seen >= captures - 2


def test_replay_mcap_has_the_measured_clouds_and_ellipses_but_no_person_truth(
    tmp_path: Path,
) -> None:
    path = tmp_path / "replay.mcap"
    bag = REPO / "recordings" / "paper-walk-in-laser.bag"
    run = svcctl.replay(bag, sensor="laser-scanner", set={"trajectory.repeat": 1}, mcap=path)
    channels, msgs = read_back(path)
    assert channels["/tf"][1] > 0
    assert {m.ns for m in msgs["/svcctl/markers"][0].markers} == {"workspace"}
    # One cloud and one ellipse array per cloud the replay measured, in the base frame.
    used = run.report["replay"]["clouds_used"]
    assert used > 10
    assert channels["/svcctl/person_points"] == ("sensor_msgs/PointCloud2", used)
    assert channels["/svcctl/ellipses"] == ("visualization_msgs/MarkerArray", used)
    stamps = [
        c.header.stamp.sec + c.header.stamp.nanosec * 1e-9 for c in msgs["/svcctl/person_points"]
    ]
    assert stamps == sorted(stamps)
    people = [m.markers[1:] for m in msgs["/svcctl/ellipses"]]
    assert all(m.markers[0].action == 3 for m in msgs["/svcctl/ellipses"])
    seen = [p for p in people if p]
    assert len(seen) >= used // 2  # the recorded person walks in front of the scanner
    # Each frame's ellipses are the people that measurement reported, when it was delivered
    # (capture + t_acq): the timeseries' ``people`` column.
    t, n_people = run.timeseries["t_s"], run.timeseries["people"]
    t_acq = run.report["pipeline"]["t_acq_s"]
    for stamp, markers in zip(stamps, msgs["/svcctl/ellipses"], strict=True):
        k = int(np.searchsorted(t, stamp + t_acq - 1e-9))
        assert n_people[k] == len(markers.markers) - 1
    for cloud in msgs["/svcctl/person_points"]:
        assert cloud.header.frame_id == "panda_link0"
        assert cloud.width * cloud.height <= MAX_CLOUD_POINTS


def test_mcap_rate_sets_the_sampling_and_is_checked_before_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], short_script: str
) -> None:
    path = tmp_path / "full.mcap"
    run = svcctl.simulate(
        sensor="ideal", scenario=short_script, set={"trajectory.repeat": 1}, mcap=path,
        mcap_rate_hz=1000.0,
    )  # fmt: skip
    channels, _ = read_back(path)
    assert channels["/tf"][1] == channels["/joint_states"][1] == run.summary["cycles"]
    too_fast = tmp_path / "fast.mcap"
    rc = main(
        ["simulate", "--sensor", "ideal", "--scenario", short_script, "--no-plots",
         "--out", str(tmp_path / "r"), "--mcap", str(too_fast), "--mcap-rate", "2000"]
    )  # fmt: skip
    assert rc == 2
    err = capsys.readouterr().err
    assert "--mcap-rate: 2000 Hz is above the controller's rate (1000 Hz)" in err
    assert not too_fast.exists()
    assert not (tmp_path / "r").exists()


def test_replay_audit_refuses_mcap(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = REPO / "recordings" / "paper-walk-in-laser.bag"
    rc = main(["replay", str(bag), "--audit", "--mcap", str(tmp_path / "a.mcap"),
               "--out", str(tmp_path / "a")])  # fmt: skip
    assert rc == 2
    assert "--mcap: --audit writes no MCAP" in capsys.readouterr().err
    assert not (tmp_path / "a").exists()


def test_a_missing_folder_is_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], short_script: str
) -> None:
    target = tmp_path / "nope" / "run.mcap"
    rc = main(
        ["simulate", "--sensor", "ideal", "--scenario", short_script, "--no-plots",
         "--out", str(tmp_path / "r"), "--mcap", str(target)]
    )  # fmt: skip
    assert rc == 2
    err = capsys.readouterr().err
    assert f"error: {target}: --mcap: folder {target.parent} does not exist" in err


def test_every_person_is_drawn_and_a_urdf_human_by_its_capsules(tmp_path: Path) -> None:
    script = tmp_path / "two.toml"
    script.write_text(
        'name = "two"\nduration_s = 0.3\n'
        '[human]\nmodel = "urdf"\n'
        "[[human.waypoints]]\nt = 0.0\nxy = [1.5, 0.4]\n"
        "[[human.waypoints]]\nt = 0.3\nxy = [1.3, 0.4]\n"
        '[[humans]]\nmodel = "cylinder"\n'
        "[[humans.waypoints]]\nt = 0.0\nxy = [0.2, -1.6]\n"
    )
    path = tmp_path / "two.mcap"
    svcctl.simulate(sensor="ideal", scenario=str(script), set={"trajectory.repeat": 1}, mcap=path)
    _, msgs = read_back(path)
    people = make_people(load_approach_script(script).people)
    assert isinstance(people[0], UrdfHuman)
    first = msgs["/svcctl/markers"][0].markers
    caps = people[0].capsules(0.0)
    body = [m for m in first if m.ns == "person"]
    assert len(body) == len(caps) + 1  # every capsule of person 1, the cylinder of person 2
    assert [m.id for m in first if m.ns == "footprint_ellipse"] == [1, 2]
    for m, a, b, r in zip(body, caps.a, caps.b, caps.radius, strict=False):
        # A cylinder along the capsule: centred on it, its length the capsule's.
        p, q = m.pose.position, m.pose.orientation
        np.testing.assert_allclose([p.x, p.y, p.z], (a + b) / 2, atol=1e-9)
        assert m.scale.x == pytest.approx(2 * r)
        assert m.scale.z == pytest.approx(np.linalg.norm(b - a) + 2 * r)
        # Its axis (the quaternion's image of z) points along b - a.
        z = np.array([2 * (q.x * q.z + q.w * q.y), 2 * (q.y * q.z - q.w * q.x),
                      1 - 2 * (q.x**2 + q.y**2)])  # fmt: skip
        if np.linalg.norm(b - a) > 1e-6:
            np.testing.assert_allclose(abs(z @ (b - a)) / np.linalg.norm(b - a), 1.0, atol=1e-9)
    cyl = body[-1].pose.position
    assert (cyl.x, cyl.y) == pytest.approx((0.2, -1.6))
