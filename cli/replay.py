"""`svcctl replay BAG...`: recorded clouds through the pipeline (or, with --audit, the recorded
robot checked against them). Thin: parses options and calls svcctl.core.commands.replay / audit."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from ..core.errors import InputError
from .app import app
from .options import (
    Mcap,
    McapRate,
    Mode,
    NoPlots,
    Out,
    PipelineOption,
    ReportJson,
    Robot,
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
from .simulate import summary_table

#: The audit table lists at most this many violations (report.json has them all).
SHOWN_VIOLATIONS = 20


def _audit_table(report: dict[str, Any]) -> Table:
    s = report["summary"]
    t = Table(title=f"audit of {report['audit']['source']}")
    t.add_column("quantity")
    t.add_column("value", justify="right")
    for key in (
        "verdict",
        "violations",
        "violating_joint_states",
        "joint_states",
        "clouds_used",
        "out_of_order_skipped",
        "duration_s",
        "min_measured_separation_m",
        "min_time_to_collision_s",
        "max_stop_time_s",
    ):
        v = s[key]
        t.add_row(key.replace("_", " "), f"{v:.4g}" if isinstance(v, float) else str(v))
    for v in report["violations"][:SHOWN_VIOLATIONS]:
        t.add_row(
            f"t = {v['t_s']:.3f} s {v['joint']}",
            f"{v['kind']}: {v['value']:.4g} > {v['limit']:.4g} {v['unit']}",
        )
    more = len(report["violations"]) - SHOWN_VIOLATIONS
    if more > 0:
        t.add_row(f"... {more} more", "see report.json")
    return t


@app.command("replay")
def replay(
    bags: Annotated[
        list[Path],
        typer.Argument(metavar="BAG", help="ROS 1 .bag files or ROS 2 bag folders"),
    ],
    topic: Annotated[
        str | None,
        typer.Option(metavar="TOPIC", help="cloud topic (default: the bag's only cloud topic)"),
    ] = None,
    pipeline: PipelineOption = None,
    robot: Robot = None,
    sensor: Annotated[
        str | None,
        typer.Option(
            metavar="NAME|FILE",
            help="sensor profile (bundled name or TOML path): rate, t_acq, range, extrinsic",
        ),
    ] = None,
    solver: Solver = None,
    mode: Mode = None,
    sets: Sets = None,
    out: Out = Path("svcctl-replay"),
    json_out: ReportJson = False,
    no_plots: NoPlots = False,
    mcap: Mcap = None,
    mcap_rate: McapRate = 100.0,
    audit: Annotated[
        bool,
        typer.Option("--audit", help="no simulation: check the recorded joint states instead"),
    ] = False,
    reference: Annotated[
        Path | None,
        typer.Option(help="background reference (learn-reference): static returns are no people"),
    ] = None,
    joint_states_topic: Annotated[
        str | None,
        typer.Option(
            metavar="TOPIC",
            help="--audit: JointState topic (default: the only one, e.g. /joint_states)",
        ),
    ] = None,
) -> None:
    """Replay recorded clouds through the pipeline; exit 1 when the run is not compliant."""
    from ..core.files.atomic import atomic_write_text

    overrides = pipeline_overrides(
        robot=robot, sensor=sensor, solver=solver, mode=mode, sets=sets, no_plots=no_plots
    )
    frames: Any = None  # --mcap: the frames the replay measured
    if mcap is not None and not audit:
        from ..core.config.pipeline import resolve_pipeline
        from ..core.report.mcap import FrameCollector, check_mcap_target, mcap_period_s

        check_mcap_target(mcap)
        mcap_period_s(mcap_rate, resolve_pipeline(pipeline, overrides).config.controller.dt_s)
        frames = FrameCollector()
    elif mcap is not None:
        raise InputError(
            "--audit writes no MCAP (the recorded joint states are judged, no run)", field="--mcap"
        )
    outcome: Any
    result: Any
    with Interrupt() as interrupt, progress_bar("audit" if audit else "replay") as bar:
        task = bar.add_task(", ".join(str(b) for b in bags), total=1.0)

        def progress(done: int, total: int) -> None:
            bar.update(task, completed=done / max(total, 1))

        stop = lambda: interrupt.requested  # noqa: E731
        if audit:
            from ..core.commands.audit import audit_bags

            outcome = audit_bags(
                bags, topic, joint_states_topic, pipeline, overrides=overrides,
                progress=progress, should_stop=stop,
            )  # fmt: skip
            report = outcome.report
            complete = outcome.result.complete
        else:
            from ..core.commands.replay import replay_bags

            result = replay_bags(
                bags, topic, pipeline, reference=reference, progress=progress,
                should_stop=stop, overrides=overrides, frame_sink=frames,
            )  # fmt: skip
            report = result.report
            complete = result.run.complete
    print_verdict(report["summary"])
    if audit:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "report.json", json.dumps(report, indent=2, allow_nan=False) + "\n")
        console.print(f"sensor profile: {report['audit']['sensor_choice']}", markup=False)
        console.print(_audit_table(report))
    else:
        from ..core.report.writer import write_report

        write_report(out, result.resolved, result.run, report)
        if mcap is not None:
            write_mcap(mcap, result.resolved, result.run, report, mcap_rate, frames.frames)
        r = report["replay"]
        console.print(f"sensor profile: {r['sensor_choice']}", markup=False)
        table = summary_table(report, f"replay of {r['source']} ({r['topic']})")
        table.add_row("clouds used", f"{r['clouds_used']} of {r['clouds']}")
        table.add_row("out of order (skipped)", str(r["out_of_order_skipped"]))
        ms = report["summary"]["min_measured_separation_m"]
        table.add_row("min measured separation", "n/a" if ms is None else f"{ms:.4g} m")
        console.print(table)
    console.print(f"report: {out / 'report.json'}")
    if json_out:
        print_json(report)
    finish(report["summary"], complete)
