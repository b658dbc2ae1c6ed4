"""`svcctl simulate [PIPELINE]`: the paper's experiment (or any pipeline) end to end."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rich.table import Table

from .app import app
from .options import (
    Mcap,
    McapRate,
    Mode,
    NoPlots,
    Out,
    PipelineArgument,
    ReportJson,
    Robot,
    Scenario,
    Sensor,
    Sets,
    Solver,
    pipeline_overrides,
)
from .output import (
    Interrupt,
    console,
    finish,
    print_json,
    print_verdict,
    progress_bar,
    write_mcap,
)


def summary_table(report: dict[str, Any], title: str) -> Table:
    s = report["summary"]
    t = Table(title=title)
    t.add_column("quantity")
    t.add_column("value", justify="right")

    def fmt(v: Any, unit: str = "") -> str:
        if v is None:
            return "n/a"
        if isinstance(v, bool):
            return "yes" if v else "no"
        if isinstance(v, float):
            return f"{v:.4g}{unit}"
        return f"{v}{unit}"

    rows = [
        ("verdict", str(s.get("verdict"))),
        ("violations (periods)", fmt(s["violations"])),
        ("complete run", fmt(s["complete"])),
        ("duration", fmt(s["duration_s"], " s")),
        ("min separation (true)", fmt(s["min_separation_m"], " m")),
        ("min time to collision", fmt(s["min_time_to_collision_s"], " s")),
        ("max stop time (Eq. 3)", fmt(s["max_stop_time_s"], " s")),
        ("task completion (fraction)", fmt(s["task_completion"])),
        ("task time", fmt(s["task_time_s"], " s")),
        ("nominal task time", fmt(s["nominal_task_time_s"], " s")),
        ("max tracking error", fmt(s["max_tracking_error_m"], " m")),
        ("rate-limiter clipped cycles (periods)", fmt(s["rate_limiter_clipped_cycles"])),
        ("braking fallbacks", fmt(s["braking_fallbacks"])),
    ]
    for k, v in rows:
        t.add_row(k, v)
    cov = s.get("coverage") or {}
    for key, label, unit in (
        ("first_detection_true_separation_m", "first detected at (true separation)", " m"),
        ("first_detection_measured_separation_m", "first detected at (measured)", " m"),
        ("unseen_in_view_s", "unseen while in sensor view", " s"),
        ("frames_with_a_person", "frames with a person", ""),
    ):
        if key in cov:
            t.add_row(label, fmt(cov[key], unit))
    if s.get("braking_start_distance_m") is not None:
        t.add_row("braking start distance", fmt(s["braking_start_distance_m"], " m"))
    for a in s["assumption_violations"]:
        t.add_row("assumption broken", a)
    flag = (s.get("task_usefulness") or {}).get("flag")
    if flag:
        t.add_row("task", flag)
    return t


@app.command()
def simulate(
    pipeline: PipelineArgument = None,
    robot: Robot = None,
    sensor: Sensor = None,
    scenario: Scenario = None,
    solver: Solver = None,
    mode: Mode = None,
    sets: Sets = None,
    out: Out = Path("svcctl-report"),
    json_out: ReportJson = False,
    no_plots: NoPlots = False,
    mcap: Mcap = None,
    mcap_rate: McapRate = 100.0,
) -> None:
    """Simulate a kinematic robot tracking its task while a scripted person approaches."""
    from ..core.config.pipeline import resolve_pipeline
    from ..core.report.writer import build_report, write_report
    from ..core.run.simulation import run_pipeline

    overrides = pipeline_overrides(
        robot=robot, sensor=sensor, scenario=scenario, solver=solver, mode=mode, sets=sets,
        no_plots=no_plots,
    )  # fmt: skip
    if mcap is not None:
        from ..core.report.mcap import check_mcap_target

        check_mcap_target(mcap)
    resolved = resolve_pipeline(pipeline, overrides)
    if mcap is not None:
        from ..core.report.mcap import mcap_period_s

        mcap_period_s(mcap_rate, resolved.config.controller.dt_s)

    with Interrupt() as interrupt, progress_bar("simulate") as bar:
        task = bar.add_task(resolved.config.name, total=1.0)

        def progress(done: int, total: int) -> None:
            bar.update(task, completed=done / max(total, 1))

        outcome = run_pipeline(resolved, progress=progress, should_stop=lambda: interrupt.requested)
    report = build_report(resolved, outcome.run, outcome.nominal.task_time_s)
    write_report(out, resolved, outcome.run, report)
    if mcap is not None:
        write_mcap(mcap, resolved, outcome.run, report, mcap_rate)
    print_verdict(report["summary"])
    mounted = ", pose from the scenario" if resolved.sensor_mount else ""
    console.print(
        summary_table(report, f"{resolved.config.name} ({resolved.sensor.name}{mounted})")
    )
    console.print(f"report: {out / 'report.json'}")
    if json_out:
        print_json(report)
    finish(report["summary"], outcome.run.complete)
