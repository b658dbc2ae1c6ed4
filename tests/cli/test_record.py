"""`svcctl record` on the command line: the bag, one JSON document, exit codes 0 and 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from support import cylinder_script

from svcctl.cli.main import main

SCRIPT = cylinder_script("walk", 0.5, [(0.0, (2.0, 0.3))])


def _inputs(tmp_path: Path) -> tuple[Path, Path]:
    (tmp_path / "walk.toml").write_text(SCRIPT)
    pipe = tmp_path / "pipe.toml"
    pipe.write_text(
        'name = "rec"\nsensor = "laser-scanner"\nscenario = "walk.toml"\n[trajectory]\nrepeat = 1\n'
    )
    return tmp_path / "walk.toml", pipe


def test_record_writes_the_bag_and_refuses_to_overwrite_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    script, pipe = _inputs(tmp_path)
    bag = tmp_path / "walk.bag"
    args = ["record", str(script), "--out", str(bag), "--pipeline", str(pipe), "--with-robot"]
    assert main([*args, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["format"] == "ros1"  # from the .bag suffix
    assert doc["topics"]["/laser-scanner/points"] == 14
    assert doc["topics"]["/joint_states"] == 50
    assert bag.is_file()
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: {bag}: exists already; not overwriting (use --force to replace it)"]
    assert main([*args, "--force"]) == 0


def test_record_ros2_formats_and_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    script, pipe = _inputs(tmp_path)
    out = tmp_path / "walk-ros2"
    rc = main(["record", str(script), "--out", str(out), "--format", "ros2-sqlite3",
               "--pipeline", str(pipe), "--json"])  # fmt: skip
    assert rc == 0
    assert json.loads(capsys.readouterr().out)["format"] == "ros2-sqlite3"
    assert (out / "metadata.yaml").is_file()
    rc = main(["record", str(script), "--out", str(tmp_path / "x"), "--format", "ros3",
               "--pipeline", str(pipe)])  # fmt: skip
    assert rc == 2
    assert "Invalid value for '--format': 'ros3' is not one of" in capsys.readouterr().err
    rc = main(["record", str(script), "--out", str(tmp_path / "i.bag"), "--sensor", "ideal",
               "--pipeline", str(pipe)])  # fmt: skip
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "it renders no clouds" in err[0]
