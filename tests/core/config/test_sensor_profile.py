"""Sensor profiles: the bundled sensors, loading by path, and every way a profile can be wrong."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from svcctl.core.config.sensor_profile import load_sensor_profile, parse_sensor_profile
from svcctl.core.errors import InputError, ProfileInvalid

PROFILES = Path(__file__).parents[3] / "profiles"


def write(tmp_path: Path, text: str, name: str = "sensor.toml") -> Path:
    f = tmp_path / name
    f.write_text(text)
    return f


def minimal(**overrides: object) -> dict[str, object]:
    d: dict[str, object] = {
        "name": "s",
        "kind": "ideal",
        "source": "test",
        "rate_hz": 100.0,
        "t_acq_s": 0.0,
        "frame_id": "panda_link0",
    }
    d.update(overrides)
    return d


def test_kinect_v2_by_name() -> None:
    s = load_sensor_profile("kinect-v2")
    assert (s.name, s.kind, s.rate_hz, s.t_acq_s) == ("kinect-v2", "depth_camera", 30.0, 0.03)
    assert s.period_s == pytest.approx(1.0 / 30.0)
    assert s.camera is not None
    assert (s.camera.width_px, s.camera.height_px) == (512, 424)
    assert s.extrinsic is not None
    T = s.extrinsic.matrix()
    assert T.shape == (4, 4)
    R = T[:3, :3]
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-5)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-5)
    assert T[:3, 3] == pytest.approx([0.28, 0.0, 3.5])  # on the ceiling, looking down
    assert T[:3, 2] == pytest.approx([0.0, 0.0, -1.0])


def test_laser_scanner_and_ideal_by_name() -> None:
    scan = load_sensor_profile("laser-scanner")
    assert scan.kind == "laser_scanner"
    assert scan.scanner is not None
    assert scan.scanner.n_beams == 2751  # 275 deg at 0.1 deg, both ends included
    ideal = load_sensor_profile("ideal")
    assert (ideal.kind, ideal.t_acq_s, ideal.position_uncertainty_m) == ("ideal", 0.0, 0.0)


def test_load_by_path(tmp_path: Path) -> None:
    f = write(tmp_path, (PROFILES / "kinect-v2.toml").read_text())
    assert load_sensor_profile(f) == load_sensor_profile("kinect-v2")


def test_depth_camera_needs_a_camera_table() -> None:
    with pytest.raises(ProfileInvalid, match=r"1 problem\(s\) in cam\.toml") as exc:
        parse_sensor_profile(minimal(kind="depth_camera"), "cam.toml")
    assert exc.value.lines() == ["cam.toml: a depth_camera needs a [camera] table"]


def test_laser_scanner_needs_a_scanner_table() -> None:
    with pytest.raises(ProfileInvalid, match=r"1 problem") as exc:
        parse_sensor_profile(minimal(kind="laser_scanner"), "l.toml")
    assert exc.value.problems[0].message == "a laser_scanner needs a [scanner] table"


def test_unknown_kind_and_negative_latency_are_both_reported() -> None:
    with pytest.raises(ProfileInvalid, match=r"2 problem\(s\)") as exc:
        parse_sensor_profile(minimal(kind="sonar", t_acq_s=-0.03), "s.toml")
    assert exc.value.lines() == [
        "s.toml: kind: Input should be 'depth_camera', 'laser_scanner' or 'ideal', found 'sonar'",
        "s.toml: t_acq_s: Input should be greater than or equal to 0, found -0.03",
    ]


def test_non_unit_quaternion() -> None:
    bad = minimal(extrinsic={"xyz_m": [0, 0, 0], "quat_xyzw": [0, 0, 0, 2]})
    with pytest.raises(ProfileInvalid, match=r"1 problem") as exc:
        parse_sensor_profile(bad, "q.toml")
    assert exc.value.lines() == [
        "q.toml: extrinsic: quat_xyzw must be a unit quaternion, its norm is 2"
    ]


def test_a_pose_with_nan_or_inf_is_rejected() -> None:
    """A NaN quaternion has a NaN norm, which no tolerance test rejects by itself: the pose's
    numbers must be finite."""
    bad = minimal(extrinsic={"xyz_m": [0, float("inf"), 0], "quat_xyzw": [float("nan"), 0, 0, 1]})
    with pytest.raises(ProfileInvalid) as exc:
        parse_sensor_profile(bad, "q.toml")
    assert {p.field for p in exc.value.problems} == {"extrinsic.xyz_m.1", "extrinsic.quat_xyzw.0"}


def test_swapped_ranges(tmp_path: Path) -> None:
    text = (PROFILES / "laser-scanner.toml").read_text()
    text = text.replace("range_min_m = 0.05", "range_min_m = 10.0")
    with pytest.raises(ProfileInvalid, match=r"1 problem") as exc:
        load_sensor_profile(write(tmp_path, text))
    assert exc.value.problems[0].field == "scanner"
    assert exc.value.problems[0].message == "range_min_m must be below range_max_m"


def test_unknown_key(tmp_path: Path) -> None:
    text = (PROFILES / "kinect-v2.toml").read_text().replace("[camera]", "[camera]\nzoom = 2")
    with pytest.raises(ProfileInvalid, match=r"1 problem") as exc:
        load_sensor_profile(write(tmp_path, text))
    p = exc.value.problems[0]
    assert (p.field, p.joint) == ("camera.zoom", None)
    assert p.message.startswith("unknown key")


def test_toml_syntax_error_gives_line_and_column(tmp_path: Path) -> None:
    f = write(tmp_path, 'name = "x"\nrate_hz = = 3\n')
    with pytest.raises(InputError, match=r"TOML syntax error: .*\(at line 2, column 11\)"):
        load_sensor_profile(f)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"sensor profile file not found"):
        load_sensor_profile(tmp_path / "absent.toml")


def test_unknown_bundled_name_lists_known_ones() -> None:
    with pytest.raises(InputError, match=r"no bundled sensor profile named 'lidar'.*kinect-v2"):
        load_sensor_profile("lidar")
