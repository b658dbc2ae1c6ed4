"""Options that several commands share, declared once so they read and behave the same."""

from __future__ import annotations

from typing import Annotated

import typer

#: The pipeline as the command's argument (simulate, compare).
PipelineArgument = Annotated[
    str | None, typer.Argument(help="pipeline TOML, or a bundled name (default: the paper's)")
]
#: The pipeline as an option, where bags or scripts are the arguments (replay, record).
PipelineOption = Annotated[
    str | None, typer.Option(help="pipeline TOML or bundled name (default: the paper's)")
]
Scenario = Annotated[str | None, typer.Option(help="approach script (name or path)")]
ReportJson = Annotated[bool, typer.Option("--json", help="print report.json on stdout")]
NoPlots = Annotated[bool, typer.Option("--no-plots", help="skip the PNG plots")]
