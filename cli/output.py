"""Where command output goes: one JSON document on stdout, everything for people on stderr."""

from __future__ import annotations

import json
import math
import sys
from typing import Any

from rich.console import Console

#: Tables, progress bars and messages: stderr, so ``--json`` stdout stays one clean document.
console = Console(stderr=True, highlight=False)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if hasattr(obj, "tolist"):
        return _jsonable(obj.tolist())
    return obj


def print_json(doc: Any) -> None:
    """Print exactly one JSON document on stdout (non-finite floats become null)."""
    sys.stdout.write(json.dumps(_jsonable(doc), indent=2, allow_nan=False) + "\n")
    sys.stdout.flush()
