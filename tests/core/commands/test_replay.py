"""`replay`: record-then-replay reproduces simulate; clock, frames, order, laziness; real bags.

What is compared in the round trip: per recorded cloud, the capture time and the separation
perception measured (record's pass over the run vs the replay's BagStream), and the series the
controller used (``separation_m``, aged at v_h) and the joint positions over the replay's
length. They agree because everything that enters them is the same: the seed (same noise
draws), the capture times (stamps on a clock exact to 1 ns), the cloud (float32 both ways for
a depth camera), and so the robot's motion and its configuration at each capture (the
self-filter). A scanner's points are float64 in simulate and float32 in the bag, hence 1e-6 m.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from support import cylinder_script

from svcctl.core.bags.messages import BagFormat
from svcctl.core.bags.reader import CloudFrame, open_bags
from svcctl.core.bags.tf import transform_matrix
from svcctl.core.bags.writer import (
    BagItem,
    FrameTransform,
    joint_state_message,
    laserscan_message,
    pointcloud2_message,
    tf_message,
    write_bag,
)
from svcctl.core.commands import replay as replay_mod
from svcctl.core.commands.record import RecordResult, record_script
from svcctl.core.commands.replay import (
    BagStream,
    CaptureClock,
    FramePlacer,
    cloud_span,
    decode_stride,
    perception_config,
    replay_bags,
)
from svcctl.core.config.pipeline import resolve_pipeline
from svcctl.core.errors import BagError, InputError
from svcctl.core.robot.body import RobotBody
from svcctl.core.robot.workspace import Circle
from svcctl.core.run import simulation
from svcctl.core.run.simulation import simulate, workspace_circle

REALBAGS = Path(__file__).resolve().parents[2] / "data" / "realbags"

SCRIPT = cylinder_script(
    "short-walk-in", 4.0, [(0.0, (2.4, 0.3)), (0.5, (2.4, 0.3)), (2.5, (0.85, 0.2))]
)


def small_kinect(kinect_toml: str) -> str:
    """The Kinect v2 profile at 128 x 106 px (same field of view): fast to render."""
    return (
        kinect_toml.replace('name = "kinect-v2"', 'name = "kinect-small"')
        .replace("width_px = 512", "width_px = 128")
        .replace("height_px = 424", "height_px = 106")
    )


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("inputs")
    (d / "walk.toml").write_text(SCRIPT)
    text = (resources.files("svcctl.profiles") / "kinect-v2.toml").read_text()
    (d / "kinect-small.toml").write_text(small_kinect(text))
    (d / "pipe.toml").write_text(
        'name = "short"\nsensor = "laser-scanner"\nscenario = "walk.toml"\ncell = "paper-cell"\n'
        "[trajectory]\nrepeat = 1\n[report]\nplots = false\n"
        # the recorded person is the rigid cylinder: C = 0, as in the simulate it must reproduce
        "[controller]\nlimb_reach_m = 0.0\n"
    )
    return d


@pytest.fixture(scope="module")
def kinect_recordings(inputs: Path) -> dict[str, tuple[Path, RecordResult]]:
    out: dict[str, tuple[Path, RecordResult]] = {}
    for fmt in ("ros1", "ros2-sqlite3", "ros2-mcap"):
        path = inputs / ("walk.bag" if fmt == "ros1" else f"walk-{fmt}")
        rec = record_script(
            inputs / "walk.toml", path, fmt, inputs / "kinect-small.toml",
            pipeline=inputs / "pipe.toml",
        )  # fmt: skip
        out[fmt] = (path, rec)
    return out


def _compare(rec: RecordResult, path: Path, inputs: Path, sensor: str | Path, tol: float) -> None:
    rep = replay_bags([path], pipeline=inputs / "pipe.toml", sensor=sensor)
    a, b = rec.captures, rep.stats.captures
    assert len(a) == len(b) > 50
    assert rep.stats.out_of_order == 0
    for x, y in zip(a, b, strict=True):
        assert y.captured_s == pytest.approx(x.captured_s, abs=1e-9)
        if math.isinf(x.separation_m):
            assert math.isinf(y.separation_m)
        else:
            assert y.separation_m == pytest.approx(x.separation_m, abs=tol)
    assert any(math.isfinite(x.separation_m) and x.separation_m < 1.0 for x in a)  # seen close
    n = min(rec.run.cycles, rep.run.cycles)
    assert n >= rec.run.cycles - 40  # the replay ends with the last cloud's arrival
    s_sim, s_rep = rec.run.columns["separation_m"][:n], rep.run.columns["separation_m"][:n]
    np.testing.assert_allclose(s_rep, s_sim, rtol=0, atol=tol)
    for i in range(1, 8):
        np.testing.assert_allclose(
            rep.run.columns[f"q_{i}"][:n], rec.run.columns[f"q_{i}"][:n], rtol=0, atol=1e-6
        )
    assert np.isnan(rep.run.columns["separation_true_m"]).all()
    assert rep.report["replay"]["frames"] == {"kinect2_ir_optical_frame": "tf"} or rep.report[
        "replay"
    ]["frames"] == {"laser": "tf"}


@pytest.mark.parametrize("fmt", ["ros1", "ros2-sqlite3", "ros2-mcap"])
def test_record_then_replay_reproduces_simulate_with_a_depth_camera(
    fmt: BagFormat, inputs: Path, kinect_recordings: dict[str, tuple[Path, RecordResult]]
) -> None:
    path, rec = kinect_recordings[fmt]
    _compare(rec, path, inputs, inputs / "kinect-small.toml", 1e-6)


def test_records_pass_is_simulate_itself(
    inputs: Path, kinect_recordings: dict[str, tuple[Path, RecordResult]]
) -> None:
    """The run a recording shows is exactly `simulate` of the same pipeline and script."""
    resolved = resolve_pipeline(inputs / "pipe.toml", {"sensor": str(inputs / "kinect-small.toml")})
    nominal = simulate(resolved, with_person=False, circle=Circle((0.0, 0.0), 0.0))
    run = simulate(resolved, circle=workspace_circle(resolved, nominal.q_samples))
    rec = kinect_recordings["ros1"][1]
    np.testing.assert_array_equal(run.columns["separation_m"], rec.run.columns["separation_m"])
    np.testing.assert_array_equal(run.columns["q_3"], rec.run.columns["q_3"])


def test_full_resolution_clouds_decoded_at_the_stride_give_what_full_decoding_gives(
    inputs: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A full-resolution recording (render_decimated = false): the replay decodes every 2nd
    row and column only, and measures exactly what perception measures on the full frame it
    decimates itself (record's pass), point counts included."""
    pipe = inputs / "pipe-full.toml"  # beside walk.toml, which it names
    pipe.write_text((inputs / "pipe.toml").read_text() + "[perception]\nrender_decimated = false\n")
    sensor = inputs / "kinect-small.toml"
    path = tmp_path / "full.bag"
    rec = record_script(inputs / "walk.toml", path, "ros1", sensor, pipeline=pipe)
    resolved = resolve_pipeline(pipe, {"sensor": str(sensor)})
    assert decode_stride(resolved)(106, 128) == 2
    with open_bags([path]) as bags:
        (f, *_) = bags.iter_clouds(None, stride=decode_stride(resolved))
        assert (f.points.shape, f.stride, f.n_recorded) == ((53, 64, 3), 2, 128 * 106)
    rep = replay_bags([path], pipeline=pipe, sensor=sensor)
    a, b = rec.captures, rep.stats.captures
    assert len(a) == len(b) > 50
    assert any(math.isfinite(x.separation_m) and x.separation_m < 1.0 for x in a)
    for x, y in zip(a, b, strict=True):
        assert y.captured_s == pytest.approx(x.captured_s, abs=1e-9)
        assert y.n_points == x.n_points == 128 * 106
        # 1e-6 m, the record -> replay tolerance: the two paths hand perception the
        # same points in differently strided arrays, and the ellipse fit's stopping test sees
        # the last bits of that (measured difference: 6e-9 m)
        assert y.separation_m == pytest.approx(x.separation_m, abs=1e-6, rel=0)
    # against the same replay decoding full frames (perception decimates): bit for bit
    monkeypatch.setattr(replay_mod, "decode_stride", lambda _r: lambda _h, _w: 1)
    whole = replay_bags([path], pipeline=pipe, sensor=sensor)
    assert [dataclasses.astuple(c) for c in whole.stats.captures] == [
        dataclasses.astuple(c) for c in b
    ]
    np.testing.assert_array_equal(whole.run.columns["q_4"], rep.run.columns["q_4"])


def test_record_then_replay_reproduces_simulate_with_a_laser_scanner(
    inputs: Path, tmp_path: Path
) -> None:
    path = tmp_path / "laser.bag"
    rec = record_script(inputs / "walk.toml", path, "ros1", pipeline=inputs / "pipe.toml")
    _compare(rec, path, inputs, "laser-scanner", 1e-6)


# --- streams built from hand-made bags ---------------------------------------------------


def _cloud(x0: float) -> np.ndarray:
    a = np.linspace(0.0, 2 * math.pi, 40, endpoint=False)
    return np.stack([x0 + 0.15 * np.cos(a), 0.15 * np.sin(a), np.full_like(a, 0.3)], axis=1)


def _clouds_bag(
    path: Path,
    stamps_s: list[float],
    frame: str = "panda_link0",
    tf: list[BagItem] | None = None,
    bag_times_s: list[float] | None = None,
) -> Path:
    items: list[BagItem] = list(tf or [])
    for k, s in enumerate(stamps_s):
        msg = pointcloud2_message("ros1", _cloud(2.0), stamp_ns=round(s * 1e9), frame_id=frame)
        bt = bag_times_s[k] if bag_times_s is not None else 10.0 + 0.01 * k
        items.append(("/points", "sensor_msgs/msg/PointCloud2", round(bt * 1e9), msg))
    write_bag(path, "ros1", items)
    return path


def test_out_of_order_clouds_are_skipped_counted_and_reported(inputs: Path, tmp_path: Path) -> None:
    stamps = [5.0, 5.04, 5.08, 5.06, 5.12, 5.16, 5.1, 5.2]
    bag = _clouds_bag(tmp_path / "ooo.bag", stamps)
    out = replay_bags([bag], pipeline=inputs / "pipe.toml")
    assert out.stats.out_of_order == 2
    assert out.stats.used == 6
    assert out.report["summary"]["out_of_order_skipped"] == 2
    kinds = [e for e in out.report["events"] if e["kind"] == "message_out_of_order"]
    assert [e["captured_s"] for e in kinds] == [pytest.approx(0.02), pytest.approx(0.06)]
    assert out.report["replay"]["span_s"] == pytest.approx(0.2)
    assert out.run.cycles == 201


def test_the_span_is_the_longer_of_the_stamp_and_the_bag_clock(
    inputs: Path, tmp_path: Path
) -> None:
    """From the index and the topic's last clouds, not a pass over every header: the stamps'
    last capture, or the receive-time span when that is longer (jittering latency)."""
    stamps = [5.0 + 0.04 * k for k in range(30)]
    same = _clouds_bag(tmp_path / "same.bag", stamps, bag_times_s=[s + 0.03 for s in stamps])
    late = [s + 0.03 for s in stamps[:-1]] + [stamps[-1] + 0.53]  # the last one 0.5 s late
    jitter = _clouds_bag(tmp_path / "late.bag", stamps, bag_times_s=late)
    with open_bags([same]) as bags:
        span, first = cloud_span(bags, None)
    assert (span.count, span.origin_s, span.span_s) == (30, 5.0, pytest.approx(1.16))
    assert first.stamp_s == 5.0
    with open_bags([jitter]) as bags:
        span, _ = cloud_span(bags, None)
    assert span.span_s == pytest.approx(1.66)
    out = replay_bags([jitter], pipeline=inputs / "pipe.toml")
    assert out.stats.used == 30  # every cloud reached; the run only ends later
    assert out.run.cycles == 1661


def test_zero_stamps_fall_back_to_bag_time(inputs: Path, tmp_path: Path) -> None:
    bag = _clouds_bag(tmp_path / "zero.bag", [0.0] * 5, bag_times_s=[3.0, 3.1, 3.2, 3.3, 3.4])
    out = replay_bags([bag], pipeline=inputs / "pipe.toml")
    caps = [c.captured_s for c in out.stats.captures]
    assert caps == pytest.approx([-0.04, 0.06, 0.16, 0.26, 0.36])
    assert out.stats.zero_stamps == 5


def test_tf_places_a_slashed_frame_and_an_unknown_frame_lists_the_known_ones(
    inputs: Path, tmp_path: Path
) -> None:
    T = transform_matrix([1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])
    tf = [
        (
            "/tf_static",
            "tf2_msgs/msg/TFMessage",
            9_000_000_000,
            tf_message("ros1", [FrameTransform("/panda_link0", "/cam", T)], stamp_ns=9_000_000_000),
        )
    ]
    bag = _clouds_bag(tmp_path / "tf.bag", [5.0, 5.04], frame="/cam", tf=tf)
    # the clouds hold the person's ring alone (no floor, no robot): taken as the whole scene
    out = replay_bags(
        [bag], pipeline=inputs / "pipe.toml",
        sensor="laser-scanner", overrides={"perception": {"unobserved_region": False}},
    )  # fmt: skip
    assert out.report["replay"]["frames"] == {"cam": "tf"}  # leading slash: the same frame
    # the person ring at x = 2 in /cam is at x = 3 in the base frame; the scanner's leg
    # pairing adds the body disc (0.2 m, circumscribed by a 12-gon) around it, and the
    # min-area ellipse of disc and body depth (0.35 m beyond, along the rays) reaches about
    # 0.04 m nearer than the disc: a tf error would move it by a metre
    body_r = 0.2 / math.cos(math.pi / 12)
    sep = out.stats.captures[0].separation_m
    assert 3.0 - body_r - 0.74 - 0.15 - 0.06 < sep < 3.0 - body_r - 0.74 - 0.15 + 0.01
    bad = _clouds_bag(tmp_path / "bad.bag", [5.0], frame="nowhere", tf=tf)
    with pytest.raises(
        BagError,
        match=r"cloud frame 'nowhere' cannot be placed in the robot base frame 'panda_link0'.*"
        r"known frames: 'cam', 'laser', 'panda_link0'",
    ):
        replay_bags([bad], pipeline=inputs / "pipe.toml", sensor="laser-scanner")


def test_laserscan_messages_replay(inputs: Path, tmp_path: Path) -> None:
    ranges = np.full(181, np.inf)
    ranges[80:100] = 1.5
    items: list[BagItem] = []
    for k in range(5):
        stamp = 4_000_000_000 + k * 40_000_000
        msg = laserscan_message(
            "ros1", ranges, stamp_ns=stamp, frame_id="laser", angle_min=-math.pi / 2,
            angle_increment=math.pi / 180, range_min=0.05, range_max=9.0,
        )  # fmt: skip
        items.append(("/scan", "sensor_msgs/msg/LaserScan", stamp, msg))
    bag = tmp_path / "scan.bag"
    write_bag(bag, "ros1", items)
    out = replay_bags([bag], pipeline=inputs / "pipe.toml")  # laser-scanner: its extrinsic
    assert out.stats.used == 5
    assert all(math.isfinite(c.separation_m) for c in out.stats.captures)
    assert out.report["replay"]["frames"] == {"laser": "sensor extrinsic"}


def test_the_stream_reads_clouds_only_when_their_capture_time_comes(
    inputs: Path, tmp_path: Path
) -> None:
    bag = _clouds_bag(tmp_path / "lazy.bag", [5.0 + 0.04 * k for k in range(20)])
    resolved = resolve_pipeline(inputs / "pipe.toml")
    read = []
    with open_bags([bag]) as bags:

        def counted() -> Iterator[CloudFrame]:
            for f in bags.iter_clouds("/points"):
                read.append(f.stamp_s)
                yield f

        stream = BagStream(
            counted(),
            placer=FramePlacer(bags.tf_tree(), resolved.robot, resolved.sensor, "b", "/points"),
            resolved=resolved,
            circle=Circle((0.28, 0.0), 0.56),
            body=RobotBody(resolved.robot),
            z_d_m=0.0,
            t_acq_s=0.04,
            clock=CaptureClock(5.0, 0.04),
        )
        q = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])
        assert len(stream.due(0.0, q)) == 2  # captured at -0.04 and 0.0
        assert len(read) == 3  # one cloud of look-ahead, no more
        assert len(stream.due(0.1, q)) == 2
        assert len(read) == 5


@pytest.mark.parametrize("which", ["kinect-ros1", "kinect-mcap", "out-of-order"])
def test_a_replays_compiled_periods_are_its_loop_bit_for_bit(
    which: str,
    inputs: Path,
    tmp_path: Path,
    kinect_recordings: dict[str, tuple[Path, RecordResult]],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """BagStream.next_due_s lets the loop run the periods between clouds compiled
    (CompiledPeriods); asking ``should_stop`` every period keeps the whole replay in the
    Python loop, the reference: the same run, stream and report, bit for bit."""
    if which == "out-of-order":
        bag = _clouds_bag(tmp_path / "ooo.bag", [5.0, 5.04, 5.08, 5.06, 5.12, 5.16, 5.1, 5.2])
        kw: dict[str, Any] = {"pipeline": inputs / "pipe.toml"}
    else:
        bag = kinect_recordings["ros1" if which == "kinect-ros1" else "ros2-mcap"][0]
        kw = {"pipeline": inputs / "pipe.toml", "sensor": inputs / "kinect-small.toml"}
    calls = []
    run_compiled = simulation.CompiledPeriods.run

    def counted(self: simulation.CompiledPeriods, *args: Any) -> tuple[int, int, float, int]:
        if not self.scheduled:  # the replay's loop (the nominal reference has a schedule)
            calls.append(args[0])
        return run_compiled(self, *args)

    monkeypatch.setattr(simulation.CompiledPeriods, "run", counted)
    fast = replay_bags([bag], **kw)
    n_calls = len(calls)
    assert n_calls > 0  # the compiled path was taken
    ref = replay_bags([bag], should_stop=lambda: False, **kw)
    assert len(calls) == n_calls  # the reference took none
    a, b = fast.run, ref.run
    assert a.columns.keys() == b.columns.keys()
    for name in b.columns:
        assert a.columns[name].tobytes() == b.columns[name].tobytes(), name
    assert [e.as_dict() for e in a.events] == [e.as_dict() for e in b.events]
    assert a.measurements.tobytes() == b.measurements.tobytes()
    assert a.q_samples.tobytes() == b.q_samples.tobytes()
    assert fast.stats == ref.stats
    assert fast.report == ref.report
    if which == "out-of-order":
        assert fast.stats.out_of_order == 2
    else:
        assert {"braking_began", "stopped"} <= {e.kind for e in b.events}  # QP periods too


def test_a_bag_without_clouds_and_a_missing_topic_are_input_errors(
    inputs: Path, tmp_path: Path
) -> None:
    js = joint_state_message("ros1", stamp_ns=1, names=["a"], position=[0.0])
    bag = tmp_path / "js.bag"
    write_bag(bag, "ros1", [("/joint_states", "sensor_msgs/msg/JointState", 1, js)])
    with pytest.raises(
        BagError, match=r"no PointCloud2 or LaserScan topic \(topics: /joint_states"
    ):
        replay_bags([bag], pipeline=inputs / "pipe.toml")
    clouds = _clouds_bag(tmp_path / "c.bag", [5.0])
    with pytest.raises(BagError, match=r"no topic '/nope' \(topics: /points"):
        replay_bags([clouds], "/nope", pipeline=inputs / "pipe.toml")


def test_an_ideal_sensor_cannot_replay(inputs: Path) -> None:
    resolved = resolve_pipeline(inputs / "pipe.toml", {"sensor": "ideal"})
    with pytest.raises(InputError, match="a replay needs a depth_camera or laser_scanner"):
        perception_config(resolved)


# --- real bags ----------------------------------------------------------------------------


def _obstacle_sensor(tmp: Path, frame: str) -> Path:
    """A depth-camera profile naming the bag's frame, 2 m in front of the robot, looking back."""
    p = tmp / f"sensor-{frame.strip('/').replace('/', '_') or 'none'}.toml"
    p.write_text(
        f'name = "obstacle"\nkind = "depth_camera"\nsource = "test"\nrate_hz = 30.0\n'
        f't_acq_s = 0.03\nframe_id = "{frame}"\nposition_uncertainty_m = 0.0\n'
        "[camera]\nwidth_px = 512\nheight_px = 424\nfov_horizontal_deg = 70.0\n"
        "fov_vertical_deg = 60.0\nrange_min_m = 0.05\nrange_max_m = 100.0\n"
        '[extrinsic]\nparent_frame = "panda_link0"\nxyz_m = [2.0, 0.0, 0.5]\n'
        "quat_xyzw = [0.0, 0.0, 1.0, 0.0]\n"
    )
    return p


@pytest.mark.parametrize(
    ("bag", "frame", "count", "seen"),
    [
        ("cdcpd_rope_example_10_points.bag", "kinect2_tripodA_rgb_optical_frame", 7, True),
        ("converted/embag_luminar_ros2_sqlite3_zstd", "luminar_lidar", 5, False),
        ("converted/embag_luminar_ros2_mcap", "luminar_lidar", 5, False),
        ("jsk_pcl_ros_watercan.bag", "/ground", 1, True),
    ],
)
def test_real_bags_replay_with_a_sensor_extrinsic(
    bag: str, frame: str, count: int, seen: bool, inputs: Path, tmp_path: Path
) -> None:
    """Each cloud is "the obstacle" (clusters of >= 3 points: the rope has 10 or 11)."""
    path = (REALBAGS / bag).resolve()
    sensor = _obstacle_sensor(tmp_path, frame.lstrip("/"))
    out = replay_bags(
        [path], pipeline=inputs / "pipe.toml", sensor=sensor,
        overrides={"perception": {"min_cluster_points": 3}},
    )  # fmt: skip
    assert out.stats.used == count
    assert out.run.complete
    assert set(out.report["replay"]["frames"].values()) == {"sensor extrinsic"}
    measured = out.report["summary"]["min_measured_separation_m"]
    assert measured is not None
    assert 0.0 <= measured < 5.0
    if not seen:  # the lidar's scene lies beyond the crop box: nobody, but the floor near the
        # robot was not observed (issue 13), so the separation is that of the unobserved floor
        rerun = replay_bags(
            [path], pipeline=inputs / "pipe.toml", sensor=sensor,
            overrides={"perception": {"min_cluster_points": 3, "unobserved_region": False}},
        )  # fmt: skip
        assert rerun.report["summary"]["min_measured_separation_m"] is None
        # no person ever detected: nothing was tested, whatever the violations
        s = out.report["summary"]
        # a recording slower than its profile is a broken assumption (issue 22), which the
        # verdict puts before "nothing was tested"
        slow = [a for a in s["assumption_violations"] if "slower than" in a]
        expected = "assumptions_broken" if slow else "inconclusive"
        assert (s["verdict"], s["replay_detections"]) == (expected, 0)
        assert len(slow) <= 1


def test_a_real_bags_frame_without_a_placement_names_the_known_frames(
    inputs: Path, tmp_path: Path
) -> None:
    path = (REALBAGS / "pointcloudset_ouster_os1_points.bag").resolve()
    with pytest.raises(BagError, match=r"cloud frame 'os1_lidar' cannot be placed.*known frames: "):
        replay_bags([path], pipeline=inputs / "pipe.toml", sensor="laser-scanner")
    # Without --sensor the frame first says it is not the pipeline's laser scanner.
    with pytest.raises(BagError, match=r"clouds are in frame 'os1_lidar'.*with --sensor"):
        replay_bags([path], pipeline=inputs / "pipe.toml")


def test_bags_days_apart_are_refused_in_one_line(inputs: Path, tmp_path: Path) -> None:
    """Two sessions merged into one bag (recorded six days apart) would be a 137 h replay."""
    path = (REALBAGS / "converted/cdcpd_merged_ros2_sqlite3").resolve()
    sensor = _obstacle_sensor(tmp_path, "kinect2_tripodA_rgb_optical_frame")
    with pytest.raises(BagError, match=r"the clouds span 494879.3 s, longer than the 3600 s"):
        replay_bags([path], pipeline=inputs / "pipe.toml", sensor=sensor)


def test_a_replay_takes_iso_13855_reach_for_recorded_people_unless_the_pipeline_sets_it(
    inputs: Path, tmp_path: Path
) -> None:
    """Recorded people are real, with arms: the scenario's rigid cylinder does not decide C."""
    bag = _clouds_bag(tmp_path / "c.bag", [5.0, 5.04])
    pipe = inputs / "nolimbs.toml"  # beside walk.toml, which it names
    pipe.write_text((inputs / "pipe.toml").read_text().replace("limb_reach_m = 0.0", ""))
    kw: dict[str, Any] = {"sensor": "laser-scanner"}
    default = replay_bags([bag], pipeline=pipe, **kw).report["pipeline"]
    assert default["limb_reach_m"] == 0.85
    assert "a recording's people have limbs" in default["limb_reach_source"]
    rigid = replay_bags([bag], pipeline=inputs / "pipe.toml", **kw).report["pipeline"]
    assert (rigid["limb_reach_m"], rigid["limb_reach_source"]) == (0.0, "controller.limb_reach_m")


def test_without_recorded_joint_states_the_replay_filters_its_own_robot(
    inputs: Path, tmp_path: Path
) -> None:
    bag = _clouds_bag(tmp_path / "c.bag", [5.0, 5.04])
    out = replay_bags([bag], pipeline=inputs / "pipe.toml", sensor="laser-scanner")
    assert out.report["replay"]["self_filter"] == (
        "the replay's simulated robot (none: no JointState topic)"
    )


def test_a_walk_in_at_v_h_past_the_laser_scanner_replays_compliant(tmp_path: Path) -> None:
    """Sensor noise and shadows (issue 14): a person walks in at v_h on the line through the
    circle's centre, 0.25 m beside the laser scanner. As they pass in front of it their shadow
    covers the floor up to the circle (the frame's separation falls from 0.62 m to 0 in 80 ms),
    which is no person seen closing in: the bounds keep shrinking at v_h. The simulation is
    compliant, and so is the replay of its recording, judged against the measured separation.
    Measured before the shadow stopped counting as a contradiction: 23 braking fallbacks in
    the simulation, 61 violation periods in the replay."""
    script = cylinder_script(
        "vh-past-the-scanner",
        8.0,
        [(0.0, (3.5, 0.0)), (1.0, (3.5, 0.0)), (2.625, (0.9, 0.0)), (5.0, (0.9, 0.0)),
         (7.0, (3.5, 0.0))],
    )  # fmt: skip
    (tmp_path / "walk.toml").write_text(script)
    (tmp_path / "pipe.toml").write_text(
        'name = "vh"\nsensor = "laser-scanner"\nscenario = "walk.toml"\ncell = "paper-cell"\n'
        "[trajectory]\nrepeat = 2\n[report]\nplots = false\n[controller]\nlimb_reach_m = 0.0\n"
    )
    bag = tmp_path / "walk.bag"
    rec = record_script(tmp_path / "walk.toml", bag, "ros1", pipeline=tmp_path / "pipe.toml")
    assert rec.run.monitor.violations == 0
    assert rec.run.fallbacks == 0
    rep = replay_bags([bag], pipeline=tmp_path / "pipe.toml")
    shadow = [c for c in rep.stats.captures if not c.from_person and c.separation_m == 0.0]
    assert shadow  # the shadow did reach the circle
    assert any(c.from_person and c.separation_m < 0.3 for c in rep.stats.captures)
    assert rep.report["summary"]["verdict"] == "compliant"
    assert rep.run.monitor.violations == 0
    assert rep.run.fallbacks == 0
    assert "measurements_contradicted" not in [e.kind for e in rep.run.events]
