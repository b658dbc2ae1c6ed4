"""Reading TOML profiles and turning pydantic's errors into one :class:`Problem` per field.

Every profile type (robot, sensor, pipeline, approach script) goes through :func:`read_toml`
and :func:`validate`, so all of them report errors the same way: file, field, joint.
"""

from __future__ import annotations

import os
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, ValidationError

from ..errors import InputError, Problem, ProfileInvalid

M = TypeVar("M", bound=BaseModel)


def bundled_names(package: str, suffix: str = ".toml") -> list[str]:
    """Names (file stems) of the TOML files bundled in ``package``."""
    root = resources.files(package)
    return sorted(p.name.removesuffix(suffix) for p in root.iterdir() if p.name.endswith(suffix))


def looks_like_path(value: str | Path) -> bool:
    """Whether a profile reference is a file path rather than a bundled name.

    A :class:`~pathlib.Path`, a ``.toml`` suffix or a path separator make it a path; anything
    else is a bundled name, even when a file or folder of that name exists in the working
    directory (e.g. the output folder of an earlier ``--out kinect-v2``).
    """
    if isinstance(value, Path):
        return True
    seps = {"/", os.sep} | ({os.altsep} if os.altsep else set())
    return value.endswith(".toml") or any(sep in value for sep in seps)


def resolve_path(path_or_name: str | Path, package: str, what: str) -> Path:
    """The bundled file ``<package>/<name>.toml`` for a bare name, or the file a path names.

    A value is read as a path only when :func:`looks_like_path` says so; the error says which
    of the two was tried and how to ask for the other.
    """
    known = ", ".join(bundled_names(package)) or "none"
    if looks_like_path(path_or_name):
        p = Path(path_or_name)
        if not p.is_file():
            kind = "is a folder, not a file" if p.is_dir() else "not found"
            raise InputError(f"{what} file {kind} (read as a path; bundled names: {known})", file=p)
        return p
    name = str(path_or_name)
    candidate = resources.files(package) / f"{name}.toml"
    if candidate.is_file():
        return Path(str(candidate))
    raise InputError(
        f"no bundled {what} named {name!r} (bundled: {known}); a file is read only when the "
        f"value ends in .toml or contains a path separator, e.g. ./{name}.toml",
        file=name,
    )


def read_toml(path: Path) -> dict[str, Any]:
    """Parse a TOML file; a syntax error becomes an :class:`InputError` with line and column."""
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", file=path) from exc
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text (byte {exc.start})", file=path) from exc
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        # tomllib's message already ends with "(at line L, column C)".
        raise InputError(f"TOML syntax error: {exc}", file=path) from exc


def _joint_label(data: dict[str, Any], loc: tuple[int | str, ...]) -> str | None:
    """The joint's name when ``loc`` points into ``joints[i]``; its index otherwise."""
    if len(loc) >= 2 and loc[0] == "joints" and isinstance(loc[1], int):
        joints = data.get("joints")
        if isinstance(joints, list) and loc[1] < len(joints) and isinstance(joints[loc[1]], dict):
            name = joints[loc[1]].get("name")
            if isinstance(name, str):
                return name
        return f"#{loc[1] + 1}"
    return None


def problems_from_validation(
    exc: ValidationError, data: dict[str, Any], file: str | None
) -> list[Problem]:
    """One problem per pydantic error, naming the field path and, inside ``joints``, the joint."""
    out = []
    for err in exc.errors():
        loc = tuple(err["loc"])
        joint = _joint_label(data, loc)
        field_loc = loc[2:] if joint is not None else loc
        field = ".".join(str(x) for x in field_loc) or None
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown key (not part of this profile's format)"
        elif err["type"] == "missing":
            msg = "required key is missing"
        elif err["type"] == "value_error":
            msg = msg.removeprefix("Value error, ")  # pydantic's prefix to a validator's text
        elif "input" in err and err["type"] not in ("value_error", "assertion_error"):
            msg = f"{msg}, found {err['input']!r}"
        out.append(Problem(msg, file, field, joint))
    return out


def validate(model: type[M], data: dict[str, Any], file: str | Path | None) -> M:
    """Validate ``data`` into ``model`` or raise :class:`ProfileInvalid` with every problem."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        f = str(file) if file is not None else None
        raise ProfileInvalid(f, problems_from_validation(exc, data, f)) from None
