"""Where command output goes: one JSON document on stdout, everything for people on stderr."""

from __future__ import annotations

import json
import sys
from typing import Any

from rich.console import Console

from svcctl.core.serialize import to_jsonable

#: Tables, progress bars and messages: stderr, so ``--json`` stdout stays one clean document.
console = Console(stderr=True, highlight=False)


def print_json(doc: Any) -> None:
    """Print exactly one JSON document on stdout (non-finite floats become null)."""
    sys.stdout.write(json.dumps(to_jsonable(doc), indent=2, allow_nan=False) + "\n")
    sys.stdout.flush()
