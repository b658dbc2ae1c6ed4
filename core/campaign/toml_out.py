"""A small TOML writer for the documents svcctl writes back (approach scripts, pipelines).

Tables, arrays of tables, strings, booleans, integers, floats (``repr``: they read back to the
same bits) and arrays of those; ``None`` values are left out (every optional field of svcctl's
formats defaults to it).
"""

from __future__ import annotations

import json
import math
from typing import Any


def _scalar(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string: JSON's escapes are TOML's
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_scalar(x) for x in v) + "]"
    if isinstance(v, dict):
        items = [f"{json.dumps(str(k))} = {_scalar(x)}" for k, x in v.items() if x is not None]
        return "{ " + ", ".join(items) + " }" if items else "{}"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def _key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else json.dumps(k)


def _emit(doc: dict[str, Any], prefix: str, out: list[str]) -> None:
    plain = {k: v for k, v in doc.items() if v is not None}
    for k, v in plain.items():
        if not isinstance(v, dict) and not _is_table_array(v):
            out.append(f"{_key(k)} = {_scalar(v)}")
    for k, v in plain.items():
        name = f"{prefix}{_key(k)}"
        if isinstance(v, dict):
            out.append("")
            out.append(f"[{name}]")
            _emit(v, f"{name}.", out)
        elif _is_table_array(v):
            for item in v:
                out.append("")
                out.append(f"[[{name}]]")
                _emit(item, f"{name}.", out)


def dumps(doc: dict[str, Any]) -> str:
    """``doc`` as TOML text."""
    out: list[str] = []
    _emit(doc, "", out)
    return "\n".join(out).lstrip("\n") + "\n"
