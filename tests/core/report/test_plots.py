"""Report figures, summary.md and the atomic writer, on synthetic timeseries."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import matplotlib.image as mpimg
import numpy as np
import pytest

from svcctl.core.files.atomic import atomic_write_bytes, atomic_write_text, atomic_writer
from svcctl.core.report.plots import (
    DPI,
    FIGSIZE_IN,
    braking_onset_index,
    fig6_phases,
    most_constrained_joint,
    plot_compare,
    plot_fig5,
    plot_fig6,
    write_summary_markdown,
)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
DT = 0.01
T_ACQ = 0.03
QD_MAX = np.array([2.0, 2.0, 2.0, 2.0, 2.5, 2.5, 2.5])
A_MAX = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
J_MAX = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])
V_H = 1.6


def _columns(n: int = 400, *, person: bool = True) -> dict[str, np.ndarray]:
    """A person walking in from 3 m and back out, a robot whose joint 3 rides its shrinking band."""
    t = np.arange(n) * DT
    half = t[-1] / 2
    sep_true = 0.1 + 2.9 * np.abs(t - half) / half
    sep = sep_true + 0.01 * np.sin(7 * t)
    if not person:
        sep_true = np.full(n, np.nan)
        sep = np.full(n, np.inf)
    t_col = sep / V_H
    t_prime = np.maximum(0.0, t_col - DT - T_ACQ)
    cols: dict[str, np.ndarray] = {"t_s": t, "separation_m": sep, "separation_true_m": sep_true}
    brake = np.clip((t_prime[:, None] - 2.5 / J_MAX * A_MAX) * A_MAX, 0.0, QD_MAX)
    brake[~np.isfinite(brake)] = QD_MAX[np.nonzero(~np.isfinite(brake))[1]]
    nominal = 0.15 * np.sin(2 * np.pi * (t - half) / 3.0)[:, None] * np.linspace(0.5, 1.0, 7)
    nominal[:, 2] = 1.5 * np.cos(2 * np.pi * (t - half) / 2.0)  # joint 3 is the busy one
    qd = np.clip(nominal, -brake, brake)
    for j in range(7):
        cols[f"qd_{j + 1}"] = qd[:, j]
        cols[f"qdd_{j + 1}"] = np.gradient(qd[:, j], DT)
        cols[f"qd_brake_{j + 1}"] = brake[:, j]
        cols[f"qd_cmd_{j + 1}"] = qd[:, j]
        cols[f"q_{j + 1}"] = np.cumsum(qd[:, j]) * DT
    cols["t_col_s"] = t_col
    cols["t_stop_available_s"] = t_prime
    cols["t_stop_s"] = np.max(np.abs(qd) / A_MAX + 2.5 * A_MAX / J_MAX, axis=1)
    scale = np.clip(np.max(np.abs(nominal) / np.maximum(brake, 1e-9), axis=1), 1.0, None)
    cols["time_scale"] = 1.0 / scale
    cols["tracking_error_m"] = 0.002 * (scale - 1.0).clip(0, 5) + 1e-4
    cols["v_des_m_s"] = 0.25 * cols["time_scale"]
    cols["task_progress"] = np.clip(np.cumsum(cols["time_scale"]) / n, 0, 1)
    cols["measurement_age_s"] = np.full(n, T_ACQ)
    return cols


def _check_png(path: Path) -> np.ndarray:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    img = mpimg.imread(path)
    w, h = round(FIGSIZE_IN[0] * DPI), round(FIGSIZE_IN[1] * DPI)
    assert img.shape[:2] == (h, w)
    assert float(np.asarray(img).std()) > 0.01  # something was drawn
    assert [p.name for p in path.parent.iterdir() if p.name.endswith(".tmp")] == []
    return np.asarray(img)


def _report(**summary_over: Any) -> dict[str, Any]:
    summary = {
        "compliant": True,
        "complete": True,
        "violations": 0,
        "cycles": 400,
        "duration_s": 4.0,
        "min_separation_m": 0.1,
        "min_time_to_collision_s": 0.0625,
        "max_stop_time_s": 0.1234,
        "task_completion": 0.95,
        "task_time_s": None,
        "nominal_task_time_s": 3.5,
        "max_tracking_error_m": 0.0042,
        "rms_tracking_error_m": 0.0011,
        "assumption_violations": [],
        "rate_limiter_clipped_cycles": 3,
        "braking_fallbacks": 0,
    }
    summary.update(summary_over)
    return {
        "summary": summary,
        "stop_time": {
            "per_joint_worst_case_s": [0.135, 0.268, 0.205, 0.165, 0.169, 0.13, 0.13],
            "limiting_joint": "panda_joint2",
            "worst_case_s": 0.268,
        },
        "events": [
            {"t_s": 1.23, "kind": "braking_began", "t_col_s": 0.18},
            {"t_s": 2.5, "kind": "braking_fallback", "reason": "qp|infeasible"},
            {"t_s": 3.01, "kind": "sensor_stale", "age_s": 0.2},
        ],
        "workspace": {"center_xy": [0.0, 0.0], "radius_m": 0.85},
        "pipeline": {
            "name": "demo",
            "robot": "panda",
            "sensor": "kinect",
            "scenario": "approach",
            "dt_s": 0.01,
            "t_acq_s": 0.03,
        },
    }


# ---------------------------------------------------------------------------- analysis


def test_braking_onset_first_crossing_ignores_inf_and_nan() -> None:
    t_col = np.array([np.inf, np.nan, 1.0, 0.5, 0.2, 0.1, 0.5])
    t_stop = np.array([0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1])
    assert braking_onset_index(t_col, t_stop, dt_s=0.05, t_acq_s=0.05) == 4
    assert braking_onset_index(np.full(3, np.inf), np.zeros(3), dt_s=0.1, t_acq_s=0.1) is None


def test_most_constrained_joint_is_the_one_riding_its_shrunk_band() -> None:
    assert most_constrained_joint(_columns()) == 3


def test_most_constrained_joint_ignores_saturated_band_and_falls_back() -> None:
    t = np.arange(5.0)
    cols = {
        "t_s": t,
        # joint 1 is fast but its band is at its maximum the whole time where it is fast
        "qd_1": np.array([1.9, 1.9, 0.0, 0.0, 0.0]),
        "qd_brake_1": np.array([2.0, 2.0, 1.0, 1.0, 2.0]),
        "qd_2": np.array([0.0, 0.0, 0.5, 0.5, 0.0]),
        "qd_brake_2": np.array([2.0, 2.0, 0.6, 0.6, 2.0]),
    }
    assert most_constrained_joint(cols) == 2
    # no band ever shrinks: the plain ratio decides
    flat = {"t_s": t, "qd_1": np.ones(5), "qd_brake_1": np.full(5, 2.0)}
    flat |= {"qd_2": np.full(5, 1.5), "qd_brake_2": np.full(5, 2.0)}
    assert most_constrained_joint(flat) == 2
    assert most_constrained_joint({"t_s": t}) is None


# ---------------------------------------------------------------------------- figures


def test_plot_fig5_writes_png(tmp_path: Path) -> None:
    path = tmp_path / "fig5.png"
    plot_fig5(_columns(), path, t_acq_s=T_ACQ, dt_s=DT, title="approach")
    _check_png(path)


def test_plot_fig5_explicit_joint_and_no_person(tmp_path: Path) -> None:
    path = tmp_path / "fig5.png"
    plot_fig5(_columns(person=False), path, joint=1, t_acq_s=T_ACQ, dt_s=DT)
    _check_png(path)
    with pytest.raises(KeyError):
        plot_fig5(_columns(), tmp_path / "x.png", joint=9, t_acq_s=T_ACQ, dt_s=DT)
    assert not (tmp_path / "x.png").exists()


def test_plot_fig5_overwrites_existing_file(tmp_path: Path) -> None:
    path = tmp_path / "fig5.png"
    path.write_bytes(b"old")
    plot_fig5(_columns(), path, t_acq_s=T_ACQ, dt_s=DT)
    _check_png(path)


def test_plot_fig6_writes_png(tmp_path: Path) -> None:
    path = tmp_path / "fig6.png"
    plot_fig6(_columns(), path, title="workspace sharing")
    _check_png(path)


def test_plot_fig6_handles_all_non_finite_and_missing_columns(tmp_path: Path) -> None:
    cols = _columns(person=False)
    cols["tracking_error_m"] = np.full(cols["t_s"].shape, np.nan)
    del cols["qd_3"], cols["qd_brake_3"], cols["time_scale"]
    path = tmp_path / "fig6.png"
    plot_fig6(cols, path)
    _check_png(path)


def test_plot_compare_writes_png(tmp_path: Path) -> None:
    slow = _columns()
    fast = _columns()
    fast["task_progress"] = np.clip(fast["t_s"] / 3.0, 0, 1)
    fast["v_des_m_s"] = np.full(fast["t_s"].shape, 0.25)
    path = tmp_path / "compare.png"
    plot_compare({"adaptive": slow, "fixed": fast}, path, title="modes")
    _check_png(path)
    with pytest.raises(ValueError, match="at least one run"):
        plot_compare({}, tmp_path / "none.png")


# ---------------------------------------------------------------------------- summary.md


def test_summary_markdown_compliant(tmp_path: Path) -> None:
    path = tmp_path / "summary.md"
    write_summary_markdown(_report(), path, ["fig5.png", "fig6.png"])
    text = path.read_text(encoding="utf-8")
    assert text.startswith("# Verdict: INCONCLUSIVE\n")  # no braking start distance given
    assert "NOT COMPLIANT" not in text
    assert "interrupted" not in text
    assert "![fig5.png](fig5.png)" in text
    assert "![fig6.png](fig6.png)" in text
    assert "braking_began" in text
    assert "sensor_stale" in text
    assert "qp\\|infeasible" in text  # pipes escaped inside a table cell
    assert "panda_joint2" in text
    assert "0.268" in text
    assert "| Max tracking error | 4.20 | mm |" in text
    assert "| Min separation (true) | 0.100 | m |" in text
    assert "demo" in text
    assert "kinect" in text


def test_summary_markdown_not_compliant_incomplete_with_none_and_inf(tmp_path: Path) -> None:
    report = _report(
        compliant=False,
        complete=False,
        violations=7,
        min_separation_m=None,
        min_time_to_collision_s=math.inf,
        max_stop_time_s=float("nan"),
        assumption_violations=["human faster than v_h"],
    )
    report["events"] = []
    report["stop_time"] = {"per_joint_worst_case_s": None, "limiting_joint": None}
    path = tmp_path / "summary.md"
    write_summary_markdown(report, path, [])
    text = path.read_text(encoding="utf-8")
    assert text.startswith("# Verdict: ASSUMPTIONS BROKEN\n")  # whatever the violations
    assert "- human faster than v_h" in text
    assert "| Violation periods | 7 | periods |" in text
    assert "| Run complete | no |  |" in text
    assert "| Min separation (true) | n/a | m |" in text
    assert "| Min time to collision | ∞ | s |" in text
    assert "| Max stop time (Eq. 3, actual velocity) | n/a | s |" in text
    assert "No events." in text
    assert "![" not in text


def test_summary_markdown_minimal_report(tmp_path: Path) -> None:
    path = tmp_path / "summary.md"
    write_summary_markdown({"summary": {"compliant": None}}, path, [])
    assert path.read_text(encoding="utf-8").startswith(
        "# Verdict: INCONCLUSIVE"
    )  # nothing to judge


# ---------------------------------------------------------------------------- atomic writes


def test_atomic_write_replaces_and_leaves_no_temp(tmp_path: Path) -> None:
    path = tmp_path / "out.txt"
    atomic_write_text(path, "first\n")
    atomic_write_text(path, "second\n")
    atomic_write_bytes(tmp_path / "b.bin", b"\x00\x01")
    assert path.read_text(encoding="utf-8") == "second\n"
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.bin", "out.txt"]


def test_atomic_write_keeps_existing_mode(tmp_path: Path) -> None:
    path = tmp_path / "out.txt"
    path.write_text("x")
    os.chmod(path, 0o640)
    atomic_write_text(path, "y")
    assert path.stat().st_mode & 0o777 == 0o640


def test_atomic_writer_failure_leaves_old_content_and_no_temp(tmp_path: Path) -> None:
    path = tmp_path / "out.txt"
    path.write_text("old")

    def boom() -> None:
        with atomic_writer(path) as fh:
            fh.write(b"partial data")
            raise RuntimeError("writer failed")

    with pytest.raises(RuntimeError, match="writer failed"):
        boom()
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]

    fresh = tmp_path / "fresh.txt"

    def boom_fresh() -> None:
        with atomic_writer(fresh) as fh:
            fh.write(b"partial")
            raise RuntimeError("again")

    with pytest.raises(RuntimeError, match="again"):
        boom_fresh()
    assert not fresh.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


def test_plot_failure_leaves_no_partial_file(tmp_path: Path) -> None:
    cols = _columns()
    del cols["t_stop_s"]
    path = tmp_path / "fig5.png"
    with pytest.raises(KeyError, match="t_stop_s"):
        plot_fig5(cols, path, t_acq_s=T_ACQ, dt_s=DT)
    assert list(tmp_path.iterdir()) == []


def test_summary_markdown_reads_as_a_report(tmp_path: Path) -> None:
    """Verdict first, assumptions with when and by how much, joints by name, chatter merged."""
    report = _report(
        verdict="assumptions_broken",
        verdict_reasons=["person walks at 2.50 m/s"],
        assumptions=[
            {"kind": "person_speed", "message": "person walks at 2.50 m/s", "start_s": 1.0,
             "end_s": 2.04, "value": 2.5, "limit": 1.6, "excess": 0.9, "unit": "m/s"},
        ],
        braking_start_distance_m=0.5216,
        coverage={"captures": 30, "unseen_in_view_s": 0.0, "first_detection_s": 1.2,
                  "first_detection_true_separation_m": 1.47474},
        task_usefulness={"moved": True, "task_completion": 0.5, "task_time_s": None,
                         "nominal_task_time_s": 14.0, "time_lost_s": None,
                         "flag": "robot idle: it completed 50% of its task"},
    )  # fmt: skip
    report["stop_time"]["joints"] = [f"panda_joint{i}" for i in range(1, 8)]
    report["events"] = [
        {"t_s": 5.46, "kind": "stopped"},
        {"t_s": 8.403, "kind": "resumed"},
        {"t_s": 8.413, "kind": "stopped"},
        {"t_s": 8.437, "kind": "resumed"},
        {"t_s": 8.462, "kind": "stopped"},
        {"t_s": 8.47, "kind": "resumed"},
    ]
    path = tmp_path / "summary.md"
    write_summary_markdown(report, path, [])
    text = path.read_text(encoding="utf-8")
    first, *_ = text.splitlines()
    assert first == "# Verdict: ASSUMPTIONS BROKEN"
    assert "| person_speed | 1.000–2.040 s | 2.500 m/s | 1.600 m/s |" in text
    assert "| True separation at first detection | 1.475 | m |" in text
    assert "**robot idle: it completed 50% of its task**" in text
    assert "| panda_joint2 (limiting) | 0.268 |" in text
    assert text.count("| stopped |") == 1  # 5.46 s alone; 8.403-8.47 s merged into one row
    assert "resumed, then stop/resume chatter" in text
    assert "until_s=8.470" in text


def test_fig6_phases_follow_the_events_and_ignore_chatter(tmp_path: Path) -> None:
    events = [
        {"t_s": 5.398, "kind": "braking_began"},
        {"t_s": 5.46, "kind": "stopped"},
        {"t_s": 8.403, "kind": "resumed"},
        {"t_s": 8.413, "kind": "stopped"},
        {"t_s": 8.437, "kind": "resumed"},
        {"t_s": 10.649, "kind": "braking_released"},
        {"t_s": 10.899, "kind": "braking_began"},  # a 0.25 s pause is no full-speed phase
        {"t_s": 13.049, "kind": "braking_released"},
    ]
    phases = fig6_phases(events, 26.0)
    assert [(round(a, 3), p) for a, _, p, _ in phases] == [
        (0.0, "full speed"),
        (5.398, "approach: braking"),
        (5.46, "stopped"),
        (8.437, "close work, slowed"),
        (13.049, "full speed"),
    ]
    assert phases[-1][1] == 26.0
    path = tmp_path / "fig6.png"
    plot_fig6(_columns(), path, events=events, joint_names=[f"j{i}" for i in range(1, 8)])
    _check_png(path)
    path5 = tmp_path / "fig5.png"
    plot_fig5(_columns(), path5, t_acq_s=T_ACQ, dt_s=DT, braking_began_s=[1.0, 2.0])
    _check_png(path5)
