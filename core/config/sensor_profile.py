"""Sensor profiles: what measures the person, how often, how late and from where.

Three kinds: a depth camera (Kinect v2), a 2D laser scanner, and ``ideal`` (the scripted
person's footprint itself, for analysis). Every sensor has a rate [Hz], an acquisition latency
``t_acq`` [s] (capture to availability, Eq. 4) and a position uncertainty ``Z_d`` [m]
(ISO/TS 15066) subtracted from the separation it measures.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal, overload

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

from ..errors import InputError
from ..files.loading import read_toml, resolve_path, validate

FloatArray = NDArray[np.float64]
PositiveFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def check_unit_quaternion(quat_xyzw: tuple[float, float, float, float]) -> None:
    """Raise ValueError unless ``quat_xyzw`` is a unit quaternion (within 1e-3)."""
    norm = float(np.linalg.norm(quat_xyzw))
    if not abs(norm - 1.0) <= 1e-3:
        raise ValueError(f"quat_xyzw must be a unit quaternion, its norm is {norm:.6g}")


class Extrinsic(_Strict):
    """Pose of the sensor frame in ``parent_frame`` (the robot base frame)."""

    parent_frame: str = Field("panda_link0", description="frame the pose is expressed in")
    xyz_m: tuple[FiniteFloat, FiniteFloat, FiniteFloat] = Field(
        description="sensor origin in the parent frame [m]"
    )
    quat_xyzw: tuple[FiniteFloat, FiniteFloat, FiniteFloat, FiniteFloat] = Field(
        description="sensor orientation in the parent frame, unit quaternion (x, y, z, w)"
    )

    @model_validator(mode="after")
    def _unit_quaternion(self) -> Extrinsic:
        check_unit_quaternion(self.quat_xyzw)
        return self

    def matrix(self) -> FloatArray:
        """The homogeneous transform base_T_sensor, shape (4, 4)."""
        x, y, z, w = np.asarray(self.quat_xyzw, dtype=np.float64) / np.linalg.norm(self.quat_xyzw)
        R = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = self.xyz_m
        return T


class CameraSpec(_Strict):
    """A pinhole depth camera (optical frame: z forward, x right, y down)."""

    width_px: int = Field(gt=0, le=8192, description="image width [px]")
    height_px: int = Field(gt=0, le=8192, description="image height [px]")
    fov_horizontal_deg: float = Field(
        gt=0.0, lt=180.0, description="horizontal field of view [deg]"
    )
    fov_vertical_deg: float = Field(gt=0.0, lt=180.0, description="vertical field of view [deg]")
    range_min_m: NonNegFloat = Field(description="closest measurable depth [m]")
    range_max_m: PositiveFloat = Field(description="farthest measurable depth [m]")
    noise_std_m: NonNegFloat = Field(0.0, description="depth noise, 1 sigma at 1 m [m]")
    noise_growth_per_m: NonNegFloat = Field(0.0, description="extra noise sigma per metre [m/m]")

    @model_validator(mode="after")
    def _range_ordered(self) -> CameraSpec:
        if not self.range_min_m < self.range_max_m:
            raise ValueError("range_min_m must be below range_max_m")
        return self


class ScannerSpec(_Strict):
    """A 2D laser scanner; the scan plane is the sensor's XY plane."""

    angle_min_deg: float = Field(ge=-180.0, le=180.0, description="first beam angle [deg]")
    angle_max_deg: float = Field(ge=-180.0, le=180.0, description="last beam angle [deg]")
    angle_increment_deg: PositiveFloat = Field(description="angle between beams [deg]")
    range_min_m: NonNegFloat = Field(description="closest measurable range [m]")
    range_max_m: PositiveFloat = Field(description="farthest measurable range [m]")
    noise_std_m: NonNegFloat = Field(0.0, description="range noise, 1 sigma [m]")

    @model_validator(mode="after")
    def _ordered(self) -> ScannerSpec:
        if not self.angle_min_deg < self.angle_max_deg:
            raise ValueError("angle_min_deg must be below angle_max_deg")
        if not self.range_min_m < self.range_max_m:
            raise ValueError("range_min_m must be below range_max_m")
        return self

    @property
    def n_beams(self) -> int:
        return round((self.angle_max_deg - self.angle_min_deg) / self.angle_increment_deg) + 1


class LegSettings(BaseModel):
    """Leg pairing of a scanner at leg height (the rule: :mod:`svcctl.core.perception.legs`)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    step_length_max_m: float = Field(
        0.8, gt=0.0, le=3.0, allow_inf_nan=False,
        description="two leg clusters whose centroids are at most this far apart are one person [m]",
    )  # fmt: skip
    leg_width_max_m: float = Field(
        0.30, gt=0.0, le=2.0, allow_inf_nan=False,
        description="a cluster spanning more than this is not one leg [m]",
    )  # fmt: skip
    torso_radius_m: float = Field(
        0.20, ge=0.0, le=1.0, allow_inf_nan=False,
        description="radius of the body disc around the middle of the legs [m]",
    )  # fmt: skip


class SensorProfile(_Strict):
    """A sensor that measures the person (DESIGN.md: sensor profiles)."""

    name: str = Field(min_length=1)
    kind: Literal["depth_camera", "laser_scanner", "ideal"]
    source: str = Field(min_length=1, description="where the numbers come from")
    rate_hz: PositiveFloat = Field(
        le=1.0e4,
        description="measurement rate [Hz], at most 10 kHz (a simulation delivers every capture)",
    )
    t_acq_s: NonNegFloat = Field(
        description="acquisition latency t_acq, capture to use [s] (Eq. 4)"
    )
    frame_id: str = Field(min_length=1, description="frame id of the sensor's messages")
    position_uncertainty_m: NonNegFloat = Field(
        0.0, description="ISO/TS 15066 Z_d, subtracted from the measured separation [m]"
    )
    camera: CameraSpec | None = None
    scanner: ScannerSpec | None = None
    extrinsic: Extrinsic | None = Field(
        None, description="sensor pose in the robot base frame (or taken from a bag's /tf)"
    )
    legs: LegSettings | None = Field(
        None,
        description="a scan at leg height: pair leg clusters into people (svcctl.core."
        "perception.legs); no table: every cluster is one person",
    )

    @model_validator(mode="after")
    def _kind_has_spec(self) -> SensorProfile:
        if self.kind == "depth_camera" and self.camera is None:
            raise ValueError("a depth_camera needs a [camera] table")
        if self.kind == "laser_scanner" and self.scanner is None:
            raise ValueError("a laser_scanner needs a [scanner] table")
        return self

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @overload
    def require_synthetic(
        self, table: Literal["camera"], what: str
    ) -> tuple[CameraSpec, Extrinsic]: ...
    @overload
    def require_synthetic(
        self, table: Literal["scanner"], what: str
    ) -> tuple[ScannerSpec, Extrinsic]: ...
    def require_synthetic(
        self, table: Literal["camera", "scanner"], what: str
    ) -> tuple[CameraSpec | ScannerSpec, Extrinsic]:
        """The ``[table]`` and ``[extrinsic]`` (the pose in the robot base frame) a synthetic
        ``what`` ("depth camera", "laser scanner") needs from this profile.

        Raises:
            InputError: either is missing (named as ``field``).
        """
        spec: CameraSpec | ScannerSpec | None = self.camera if table == "camera" else self.scanner
        if spec is None:
            raise InputError(
                f"sensor profile {self.name!r} is a {self.kind}, not a {what}: "
                f"it has no [{table}] table",
                field=table,
            )
        if self.extrinsic is None:
            raise InputError(
                f"sensor profile {self.name!r} has no [extrinsic]: a synthetic {what} needs "
                "its pose in the robot base frame",
                field="extrinsic",
            )
        return spec, self.extrinsic


def parse_sensor_profile(data: dict[str, Any], file: str | Path | None = None) -> SensorProfile:
    return validate(SensorProfile, data, file)


def load_sensor_profile(path_or_name: str | Path) -> SensorProfile:
    """Load a sensor profile by bundled name (``kinect-v2``) or by path."""
    path = resolve_path(path_or_name, "svcctl.profiles", "sensor profile")
    return parse_sensor_profile(read_toml(path), path)
