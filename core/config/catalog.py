"""The bundled profiles, by kind: what `svcctl profiles` lists and what a bare name resolves to.

Robot and sensor profiles share one folder (``svcctl.profiles``) and are told apart by their
content (a sensor profile has ``kind``, a robot profile ``joints``); pipelines, approach
scripts (scenarios) and campaign specs each have their own package. A kind whose package is not
installed (campaigns before that command exists) is simply absent from the listing.
"""

from __future__ import annotations

import importlib.util
import tomllib
from dataclasses import dataclass
from importlib import resources
from typing import Any

#: Where each kind of bundled file lives (campaigns: the first of these packages that exists).
PROFILE_PACKAGE = "svcctl.profiles"
PIPELINE_PACKAGE = "svcctl.profiles.pipelines"
SCENARIO_PACKAGE = "svcctl.recordings"
CAMPAIGN_PACKAGES = ("svcctl.profiles.campaigns", "svcctl.campaigns")


@dataclass(frozen=True)
class BundledProfile:
    """One bundled file: its name (what ``--robot`` etc. accept), kind and one-line summary."""

    kind: str
    name: str
    summary: str
    file: str

    def as_dict(self) -> dict[str, str]:
        return {"name": self.name, "summary": self.summary, "file": self.file}


def _package_exists(package: str) -> bool:
    try:
        return importlib.util.find_spec(package) is not None
    except ModuleNotFoundError:
        return False


def _entries(package: str) -> list[tuple[str, str, dict[str, Any]]]:
    """(name, file, parsed TOML) of every ``*.toml`` in ``package``; unreadable files parse
    as ``{}`` (they are still listed: loading one by name reports its error)."""
    out = []
    for item in sorted(resources.files(package).iterdir(), key=lambda p: p.name):
        if not item.name.endswith(".toml") or not item.is_file():
            continue
        try:
            data = tomllib.loads(item.read_text(encoding="utf-8"))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError, OSError):
            data = {}
        out.append((item.name.removesuffix(".toml"), str(item), data))
    return out


def _summary(data: dict[str, Any], width: int = 90) -> str:
    """The file's ``description`` (or ``source``): its first sentence, at most ``width`` chars."""
    for key in ("description", "source"):
        v = data.get(key)
        if isinstance(v, str) and v:
            first = v.split(". ")[0].strip()
            return first if len(first) <= width else first[: width - 3].rstrip() + "..."
    return ""


def _profile_kind(data: dict[str, Any]) -> str:
    if "joints" in data or "model" in data:
        return "robots"
    if "kind" in data:
        return "sensors"
    return "other"


def bundled_profiles() -> dict[str, list[BundledProfile]]:
    """Every bundled name by kind: ``robots``, ``sensors``, ``pipelines``, ``scenarios`` and,
    when installed, ``campaigns``; each list sorted by name."""
    kinds: dict[str, list[BundledProfile]] = {
        "robots": [],
        "sensors": [],
        "pipelines": [],
        "scenarios": [],
    }
    for name, file, data in _entries(PROFILE_PACKAGE):
        kind = _profile_kind(data)
        kinds.setdefault(kind, []).append(BundledProfile(kind, name, _summary(data), file))
    for kind, package in (("pipelines", PIPELINE_PACKAGE), ("scenarios", SCENARIO_PACKAGE)):
        for name, file, data in _entries(package):
            kinds[kind].append(BundledProfile(kind, name, _summary(data), file))
    for package in CAMPAIGN_PACKAGES:
        if _package_exists(package):
            kinds["campaigns"] = [
                BundledProfile("campaigns", name, _summary(data), file)
                for name, file, data in _entries(package)
            ]
            break
    return kinds
