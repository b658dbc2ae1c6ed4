"""Loading a robot profile's URDF with pinocchio: every failure is bad input naming the element.

:func:`build_model` and :func:`build_collision` wrap ``pinocchio.buildModelFromUrdf`` and
``buildGeomFromUrdf`` (``package://`` URIs found through
:func:`svcctl.core.robot.profile.package_dirs`). A broken URDF, a missing or unreadable mesh, an
unknown frame is an :class:`~svcctl.core.errors.InputError` (exit 2) naming the file and the
link / mesh / frame, never an internal error. The URDF's collision meshes are checked before
pinocchio loads them (:func:`collision_meshes`), so a missing one names its link.

:func:`home_configuration` gives the robot's home configuration: ``[model] home_rad``, else the
SRDF's group state ``home`` (or ``default``).
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..errors import InputError
from .profile import RobotProfile, package_dirs

FloatArray = NDArray[np.float64]

#: SRDF group states taken as the home configuration, in order of preference.
HOME_STATES = ("home", "default")


def _short(msg: str) -> str:
    """pinocchio's multi-line C++ messages, on one line."""
    lines = [ln.strip() for ln in str(msg).splitlines() if ln.strip()]
    keep = [ln for ln in lines if not ln.startswith(("From file:", "in function:", "at line:"))]
    return " ".join(keep or lines)


#: A ``continuous`` joint is loaded as a revolute one with these limits [rad], so every profile
#: joint has one position coordinate; the sheet's position_min / position_max bound it.
CONTINUOUS_LIMIT_RAD = 1000.0


def _parse(urdf: Path, file: str | None, field: str) -> ET.Element:
    try:
        return ET.parse(urdf).getroot()
    except ET.ParseError as exc:
        raise InputError(
            f"pinocchio cannot load the URDF: {urdf} is not valid XML ({exc})",
            file=file,
            field=field,
        ) from exc
    except OSError as exc:
        raise InputError(
            f"pinocchio cannot load the URDF: cannot read {urdf}: {exc}", file=file, field=field
        ) from exc


def continuous_as_revolute(urdf: Path, root: ET.Element) -> str | None:
    """The URDF's text with each ``continuous`` joint made ``revolute`` (limits
    +-:data:`CONTINUOUS_LIMIT_RAD`) and each mesh filename made absolute (the text is loaded
    from a string, without the file's folder); None when there is no continuous joint."""
    joints = [j for j in root.iter("joint") if j.get("type") == "continuous"]
    if not joints:
        return None
    for j in joints:
        j.set("type", "revolute")
        limit = j.find("limit")
        if limit is None:
            limit = ET.SubElement(j, "limit", {"effort": "0", "velocity": "0"})
        limit.set("lower", repr(-CONTINUOUS_LIMIT_RAD))
        limit.set("upper", repr(CONTINUOUS_LIMIT_RAD))
    dirs = _search_dirs(urdf)
    for mesh in root.iter("mesh"):
        found = _resolve_uri(mesh.get("filename", ""), urdf, dirs)
        if found is not None:
            mesh.set("filename", str(found))
    return ET.tostring(root, encoding="unicode")


def build_model(urdf: Path, *, file: str | None = None, field: str = "model.urdf") -> pin.Model:
    """``pinocchio.buildModelFromUrdf`` (continuous joints loaded as revolute ones,
    :func:`continuous_as_revolute`); a URDF it cannot read is an InputError naming it."""
    xml = continuous_as_revolute(urdf, _parse(urdf, file, field))
    try:
        if xml is not None:
            return pin.buildModelFromXML(xml)
        return pin.buildModelFromUrdf(str(urdf))
    except (ValueError, RuntimeError) as exc:
        raise InputError(
            f"pinocchio cannot load the URDF: {urdf}: {_short(str(exc))}", file=file, field=field
        ) from exc


def _search_dirs(urdf: Path) -> list[str]:
    """Where ``package://`` URIs are looked for: :func:`package_dirs` and ``ROS_PACKAGE_PATH``."""
    extra = [p for p in os.environ.get("ROS_PACKAGE_PATH", "").split(":") if p]
    return package_dirs(urdf) + extra


@dataclass(frozen=True)
class MeshRef:
    """One ``<collision><geometry><mesh>`` of a URDF: its link, URI and the file it names."""

    link: str
    uri: str
    path: Path | None  # None: not found


def _resolve_uri(uri: str, urdf: Path, dirs: list[str]) -> Path | None:
    if uri.startswith("package://"):
        rest = uri.removeprefix("package://")
        for d in dirs:
            cand = Path(d) / rest
            if cand.is_file():
                return cand
        return None
    if uri.startswith("file://"):
        cand = Path(unquote(uri.removeprefix("file://")))
    else:
        cand = Path(uri)
        if not cand.is_absolute():
            cand = urdf.parent / cand
    return cand if cand.is_file() else None


def collision_meshes(urdf: Path) -> list[MeshRef]:
    """Every collision mesh the URDF names, with the file it resolves to (None if missing)."""
    try:
        root = ET.parse(urdf).getroot()
    except (ET.ParseError, OSError):
        return []  # build_model reports it
    dirs = _search_dirs(urdf)
    out = []
    for link in root.iter("link"):
        for mesh in link.findall("./collision/geometry/mesh"):
            uri = mesh.get("filename", "")
            out.append(MeshRef(link.get("name", "?"), uri, _resolve_uri(uri, urdf, dirs)))
    return out


def build_collision(
    model: pin.Model, urdf: Path, *, file: str | None = None, field: str = "model.urdf"
) -> pin.GeometryModel:
    """The URDF's collision geometry (``package://`` resolved); a missing mesh names its link."""
    meshes = collision_meshes(urdf)
    for m in meshes:
        if m.path is None:
            raise InputError(
                f"link {m.link!r} of {urdf}: collision mesh {m.uri!r} not found "
                f"(package dirs: {', '.join(package_dirs(urdf))})",
                file=file,
                field=field,
            )
    xml = continuous_as_revolute(urdf, _parse(urdf, file, field))
    try:
        if xml is not None:
            return pin.buildGeomFromUrdfString(
                model, xml, pin.COLLISION, package_dirs=package_dirs(urdf)
            )
        return pin.buildGeomFromUrdf(
            model, str(urdf), pin.COLLISION, package_dirs=package_dirs(urdf)
        )
    except (ValueError, RuntimeError) as exc:
        msg = _short(str(exc))
        links = [m.link for m in meshes if m.path is not None and str(m.path) in str(exc)]
        where = f"link {links[0]!r} of " if links else ""
        raise InputError(
            f"{where}{urdf}: cannot load the collision geometry: {msg}", file=file, field=field
        ) from exc


def srdf_group_states(srdf: Path, *, file: str | None = None) -> dict[str, dict[str, float]]:
    """``{state name: {joint: value [rad]}}`` of an SRDF's ``<group_state>`` elements."""
    try:
        root = ET.parse(srdf).getroot()
    except (ET.ParseError, OSError) as exc:
        raise InputError(
            f"cannot read the SRDF {srdf}: {exc}", file=file, field="model.srdf"
        ) from exc
    out: dict[str, dict[str, float]] = {}
    for gs in root.iter("group_state"):
        values: dict[str, float] = {}
        for j in gs.findall("joint"):
            try:
                values[j.get("name", "")] = float((j.get("value") or "").split()[0])
            except (ValueError, IndexError) as exc:
                raise InputError(
                    f"SRDF {srdf}: group_state {gs.get('name')!r}, joint {j.get('name')!r}: "
                    f"value {j.get('value')!r} is not a number",
                    file=file,
                    field="model.srdf",
                ) from exc
        out.setdefault(gs.get("name", ""), {}).update(values)
    return out


@dataclass(frozen=True)
class Home:
    """A home configuration q (n,) [rad] in profile joint order, and where it came from."""

    q: FloatArray
    source: str


def home_configuration(profile: RobotProfile) -> Home:
    """``[model] home_rad``, else the SRDF's group state ``home`` / ``default``.

    Raises InputError (exit 2) naming ``model.home_rad`` when there is neither, or when the SRDF
    state leaves a profile joint out.
    """
    if profile.model.home_rad is not None:
        return Home(np.array(profile.model.home_rad, dtype=np.float64), "model.home_rad")
    srdf = profile.srdf_path()
    n = profile.n
    if srdf is not None:
        states = srdf_group_states(srdf, file=profile.file)
        for name in HOME_STATES:
            if name in states:
                values = states[name]
                missing = [j for j in profile.joint_names if j not in values]
                if missing:
                    raise InputError(
                        f"the SRDF {srdf} group state {name!r} has no value for "
                        f"{', '.join(missing)}; set [model] home_rad = [...] ({n} values)",
                        file=profile.file,
                        field="model.home_rad",
                    )
                q = np.array([values[j] for j in profile.joint_names], dtype=np.float64)
                return Home(q, f"SRDF {srdf.name} group state {name!r}")
        where = f"the SRDF {srdf} has no group state {' or '.join(map(repr, HOME_STATES))}"
    else:
        where = "no SRDF found beside the URDF (or set [model] srdf)"
    raise InputError(
        f"no home configuration: set [model] home_rad = [...] ({n} values, rad, in joint "
        f"order); {where}",
        file=profile.file,
        field="model.home_rad",
    )
