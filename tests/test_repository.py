"""The repository is self-contained: its test data travel with it, unchanged, and nothing under
``tests/`` or ``.ci/`` reaches for a path above the repository root (issue 12).

A clone on a user's machine has no ``shared/`` folder beside it; a test that reads one passes
only on its authors' machines.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "tests" / "data"
#: Folders of third-party data copied into the repository, each with a SHA256SUMS.
DATA_SETS = ("realbags", "realpeople", "realpeople-derived")
#: Documentation beside the data that the checksums do not cover.
UNLISTED = {"README.md", "SHA256SUMS", "LICENSE.leg_tracker"}


def _sums(folder: Path) -> dict[str, str]:
    """``SHA256SUMS`` as {path relative to the folder: hex digest}."""
    sums: dict[str, str] = {}
    for line in (folder / "SHA256SUMS").read_text().splitlines():
        if line.strip():
            digest, name = line.split(maxsplit=1)
            sums[str(Path(name.strip()))] = digest
    return sums


@pytest.mark.parametrize("name", DATA_SETS)
def test_every_data_file_matches_its_checksum(name: str) -> None:
    folder = DATA / name
    sums = _sums(folder)
    assert sums, f"{folder / 'SHA256SUMS'} lists no file"
    for rel, digest in sums.items():
        path = folder / rel
        assert path.is_file(), f"{path}: listed in SHA256SUMS but missing"
        assert hashlib.sha256(path.read_bytes()).hexdigest() == digest, f"{path}: checksum differs"


@pytest.mark.parametrize("name", DATA_SETS)
def test_no_data_file_is_unlisted(name: str) -> None:
    folder = DATA / name
    present = {
        str(p.relative_to(folder))
        for p in folder.rglob("*")
        if p.is_file() and p.name not in UNLISTED
    }
    assert present == set(_sums(folder)), "every data file has a checksum and provenance"


@pytest.mark.parametrize("name", DATA_SETS)
def test_each_data_set_states_its_provenance(name: str) -> None:
    readme = (DATA / name / "README.md").read_text()
    for rel in _sums(DATA / name):
        assert Path(rel).name in readme or Path(rel).parts[0] in readme, f"{rel}: no provenance"
    assert "icen" in readme  # a licence note


# --- nothing above the root --------------------------------------------------------------------

_PARENTS = re.compile(r"parents\[(\d+)\]")
_DOTDOT = re.compile(r"""(?:^|[\s"'=(/\\])\.\.(?:[/\\]|["'])""")
_ROOT_PARENT = re.compile(r"\b(?:REPO|ROOT|repo|root)\.parent\b")
_SHARED = re.compile("shar" + r"ed[/\\]data|[\"']shar" + r"ed[\"']")
_ABSOLUTE = re.compile(r"""["'](?:/work|/home|/root|/Users)/""")


def escapes(rel: Path, text: str) -> list[str]:
    """The places in ``text`` (the file at ``rel`` below the root) that name a path above it.

    ``Path(__file__).parents[k]`` leaves the root when k >= the file's depth (the number of
    parts of its relative path); parent-directory segments, the root's parent, absolute home or
    work paths and the third-party data folder beside the checkout are refused outright.
    """
    found = []
    refused = (_DOTDOT, _ROOT_PARENT, _SHARED, _ABSOLUTE)
    for n, line in enumerate(text.splitlines(), 1):
        too_far = any(int(k) >= len(rel.parts) for k in _PARENTS.findall(line))
        if too_far or any(r.search(line) for r in refused):
            found.append(f"{rel}:{n}: {line.strip()}")
    return found


def _text_files() -> list[Path]:
    files = []
    for top in (ROOT / "tests", ROOT / ".ci"):
        for p in sorted(top.rglob("*")):
            if p.is_file() and DATA not in p.parents and "__pycache__" not in p.parts:
                files.append(p)
    return files


def test_no_test_or_ci_file_names_a_path_above_the_root() -> None:
    problems = []
    for path in _text_files():
        try:
            text = path.read_text()
        except UnicodeDecodeError:
            continue  # binary fixtures hold no paths
        problems += escapes(path.relative_to(ROOT), text)
    assert problems == []


#: Escapes the check must catch, written so that this file itself names none of them.
_UP, _P = "." + ".", "parents"
_BAD = [
    f'REALBAGS = Path(__file__).resolve().{_P}[3] / "x"',
    f'p = Path(__file__).parent / "{_UP}" / "{_UP}" / "elsewhere"',
    "data = REPO" + ".parent / 'anything'",
    f'open("{_UP}/data/x.bag")',
    "d = Path('/" + "work/x')",
    'x = base / "shar' + 'ed" / "data"',
]


@pytest.mark.parametrize("line", _BAD)
def test_the_check_catches_escapes(line: str) -> None:
    assert escapes(Path("tests/core/test_x.py"), line), line


def test_the_check_lets_paths_inside_the_root_pass() -> None:
    inside = f'RECORDINGS = Path(__file__).resolve().{_P}[2] / "recordings"\n'
    assert escapes(Path("tests/core/test_x.py"), inside) == []
