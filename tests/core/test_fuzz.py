"""Input fuzzing in CI (issue #7), bounded: damaged bags and profiles give exit 2, never a crash.

What is allowed (the same rules as ``tests/fuzz_campaign.py``, which runs >= 10,000 cases):
a damaged input is either read back (random corruption often yields other but valid values:
then the command exits 0, or 1 for a limit sheet that breaks physics, with one JSON document
on stdout) or rejected with exit 2 and stderr lines that all start with ``error:`` (exactly
one for a bag). Never exit 3, never a traceback, never a hang (every case is time-limited).
Inputs are copied into ``tmp_path`` before they are damaged.
"""

from __future__ import annotations

import importlib.util
import random
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

from svcctl.cli.main import main
from svcctl.core.errors import InputError


def _campaign() -> ModuleType:
    path = Path(__file__).resolve().parents[1] / "fuzz_campaign.py"
    spec = importlib.util.spec_from_file_location("svcctl_fuzz_campaign", path)
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


FC = _campaign()
TIMEOUT_S = 20.0
SVCCTL = Path(sys.executable).with_name("svcctl")


def test_the_real_bags_are_there() -> None:
    assert FC.REALBAGS.is_dir(), f"{FC.REALBAGS}: the real bags are missing"


def _read_or_reject(read: object, path: Path) -> str:
    """'read' or 'rejected'; anything else (a crash, a hang) fails the test."""
    error: InputError | None = None
    with FC.time_limit(TIMEOUT_S):
        try:
            read(path)  # type: ignore[operator]
        except InputError as exc:
            error = exc
    if error is None:
        return "read"
    assert error.exit_code == 2
    assert error.lines()
    return "rejected"


@pytest.mark.parametrize("seed", range(4))
def test_damaged_bags_are_read_back_or_rejected(tmp_path: Path, seed: int) -> None:
    rng = random.Random(seed)
    seen = set()
    for k in range(30):
        case = tmp_path / f"c{k}"
        case.mkdir()
        src = FC.LARGE_BAGS[seed] if k == 0 else rng.choice(FC.SMALL_BAGS)
        path, what = FC.damaged_bag(src, case, rng)
        try:
            seen.add(_read_or_reject(FC.read_bag, path))
        except FC.Hang:
            pytest.fail(f"hang: {what}")
    assert "rejected" in seen


@pytest.mark.parametrize("kind", sorted(FC.PROFILES))
def test_damaged_profiles_are_read_back_or_rejected(tmp_path: Path, kind: str) -> None:
    rng = random.Random(kind)
    text = FC.PROFILES[kind].read_text()
    outcomes = []
    for k in range(15):
        data, _ = FC.mutate_toml(text, rng)
        path = tmp_path / f"{k}-{FC.PROFILES[kind].name}"
        path.write_bytes(data)
        outcomes.append(_read_or_reject(lambda p: FC.read_profile(kind, p), path))
    assert "rejected" in outcomes


@pytest.mark.parametrize(
    "name",
    [
        "edge/rosbagjs_empty-file.bag",
        "edge/bwi_moveit_utils_grab_damaged_index.bag",
        "pointcloudset_test_ros1profile.mcap",
    ],
)
def test_broken_real_bags_give_exit_2_and_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str
) -> None:
    path = tmp_path / Path(name).name
    path.write_bytes((FC.REALBAGS / name).read_bytes())
    rc = main(["inspect", str(path), "--json"])
    captured = capsys.readouterr()
    assert rc == 2
    assert FC.check_cli("bag", rc, captured.out, captured.err) is None
    assert str(path) in captured.err


def test_damaged_inputs_through_main_follow_the_exit_code_contract(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rng = random.Random(7)
    codes = []
    for k in range(12):
        case = tmp_path / f"c{k}"
        case.mkdir()
        if k % 2 == 0:
            target = "bag"
            path, what = FC.damaged_bag(rng.choice(FC.SMALL_BAGS), case, rng)
        else:
            target = "robot"
            data, what = FC.mutate_toml(FC.PROFILES["robot"].read_text(), rng)
            path = case / "robot.toml"
            path.write_bytes(data)
        with FC.time_limit(TIMEOUT_S):
            rc = main(FC.cli_args(target, path, case / "out"))
        captured = capsys.readouterr()
        assert FC.check_cli(target, rc, captured.out, captured.err) is None, what
        codes.append(rc)
    assert 2 in codes


@pytest.mark.parametrize("seed", range(5))
def test_damaged_inputs_on_the_command_line_never_crash_or_hang(tmp_path: Path, seed: int) -> None:
    rng = random.Random(100 + seed)
    if seed < 3:
        target = "bag"
        path, what = FC.damaged_bag(FC.SMALL_BAGS[seed * 2], tmp_path, rng)
    else:
        target = "pipeline" if seed == 3 else "script"
        kind = target
        while True:  # a damage that fails validation (a valid one would run the whole scenario)
            data, what = FC.mutate_toml(FC.PROFILES[kind].read_text(), rng)
            path = tmp_path / FC.PROFILES[kind].name
            path.write_bytes(data)
            try:
                FC.read_profile(kind, path)
            except InputError:
                break
    proc = subprocess.run(
        [str(SVCCTL), *FC.cli_args(target, path, tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    problem = FC.check_cli(target, proc.returncode, proc.stdout, proc.stderr)
    assert problem is None, f"{what}: {problem}"
