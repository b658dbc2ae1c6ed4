"""Shared paths of the real third-party bags (see shared/data/realbags/README.md)."""

from __future__ import annotations

from pathlib import Path

import pytest

#: The repository root's parent holds ``shared/`` (here and in CI).
REALBAGS = Path(__file__).resolve().parents[3] / ".." / "shared" / "data" / "realbags"


@pytest.fixture(scope="session")
def realbags() -> Path:
    assert REALBAGS.is_dir(), f"real bags missing at {REALBAGS}"
    return REALBAGS.resolve()
