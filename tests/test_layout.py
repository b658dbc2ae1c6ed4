"""The package's shape (issue 17): the layers' dependency rule holds (import-linter's contracts
in ``pyproject.toml``, function-level imports included), imports inside the package are
relative, so the source tree reads as it is installed, and every sub-package folder is one the
wheel ships."""

from __future__ import annotations

import ast
import os
import re
import shutil
import subprocess
import sys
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


def lint_imports(
    config: Path, cwd: Path, pythonpath: Path | None = None
) -> subprocess.CompletedProcess[str]:
    """``lint-imports`` on ``config`` (no cache: nothing is written), run from ``cwd``."""
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    code = "from importlinter.cli import lint_imports_command; lint_imports_command()"
    return subprocess.run(
        [sys.executable, "-c", code, "--no-cache", "--no-logo", str(config)],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_the_import_contracts_hold() -> None:
    done = lint_imports(ROOT / "pyproject.toml", ROOT)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "Contracts: 4 kept, 0 broken." in done.stdout


def _tree_as_installed(dest: Path) -> Path:
    """A copy of the package's sources laid out as installed (``svcctl/core``, ``svcctl/cli``)."""
    skip = shutil.ignore_patterns("__pycache__")
    shutil.copytree(ROOT / "core" / "_package", dest / "svcctl", ignore=skip)
    shutil.copytree(
        ROOT / "core",
        dest / "svcctl" / "core",
        ignore=shutil.ignore_patterns("__pycache__", "_package"),
    )
    shutil.copytree(ROOT / "cli", dest / "svcctl" / "cli", ignore=skip)
    shutil.copy(ROOT / "pyproject.toml", dest / "pyproject.toml")
    return dest


def test_a_forbidden_import_inside_a_function_breaks_the_contracts(tmp_path: Path) -> None:
    """Braking (Eq. 3-6) importing the simulation, hidden in a function: an upward import and
    a cycle (the simulation imports braking)."""
    tree = _tree_as_installed(tmp_path)
    braking = tree / "svcctl" / "core" / "braking" / "capability.py"
    braking.write_text(
        braking.read_text()
        + "\n\ndef _probe() -> None:\n    from ..run import simulation  # noqa\n"
    )
    done = lint_imports(tree / "pyproject.toml", tree, pythonpath=tree)
    assert done.returncode == 1, done.stdout + done.stderr
    out = done.stdout
    assert "svcctl.core.braking is not allowed to import svcctl.core.run" in out
    assert "svcctl.core.braking.capability -> svcctl.core.run.simulation" in out
    assert "Contracts: 2 kept, 2 broken." in out


def test_the_untouched_copy_passes(tmp_path: Path) -> None:
    """The copy itself is sound: only the probe breaks it."""
    tree = _tree_as_installed(tmp_path)
    done = lint_imports(tree / "pyproject.toml", tree, pythonpath=tree)
    assert done.returncode == 0, done.stdout + done.stderr


def test_the_readme_layout_names_every_layer_and_nothing_else() -> None:
    """The README's layout table lists each folder and top-level module under core/."""
    readme = (ROOT / "README.md").read_text()
    section = readme.split("\n## Layout\n", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| `")]
    named = {n for row in rows for n in re.findall(r"`([a-z_]+(?:/|\.py))`", row.split("|")[1])}
    present = {
        p.name + ("/" if p.is_dir() else "")
        for p in (ROOT / "core").iterdir()
        if (p.is_dir() and (p / "__init__.py").exists() and p.name != "_package")
        or (p.suffix == ".py" and p.name != "__init__.py")
    }
    assert named == present
    # the "may import" column names layers of the table (or nothing of svcctl)
    layers = {n.removesuffix("/").removesuffix(".py") for n in present}
    allowed = {w for row in rows for w in re.findall(r"[a-z_]+", row.split("|")[3])}
    assert allowed - {"nothing", "of", "svcctl"} <= layers


def test_the_readme_equation_table_names_functions_and_kernels_that_exist() -> None:
    import importlib

    readme = (ROOT / "README.md").read_text()
    section = readme.split("### Every equation in one place\n", 1)[1].split("\n#", 1)[0]
    rows = [line for line in section.splitlines() if re.match(r"\| \d+ \|", line)]
    assert [row.split("|")[1].strip() for row in rows] == ["3", "4", "5", "6", "7", "9", "10"]
    for row in rows:
        for cell in row.split("|")[3:5]:
            for name in re.findall(r"`((?:[a-z_]+\.)+[a-z_0-9]+)`", cell):
                module, _, attr = f"svcctl.core.{name}".rpartition(".")
                assert callable(getattr(importlib.import_module(module), attr)), name
