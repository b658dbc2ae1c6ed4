"""`svcctl record SCRIPT --out PATH`: render an approach script into a rosbag (thin wrapper of
svcctl.core.commands.record)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from .app import app
from .options import (
    NO_COMPRESSION,
    BagFormatOption,
    Compression,
    JsonOut,
    PipelineOption,
    Robot,
    Sets,
    choice,
    pipeline_overrides,
)
from .output import Interrupt, console, print_json, progress_bar


@app.command("record")
def record(
    script: Annotated[
        str,
        typer.Argument(metavar="SCRIPT", help="approach script: bundled name or TOML path"),
    ],
    out: Annotated[
        Path,
        typer.Option(metavar="PATH", help="the bag: a .bag file (ros1) or a ROS 2 bag folder"),
    ],
    fmt: BagFormatOption = None,
    compression: Compression = NO_COMPRESSION,
    sensor: Annotated[
        str | None,
        typer.Option(metavar="NAME|FILE", help="sensor profile (default: the pipeline's)"),
    ] = None,
    with_robot: Annotated[
        bool, typer.Option("--with-robot", help="also record the simulated /joint_states")
    ] = False,
    force: Annotated[bool, typer.Option("--force", help="replace an existing bag")] = False,
    pipeline: PipelineOption = None,
    robot: Robot = None,
    sets: Sets = None,
    duration: Annotated[
        float | None,
        typer.Option(metavar="SECONDS", help="end of the run [s] (default: the script's)"),
    ] = None,
    start: Annotated[
        float, typer.Option(metavar="SECONDS", help="write only messages from this time [s]")
    ] = 0.0,
    decimate: Annotated[
        int,
        typer.Option(metavar="K", help="depth camera: keep every k-th row and column in the bag"),
    ] = 1,
    joint_state_rate: Annotated[
        float, typer.Option(metavar="HZ", help="--with-robot: joint state rate [Hz]")
    ] = 100.0,
    json_out: JsonOut = False,
) -> None:
    """Render a scripted approach with a synthetic sensor into a rosbag (atomically)."""
    from ..core.bags.reader import bag_size_bytes
    from ..core.commands.record import RecordingInterrupted, record_script

    chosen: Any = choice(fmt) or ("ros1" if out.suffix == ".bag" else "ros2-mcap")
    compression_name = choice(compression) or "none"
    with Interrupt() as interrupt, progress_bar("record") as bar:
        task = bar.add_task("record", total=1.0)

        def progress(phase: str, done: int, total: int) -> None:
            bar.update(task, description=phase, completed=done / max(total, 1))

        try:
            result = record_script(
                script, out, chosen, sensor, with_robot, force, pipeline,
                duration_s=duration, start_s=start, decimation=decimate,
                joint_state_rate_hz=joint_state_rate, compression=compression_name,
                overrides=pipeline_overrides(robot=robot, sets=sets), progress=progress,
                should_stop=lambda: interrupt.requested,
            )  # fmt: skip
        except RecordingInterrupted as exc:
            console.print(f"interrupted: {exc}")
            raise typer.Exit(130) from exc
    bag = result.bag
    size_bytes = bag_size_bytes(bag.path)
    doc = {
        "bag": str(bag.path),
        "format": bag.fmt,
        "compression": compression_name,
        "size_bytes": size_bytes,
        "messages": bag.message_count,
        "topics": bag.topics,
        "cloud_topic": result.topic,
        "duration_s": result.duration_s,
        "captures": len(result.captures),
        "workspace": {
            "center_xy": list(result.circle.center_xy),
            "radius_m": result.circle.radius_m,
        },
    }
    console.print(
        f"wrote {bag.path} ({bag.fmt}, compression {compression_name}, "
        f"{size_bytes / 1e6:.1f} MB): {bag.message_count} messages, "
        + ", ".join(f"{k} x{v}" for k, v in sorted(bag.topics.items()))
    )
    if json_out:
        print_json(doc)
