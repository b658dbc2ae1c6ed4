"""`svcctl learn-reference` and `svcctl detect` on a real recording (issue 22)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from svcctl.cli.main import main
from svcctl.core.config.sensor_profile import load_sensor_profile

DATA = Path(__file__).resolve().parents[1] / "data"
DEMO = DATA / "realpeople" / "demo_stationary_simple_environment.bag"
DEMO_10S = DATA / "realpeople-derived" / "demo_10s.bag"
TURNED = DATA / "realpeople-derived" / "demo_turned_at_5s.bag"


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ref") / "demo.json"
    assert main(["learn-reference", str(DEMO), "--sensor", "laser-scanner", "--out", str(out)]) == 0
    return out


def test_learn_reference_refuses_to_overwrite(
    reference: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(
        ["learn-reference", str(DEMO), "--sensor", "laser-scanner", "--out", str(reference)]
    )
    assert code == 2
    assert "exists" in capsys.readouterr().err


def test_detect_json_in_the_cloud_and_base_frames(
    reference: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    png = tmp_path / "frame.png"
    code = main([
        "detect", str(DEMO_10S), "--sensor", "laser-scanner", "--reference", str(reference),
        "--json", "--plot", str(png), "--start", "2.0",
    ])  # fmt: skip
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["frame_id"] == "laser"
    assert doc["base_frame"] == "panda_link0"
    assert doc["placed"] == {"laser": "sensor extrinsic"}
    frames = doc["frames"]
    assert len(frames) == 100
    assert frames[0]["t_s"] == 0.0
    assert frames[1]["stamp_s"] > frames[0]["stamp_s"] > 1.4e9
    counts = [len(f["people"]) for f in frames]
    assert min(counts) >= 1
    assert max(counts) <= 4
    T = load_sensor_profile("laser-scanner").extrinsic.matrix()  # type: ignore[union-attr]
    yaw = math.atan2(T[1, 0], T[0, 0])
    for f in frames:
        for p in f["people"]:
            assert p["points"] >= 3
            a, b = p["axes_m"]
            assert a >= b >= 0.2  # the body disc
            c = np.array(p["center_xy_m"])
            base = p["base"]
            assert np.allclose(T[:2, :2] @ c + T[:2, 3], base["center_xy_m"], atol=2e-4)
            assert base["axes_m"] == p["axes_m"]
            da = (base["angle_rad"] - p["angle_rad"] - yaw) % math.pi
            assert min(da, math.pi - da) < 1e-3 or abs(a - b) < 1e-3
    assert png.stat().st_size > 10_000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_detect_without_reference_sees_the_room_as_people(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["detect", str(DEMO_10S), "--sensor", "laser-scanner", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["summary"]["mean_people_per_frame"] > 5  # the 6 to 14 "people"


def test_detect_a_turned_scanner_has_no_people_after_the_turn(
    reference: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["detect", str(TURNED), "--sensor", "laser-scanner", "--reference", str(reference)]
    assert main([*args, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["summary"]["view_changed_frames"] == 50
    assert all(f["view_changed"] and f["people"] == [] for f in doc["frames"][50:])


def test_detect_bad_inputs_exit_2(
    reference: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pos = DATA / "realpeople" / "positive_1_extracted.bag"
    assert main(["detect", str(pos), "--reference", str(reference)]) == 2
    err = capsys.readouterr().err
    assert str(reference) in err
    assert "does not fit" in err
    assert main(["detect", str(DEMO_10S), "--labels", "/scan"]) == 2
    assert "not geometry_msgs/PoseArray" in capsys.readouterr().err
    assert main(["detect", str(DEMO_10S), "--reference", str(tmp_path / "none.json")]) == 2
    assert "no such background reference" in capsys.readouterr().err
    assert (
        main(
            [
                "detect",
                str(DEMO_10S),
                "--plot",
                str(tmp_path / "x.png"),
                "--start",
                "3",
                "--end",
                "1",
            ]
        )
        == 2
    )
