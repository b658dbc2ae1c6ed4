"""The real third-party bags the tests read (see tests/data/realbags/README.md)."""

from __future__ import annotations

from pathlib import Path

import pytest

#: Copied into the repository with their provenance and checksums: a clone is all a test needs.
REALBAGS = Path(__file__).resolve().parents[2] / "data" / "realbags"


@pytest.fixture(scope="session")
def realbags() -> Path:
    assert REALBAGS.is_dir(), f"real bags missing at {REALBAGS}"
    return REALBAGS.resolve()
