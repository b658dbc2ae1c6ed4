"""Input fuzzing campaign (issue #7): damaged bags and profiles never crash or hang svcctl.

Run it (not collected by pytest)::

    python tests/fuzz_campaign.py --cases 10000 [--seed 0] [--timeout 10]

Each case takes one real input (a rosbag from ``tests/data/realbags`` or a bundled TOML
profile: robot, sensor, pipeline, approach script), damages a copy in a temporary folder
(truncation, bit flips, random bytes over a span, bytes inserted or deleted, a wholly random
file; for TOML also a value replaced by an odd token, a line deleted or duplicated) and reads
it with what svcctl uses: ``inspect_bags``, ``load_robot_profile``, ``load_sensor_profile``,
``load_approach_script``, ``resolve_pipeline``; a sample of the cases also goes through
``svcctl.cli.main.main`` (``inspect --json``, ``verify-limits --json``, ``simulate`` of an
input that fails validation), and a sample of the profiles that still validate is simulated
for 0.2 s, so values that parse but cannot run are found too.

What is allowed (anything else is a crash):

- the reader returns (random corruption is often read back silently with altered values:
  fine when the values are valid), or raises :class:`svcctl.core.errors.InputError`
  (exit 2: a ``BagError`` or ``ProfileInvalid``);
- on the CLI: exit 0 (or 1 for verify-limits: a sheet that parses but breaks physics) with
  exactly one JSON document on stdout, or exit 2 with stderr lines that all start with
  ``error:`` (exactly one line for a bag); never exit 3 or any other code, never a traceback;
- every case ends within ``--timeout`` seconds (SIGALRM), else it is a hang.

The summary prints cases run per target, crashes (with their first lines), hangs and time.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import random
import shutil
import signal
import sys
import tempfile
import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

REPO = Path(__file__).resolve().parents[1]
REALBAGS = REPO / "tests" / "data" / "realbags"

#: Real bags small enough to damage thousands of times (files, or ROS 2 bag folders).
SMALL_BAGS = (
    "cdcpd_rope_example_10_points.bag",
    "cdcpd_rope_example_11_points.bag",
    "ros_numpy_test.bag",
    "edge/rosbagjs_no-messages.bag",
    "edge/bwi_moveit_utils_grab_damaged_index.bag",
    "converted/cdcpd_merged_ros2_sqlite3",
    "converted/jsk_watercan_ros2_humble_mcap",
)
#: Larger ones, damaged now and then.
LARGE_BAGS = (
    "jsk_pcl_ros_watercan.bag",
    "pointcloudset_ouster_os1_points.bag",
    "embag_luminar_test.bag",
    "converted/embag_luminar_ros2_mcap",
    "converted/embag_luminar_ros2_sqlite3_zstd",
)
PROFILES = {
    "robot": REPO / "profiles" / "franka-panda.toml",
    "sensor": REPO / "profiles" / "kinect-v2.toml",
    "sensor-scanner": REPO / "profiles" / "laser-scanner.toml",
    "pipeline": REPO / "profiles" / "pipelines" / "paper-experiment.toml",
    "script": REPO / "recordings" / "paper-walk-in.toml",
    "script-faults": REPO / "recordings" / "fault-clutter.toml",
}
ODD_TOKENS = (
    "-1",
    "0",
    "-0.0",
    "1e308",
    "-1e308",
    "1e-320",
    "nan",
    "inf",
    "-inf",
    "9999999999999999999999",
    "true",
    '"x"',
    '""',
    "[]",
    "{}",
    "[1.0, 2.0]",
    "[nan, nan, nan]",
    "1979-05-27",
    "0x7fffffff",
)


class Hang(Exception):
    """A case ran past its time limit."""


@contextlib.contextmanager
def time_limit(seconds: float) -> Iterator[None]:
    def _alarm(signum: int, frame: FrameType | None) -> None:
        raise Hang(f"no result after {seconds:g} s")

    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


# --- mutations ------------------------------------------------------------------------------


def mutate_bytes(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    """One byte-level damage of ``data``: (damaged bytes, what was done)."""
    n = len(data)
    kind = rng.choice(["truncate", "bitflip", "span", "insert", "delete", "random"])
    if kind == "random" or n == 0:
        size = rng.choice([0, 1, 16, 200, 4096, max(n, 1)])
        return rng.randbytes(size), f"random {size} bytes"
    if kind == "truncate":
        cut = rng.randrange(n)
        return data[:cut], f"truncated at {cut}/{n}"
    if kind == "bitflip":
        buf = bytearray(data)
        flips = rng.choice([1, 1, 2, 4, 8, 64])
        for _ in range(flips):
            i = rng.randrange(n)
            buf[i] ^= 1 << rng.randrange(8)
        return bytes(buf), f"{flips} bit flips"
    start = rng.randrange(n)
    size = rng.choice([1, 2, 4, 8, 64, 512])
    if kind == "span":
        buf = bytearray(data)
        buf[start : start + size] = rng.randbytes(len(buf[start : start + size]))
        return bytes(buf), f"{size} random bytes at {start}"
    if kind == "insert":
        return data[:start] + rng.randbytes(size) + data[
            start:
        ], f"{size} bytes inserted at {start}"
    return data[:start] + data[start + size :], f"{size} bytes deleted at {start}"


def mutate_toml(text: str, rng: random.Random) -> tuple[bytes, str]:
    """One damage of a TOML profile: structured (values, lines) or byte-level."""
    lines = text.splitlines(keepends=True)
    kind = rng.choice(["value", "value", "value", "delete-line", "dup-line", "bytes"])
    valued = [i for i, ln in enumerate(lines) if "=" in ln and not ln.lstrip().startswith("#")]
    if kind == "bytes" or not valued:
        return mutate_bytes(text.encode(), rng)
    i = rng.choice(valued)
    if kind == "delete-line":
        return "".join(lines[:i] + lines[i + 1 :]).encode(), f"line {i + 1} deleted"
    if kind == "dup-line":
        return "".join(lines[: i + 1] + lines[i:]).encode(), f"line {i + 1} duplicated"
    key, _, value = lines[i].partition("=")
    token = rng.choice(ODD_TOKENS)
    if value.strip().startswith("[") and rng.random() < 0.5:  # damage one list element
        items = value.strip().strip("[]").split(",")
        items[rng.randrange(len(items))] = f" {token}"
        token = "[" + ",".join(items) + "]"
    lines[i] = f"{key}= {token}\n"
    return "".join(lines).encode(), f"line {i + 1}: {key.strip()} = {token}"


# --- targets --------------------------------------------------------------------------------


@dataclass
class Outcome:
    target: str
    what: str
    ok: bool  # read back (valid values) or a clean InputError
    crash: str | None = None  # first lines of the unexpected failure
    hang: bool = False


@dataclass
class Tally:
    cases: Counter[str] = field(default_factory=Counter)
    read_back: Counter[str] = field(default_factory=Counter)
    rejected: Counter[str] = field(default_factory=Counter)
    crashes: list[Outcome] = field(default_factory=list)
    hangs: list[Outcome] = field(default_factory=list)
    cli_runs: int = 0
    sim_runs: int = 0


def damaged_bag(src: str, tmp: Path, rng: random.Random) -> tuple[Path, str]:
    """A damaged copy of a real bag (for a ROS 2 folder: its storage file or metadata.yaml)."""
    path = REALBAGS / src
    out = tmp / Path(src).name
    if path.is_dir():
        shutil.copytree(path, out)
        for p in out.iterdir():
            p.chmod(0o644)
        victims = sorted(out.iterdir())
        victim = rng.choice(victims)
        data, what = mutate_bytes(victim.read_bytes(), rng)
        victim.write_bytes(data)
        return out, f"{src}/{victim.name}: {what}"
    data, what = mutate_bytes(path.read_bytes(), rng)
    out.write_bytes(data)
    return out, f"{src}: {what}"


def read_bag(path: Path) -> None:
    from svcctl.core.bags.inspect import inspect_bags

    report = inspect_bags([path])
    json.dumps(report.json_doc(), allow_nan=False)  # what --json prints must be valid JSON


def read_profile(kind: str, path: Path) -> Any:
    if kind == "robot":
        from svcctl.core.robot.profile import load_robot_profile

        return load_robot_profile(path)
    if kind.startswith("sensor"):
        from svcctl.core.config.sensor_profile import load_sensor_profile

        return load_sensor_profile(path)
    if kind.startswith("script"):
        from svcctl.core.config.scenario import load_approach_script

        return load_approach_script(path)
    from svcctl.core.config.pipeline import resolve_pipeline

    return resolve_pipeline(path)


def short_simulation(kind: str, path: Path) -> None:
    """0.2 s of the default pipeline with the damaged (but valid) profile in its place."""
    from svcctl.core.config.pipeline import resolve_pipeline
    from svcctl.core.robot.workspace import Circle
    from svcctl.core.run.simulation import simulate

    over: dict[str, Any] = {"report": {"plots": False}}
    if kind == "pipeline":
        resolved = resolve_pipeline(path)
    else:
        over[{"robot": "robot", "script": "scenario"}.get(kind.split("-")[0], "sensor")] = str(path)
        resolved = resolve_pipeline(None, over)
    simulate(resolved, circle=Circle((0.28, 0.0), 0.46), duration_s=0.2)


def cli_args(target: str, path: Path, out: Path) -> list[str]:
    if target == "bag":
        return ["inspect", str(path), "--json"]
    if target == "robot":
        return ["verify-limits", str(path), "--json"]
    if target == "pipeline":
        return ["simulate", str(path), "--out", str(out), "--json"]  # --no-plots would override
    if target.startswith("sensor"):
        return ["simulate", "--sensor", str(path), "--out", str(out), "--json", "--no-plots"]
    return ["simulate", "--scenario", str(path), "--out", str(out), "--json", "--no-plots"]


def check_cli(target: str, rc: int, stdout: str, stderr: str) -> str | None:
    """None if the CLI's answer is one the contract allows, else what is wrong with it."""
    if "Traceback" in stderr or "Traceback" in stdout:
        return f"traceback (exit {rc}): {stderr.strip().splitlines()[-1:]}"
    if rc == 2:
        lines = [ln for ln in stderr.splitlines() if ln.strip()]
        if not lines or not all(ln.startswith("error: ") for ln in lines):
            return f"exit 2 but stderr is not error lines: {stderr[:300]!r}"
        if target == "bag" and len(lines) != 1:
            return f"exit 2 with {len(lines)} stderr lines for one bag"
        if stdout.strip():  # with --json: the same problems as one {"errors": [...]} document
            try:
                errors = json.loads(stdout)["errors"]
            except (ValueError, KeyError, TypeError):
                return f"exit 2 with stdout that is not an errors document: {stdout[:200]!r}"
            if len(errors) != len(lines) or not all(e.get("message") for e in errors):
                return f"exit 2: {len(errors)} JSON errors for {len(lines)} error lines"
        return None
    if rc == 0 or (rc == 1 and target != "bag"):
        try:
            json.loads(stdout)
        except ValueError:
            return f"exit {rc} without one JSON document on stdout: {stdout[:200]!r}"
        return None
    return f"exit {rc}: {stderr.strip()[:300]!r}"


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    """``svcctl.cli.main.main`` in this process, capturing what it writes."""
    from svcctl.cli.main import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


def one_case(
    target: str,
    make: Callable[[Path], tuple[Path, str]],
    read: Callable[[Path], Any],
    tmp: Path,
    timeout_s: float,
    cli: bool,
    simulate: Callable[[Path], None] | None,
    tally: Tally,
    sim_every: int = 1,
) -> Outcome:
    """Damage, read, maybe run the CLI and a short simulation; classify the result."""
    from svcctl.core.errors import InputError

    path, what = make(tmp)
    outcome = Outcome(target, what, ok=True)
    valid = False
    try:
        with time_limit(timeout_s):
            try:
                read(path)
                valid = True
                tally.read_back[target] += 1
            except InputError:
                tally.rejected[target] += 1
            # simulate only what fails validation (a valid one would run the whole scenario)
            if cli and (target in ("bag", "robot") or not valid):
                tally.cli_runs += 1
                rc, so, se = run_cli(cli_args(target, path, tmp / "out"))
                problem = check_cli(target, rc, so, se)
                if problem is not None:
                    outcome.ok, outcome.crash = False, f"cli: {problem}"
            if simulate is not None and valid and tally.read_back[target] % sim_every == 1:
                tally.sim_runs += 1
                with contextlib.suppress(InputError):
                    simulate(path)
    except Hang as exc:
        outcome.ok, outcome.hang, outcome.crash = False, True, str(exc)
    except Exception as exc:
        outcome.ok = False
        tb = traceback.format_exception(exc)
        outcome.crash = f"{type(exc).__name__}: {exc}"[:300] + " | " + tb[-2].strip()[:300]
    return outcome


def campaign(cases: int, seed: int, timeout_s: float, cli_every: int, sim_every: int) -> Tally:
    rng = random.Random(seed)
    tally = Tally()
    texts = {k: p.read_text() for k, p in PROFILES.items()}
    base = Path(tempfile.mkdtemp(prefix="svcctl-fuzz-"))
    try:
        for k in range(cases):
            tmp = base / f"case{k}"
            tmp.mkdir()
            cli = k % cli_every == 0
            if rng.random() < 0.5:
                pool = LARGE_BAGS if rng.random() < 0.03 else SMALL_BAGS
                src = rng.choice(pool)

                def make_bag(d: Path, src: str = src) -> tuple[Path, str]:
                    return damaged_bag(src, d, rng)

                outcome = one_case("bag", make_bag, read_bag, tmp, timeout_s, cli, None, tally)
            else:
                kind = rng.choice(list(PROFILES))

                def make_toml(d: Path, kind: str = kind) -> tuple[Path, str]:
                    data, what = mutate_toml(texts[kind], rng)
                    p = d / PROFILES[kind].name
                    p.write_bytes(data)
                    return p, f"{kind} {PROFILES[kind].name}: {what}"

                def read(p: Path, kind: str = kind) -> Any:
                    return read_profile(kind, p)

                def sim(p: Path, kind: str = kind) -> None:
                    short_simulation(kind, p)

                target = kind.split("-")[0]
                outcome = one_case(
                    target,
                    make_toml,
                    read,
                    tmp,
                    timeout_s,
                    cli,
                    sim,
                    tally,
                    sim_every,
                )
            tally.cases[outcome.target] += 1
            if outcome.hang:
                tally.hangs.append(outcome)
            elif not outcome.ok:
                tally.crashes.append(outcome)
            shutil.rmtree(tmp, ignore_errors=True)
    finally:
        shutil.rmtree(base, ignore_errors=True)
    return tally


def summary(tally: Tally, elapsed_s: float) -> str:
    total = sum(tally.cases.values())
    out = [
        f"cases run: {total} in {elapsed_s:.1f} s ({1e3 * elapsed_s / max(total, 1):.1f} ms/case)"
    ]
    for t in sorted(tally.cases):
        out.append(
            f"  {t:9s} {tally.cases[t]:6d} cases: {tally.read_back[t]:6d} read back, "
            f"{tally.rejected[t]:6d} rejected (exit 2)"
        )
    out.append(f"CLI runs (svcctl.cli.main.main): {tally.cli_runs}")
    out.append(f"short simulations of damaged but valid profiles: {tally.sim_runs}")
    out.append(f"crashes (traceback / exit 3 / contract broken): {len(tally.crashes)}")
    seen: Counter[str] = Counter(o.crash or "" for o in tally.crashes)
    for crash, count in seen.most_common(20):
        example = next(o for o in tally.crashes if o.crash == crash)
        out.append(f"  {count:4d} x {crash}\n         e.g. {example.what}")
    out.append(f"hangs (> timeout): {len(tally.hangs)}")
    for o in tally.hangs[:10]:
        out.append(f"  {o.what}: {o.crash}")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--cases", type=int, default=10000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--timeout", type=float, default=10.0, help="per case [s]")
    p.add_argument("--cli-every", type=int, default=20, help="every k-th case also via main()")
    p.add_argument("--sim-every", type=int, default=25, help="simulate every k-th valid profile")
    args = p.parse_args(argv)
    if not REALBAGS.is_dir():
        sys.stderr.write(f"error: {REALBAGS}: the real bags are missing\n")
        return 2
    t0 = time.perf_counter()
    tally = campaign(args.cases, args.seed, args.timeout, args.cli_every, args.sim_every)
    print(summary(tally, time.perf_counter() - t0))
    return 0 if not tally.crashes and not tally.hangs else 1


if __name__ == "__main__":
    raise SystemExit(main())
