"""Where command output goes: one JSON document on stdout, everything for people on stderr."""

from __future__ import annotations

import json
import signal
import sys
from pathlib import Path
from types import FrameType
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

from ..core.files.serialize import to_jsonable

#: Tables, progress bars and messages: stderr, so ``--json`` stdout stays one clean document.
console = Console(stderr=True, highlight=False)


def print_json(doc: Any) -> None:
    """Print exactly one JSON document on stdout (non-finite floats become null)."""
    sys.stdout.write(json.dumps(to_jsonable(doc), indent=2, allow_nan=False) + "\n")
    sys.stdout.flush()


def print_verdict(summary: Any) -> None:
    """The verdict headline: the first line a person reads (svcctl.core.run.verdict)."""
    from ..core.run.verdict import headline

    style = "bold green" if summary.get("verdict") == "compliant" else "bold red"
    console.print(headline(summary), style=style, markup=False)


def finish(summary: Any, complete: bool) -> None:
    """Exit as the contract says: 130 when interrupted, else 0 only for ``compliant``."""
    import typer

    from ..core.run.verdict import exit_code

    if not complete:
        console.print("interrupted: the report covers the run so far (complete: false)")
        raise typer.Exit(130)
    code = exit_code(str(summary.get("verdict")))
    if code:
        raise typer.Exit(code)


def progress_bar(label: str) -> Progress:
    """The transient progress bar of long commands, on stderr: ``label`` then the task."""
    return Progress(
        TextColumn(f"[bold]{label}[/] {{task.description}}"),
        BarColumn(),
        TextColumn("{task.percentage:>3.0f}%"),
        TimeRemainingColumn(),
        console=console,
        transient=True,
        disable=not console.is_terminal,  # piped: no bar, so the verdict is the first line
    )


class Interrupt:
    """Ctrl-C sets a flag the run polls, so the partial report is still written."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: Any = None

    def __enter__(self) -> Interrupt:
        self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.requested = True

    def __exit__(self, *exc: object) -> None:
        signal.signal(signal.SIGINT, self._previous)


def write_mcap(
    path: Path,
    resolved: Any,
    run: Any,
    report: dict[str, Any],
    rate_hz: float,
    frames: Any = None,
) -> None:
    """``--mcap``: the run as an MCAP file, and one line saying what was written."""
    from ..core.report.mcap import mcap_period_s, write_run_mcap

    period_s = mcap_period_s(rate_hz, resolved.config.controller.dt_s)
    counts = write_run_mcap(path, resolved, run, report, period_s=period_s, frames=frames)
    size = path.stat().st_size
    console.print(
        f"mcap: {path} ({sum(counts.values())} messages on {len(counts)} topics, "
        f"{size / 1e6:.1f} MB)",
        soft_wrap=True,
    )
