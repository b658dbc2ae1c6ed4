"""``svcctl detect BAG...``: perception alone, frame by frame (thin wrapper of
svcctl.core.commands.detect)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from ..core.errors import InputError
from .app import app
from .options import JsonOut, PipelineOption, Robot, Sensor, Sets, pipeline_overrides
from .output import console, print_json


@app.command("detect")
def detect(
    bags: Annotated[
        list[Path],
        typer.Argument(metavar="BAG", help="ROS 1 .bag files or ROS 2 bag folders"),
    ],
    topic: Annotated[
        str | None,
        typer.Option(metavar="TOPIC", help="cloud or scan topic (default: the bag's only one)"),
    ] = None,
    pipeline: PipelineOption = None,
    robot: Robot = None,
    sensor: Sensor = None,
    sets: Sets = None,
    reference: Annotated[
        Path | None,
        typer.Option(
            metavar="FILE",
            help="background reference (learn-reference): static returns are no people",
        ),
    ] = None,
    labels: Annotated[
        str | None,
        typer.Option(
            metavar="TOPIC",
            help="PoseArray topic of annotated positions (e.g. /leg_cluster_positions): the "
            "share inside a detected person's footprint",
        ),
    ] = None,
    as_json: JsonOut = False,
    plot: Annotated[
        Path | None,
        typer.Option(metavar="PNG", help="picture of the frames from --start to --end"),
    ] = None,
    start: Annotated[
        float, typer.Option(help="picture: first frame [s from the first frame's stamp]")
    ] = 0.0,
    end: Annotated[
        float | None, typer.Option(help="picture: last frame [s] (default: --start, one frame)")
    ] = None,
) -> None:
    """Detect the people in every frame, as replay's perception sees them.

    Exit 0 on success, 2 on bad input (one line naming the file).
    """
    from ..core.commands.detect import detect_bags, plot_detections

    stop = start if end is None else end
    if not (math.isfinite(start) and math.isfinite(stop) and stop >= start):
        raise InputError(f"--end ({stop}) must not be before --start ({start})", field="end")
    eps = 1e-6
    keep = None
    if plot is not None:
        first_after: list[float] = []

        def keep(t_s: float) -> bool:
            if end is None:  # one frame: the first at or after --start
                if first_after or t_s < start - eps:
                    return False
                first_after.append(t_s)
                return True
            return start - eps <= t_s <= stop + eps

    overrides = pipeline_overrides(robot=robot, sensor=sensor, sets=sets)
    out = detect_bags(
        bags, topic, pipeline, overrides=overrides, reference=reference, keep_points=keep,
        labels=labels,
    )  # fmt: skip
    s = out.doc["summary"]
    table = Table(title=f"detect {out.doc['topic']} ({out.doc['frame_id']})")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    table.add_row("frames", str(s["frames"]))
    table.add_row("mean people per frame", f"{s['mean_people_per_frame']:.2f}")
    for n, count in enumerate(s["people_per_frame"]):
        if count:
            table.add_row(f"frames with {n} people", str(count))
    table.add_row("view changed (no measurement)", str(s["view_changed_frames"]))
    table.add_row("held people (walked into the static band), summed", str(s["held_people"]))
    table.add_row("placed", ", ".join(f"{k}: {v}" for k, v in out.doc["placed"].items()))
    lab = out.doc.get("labels")
    if lab is not None and lab["positions"]:
        table.add_row(
            f"labels {lab['topic']} inside a footprint",
            f"{lab['inside']} of {lab['positions']} ({100 * lab['share_inside']:.2f} %)",
        )
        if lab["on_background"] is not None:
            off = lab["positions"] - lab["on_background"]
            share = lab["share_inside_off_background"]
            table.add_row("labels on the static background (reference)", str(lab["on_background"]))
            table.add_row(
                "labels off the background inside a footprint",
                f"{lab['inside_off_background']} of {off}"
                + ("" if share is None else f" ({100 * share:.2f} %)"),
            )
        if lab["on_bare_background"] is not None:
            share = lab["share_inside_off_bare_background"]
            table.add_row(
                "labels on the bare background (no leg there) / inside, the others",
                f"{lab['on_bare_background']} / "
                + ("-" if share is None else f"{100 * share:.2f} %"),
            )
        table.add_row(
            "labels / people per labelled frame",
            f"{lab['labels_per_labelled_frame']:.2f} / {lab['people_per_labelled_frame']:.2f}",
        )
        table.add_row(
            "annotated people / people holding a label, per labelled frame",
            f"{lab['annotated_people_per_labelled_frame']:.2f} / "
            f"{lab['people_holding_a_label_per_labelled_frame']:.2f}",
        )
    console.print(table)
    if plot is not None:
        n = plot_detections(out.frames, plot, frame_id=out.plot_frame, title=out.doc["source"])
        console.print(f"picture: {plot} ({n} frame(s))", markup=False)
    if as_json:
        print_json(out.doc)
