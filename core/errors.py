"""One exception family for the whole library.

Every error carries where it came from (file, field, joint) so the command line can print one
line per problem and exit with the contract's code: 2 for bad input, 3 for internal failure.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Problem:
    """One thing wrong with an input: where it is and what is wrong with it."""

    message: str
    file: str | None = None
    field: str | None = None
    joint: str | None = None

    def line(self) -> str:
        """The problem as one human-readable line: ``file: joint panda_joint2: field: message``."""
        parts = []
        if self.file:
            parts.append(self.file)
        if self.joint:
            parts.append(f"joint {self.joint}")
        if self.field:
            parts.append(self.field)
        parts.append(self.message)
        return ": ".join(parts)

    def as_dict(self) -> dict[str, str | None]:
        return {
            "file": self.file,
            "joint": self.joint,
            "field": self.field,
            "message": self.message,
        }


class SvcctlError(Exception):
    """Base of every error svcctl raises on purpose."""

    exit_code = 3

    def __init__(self, message: str, problems: list[Problem] | None = None) -> None:
        super().__init__(message)
        self.problems: list[Problem] = problems or [Problem(message)]

    def lines(self) -> list[str]:
        return [p.line() for p in self.problems]


class InputError(SvcctlError):
    """A missing, unreadable or malformed input (file, option, field): exit code 2."""

    exit_code = 2

    def __init__(
        self,
        message: str,
        *,
        file: str | Path | None = None,
        field: str | None = None,
        joint: str | None = None,
        problems: list[Problem] | None = None,
    ) -> None:
        f = str(file) if file is not None else None
        super().__init__(message, problems or [Problem(message, f, field, joint)])
        self.file = f
        self.field = field
        self.joint = joint


class ProfileInvalid(InputError):
    """A profile that parses but breaks its schema or physics; carries every problem found."""

    def __init__(self, file: str | Path | None, problems: list[Problem]) -> None:
        super().__init__(
            f"{len(problems)} problem(s) in {file}", file=file, problems=list(problems)
        )


class BagError(InputError):
    """A rosbag that cannot be read, or lacks what the command needs."""


class SolverError(SvcctlError):
    """A QP solver failed or returned a solution that breaks its constraints."""


class InternalError(SvcctlError):
    """A bug: something that should not happen did. Exit code 3."""
