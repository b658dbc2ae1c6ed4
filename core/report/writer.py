"""Reports: ``report.json`` (DESIGN.md's fields), ``timeseries.csv``, ``summary.md`` and plots.

Every file is written atomically (temp file + rename), so an interrupted run never leaves a
half-written report; an interrupted run's report says ``complete: false``.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..braking.capability import stopping_times
from ..config.pipeline import ResolvedPipeline
from ..files.atomic import atomic_write_text
from ..files.serialize import to_jsonable
from ..run.coverage import braking_start_distance_m, coverage_summary
from ..run.measured import ReplayedCapture, judge_measured
from ..run.simulation import REST_SPEED, RunResult
from ..run.verdict import apply_verdict
from ..sensing.synthetic import limb_reach_m, limb_reach_source
from .schema import SCHEMA_VERSION

TIMESERIES_FILE = "timeseries.csv"


def _finite_or_none(x: float | None) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return float(x)


@dataclass(frozen=True)
class MeasuredRun:
    """A run fed by a recording (``replay``): what its report is judged on instead of a
    ground truth, and the command's own section (``section``: its key, ``details``: its
    document)."""

    captures: Sequence[ReplayedCapture]
    out_of_order_skipped: int
    section: str
    details: Mapping[str, Any]


def build_report(
    resolved: ResolvedPipeline,
    run: RunResult,
    nominal_task_time_s: float | None,
    measured: MeasuredRun | None = None,
    summary_extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The report document (DESIGN.md: Report).

    ``summary_extra``: more quantities for the end of the summary (``compare``'s).

    ``measured``: the run was fed by a recording (no script, no ground truth): the summary
    gains the measured separation and is judged on it
    (:func:`svcctl.core.run.measured.judge_measured`), the pipeline names no scenario, and
    the document gains ``measured.section``.
    """
    c = run.columns
    lim = resolved.robot.arrays()
    per_joint = stopping_times(lim.qd_max, lim)
    worst = int(np.argmax(per_joint))
    sep_true = c["separation_true_m"]
    err = c["tracking_error_m"]
    finite_true = sep_true[np.isfinite(sep_true)]
    mon = run.monitor
    start_m = braking_start_distance_m(resolved)
    summary = {
        "verdict": None,  # set below (svcctl.core.run.verdict)
        "verdict_reasons": [],
        "compliant": bool(mon.violations == 0 and run.complete),
        "complete": run.complete,
        "violations": mon.violations,
        "cycles": run.cycles,
        "duration_s": run.cycles * resolved.config.controller.dt_s,
        "min_separation_m": _finite_or_none(float(finite_true.min()) if finite_true.size else None),
        "min_time_to_collision_s": _finite_or_none(
            float(np.nanmin(mon.time_to_collision_s)) if run.cycles else None
        ),
        "max_stop_time_s": _finite_or_none(float(np.nanmax(c["t_stop_s"])) if run.cycles else None),
        "max_braking_rollout_s": _finite_or_none(
            float(mon.stop_duration_s.max()) if run.cycles else None
        ),
        "task_completion": round(run.task_completion, 6),
        "task_time_s": run.task_time_s,
        "nominal_task_time_s": nominal_task_time_s,
        "max_tracking_error_m": _finite_or_none(float(np.nanmax(err)) if run.cycles else None),
        "rms_tracking_error_m": _finite_or_none(
            float(np.sqrt(np.nanmean(err**2))) if run.cycles else None
        ),
        "assumption_violations": list(run.assumption_violations),
        "assumptions": [a.as_dict() for a in run.assumptions],
        "braking_start_distance_m": start_m,
        "closest_approach_m": _finite_or_none(
            float(finite_true.min()) if finite_true.size else None
        ),
        "coverage": coverage_summary(run.coverages),
        "task_usefulness": task_usefulness(resolved, run, nominal_task_time_s, start_m),
        "rate_limiter_clipped_cycles": run.clipped_cycles,
        "braking_fallbacks": run.fallbacks,
        "first_violation_s": mon.first_violation_s,
        "monitor_criterion": run.monitor_criterion,
        "sensing": sensing_accuracy(run, resolved.sensor.position_uncertainty_m),
    }
    apply_verdict(summary)
    summary.update(summary_extra or {})
    doc: dict[str, Any] = to_jsonable(
        {
            "schema_version": SCHEMA_VERSION,
            "summary": summary,
            "stop_time": {
                "joints": list(lim.names),
                "per_joint_worst_case_s": [float(x) for x in per_joint],
                "limiting_joint": lim.names[worst],
                "worst_case_s": float(per_joint[worst]),
            },
            "events": [e.as_dict() for e in run.events],
            "workspace": {
                "center_xy": [float(run.circle.center_xy[0]), float(run.circle.center_xy[1])],
                "radius_m": float(run.circle.radius_m),
            },
            "timeseries": TIMESERIES_FILE if resolved.config.report.timeseries else None,
            "pipeline": {
                "name": resolved.config.name,
                "source": resolved.source,
                "robot": resolved.robot.name,
                "sensor": resolved.sensor.name,
                "sensor_extrinsic": (
                    None
                    if resolved.sensor.extrinsic is None
                    else resolved.sensor.extrinsic.model_dump(mode="json")
                ),
                "sensor_mount": resolved.sensor_mount,
                "scenario": resolved.scenario.name,
                "mode": resolved.config.controller.mode,
                "dt_s": resolved.config.controller.dt_s,
                "v_h_m_s": resolved.config.controller.v_h_m_s,
                "t_acq_s": resolved.sensor.t_acq_s,
                "limb_reach_m": limb_reach_m(resolved),
                "limb_reach_source": limb_reach_source(resolved),
                "config": resolved.config.model_dump(mode="json"),
            },
        }
    )
    if run.parts:  # built from other parts than svcctl's (mutation tests, a library user's)
        doc["pipeline"]["parts"] = dict(run.parts)
    if measured is not None:
        summary = doc["summary"]
        seps = [c.separation_m for c in measured.captures if math.isfinite(c.separation_m)]
        summary["min_measured_separation_m"] = min(seps) if seps else None
        summary["out_of_order_skipped"] = measured.out_of_order_skipped
        judge_measured(summary, measured.captures, resolved)
        doc["pipeline"]["scenario"] = None  # no script: the recording is the scenario
        doc[measured.section] = dict(measured.details)
    return doc


def task_usefulness(
    resolved: ResolvedPipeline,
    run: RunResult,
    nominal_task_time_s: float | None,
    braking_start_m: float,
) -> dict[str, Any]:
    """What the run achieved beside its safety: completion, time lost, and a ``flag``
    (``robot idle: ...``) when the robot never moved, or completed less than its task in a run
    long enough for it, with the likely cause when one is known."""
    c = run.columns
    dt = resolved.config.controller.dt_s
    qd = [c[k] for k in c if k.startswith("qd_") and k[3:].isdigit()]
    peak = float(np.nanmax(np.abs(np.column_stack(qd)))) if qd and run.cycles else 0.0
    moved = bool(peak > REST_SPEED)
    duration = run.cycles * dt
    lost = (
        run.task_time_s - nominal_task_time_s
        if run.task_time_s is not None and nominal_task_time_s is not None
        else None
    )
    flag: str | None = None
    cause = (
        idle_cause(resolved, braking_start_m, run) if not moved or run.task_completion < 1 else None
    )
    if not moved:
        flag = f"robot idle: the robot never moved in {duration:.1f} s"
    elif (
        run.complete
        and nominal_task_time_s is not None
        and duration >= nominal_task_time_s
        and run.task_completion < 1.0 - 1e-9
    ):
        flag = (
            f"robot idle: it completed {100 * run.task_completion:.0f}% of its task in "
            f"{duration:.1f} s (nobody around it takes {nominal_task_time_s:.1f} s)"
        )
    if flag is not None and cause is not None:
        flag += f"; likely cause: {cause}"
    return {
        "moved": moved,
        "task_completion": round(run.task_completion, 6),
        "task_time_s": run.task_time_s,
        "nominal_task_time_s": nominal_task_time_s,
        "time_lost_s": lost,
        "flag": flag,
        "likely_cause": cause if flag is not None else None,
    }


def idle_cause(
    resolved: ResolvedPipeline, braking_start_m: float, run: RunResult | None = None
) -> str | None:
    """A sensor or controller setting that keeps the robot from moving, when there is one.

    With nobody in view the controller's separation is at most the clear distance less what
    the measurement ages before the next one arrives, ``v_h (t_acq + 1 / rate)``; the robot can
    move only while it exceeds ``v_h (dt + 2.5 max_i a_i / j_i)`` (Eq. 4-5).
    """
    sensor = resolved.sensor
    ccfg = resolved.config.controller
    lim = resolved.robot.arrays()
    v_h = ccfg.v_h_m_s
    free_m = ccfg.clear_distance_m - v_h * (sensor.t_acq_s + sensor.period_s)
    need_m = v_h * (ccfg.dt_s + 2.5 * float(np.max(lim.qdd_max / lim.qddd_max)))
    why = []
    if sensor.t_acq_s >= 1.0:
        why.append(f"t_acq_s = {sensor.t_acq_s:g} s is not a plausible latency (ms given as s?)")
    if sensor.rate_hz < 1.0:
        why.append(f"rate_hz = {sensor.rate_hz:g} is not a plausible sensor rate")
    if braking_start_m >= ccfg.clear_distance_m:
        why.append(
            f"braking from full speed must begin {braking_start_m:.2f} m from the workspace "
            f"circle, beyond the clear distance ({ccfg.clear_distance_m:g} m) the controller "
            "assumes when it sees nobody"
        )
    if free_m <= need_m:
        why.append(
            f"with nobody in view the controller's separation stays below {max(free_m, 0):.2f} m "
            f"(sensor {sensor.name!r}: t_acq {sensor.t_acq_s:g} s, {sensor.rate_hz:g} Hz), under "
            f"the {need_m:.3f} m the robot needs to move at all"
        )
    if run is not None and run.fallbacks and run.cycles and run.fallbacks >= 0.5 * run.cycles:
        reasons = sorted(
            {str(e.detail.get("reason")) for e in run.events if e.kind == "braking_fallback"}
        )
        why.append(
            f"the QP fell back to braking in {run.fallbacks} of {run.cycles} periods "
            f"({'; '.join(reasons)})"
        )
    return "; ".join(why) if why else None


def sensing_accuracy(run: RunResult, z_d_m: float, near_m: float = 1.0) -> dict[str, Any]:
    """Sensed (before Z_d) against true separation at each capture, person within ``near_m``.

    ``worst_over_m`` is the largest amount by which a measurement exceeded the truth: it must
    not exceed the sensor's stated tolerance Z_d (``within_tolerance``).
    """
    m = run.measurements
    raw, true = m[:, 3], m[:, 4]
    ok = np.isfinite(raw) & np.isfinite(true) & (true < near_m)
    if not ok.any():
        return {"frames_within_1m": 0}
    err = raw[ok] - true[ok]
    return {
        "frames_within_1m": int(ok.sum()),
        "median_abs_error_m": float(np.median(np.abs(err))),
        "worst_abs_error_m": float(np.max(np.abs(err))),
        "worst_over_m": float(np.max(err)),
        "tolerance_m": z_d_m,
        "within_tolerance": bool(np.max(err) <= z_d_m + 1e-9),
    }


def timeseries_csv(run: RunResult) -> str:
    """One row per control period; empty cells for unknown values (NaN, inf)."""
    names = list(run.columns)
    data = np.column_stack([run.columns[k] for k in names]) if names else np.zeros((0, 0))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(names)
    for row in data:
        w.writerow(["" if not math.isfinite(v) else f"{v:.9g}" for v in row])
    return buf.getvalue()


def write_report(
    out_dir: Path, resolved: ResolvedPipeline, run: RunResult, report: dict[str, Any]
) -> list[Path]:
    """Write the report files into ``out_dir`` (created); each one atomically."""
    from .plots import plot_fig5, plot_fig6, write_summary_markdown

    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    if resolved.config.report.timeseries:
        p = out_dir / TIMESERIES_FILE
        atomic_write_text(p, timeseries_csv(run))
        written.append(p)
    plots: list[str] = []
    if resolved.config.report.plots and run.cycles > 1:
        names = resolved.robot.arrays().names
        plot_fig5(
            run.columns,
            out_dir / "fig5.png",
            t_acq_s=resolved.sensor.t_acq_s,
            dt_s=resolved.config.controller.dt_s,
            title=f"{resolved.config.name}: time to collision and stop time",
            braking_began_s=[e.t_s for e in run.events if e.kind == "braking_began"],
            joint_names=names,
        )
        plot_fig6(
            run.columns,
            out_dir / "fig6.png",
            title=f"{resolved.config.name}",
            events=[e.as_dict() for e in run.events],
            joint_names=names,
        )
        plots = ["fig5.png", "fig6.png"]
        written += [out_dir / p for p in plots]
    write_summary_markdown(report, out_dir / "summary.md", plots)
    written.append(out_dir / "summary.md")
    p = out_dir / "report.json"
    atomic_write_text(p, json.dumps(report, indent=2, allow_nan=False) + "\n")
    written.append(p)
    return written
