"""`svcctl schema`: the JSON Schema of report.json, on stdout."""

from __future__ import annotations

from .app import app
from .output import print_json


@app.command("schema")
def schema() -> None:
    """Print the JSON Schema of report.json (simulate, replay); every report carries its
    schema_version."""
    from ..core.report.schema import report_json_schema

    print_json(report_json_schema())
