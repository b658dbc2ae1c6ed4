"""`svcctl compare [PIPELINE]`: the same scenario under several controller modes."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from ..core.config.pipeline import CONTROLLER_MODES
from .app import app
from .options import (
    JsonOut,
    McapRate,
    NoPlots,
    PipelineArgument,
    Robot,
    Scenario,
    Sensor,
    Sets,
    Solver,
    pipeline_overrides,
)
from .output import console, finish, print_json, print_verdict, progress_bar, write_mcap

_ROWS: tuple[tuple[str, str, str], ...] = (
    ("verdict", "verdict", ""),
    ("violations", "violations (periods)", ""),
    ("task_time_s", "task time", " s"),
    ("task_time_lost_s", "task time lost", " s"),
    ("efficiency", "efficiency (nominal / task time)", ""),
    ("time_at_rest_s", "time at rest (during task)", " s"),
    ("mean_speed", "mean task progress rate", " m/s"),
    ("min_separation_m", "min separation (true)", " m"),
    ("max_tracking_error_m", "max tracking error", " m"),
    ("task_completion", "task completion (fraction)", ""),
)


def _fmt(v: Any, unit: str) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}{unit}"
    return f"{v}{unit}"


def compare_table(doc: dict[str, Any], title: str) -> Table:
    """One column per mode, one row per quantity (plus the shared nominal task time)."""
    t = Table(title=title)
    t.add_column("quantity")
    modes = doc["modes"]
    for m in modes:
        t.add_column(m, justify="right")
    for key, label, unit in _ROWS:
        t.add_row(label, *(_fmt(s.get(key), unit) for s in modes.values()))
    t.add_row("nominal task time", *(_fmt(doc["nominal_task_time_s"], " s") for _ in modes))
    return t


@app.command()
def compare(
    pipeline: PipelineArgument = None,
    robot: Robot = None,
    sensor: Sensor = None,
    scenario: Scenario = None,
    solver: Solver = None,
    sets: Sets = None,
    modes: Annotated[
        str,
        typer.Option(
            metavar="MODE,...",
            help=f"comma-separated controller modes, of: {', '.join(CONTROLLER_MODES)}",
        ),
    ] = "adaptive,adaptive-links,zones,iso-ssm",
    out: Annotated[Path, typer.Option(metavar="DIR", help="output folder")] = Path(
        "svcctl-compare"
    ),
    json_out: JsonOut = False,
    no_plots: NoPlots = False,
    mcap: Annotated[
        Path | None,
        typer.Option(
            metavar="FILE",
            help="also write the first mode's run as an MCAP file for Foxglove (see simulate)",
        ),
    ] = None,
    mcap_rate: McapRate = 100.0,
) -> None:
    """Run the same scenario under several controller modes and report them side by side."""
    from ..core.commands.compare import compare_modes, parse_modes, write_comparison
    from ..core.config.pipeline import resolve_pipeline

    mode_list = parse_modes(modes)
    overrides = pipeline_overrides(
        robot=robot, sensor=sensor, scenario=scenario, solver=solver, sets=sets,
        no_plots=no_plots,
    )  # fmt: skip
    if mcap is not None:
        from ..core.report.mcap import check_mcap_target

        check_mcap_target(mcap)
    resolved = resolve_pipeline(pipeline, overrides)
    if mcap is not None:
        from ..core.report.mcap import mcap_period_s

        mcap_period_s(mcap_rate, resolved.config.controller.dt_s)
    with progress_bar("compare") as bar:
        task = bar.add_task(resolved.config.name, total=float(len(mode_list)))

        def progress(mode: str, done: int, total: int) -> None:
            i = mode_list.index(mode)
            bar.update(task, completed=i + done / max(total, 1), description=mode)

        comparison = compare_modes(resolved, mode_list, progress=progress)
    title = f"{resolved.config.name}: {resolved.scenario.name}"
    write_comparison(out, comparison, title=title)
    if mcap is not None:
        first = comparison.runs[mode_list[0]]
        write_mcap(mcap, first.resolved, first.run, first.report, mcap_rate)
    doc = comparison.document()
    print_verdict({"verdict": doc["verdict"], "verdict_reasons": [
        f"{m}: {v}" for m, v in doc["verdicts"].items() if v != "compliant"
    ]})  # fmt: skip
    console.print(compare_table(doc, title))
    console.print(f"comparison: {out / 'compare.json'}")
    if json_out:
        print_json(doc)
    finish(doc, complete=True)
