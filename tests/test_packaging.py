"""Packaging smoke test: build the wheel, install it in a clean venv, run ``svcctl`` elsewhere.

How the clean venv gets svcctl's dependencies without the network:

- The venv is created with ``--without-pip`` and *without* ``--system-site-packages``: a venv
  made from inside a venv is based on the base interpreter, whose site-packages is not the one
  holding pinocchio, numpy, ...
- The wheel is installed first, into the still empty venv, by the test interpreter's own pip
  (``pip --python NEW_PYTHON install --no-deps --no-index WHEEL``), so pip never sees the
  development install of svcctl and never touches the development environment.
- Only then a ``.pth`` hook in the new venv appends the development site-packages to
  ``sys.path`` and runs its ``.pth`` files (cmeel's, which puts pinocchio on the path), *except*
  ``__editable__*`` ones: the editable finder that maps ``svcctl`` to the repository is never
  installed. The new venv's own site-packages comes first on ``sys.path``, so ``import svcctl``
  must resolve to the installed wheel, which the test asserts.

The wheel is built from a copy of the source tree in tmp_path (setuptools writes ``build/`` and
``*.egg-info`` next to the sources; tests must not write into the repository). Without build
isolation when this interpreter already has the build-system requirements (offline); otherwise
pip builds in an isolated environment from its configured index.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from pathlib import Path
from typing import Any

from packaging.requirements import Requirement

REPO = Path(__file__).parents[1]
PYPROJECT: dict[str, Any] = tomllib.loads((REPO / "pyproject.toml").read_text())
SETUPTOOLS: dict[str, Any] = PYPROJECT["tool"]["setuptools"]

HOOK = '''\
"""Test-only: make the development environment's packages (not svcctl) importable."""
import os
import sys

DEV = {dev!r}
if DEV not in sys.path:
    sys.path.append(DEV)
    for name in sorted(os.listdir(DEV)):
        if not name.endswith(".pth") or name.startswith("__editable__"):
            continue
        with open(os.path.join(DEV, name), encoding="utf-8") as f:
            for line in f:
                line = line.rstrip()
                if not line or line.startswith("#"):
                    continue
                if line.startswith(("import ", "import\\t")):
                    exec(line)
                elif os.path.exists(os.path.join(DEV, line)):
                    sys.path.append(os.path.join(DEV, line))
'''


def run(cmd: list[str], cwd: Path, **kw: Any) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        cmd, cwd=cwd, capture_output=True, text=True, timeout=300, check=False, **kw
    )


def build_requirements_met() -> bool:
    """Whether this interpreter has every ``build-system.requires`` (then build offline)."""
    for spec in PYPROJECT["build-system"]["requires"]:
        req = Requirement(spec)
        try:
            version = importlib.metadata.version(req.name)
        except importlib.metadata.PackageNotFoundError:
            return False
        if not req.specifier.contains(version, prereleases=True):
            return False
    return True


def source_packages() -> dict[str, Path]:
    """Every regular package (folder with ``__init__.py``) under the package-dir mapping."""
    roots = {pkg: REPO / d for pkg, d in SETUPTOOLS["package-dir"].items()}
    root_dirs = {p.resolve() for p in roots.values()}
    found: dict[str, Path] = {}
    for pkg, root in roots.items():
        for init in sorted(root.rglob("__init__.py")):
            folder = init.parent
            if folder.resolve() in root_dirs and folder != root:
                continue  # another mapping's root (core/_package is svcctl itself)
            if any(p.resolve() in root_dirs for p in folder.parents if root in p.parents):
                continue  # inside another mapping's root
            rel = folder.relative_to(root).parts
            if "__pycache__" in rel:
                continue
            found[".".join((pkg, *rel))] = folder
    return found


def copy_sources(dest: Path) -> Path:
    """The files the build needs, without caches or earlier build output."""
    src = dest / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        if (REPO / name).is_file():
            shutil.copy2(REPO / name, src / name)
    tops = {Path(d).parts[0] for d in SETUPTOOLS["package-dir"].values()}
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", "build")
    for top in sorted(tops):
        shutil.copytree(REPO / top, src / top, ignore=ignore)
    return src


def build_wheel(tmp_path: Path) -> Path:
    src = copy_sources(tmp_path)
    dist = tmp_path / "dist"
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", str(dist)]
    if build_requirements_met():
        cmd += ["--no-build-isolation", "--no-index"]
    r = run([*cmd, str(src)], cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    (wheel,) = dist.glob("svcctl-*.whl")
    return wheel


def make_venv(tmp_path: Path, wheel: Path) -> tuple[Path, Path]:
    """A fresh venv with the wheel installed and the dev dependencies visible; (python, bin)."""
    env = tmp_path / "venv"
    r = run([sys.executable, "-m", "venv", "--without-pip", str(env)], cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    bindir = env / ("Scripts" if sys.platform == "win32" else "bin")
    py = bindir / ("python.exe" if sys.platform == "win32" else "python")
    pip = [sys.executable, "-m", "pip", "--python", str(py)]
    r = run([*pip, "install", "--no-deps", "--no-index", str(wheel)], cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    site = Path(
        run(
            [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp_path
        ).stdout.strip()
    )
    dev_site = sysconfig.get_paths()["purelib"]
    (site / "_svcctl_test_deps.py").write_text(HOOK.format(dev=dev_site))
    (site / "_svcctl_test_deps.pth").write_text("import _svcctl_test_deps\n")
    return py, bindir


def test_every_source_package_is_listed_in_pyproject() -> None:
    """A package left out of ``packages`` works in the editable install but not in the wheel."""
    missing = sorted(set(source_packages()) - set(SETUPTOOLS["packages"]))
    assert missing == [], f"add to [tool.setuptools] packages in pyproject.toml: {missing}"


def test_wheel_installs_and_runs_from_elsewhere(tmp_path: Path) -> None:
    wheel = build_wheel(tmp_path)
    names = set(zipfile.ZipFile(wheel).namelist())

    # Every listed package, the bundled profiles and the typing marker are in the wheel; the
    # repository folders never appear as top-level packages.
    for pkg in SETUPTOOLS["packages"]:
        assert "/".join(pkg.split(".")) + "/__init__.py" in names, pkg
    profiles = REPO / SETUPTOOLS["package-dir"]["svcctl.profiles"]
    for toml in sorted(profiles.rglob("*.toml")):
        rel = toml.relative_to(profiles).as_posix()
        assert f"svcctl/profiles/{rel}" in names, f"profile {rel} is not in the wheel"
    assert "svcctl/py.typed" in names
    assert "svcctl/core/commands/verify_limits.py" in names
    assert "svcctl/cli/verify_limits.py" in names
    assert not any(n.startswith(("core/", "cli/", "profiles/")) for n in names)

    py, bindir = make_venv(tmp_path, wheel)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}

    probe = run(
        [
            str(py),
            "-c",
            "import json, sys, svcctl, svcctl.cli.main, svcctl.core.commands.verify_limits, "
            "svcctl.profiles; from importlib import resources; "
            "print(json.dumps({'files': [svcctl.__file__, svcctl.cli.main.__file__, "
            "svcctl.core.commands.verify_limits.__file__, svcctl.profiles.__file__], "
            "'tomls': sorted(p.name for p in resources.files('svcctl.profiles').iterdir() "
            "if p.name.endswith('.toml')), "
            "'finders': [type(f).__name__ if not isinstance(f, type) else f.__name__ "
            "for f in sys.meta_path]}))",
        ],
        cwd=elsewhere,
        env=env,
    )
    assert probe.returncode == 0, probe.stderr
    info = json.loads(probe.stdout)
    env_root = py.parent.parent.resolve()
    for f in info["files"]:
        path = Path(f).resolve()
        assert env_root in path.parents, f"{f} is not from the new venv"
        assert "site-packages" in path.parts, f
        assert REPO.resolve() not in path.parents, f"{f} comes from the repository"
    assert "_EditableFinder" not in info["finders"]
    assert info["tomls"] == sorted(p.name for p in (REPO / "profiles").glob("*.toml"))

    script = bindir / ("svcctl.exe" if sys.platform == "win32" else "svcctl")
    r = run([str(script), "verify-limits", "franka-panda", "--json"], cwd=elsewhere, env=env)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["valid"] is True
    assert doc["limiting_joint"] == "panda_joint2"
    assert abs(doc["worst_case_stop_time_s"] - 0.295) < 1e-12
    assert abs(doc["braking_start_distance_m"]["kinect-v2"] - 0.5216) < 1e-12
    assert Path(doc["file"]).resolve().is_relative_to(env_root)
    assert "Traceback" not in r.stderr
