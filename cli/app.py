"""The typer application every subcommand module registers on."""

from __future__ import annotations

import typer

app = typer.Typer(
    name="svcctl",
    help=(
        "Safe velocity constraint control: adaptive joint velocity bounds that keep a "
        "collaborative robot able to stop before a person arrives (Joseph et al., IROS 2020)."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)


@app.callback()
def _root() -> None:
    """Safe velocity constraint control (Joseph et al., IROS 2020)."""
