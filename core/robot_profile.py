"""Robot limit sheets: the TOML format of DESIGN.md, validated with pydantic.

A profile gives, per joint, the position range [rad], the maximum velocity [rad/s],
acceleration [rad/s^2] and jerk [rad/s^3] (and optionally torque [N m] and torque rate
[N m/s]). The braking math (Eq. 3-6) uses it through :class:`JointArrays`, the same numbers as
float64 vectors in joint order.
"""

from __future__ import annotations

import importlib.metadata
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, model_validator

from svcctl.core.config_loading import read_toml, resolve_path, validate
from svcctl.core.errors import InputError

FloatArray = NDArray[np.float64]

_ERD_PREFIX = "example-robot-data:"
_ERD_URDFS = {
    "panda": "panda_description/urdf/panda.urdf",
    "panda_collision": "panda_description/urdf/panda_collision.urdf",
    "human": "human_description/robots/human.urdf",
}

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
        description="URDF whose collision geometry is the robot's body (self-filter, workspace)",
    )


class RobotProfile(BaseModel):
    """A robot's limit sheet (DESIGN.md: Robot profile)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(min_length=1)
    source: str = Field(min_length=1, description="where the numbers come from")
    model: ModelRef
    joints: list[JointSheet] = Field(min_length=1)

    _base_dir: Path | None = PrivateAttr(default=None)

    @model_validator(mode="after")
    def _unique_names(self) -> RobotProfile:
        names = [j.name for j in self.joints]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"joint names must be unique, repeated: {', '.join(dup)}")
        return self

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
        """The URDF with the robot's collision geometry (defaults to ``*_collision.urdf``)."""
        if self.model.collision_urdf is not None:
            return resolve_urdf(self.model.collision_urdf, self._base_dir)
        main = self.urdf_path()
        sibling = main.with_name(main.stem + "_collision.urdf")
        return sibling if sibling.is_file() else main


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


def resolve_urdf(ref: str, base_dir: Path | None) -> Path:
    """``example-robot-data:panda`` to the URDF inside that wheel; a path relative to base_dir."""
    if ref.startswith(_ERD_PREFIX):
        key = ref.removeprefix(_ERD_PREFIX)
        if key not in _ERD_URDFS:
            raise InputError(
                f"unknown example-robot-data model {key!r} (known: {', '.join(sorted(_ERD_URDFS))})",
                field="model.urdf",
            )
        try:
            dist = importlib.metadata.distribution("example-robot-data")
        except importlib.metadata.PackageNotFoundError as exc:  # pragma: no cover - a dependency
            raise InputError("example-robot-data is not installed", field="model.urdf") from exc
        path = Path(
            str(dist.locate_file(f"cmeel.prefix/share/example-robot-data/robots/{_ERD_URDFS[key]}"))
        )
    else:
        path = Path(ref)
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
    if not path.is_file():
        raise InputError(f"URDF not found: {path}", field="model.urdf")
    return path


def parse_robot_profile(data: dict[str, Any], file: str | Path | None = None) -> RobotProfile:
    """Validate an already-parsed TOML document into a :class:`RobotProfile`."""
    profile = validate(RobotProfile, data, file)
    if file is not None:
        profile._base_dir = Path(file).resolve().parent
    return profile


def load_robot_profile(path_or_name: str | Path) -> RobotProfile:
    """Load a robot profile by bundled name (``franka-panda``) or by path.

    Raises :class:`~svcctl.core.errors.InputError` for an unreadable file or TOML syntax error and
    :class:`~svcctl.core.errors.ProfileInvalid` (listing every problem) for a bad profile.
    """
    path = resolve_path(path_or_name, "svcctl.profiles", "robot profile")
    return parse_robot_profile(read_toml(path), path)
