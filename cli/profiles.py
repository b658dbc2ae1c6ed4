"""`svcctl profiles`: the bundled robots, sensors, pipelines, scenarios (and campaigns)."""

from __future__ import annotations

from rich import box
from rich.table import Table

from .app import app
from .options import JsonOut
from .output import console, print_json


@app.command("profiles")
def profiles(json_out: JsonOut = False) -> None:
    """List the bundled profiles: the names --robot, --sensor, --scenario and PIPELINE accept.

    A bare name always means a bundled profile; a value ending in .toml or containing a path
    separator is read as a file.
    """
    from ..core.config.catalog import bundled_profiles

    kinds = bundled_profiles()
    if json_out:
        print_json({kind: [p.as_dict() for p in items] for kind, items in kinds.items()})
        return
    table = Table(box=box.SIMPLE_HEAD, show_edge=False, pad_edge=False)
    table.add_column("kind")
    table.add_column("name", no_wrap=True)
    table.add_column("summary", overflow="fold")
    for kind, items in kinds.items():
        for p in items:
            table.add_row(kind, p.name, p.summary)
    console.print(table, markup=False)
