"""The package's shape (issue 17): imports inside the package are relative, so the source tree
reads as it is installed, and every sub-package folder is one the wheel ships."""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE_DIRS = (ROOT / "core", ROOT / "cli")
OWN = ("svcctl", "core", "cli")


def absolute_own_imports(text: str, where: str) -> list[str]:
    """The import statements in ``text`` that name svcctl (or a bare repository folder) by an
    absolute name, as ``where:line: module``."""
    found = []
    for node in ast.walk(ast.parse(text, where)):
        names: list[str] = []
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        found += [f"{where}:{node.lineno}: {n}" for n in names if n.split(".")[0] in OWN]
    return found


def test_no_module_inside_the_package_imports_it_by_an_absolute_name() -> None:
    found = [
        line
        for folder in PACKAGE_DIRS
        for path in sorted(folder.rglob("*.py"))
        for line in absolute_own_imports(path.read_text(), str(path.relative_to(ROOT)))
    ]
    assert found == []


def test_the_check_sees_absolute_imports_and_lets_relative_ones_pass() -> None:
    text = (
        "from svcctl.core.errors import InputError\n"
        "import core.fast\n"
        "from .x import y\n"
        "def f():\n"
        "    import svcctl.cli.app\n"
    )
    assert absolute_own_imports(text, "m.py") == [
        "m.py:1: svcctl.core.errors",
        "m.py:2: core.fast",
        "m.py:5: svcctl.cli.app",
    ]


def test_every_package_folder_is_listed_for_the_wheel() -> None:
    """A folder left out of ``[tool.setuptools] packages`` works in the editable install but is
    missing from the wheel."""
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(setuptools["packages"])
    folders = {
        "svcctl." + ".".join(init.parent.relative_to(ROOT).parts)
        for top in ("core", "cli")
        for init in (ROOT / top).rglob("__init__.py")
        if "_package" not in init.parts
    }
    assert folders - listed == set()
