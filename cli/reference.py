"""``svcctl learn-reference BAG... --out FILE``: the background reference of a cell (thin
wrapper of svcctl.core.commands.reference)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import typer

from ..core.errors import InputError
from .app import app
from .options import PipelineOption, Robot, Sensor, Sets, pipeline_overrides
from .output import console


@app.command("learn-reference")
def learn_reference(
    bags: Annotated[
        list[Path], typer.Argument(metavar="BAG", help="recordings of the cell, one sensor")
    ],
    out: Annotated[Path, typer.Option(metavar="FILE", help="reference file to write (JSON)")],
    topic: Annotated[
        str | None,
        typer.Option(metavar="TOPIC", help="scan or cloud topic (default: the bag's only one)"),
    ] = None,
    pipeline: PipelineOption = None,
    robot: Robot = None,
    sensor: Sensor = None,
    sets: Sets = None,
    empty: Annotated[
        bool,
        typer.Option(
            "--empty", help="the recording shows the empty cell: the median range per beam"
        ),
    ] = False,
    percentile: Annotated[
        float,
        typer.Option(help="people move in the recording: this percentile of each beam's ranges"),
    ] = 90.0,
    force: Annotated[bool, typer.Option("--force", help="overwrite an existing file")] = False,
) -> None:
    """Learn the static background range of every beam or pixel and write it to --out.

    Use it with `replay --reference` and `detect --reference`. Exit 2 on bad input.
    """
    from ..core.commands.reference import learn_from_bags
    from ..core.perception.background import save_reference

    if out.exists() and not force:
        raise InputError("exists; pass --force to overwrite it", file=str(out))
    method: Literal["percentile", "empty"] = "empty" if empty else "percentile"
    overrides = pipeline_overrides(robot=robot, sensor=sensor, sets=sets)
    ref = learn_from_bags(
        bags, topic, pipeline, overrides=overrides, method=method, percentile=percentile
    )
    save_reference(ref, out)
    console.print(
        f"{out}: {ref.n_referenced} of {ref.ranges_m.size} elements referenced "
        f"({int(ref.solid.sum())} solid) from {ref.doc.learned['frames']} frames of "
        f"{ref.doc.learned['topic']} (frame {ref.doc.frame_id!r}, {ref.doc.learned['statistic']})",
        soft_wrap=True,
        markup=False,
    )
