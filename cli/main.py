"""Entry point of the ``svcctl`` console script.

Exit codes (DESIGN.md): 0 ok; 1 finished but not compliant / sheet invalid; 2 bad input, one line
per problem on stderr and no traceback; 3 internal failure.
"""

from __future__ import annotations

import json
import os
import sys
import traceback

import typer

from ..core.errors import SvcctlError
from . import bench as _bench  # noqa: F401
from . import campaign as _campaign  # noqa: F401
from . import compare as _compare  # noqa: F401
from . import detect as _detect  # noqa: F401
from . import inspect as _inspect  # noqa: F401
from . import profiles as _profiles  # noqa: F401
from . import record as _record  # noqa: F401
from . import reference as _reference  # noqa: F401
from . import replay as _replay  # noqa: F401
from . import schema as _schema  # noqa: F401
from . import simulate as _simulate  # noqa: F401
from . import verify_limits  # noqa: F401
from .app import app


def _json_errors(argv: list[str] | None, problems: list[dict[str, str | None]]) -> None:
    """With ``--json``, an error is one JSON document on stdout too: ``{"errors": [...]}``,
    each with file, field, joint and message, so a pipe to a JSON reader never breaks."""
    args = sys.argv[1:] if argv is None else argv
    if "--json" in args:
        sys.stdout.write(json.dumps({"errors": problems}, indent=2) + "\n")
        sys.stdout.flush()


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; map svcctl's errors to the contract's exit codes."""
    try:
        rv = app(args=argv, prog_name="svcctl", standalone_mode=False)
    except SvcctlError as exc:
        for line in exc.lines():
            sys.stderr.write(f"error: {line}\n")
        _json_errors(argv, [p.as_dict() for p in exc.problems])
        return exc.exit_code
    except typer.Exit as exc:
        return int(exc.exit_code)
    except typer.TyperException as exc:  # usage errors: bad option, missing argument
        message = getattr(exc, "message", None)
        if isinstance(message, str):  # typer's choice check speaks pydantic: drop its prefix
            exc.message = message.replace("Value error, ", "")
        show = getattr(exc, "show", None)
        if callable(show):
            show()
        else:
            sys.stderr.write(f"error: {exc.format_message()}\n")
        option = getattr(getattr(exc, "param", None), "name", None)
        _json_errors(
            argv, [{"file": None, "joint": None, "field": option, "message": exc.format_message()}]
        )
        return 2
    except typer.Abort:
        sys.stderr.write("aborted\n")
        return 130
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        return 130
    except Exception as exc:
        if os.environ.get("SVCCTL_DEBUG"):
            traceback.print_exc()
        sys.stderr.write(
            f"internal error: {type(exc).__name__}: {exc} (set SVCCTL_DEBUG=1 for a traceback)\n"
        )
        _json_errors(
            argv,
            [{"file": None, "joint": None, "field": None,
              "message": f"internal error: {type(exc).__name__}: {exc}"}],
        )  # fmt: skip
        return 3
    return rv if isinstance(rv, int) else 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
