"""Ctrl-C during ``svcctl simulate``: a complete, valid report of the run so far (issue #7).

The command runs in a subprocess whose stderr is a pseudo-terminal, so it shows its progress
bar; the bar is drawn inside the command's Ctrl-C handler, so once it appears the test sends
SIGINT (however long the imports took on a loaded machine). The command must exit 130 and
leave ``report.json`` (parseable, ``complete: false``, fewer cycles than the full run) with a
timeseries of exactly those cycles, and no half-written or temporary file.
"""

from __future__ import annotations

import csv
import json
import os
import pty
import signal
import subprocess
import sys
import threading
from pathlib import Path

SVCCTL = Path(sys.executable).with_name("svcctl")


def _interrupt_when_running(
    args: list[str], cwd: Path, label: str, timeout_s: float = 300.0
) -> subprocess.CompletedProcess[str]:
    """Run svcctl, send SIGINT once its progress bar ``label`` is on the terminal."""
    master, slave = pty.openpty()
    proc = subprocess.Popen(
        [str(SVCCTL), *args],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=slave,
        text=True,
        env={**os.environ, "COLUMNS": "120", "TERM": "xterm"},
    )
    os.close(slave)
    seen = bytearray()
    running = threading.Event()

    def drain() -> None:  # the terminal's reader: keeps the pty from filling up
        while True:
            try:
                chunk = os.read(master, 4096)
            except OSError:  # the command closed its terminal
                return
            if not chunk:
                return
            seen.extend(chunk)
            if label.encode() in seen:
                running.set()

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    try:
        assert running.wait(timeout_s), f"no {label!r} progress bar: {bytes(seen[-2000:])!r}"
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        reader.join(5.0)
        os.close(master)
    err = bytes(seen).decode(errors="replace")
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def test_ctrl_c_during_simulate_leaves_a_complete_partial_report(tmp_path: Path) -> None:
    out = tmp_path / "report"
    # The default pipeline: 26 s of simulated time; Ctrl-C as soon as it runs.
    done = _interrupt_when_running(["simulate", "--out", str(out), "--json"], tmp_path, "simulate")
    assert done.returncode == 130, done.stderr[-2000:]
    assert "Traceback" not in done.stderr
    report = json.loads((out / "report.json").read_text())
    assert json.loads(done.stdout) == report  # --json: the same one document on stdout
    s = report["summary"]
    assert s["complete"] is False
    assert s["compliant"] is False  # an unfinished run is never called compliant
    full_cycles = round(26.0 / report["pipeline"]["dt_s"])
    assert 0 <= s["cycles"] < full_cycles
    assert s["duration_s"] == s["cycles"] * report["pipeline"]["dt_s"]
    with (out / "timeseries.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert len(rows) == s["cycles"] + 1  # header + one row per period actually run
    assert all(len(r) == len(rows[0]) for r in rows)
    assert (out / "summary.md").read_text().strip()
    leftovers = [p.name for p in out.iterdir() if p.name.startswith(".") or p.suffix == ".tmp"]
    assert leftovers == []


def test_ctrl_c_during_replay_leaves_a_complete_partial_report(tmp_path: Path) -> None:
    bag = Path(__file__).resolve().parents[2] / "recordings" / "paper-walk-in-laser.bag"
    out = tmp_path / "replay"
    args = ["replay", str(bag), "--sensor", "laser-scanner", "--out", str(out), "--json"]
    # Ctrl-C as soon as the replay's bar is up (before the 8 s bag is done).
    done = _interrupt_when_running(args, tmp_path, "replay")
    assert "Traceback" not in done.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["summary"]["complete"] is False
    assert done.returncode == 130
    assert json.loads(done.stdout) == report
    assert report["summary"]["compliant"] is False
    with (out / "timeseries.csv").open() as fh:
        assert len(list(csv.reader(fh))) == report["summary"]["cycles"] + 1
    assert [p.name for p in out.iterdir() if p.name.startswith(".") or p.suffix == ".tmp"] == []
