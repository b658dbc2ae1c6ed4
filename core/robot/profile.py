"""Robot limit sheets: the TOML format of DESIGN.md, validated with pydantic.

A profile gives, per joint, the position range [rad], the maximum velocity [rad/s],
acceleration [rad/s^2] and jerk [rad/s^3] (and optionally torque [N m] and torque rate
[N m/s]). The braking math (Eq. 3-6) uses it through :class:`JointArrays`, the same numbers as
float64 vectors in joint order.
"""

from __future__ import annotations

import functools
import importlib.metadata
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, model_validator

from ..errors import InputError
from ..files.loading import read_toml, resolve_path, validate

FloatArray = NDArray[np.float64]

_ERD_PREFIX = "example-robot-data:"
#: Where the example-robot-data wheel (6.x, data only) keeps its robot descriptions.
_ERD_SHARE = "cmeel.prefix/share"
_ERD_ROBOTS = "example-robot-data/robots"

PositiveFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]


class JointSheet(BaseModel):
    """The limits of one joint, as published by the manufacturer."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(min_length=1, description="joint name, as in the URDF")
    position_min: FiniteFloat = Field(description="lower position limit [rad]")
    position_max: FiniteFloat = Field(description="upper position limit [rad]")
    velocity_max: PositiveFloat = Field(description="maximum absolute velocity [rad/s]")
    acceleration_max: PositiveFloat = Field(description="maximum absolute acceleration [rad/s^2]")
    jerk_max: PositiveFloat = Field(description="maximum absolute jerk [rad/s^3]")
    torque_max: PositiveFloat | None = Field(None, description="maximum absolute torque [N m]")
    torque_rate_max: PositiveFloat | None = Field(
        None, description="maximum absolute torque rate [N m/s]"
    )

    @model_validator(mode="after")
    def _range_ordered(self) -> JointSheet:
        if not self.position_min < self.position_max:
            raise ValueError(
                f"position_min ({self.position_min}) must be below position_max "
                f"({self.position_max}); are they swapped?"
            )
        return self


class ModelRef(BaseModel):
    """Where the robot's kinematics come from."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    urdf: str = Field(
        description="'example-robot-data:NAME' or a URDF path, relative to the profile file"
    )
    end_effector: str = Field(min_length=1, description="frame tracked by the task")
    collision_urdf: str | None = Field(
        None,
        description="override: a URDF (same refs as urdf) whose collision geometry is the "
        "robot's body (self-filter, workspace, monitor); default: the urdf's own geometry",
    )
    srdf: str | None = Field(
        None,
        description="SRDF with the home group state (path relative to this file); default: the "
        "URDF's ../srdf/<name>.srdf or <name>.srdf beside it",
    )
    home_rad: list[FiniteFloat] | None = Field(
        None,
        description="home configuration, one value per profile joint [rad]; default: the "
        "SRDF's group state 'home' or 'default'",
    )


class RobotProfile(BaseModel):
    """A robot's limit sheet (DESIGN.md: Robot profile)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(min_length=1)
    source: str = Field(min_length=1, description="where the numbers come from")
    model: ModelRef
    joints: list[JointSheet] = Field(min_length=1)

    _base_dir: Path | None = PrivateAttr(default=None)
    _file: str | None = PrivateAttr(default=None)

    @model_validator(mode="after")
    def _unique_names(self) -> RobotProfile:
        names = [j.name for j in self.joints]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"joint names must be unique, repeated: {', '.join(dup)}")
        return self

    @model_validator(mode="after")
    def _home_length(self) -> RobotProfile:
        if self.model.home_rad is not None and len(self.model.home_rad) != len(self.joints):
            raise ValueError(
                f"model.home_rad has {len(self.model.home_rad)} values, the profile has "
                f"{len(self.joints)} joints (one value per [[joints]] entry, in order)"
            )
        return self

    @property
    def file(self) -> str | None:
        """The profile's TOML file (None for a profile built in memory)."""
        return self._file

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def n(self) -> int:
        """Number of actuated joints."""
        return len(self.joints)

    def arrays(self) -> JointArrays:
        """The limits as float64 vectors in joint order."""
        return JointArrays.from_sheets(self.joints)

    def urdf_path(self) -> Path:
        """The kinematic URDF, resolved (example-robot-data or relative to the profile)."""
        return resolve_urdf(self.model.urdf, self._base_dir)

    def collision_urdf_path(self) -> Path:
        """The URDF whose collision geometry is the robot's body: ``model.collision_urdf`` when
        given (an override, e.g. the Panda's hand-made capsules), else the kinematic URDF."""
        if self.model.collision_urdf is not None:
            return resolve_urdf(
                self.model.collision_urdf, self._base_dir, field="model.collision_urdf"
            )
        return self.urdf_path()

    def srdf_path(self) -> Path | None:
        """The SRDF holding the home group state, or None when there is none."""
        if self.model.srdf is not None:
            path = Path(self.model.srdf)
            if not path.is_absolute() and self._base_dir is not None:
                path = self._base_dir / path
            if not path.is_file():
                raise InputError(f"SRDF not found: {path}", file=self._file, field="model.srdf")
            return path
        return find_srdf(self.urdf_path())


@dataclass(frozen=True)
class JointArrays:
    """A robot profile's limits as vectors, shape (n,), in joint order."""

    names: tuple[str, ...]
    q_min: FloatArray  # [rad]
    q_max: FloatArray  # [rad]
    qd_max: FloatArray  # [rad/s]
    qdd_max: FloatArray  # [rad/s^2]
    qddd_max: FloatArray  # [rad/s^3]

    @staticmethod
    def from_sheets(joints: list[JointSheet]) -> JointArrays:
        def vec(attr: str) -> FloatArray:
            a = np.array([getattr(j, attr) for j in joints], dtype=np.float64)
            a.setflags(write=False)
            return a

        return JointArrays(
            names=tuple(j.name for j in joints),
            q_min=vec("position_min"),
            q_max=vec("position_max"),
            qd_max=vec("velocity_max"),
            qdd_max=vec("acceleration_max"),
            qddd_max=vec("jerk_max"),
        )

    @property
    def n(self) -> int:
        return len(self.names)


def erd_share_dir() -> Path:
    """The folder holding ``example-robot-data/`` (the package dir of its ``package://`` URIs)."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as exc:  # pragma: no cover - a dependency
        raise InputError("example-robot-data is not installed", field="model.urdf") from exc
    return Path(str(dist.locate_file(_ERD_SHARE)))


@functools.cache
def erd_models() -> dict[str, Path]:
    """Every robot description the installed example-robot-data ships, by name.

    Found by reading its ``robots/`` folder: each ``*.urdf`` is named by its file stem
    (``ur5_robot``, ``xarm7``, ``panda_collision``); a stem ending in ``_robot`` is also known
    without it (``ur5``) unless that name is taken. A stem found in two descriptions is only
    known qualified, ``DESCRIPTION/STEM`` (``anymal_c_simple_description/anymal``); every model
    is also known by that qualified name.
    """
    root = erd_share_dir() / _ERD_ROBOTS
    found = sorted(root.glob("*/**/*.urdf")) if root.is_dir() else []
    by_stem: dict[str, list[Path]] = {}
    out: dict[str, Path] = {}
    for path in found:
        desc = path.relative_to(root).parts[0]
        by_stem.setdefault(path.stem, []).append(path)
        out[f"{desc}/{path.stem}"] = path
    for stem, paths in by_stem.items():
        if len(paths) == 1:
            out[stem] = paths[0]
    for stem, paths in by_stem.items():
        short = stem.removesuffix("_robot")
        if short != stem and len(paths) == 1 and short not in by_stem:
            out[short] = paths[0]
    return out


def erd_names() -> list[str]:
    """The short names of :func:`erd_models` (qualified names only where a stem repeats)."""
    models = erd_models()
    short = [n for n in models if "/" not in n]
    qualified = [n for n in models if "/" in n and n.split("/", 1)[1] not in models]
    return sorted(short) + sorted(qualified)


def resolve_urdf(ref: str, base_dir: Path | None, field: str = "model.urdf") -> Path:
    """``example-robot-data:NAME`` to that URDF inside the wheel (:func:`erd_models`); any other
    string is a path, relative to ``base_dir``."""
    if ref.startswith(_ERD_PREFIX):
        key = ref.removeprefix(_ERD_PREFIX)
        models = erd_models()
        if key not in models:
            raise InputError(
                f"unknown example-robot-data model {key!r}; the installed example-robot-data "
                f"ships: {', '.join(erd_names())}",
                field=field,
            )
        path = models[key]
    else:
        path = Path(ref)
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
    if not path.is_file():
        raise InputError(f"URDF not found: {path}", field=field)
    return path


def package_dirs(urdf: Path) -> list[str]:
    """Folders searched for ``package://NAME/...`` URIs: example-robot-data's share folder and
    the URDF's ancestors (``.../NAME_description/urdf/x.urdf`` finds ``package://NAME_description``)
    (pinocchio also searches ``ROS_PACKAGE_PATH``)."""
    dirs = [str(erd_share_dir())]
    for parent in list(urdf.resolve().parents)[:4]:
        dirs.append(str(parent))
    return dirs


def find_srdf(urdf: Path) -> Path | None:
    """The SRDF that goes with a URDF: ``../srdf/STEM.srdf`` (example-robot-data's layout, also
    with a trailing ``_robot`` dropped: ``ur5_robot.urdf`` -> ``ur5.srdf``) or ``STEM.srdf``
    beside it; None when there is none."""
    stems = [urdf.stem]
    if urdf.stem.endswith("_robot"):
        stems.append(urdf.stem.removesuffix("_robot"))
    for stem in stems:
        for cand in (urdf.parent.parent / "srdf" / f"{stem}.srdf", urdf.with_name(f"{stem}.srdf")):
            if cand.is_file():
                return cand
    return None


def parse_robot_profile(data: dict[str, Any], file: str | Path | None = None) -> RobotProfile:
    """Validate an already-parsed TOML document into a :class:`RobotProfile`."""
    profile = validate(RobotProfile, data, file)
    if file is not None:
        profile._base_dir = Path(file).resolve().parent
        profile._file = str(file)
    return profile


def load_robot_profile(path_or_name: str | Path) -> RobotProfile:
    """Load a robot profile by bundled name (``franka-panda``) or by path.

    Raises :class:`~svcctl.core.errors.InputError` for an unreadable file or TOML syntax error and
    :class:`~svcctl.core.errors.ProfileInvalid` (listing every problem) for a bad profile.
    """
    path = resolve_path(path_or_name, "svcctl.profiles", "robot profile")
    return parse_robot_profile(read_toml(path), path)
