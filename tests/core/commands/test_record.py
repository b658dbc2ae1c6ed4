"""`record`: what the bag holds (topics, frames, stamps, extrinsic, person, joint states), and
that it is written atomically, never over an existing bag without force."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from support import cylinder_script

from svcctl.core.bags.reader import open_bags
from svcctl.core.commands.record import CLOCK_OFFSET_S, RecordingInterrupted, record_script
from svcctl.core.config.pipeline import resolve_pipeline
from svcctl.core.config.scenario import human_xy
from svcctl.core.errors import BagError, InputError
from svcctl.core.sensing.laser_scanner import LaserScanner

SCRIPT = cylinder_script("walk", 1.0, [(0.0, (2.0, 0.3)), (1.0, (1.5, 0.3))])


@pytest.fixture
def inputs(tmp_path: Path) -> Path:
    (tmp_path / "walk.toml").write_text(SCRIPT)
    (tmp_path / "pipe.toml").write_text(
        'name = "rec"\nsensor = "laser-scanner"\nscenario = "walk.toml"\n[trajectory]\nrepeat = 1\n'
    )
    return tmp_path


def test_the_bag_holds_clouds_tf_person_and_joint_states(inputs: Path) -> None:
    bag = inputs / "walk.bag"
    rec = record_script(
        inputs / "walk.toml", bag, "ros1", with_robot=True, pipeline=inputs / "pipe.toml",
        joint_state_rate_hz=50.0,
    )  # fmt: skip
    sensor = resolve_pipeline(inputs / "pipe.toml").sensor
    assert sensor.extrinsic is not None
    # laser: 25 Hz, t_acq 0.04 s, first capture t_acq before t = 0: -0.04, 0.0, ..., 0.96
    assert rec.bag.topics == {
        "/tf_static": 1,
        "/laser-scanner/points": 26,
        "/person/pose": 26,
        "/joint_states": 50,
    }
    with open_bags([bag]) as bags:
        clouds = list(bags.iter_clouds())
        assert {c.frame_id for c in clouds} == {"laser"}  # the SENSOR frame
        stamps = np.array([c.stamp_s for c in clouds]) - CLOCK_OFFSET_S
        np.testing.assert_allclose(stamps, -0.04 + 0.04 * np.arange(26), atol=1e-9)
        np.testing.assert_allclose(
            np.array([c.bag_time_s for c in clouds]) - CLOCK_OFFSET_S, stamps + 0.04, atol=1e-9
        )
        assert all(c.points.ndim == 2 and np.all(c.points[:, 2] == 0.0) for c in clouds)
        T = bags.tf_tree().lookup("panda_link0", "laser")
        np.testing.assert_allclose(T, sensor.extrinsic.matrix(), atol=1e-9)
        poses = list(bags.messages(["/person/pose"]))
        script = resolve_pipeline(inputs / "pipe.toml").scenario
        assert script.human is not None
        for m in poses:
            t = m.msg.header.stamp.sec + m.msg.header.stamp.nanosec * 1e-9 - CLOCK_OFFSET_S
            xy = human_xy(script.human, max(t, 0.0))
            assert (m.msg.pose.position.x, m.msg.pose.position.y) == pytest.approx(tuple(xy))
            assert m.msg.header.frame_id == "panda_link0"
        js = list(bags.iter_joint_states())
        assert js[0].names == tuple(f"panda_joint{i}" for i in range(1, 8))
        k = 10  # t = 0.2 s
        assert js[k].stamp_s - CLOCK_OFFSET_S == pytest.approx(0.2)
        np.testing.assert_array_equal(
            js[k].position, [rec.run.columns[f"q_{i}"][200] for i in range(1, 8)]
        )
        np.testing.assert_array_equal(
            js[k].velocity, [rec.run.columns[f"qd_{i}"][200] for i in range(1, 8)]
        )
    assert [c.captured_s for c in rec.captures] == pytest.approx(list(stamps), abs=1e-9)
    assert all(math.isfinite(c.separation_m) for c in rec.captures)  # the person is in view


def test_start_and_decimation_shape_what_is_written(inputs: Path, tmp_path: Path) -> None:
    from importlib import resources

    text = (resources.files("svcctl.profiles") / "kinect-v2.toml").read_text()
    small = text.replace("width_px = 512", "width_px = 128").replace(
        "height_px = 424", "height_px = 106"
    )
    (tmp_path / "cam.toml").write_text(small)
    out = tmp_path / "cam-ros2"
    rec = record_script(
        inputs / "walk.toml", out, "ros2-mcap", tmp_path / "cam.toml", pipeline=inputs / "pipe.toml",
        start_s=0.5, decimation=4,
    )  # fmt: skip
    with open_bags([out]) as bags:
        clouds = list(bags.iter_clouds())
    # 30 Hz, t_acq 0.03: captures at j/30 - 0.03 >= 0.47 s -> j = 15..30
    assert len(clouds) == 16
    assert clouds[0].stamp_s - CLOCK_OFFSET_S == pytest.approx(15 / 30 - 0.03)
    # the pipeline renders at 1/2 resolution (64 x 53); 1/4 of that is kept
    assert clouds[0].points.shape == (14, 16, 3)
    assert rec.bag.topics["/person/pose"] == 16


def test_an_existing_bag_is_kept_unless_forced(inputs: Path) -> None:
    bag = inputs / "keep.bag"
    bag.write_bytes(b"precious")
    with pytest.raises(BagError, match=r"keep.bag: exists already; not overwriting"):
        record_script(inputs / "walk.toml", bag, "ros1", pipeline=inputs / "pipe.toml")
    assert bag.read_bytes() == b"precious"
    record_script(inputs / "walk.toml", bag, "ros1", pipeline=inputs / "pipe.toml", force=True)
    assert bag.read_bytes()[:13] == b"#ROSBAG V2.0\n"


def test_an_interrupted_recording_writes_nothing(inputs: Path) -> None:
    bag = inputs / "stop.bag"
    with pytest.raises(RecordingInterrupted, match="not written"):
        record_script(
            inputs / "walk.toml", bag, "ros1", pipeline=inputs / "pipe.toml",
            should_stop=lambda: True,
        )  # fmt: skip
    assert not bag.exists()
    assert list(inputs.glob(".stop.bag*")) == []


@pytest.mark.parametrize("people", [True, False])
def test_each_capture_is_rendered_once_in_the_run_that_writes_it(
    inputs: Path, monkeypatch: pytest.MonkeyPatch, people: bool
) -> None:
    """One pass: the run's sensor renders each capture and the bag gets that cloud; with
    nobody in the script the run reads an ideal sensor, so the recorder renders the room."""
    if not people:
        (inputs / "walk.toml").write_text('name = "empty"\nduration_s = 1.0\n')
    scans = []
    real = LaserScanner.scan_rays

    def counted(self: LaserScanner, *args: object, **kwargs: object) -> np.ndarray:
        out = real(self, *args, **kwargs)  # type: ignore[arg-type]
        scans.append(out)
        return out

    monkeypatch.setattr(LaserScanner, "scan_rays", counted)
    bag = inputs / "once.bag"
    rec = record_script(inputs / "walk.toml", bag, "ros1", pipeline=inputs / "pipe.toml")
    assert len(scans) == len(rec.captures) == rec.bag.topics["/laser-scanner/points"] == 26
    with open_bags([bag]) as bags:
        clouds = list(bags.iter_clouds())
    for scan, cloud in zip(scans, clouds, strict=True):  # the scan's returns, in order
        np.testing.assert_array_equal(cloud.points, scan[np.isfinite(scan).all(axis=-1)])


def test_a_recording_stopped_midway_leaves_nothing(inputs: Path) -> None:
    asked = iter(range(10**6))
    bag = inputs / "mid.bag"
    with pytest.raises(RecordingInterrupted, match=r"interrupted at t = 0\.300 s; .*not written"):
        record_script(
            inputs / "walk.toml", bag, "ros1", with_robot=True, pipeline=inputs / "pipe.toml",
            should_stop=lambda: next(asked) >= 300,
        )  # fmt: skip
    assert sorted(p.name for p in inputs.iterdir()) == ["pipe.toml", "walk.toml"]


def test_bad_options_are_input_errors(inputs: Path) -> None:
    pipe = inputs / "pipe.toml"
    with pytest.raises(InputError, match="it renders no clouds"):
        record_script(inputs / "walk.toml", inputs / "i.bag", "ros1", "ideal", pipeline=pipe)
    with pytest.raises(InputError, match="unknown bag format 'ros3'"):
        record_script(inputs / "walk.toml", inputs / "i.bag", "ros3", pipeline=pipe)  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"start \(2 s\) must be before the end of the run"):
        record_script(inputs / "walk.toml", inputs / "i.bag", "ros1", pipeline=pipe, start_s=2.0)
    with pytest.raises(BagError, match=r"a ROS 2 bag folder must not be named \*\.bag"):
        record_script(inputs / "walk.toml", inputs / "i.bag", "ros2-mcap", pipeline=pipe)
    with pytest.raises(InputError, match="approach script file not found"):
        record_script(inputs / "nope.toml", inputs / "i.bag", "ros1", pipeline=pipe)
