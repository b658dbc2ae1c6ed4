"""The typer application every subcommand module registers on."""

from __future__ import annotations

from typing import Annotated

import typer
from typer.core import TyperArgument

_typed_label = TyperArgument.display_type_rich


def _plain_label(self: TyperArgument, ctx: typer.Context) -> str | None:
    """An argument with a metavar is shown by it alone (``BAG...``, not ``BAG... <list[Path]>``),
    as options with a metavar already are."""
    return None if self.metavar is not None else _typed_label(self, ctx)


TyperArgument.display_type_rich = _plain_label  # type: ignore[method-assign,assignment]

app = typer.Typer(
    name="svcctl",
    help=(
        "Safe velocity constraint control: adaptive joint velocity bounds that keep a "
        "collaborative robot able to stop before a person arrives (Joseph et al., IROS 2020)."
    ),
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)


def _print_version(value: bool) -> None:
    if value:
        from .. import __version__

        typer.echo(f"svcctl {__version__}")
        raise typer.Exit(0)


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version",
            callback=_print_version,
            is_eager=True,
            help="print the version and exit",
        ),
    ] = False,
) -> None:
    """Safe velocity constraint control (Joseph et al., IROS 2020)."""
