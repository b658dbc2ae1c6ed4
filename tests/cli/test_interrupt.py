"""Ctrl-C during ``svcctl simulate``: a complete, valid report of the run so far (issue #7).

The command runs in a subprocess that receives SIGINT about 2 s in; it must exit 130 and leave
``report.json`` (parseable, ``complete: false``, fewer cycles than the full run) with a
timeseries of exactly those cycles, and no half-written or temporary file.
"""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

SVCCTL = Path(sys.executable).with_name("svcctl")


def _interrupt_after(
    args: list[str], cwd: Path, delay_s: float
) -> subprocess.CompletedProcess[str]:
    proc = subprocess.Popen(
        [str(SVCCTL), *args],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(delay_s)
    proc.send_signal(signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def test_ctrl_c_during_simulate_leaves_a_complete_partial_report(tmp_path: Path) -> None:
    out = tmp_path / "report"
    # The default pipeline: 26 s of simulated time, far longer than the 2 s before Ctrl-C.
    # A loaded machine may still be importing at 2 s (Ctrl-C then just exits, nothing to
    # report): then try again a little later.
    for delay_s in (2.0, 4.0, 8.0):
        done = _interrupt_after(["simulate", "--out", str(out), "--json"], tmp_path, delay_s)
        if (out / "report.json").exists():
            break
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
    # SIGINT must land while the replay runs (after the imports and the nominal run, before
    # the 8 s bag is done): try a few moments until one does.
    report = None
    for delay_s in (2.0, 3.0, 1.5, 4.0, 2.5):
        done = _interrupt_after(args, tmp_path, delay_s)
        assert "Traceback" not in done.stderr
        if (out / "report.json").exists():
            candidate = json.loads((out / "report.json").read_text())
            if not candidate["summary"]["complete"]:
                report = candidate
                break
    assert report is not None, "no attempt interrupted the replay mid-run"
    assert done.returncode == 130
    assert json.loads(done.stdout) == report
    assert report["summary"]["compliant"] is False
    with (out / "timeseries.csv").open() as fh:
        assert len(list(csv.reader(fh))) == report["summary"]["cycles"] + 1
    assert [p.name for p in out.iterdir() if p.name.startswith(".") or p.suffix == ".tmp"] == []
