"""``svcctl inspect``: what a bag holds (thin wrapper of svcctl.core.bags.inspect)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich import box
from rich.console import Console
from rich.table import Table

from svcctl.cli.app import app
from svcctl.cli.output import console, print_json
from svcctl.core.bags.inspect import InspectReport, inspect_bags


def _span(lo: int, hi: int) -> str:
    return str(lo) if lo == hi else f"{lo}-{hi}"


def _frames(frame_ids: list[str], shown: int = 3) -> str:
    names = [f or "''" for f in frame_ids[:shown]]
    more = len(frame_ids) - shown
    return ", ".join(names) + (f" +{more} more" if more > 0 else "")


def render(report: InspectReport) -> None:
    """One row per topic and type, on stderr; long names fold instead of being cut off."""
    console.print(", ".join(report.files), soft_wrap=True, markup=False)
    table = Table(box=box.SIMPLE_HEAD, show_edge=False, pad_edge=False)
    for col in ("topic", "type", "count", "frames", "span [s]", "points", "valid"):
        numeric = col in ("count", "span [s]", "points", "valid")
        table.add_column(col, justify="right" if numeric else "left", overflow="fold")
    for t in report.topics:
        table.add_row(
            t.name,
            t.msgtype,
            str(t.count),
            _frames(t.frame_ids),
            f"{t.end_s - t.start_s:.3f}" if t.start_s is not None and t.end_s is not None else "-",
            "" if t.points is None else _span(t.points.min, t.points.max),
            "" if t.points is None else _span(t.points.valid_min, t.points.valid_max),
        )
    starts = [t.start_s for t in report.topics if t.start_s is not None]
    ends = [t.end_s for t in report.topics if t.end_s is not None]
    if starts and ends:
        console.print(
            f"start {min(starts):.3f} s, duration {max(ends) - min(starts):.3f} s", soft_wrap=True
        )
    # A terminal folds long names; a pipe or a file gets whole lines.
    out = console if console.is_terminal else Console(stderr=True, highlight=False, width=10_000)
    out.print(table, markup=False)


@app.command("inspect")
def inspect(
    bags: Annotated[
        list[Path],
        typer.Argument(
            metavar="BAG...",
            help="ROS 1 .bag files, ROS 2 bag folders, or bare .db3 / .mcap files",
        ),
    ],
    as_json: Annotated[bool, typer.Option("--json", help="one JSON document on stdout")] = False,
) -> None:
    """List each topic's type, message count, frames, time span and points per cloud.

    Exit 0 on success, 2 when a bag cannot be read (one line naming the file).
    """
    report = inspect_bags(bags)
    if as_json:
        print_json(report.json_doc())
    else:
        render(report)
