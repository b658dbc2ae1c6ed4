"""The ``svcctl`` console script: Ctrl-C is caught even while the heavy imports load."""

from __future__ import annotations

import sys


def run() -> None:
    """Import the CLI (numpy, pinocchio...) under the same Ctrl-C handling as the commands."""
    try:
        from .main import main
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        raise SystemExit(130) from None
    raise SystemExit(main())
