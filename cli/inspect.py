"""``svcctl inspect``: what a bag holds (thin wrapper of svcctl.core.bags.inspect)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich import box
from rich.console import Console
from rich.table import Table

from ..core.bags.inspect import BagReport, InspectReport, inspect_bags
from .app import app
from .options import JsonOut
from .output import console, print_json


def _span(lo: int, hi: int) -> str:
    return str(lo) if lo == hi else f"{lo}-{hi}"


def _frames(frame_ids: list[str], shown: int = 3) -> str:
    names = [f or "''" for f in frame_ids[:shown]]
    more = len(frame_ids) - shown
    return ", ".join(names) + (f" +{more} more" if more > 0 else "")


def _size(n: int) -> str:
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= scale:
            return f"{n / scale:.1f} {unit} ({n} B)"
    return f"{n} B"


def _time(iso: str | None, t_ns: int | None) -> str:
    if iso is None or t_ns is None:
        return "-"
    return f"{iso} ({t_ns // 10**9}.{t_ns % 10**9:09d} s)"


def render_bag(bag: BagReport) -> None:
    """One section per bag, as ``ros2 bag info``: the bag's lines, then one row per topic."""
    lines = [
        ("Files", bag.file),
        ("Storage", bag.storage),
        ("Compression", bag.compression),
        ("Bag size", _size(bag.size_bytes)),
        ("Duration", f"{bag.duration_s:.3f} s"),
        ("Start", _time(bag.start, bag.start_ns)),
        ("End", _time(bag.end, bag.end_ns)),
        ("Messages", str(bag.message_count)),
    ]
    for key, value in lines:
        console.print(f"{key + ':':<13}{value}", soft_wrap=True, markup=False, highlight=False)
    if not bag.topics:
        console.print("Topics:      none", soft_wrap=True, markup=False)
        return
    table = Table(box=box.SIMPLE_HEAD, show_edge=False, pad_edge=False)
    for col in (
        "topic", "type", "count", "rate [Hz]", "frames", "span [s]", "points", "valid points",
    ):  # fmt: skip
        numeric = col in ("count", "rate [Hz]", "span [s]", "points", "valid points")
        table.add_column(col, justify="right" if numeric else "left", overflow="fold")
    for t in bag.topics:
        table.add_row(
            t.name,
            t.msgtype,
            str(t.count),
            "-" if t.rate_hz is None else f"{t.rate_hz:.3g}",
            _frames(t.frame_ids),
            f"{t.end_s - t.start_s:.3f}" if t.start_s is not None and t.end_s is not None else "-",
            "" if t.points is None else _span(t.points.min, t.points.max),
            "" if t.points is None else _span(t.points.valid_min, t.points.valid_max),
        )
    # A terminal folds long names; a pipe or a file gets whole lines.
    out = console if console.is_terminal else Console(stderr=True, highlight=False, width=10_000)
    out.print(table, markup=False)


def render(report: InspectReport) -> None:
    """Every bag's section, a blank line between two."""
    for i, bag in enumerate(report.bags):
        if i:
            console.print()
        render_bag(bag)


@app.command("inspect")
def inspect(
    bags: Annotated[
        list[Path],
        typer.Argument(
            metavar="BAG",
            show_default=False,
            help="ROS 1 .bag files, ROS 2 bag folders, or bare .db3 / .mcap files",
        ),
    ],
    as_json: JsonOut = False,
) -> None:
    """Show each bag like `ros2 bag info`: storage, compression, size, start, end, duration,
    and per topic the type, count, rate, frames and points per cloud.

    One section per bag (--json: one entry per bag). Exit 0 on success, also for a valid bag
    without messages; 2 when a bag cannot be read (one line naming the file).
    """
    report = inspect_bags(bags)
    if as_json:
        print_json(report.json_doc())
    else:
        render(report)
