"""``svcctl verify-limits``: audit a robot limit sheet (thin wrapper of svcctl.core.commands.verify_limits)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer
from rich import box
from rich.console import Console
from rich.measure import Measurement
from rich.table import Table

from ..core.commands.unit_checks import exact
from ..core.commands.verify_limits import LimitReport, check_robot_sheet
from .app import app
from .output import console, print_json

#: The bundled sensors the braking start distance is given for when no --sensor is passed.
DEFAULT_SENSORS = ("kinect-v2", "laser-scanner", "ideal")


def _num(v: float) -> str:
    """Text that reads back as the same float: every printed limit can be copied into a sheet
    as it is (:func:`svcctl.core.commands.unit_checks.exact`)."""
    return exact(float(v))


def _opt(v: float | None) -> str:
    return "-" if v is None else _num(v)


def render(report: LimitReport) -> None:
    """The per-joint table, the braking summary and one line per problem, on stderr."""
    console.print(f"{report.robot or '?'}: {report.file}", soft_wrap=True, markup=False)
    table = Table(
        box=box.SIMPLE_HEAD,
        show_edge=False,
        padding=0,
        pad_edge=False,
        collapse_padding=True,
    )
    for col in (
        "joint",
        "q_min",
        "q_max",
        "qd_max",
        "qdd_max",
        "jerk_max",
        "tau_max",
        "t_stop",
        "travel",
    ):
        table.add_column(col, justify="left" if col == "joint" else "right", no_wrap=True)
    for j in report.joints:
        limiting = j.name == report.limiting_joint
        table.add_row(
            f"{j.name} *" if limiting else j.name,
            _num(j.position_min),
            _num(j.position_max),
            _num(j.velocity_max),
            _num(j.acceleration_max),
            _num(j.jerk_max),
            _opt(j.torque_max),
            f"{j.worst_case_stop_time_s:.4f}",
            f"{j.braking_travel_rad:.4f}",
            style="bold" if limiting else None,
        )
    if report.joints:
        # never truncated to the terminal's width: each number must be readable whole
        width = Measurement.get(console, console.options.update(max_width=1000), table).maximum
        wide = Console(stderr=True, highlight=False, width=max(console.width, width))
        wide.print(table)
        console.print(
            "units: rad, rad/s, rad/s^2, rad/s^3, N m; t_stop: Eq. 3 at full speed [s]; "
            "travel: braking travel during that stop [rad]; * limiting joint",
            soft_wrap=True,
            markup=False,
        )
    if report.worst_case_stop_time_s is not None:
        console.print(
            f"worst-case stop time {report.worst_case_stop_time_s:.4f} s on "
            f"{report.limiting_joint} (* above; Eq. 3 at full speed)",
            soft_wrap=True,
        )
        for s in report.sensors:
            console.print(
                f"{s.name} (t_acq {s.t_acq_s:g} s): braking from full speed must begin "
                f"{s.braking_start_distance_m:.4f} m from the workspace circle "
                f"(v_h {report.v_h:g} m/s, dt {report.dt:g} s)",
                soft_wrap=True,
            )
    else:
        console.print(
            "worst-case stop time not computed: some joint entries cannot be read",
            soft_wrap=True,
        )
    m = report.model
    if m.capsules is not None:
        console.print(
            f"collision model: {m.capsules} capsules ({m.fitted_capsules} fitted to meshes or "
            f"boxes) from {m.collision_urdf}",
            soft_wrap=True,
            markup=False,
        )
    if m.home_rad is not None:
        console.print(
            f"home configuration ({m.home_source}): [{', '.join(_num(q) for q in m.home_rad)}] "
            "rad"
            + (
                f", smallest Jacobian singular value {m.home_min_singular_value:.3g}"
                if m.home_min_singular_value is not None
                else ""
            ),
            soft_wrap=True,
            markup=False,
        )
    # Problems go straight to stderr, one line each, never wrapped or styled.
    for p in report.problems:
        sys.stderr.write(f"problem: {p.line()}\n")
    if report.valid:
        console.print("limit sheet valid", soft_wrap=True)
    else:
        sys.stderr.write(f"limit sheet INVALID: {len(report.problems)} problem(s)\n")


@app.command("verify-limits")
def verify_limits(
    profile: Annotated[
        str, typer.Argument(metavar="PROFILE", help="robot profile: bundled name or TOML path")
    ],
    sensor: Annotated[
        list[str] | None,
        typer.Option(
            "--sensor",
            help="sensor profile (bundled name or path), repeatable; "
            f"default: {', '.join(DEFAULT_SENSORS)}",
        ),
    ] = None,
    v_h: Annotated[float, typer.Option("--v-h", help="person's speed v_h [m/s]")] = 1.6,
    dt: Annotated[float, typer.Option("--dt", help="controller period dt [s]")] = 0.001,
    as_json: Annotated[bool, typer.Option("--json", help="one JSON document on stdout")] = False,
) -> None:
    """Check a robot limit sheet against its URDF and report its worst-case braking.

    Exit 0 when the sheet is valid, 1 when it has problems, 2 when it cannot be read.
    """
    sensors: list[str | Path] = list(sensor) if sensor else list(DEFAULT_SENSORS)
    report = check_robot_sheet(profile, sensors, v_h=v_h, dt=dt)
    render(report)
    if as_json:
        print_json(report.as_dict())
    if not report.valid:
        raise typer.Exit(code=1)
