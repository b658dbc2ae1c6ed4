"""`svcctl bench`: measured speed of the controller, perception, simulate and replay."""

from __future__ import annotations

from typing import Annotated, Any

import typer
from rich.table import Table

from .app import app
from .output import console, print_json


def bench_table(doc: dict[str, Any]) -> Table:
    """Every value carries its unit (us, ms, s, x real time), also when copied alone."""
    t = Table(title=f"svcctl bench ({doc['machine']['cpu']}, {doc['machine']['cores']} cores)")
    t.add_column("measure")
    t.add_column("median", justify="right")
    t.add_column("p99", justify="right")
    c = doc["controller_step_us"]
    t.add_row(f"controller step ({c['solver']})", f"{c['median']:.1f} us", f"{c['p99']:.1f} us")
    for name, v in doc["solvers"].items():
        t.add_row(
            f"  QP solved every period: {name}", f"{v['median']:.1f} us", f"{v['p99']:.1f} us"
        )
    n = doc["plain_step_us"]
    t.add_row(
        "plain step (pinocchio + numpy + piqp)", f"{n['median']:.1f} us", f"{n['p99']:.1f} us"
    )
    n = doc["minimal_step_us"]
    t.add_row("minimal step (kinematics + solve_qp)", f"{n['median']:.1f} us", f"{n['p99']:.1f} us")
    t.add_row("speed-up vs plain", f"{doc['speedup_vs_plain']:.1f}x", "")
    lp = doc["loop_period_us"]
    t.add_row("simulate loop period, ideal", f"{lp['median']:.1f} us", f"{lp['p99']:.1f} us")
    t.add_row("one case, ideal", f"{doc['case_s']:.3f} s", "")
    p = doc["perception_ms"]
    t.add_row("perception 512x424, 30% NaN", f"{p['median']:.2f} ms", f"{p['p99']:.2f} ms")
    for k, v in doc["simulate_realtime_factor"].items():
        t.add_row(f"simulate real-time factor ({k})", f"{v:.1f}x real time", "")
    r = doc["replay_realtime_factor"]
    t.add_row(
        "replay real-time factor (Kinect v2)", "n/a" if r is None else f"{r:.1f}x real time", ""
    )
    return t


@app.command()
def bench(
    json_out: Annotated[bool, typer.Option("--json", help="print the results as JSON")] = False,
    solver: Annotated[
        list[str] | None, typer.Option("--solver", help="QP backends to time (default: all)")
    ] = None,
    quick: Annotated[bool, typer.Option("--quick", help="a short run (few cycles)")] = False,
) -> None:
    """Time the 1 kHz controller, perception, simulate and replay on this machine."""
    from ..core.commands.bench import run_bench

    with console.status("benchmarking") as status:
        doc = run_bench(solvers=solver, quick=quick, progress=lambda s: status.update(s))
    console.print(bench_table(doc))
    if json_out:
        print_json(doc)
