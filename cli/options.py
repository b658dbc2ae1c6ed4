"""Options that several commands share, declared once so they read and behave the same.

A new command that takes a pipeline uses :data:`PipelineArgument` (or :data:`PipelineOption`)
with :data:`Robot`, :data:`Sensor`, :data:`Scenario`, :data:`Solver`, :data:`Mode` and
:data:`Sets`, and turns them into the pipeline's overrides with :func:`pipeline_overrides`.
Choices are listed in ``--help`` and a wrong value is an error naming the option
(``Invalid value for '--mode': 'adaptiv' is not one of ...``); labels are plain words.
"""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Annotated, Any

import qpsolvers
import typer

from ..core.bags.messages import BAG_FORMATS
from ..core.config.pipeline import CONTROLLER_MODES, PipelineOverrides, build_overrides

#: The QP backends ``--solver`` accepts: piqp (the fast path) and every installed qpsolvers one.
SOLVERS: tuple[str, ...] = tuple(sorted({"piqp", *qpsolvers.available_solvers}))

#: Choices as typer takes them (an Enum of strings): ``--help`` lists them, a wrong value is an
#: error naming the option. The values are checked against the core's lists by the tests.
ModeChoice = Enum("ModeChoice", {m: m for m in CONTROLLER_MODES}, type=str)  # type: ignore[misc]
SolverChoice = Enum("SolverChoice", {s: s for s in SOLVERS}, type=str)  # type: ignore[misc]
FormatChoice = Enum("FormatChoice", {f: f for f in BAG_FORMATS}, type=str)  # type: ignore[misc]
CompressionChoice = Enum(  # type: ignore[misc]
    "CompressionChoice", {c: c for c in ("none", "lz4", "bz2", "zstd")}, type=str
)


#: The default of ``--compression``.
NO_COMPRESSION = CompressionChoice("none")


def choice(value: Enum | str | None) -> str | None:
    """The string of a choice option (typer hands over the Enum member)."""
    if value is None:
        return None
    return str(value.value) if isinstance(value, Enum) else value


#: The pipeline as the command's argument (simulate, compare).
PipelineArgument = Annotated[
    str | None,
    typer.Argument(
        metavar="PIPELINE",
        help="pipeline: a bundled name (svcctl profiles) or a TOML path (default: the paper's)",
        show_default=False,
    ),
]
#: The pipeline as an option, where bags or scripts are the arguments (replay, record).
PipelineOption = Annotated[
    str | None,
    typer.Option(
        metavar="NAME|FILE",
        help="pipeline: a bundled name (svcctl profiles) or a TOML path (default: the paper's)",
    ),
]
Robot = Annotated[
    str | None,
    typer.Option(metavar="NAME|FILE", help="robot profile: bundled name or TOML path"),
]
Sensor = Annotated[
    str | None,
    typer.Option(metavar="NAME|FILE", help="sensor profile: bundled name or TOML path"),
]
Scenario = Annotated[
    str | None,
    typer.Option(metavar="NAME|FILE", help="approach script: bundled name or TOML path"),
]
Solver = Annotated[
    SolverChoice | None,
    typer.Option(help="QP solver of Eq. 10 (default: the pipeline's, piqp)"),
]
Mode = Annotated[
    ModeChoice | None,
    typer.Option(help="controller mode: the paper's adaptive bounds, or a baseline"),
]
Sets = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        metavar="KEY=VALUE",
        help="override one pipeline field, repeatable: e.g. --set controller.v_h_m_s=2.0 "
        "--set trajectory.repeat=1 (VALUE is a TOML value; a bare word is a string)",
    ),
]
Out = Annotated[Path, typer.Option(metavar="DIR", help="output folder for the report")]
Mcap = Annotated[
    Path | None,
    typer.Option(
        metavar="FILE",
        help="also write the run as an MCAP file for Foxglove: robot model, /tf, "
        "/joint_states, person and workspace markers, signals",
    ),
]
McapRate = Annotated[
    float,
    typer.Option(
        "--mcap-rate",
        metavar="HZ",
        min=0.001,
        help="--mcap: rate of /tf, /joint_states, markers and signals [Hz] (at most the "
        "controller's rate; clouds and ellipses: every frame)",
    ),
]
ReportJson = Annotated[bool, typer.Option("--json", help="print report.json on stdout")]
JsonOut = Annotated[bool, typer.Option("--json", help="print one JSON document on stdout")]
NoPlots = Annotated[bool, typer.Option("--no-plots", help="skip the PNG plots")]
BagFormatOption = Annotated[
    FormatChoice | None,
    typer.Option("--format", help="bag format (default: ros1 for *.bag, else ros2-mcap)"),
]
Compression = Annotated[
    CompressionChoice,
    typer.Option(
        help="lz4 or bz2 chunks (ros1); zstd (ros2-mcap: MCAP's own compressed chunks, "
        "ros2-sqlite3: each message)",
    ),
]


def pipeline_overrides(
    *,
    robot: str | None = None,
    sensor: str | None = None,
    scenario: str | None = None,
    solver: Enum | str | None = None,
    mode: Enum | str | None = None,
    sets: list[str] | None = None,
    no_plots: bool = False,
) -> PipelineOverrides:
    """The pipeline overrides of the shared options, each labelled with the option it came
    from (so a bad value is reported as ``--set controller.v_h_m_s=-1: ...``)."""
    given: dict[str, Any] = {
        "--robot": robot,
        "--sensor": sensor,
        "--scenario": scenario,
        "--solver": choice(solver),
        "--mode": choice(mode),
    }
    return build_overrides(
        {k: v for k, v in given.items() if v is not None},
        sets=sets or [],
        plots=False if no_plots else None,
    )
