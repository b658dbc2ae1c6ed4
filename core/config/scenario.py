"""Approach scripts: where the person is, when, and what goes wrong (DESIGN.md: Approach script).

```toml
name = "walk-in"
duration_s = 20.0
[human]
model = "urdf"          # "urdf" (example-robot-data human, posed) | "cylinder"
[[human.waypoints]]
t = 0.0
xy = [3.0, 0.0]         # robot base frame [m]
[[humans]]              # more people (issue 13), each a table like [human]
model = "cylinder"
[[humans.waypoints]]
t = 0.0
xy = [2.0, 1.0]
[[faults]]
kind = "dropout"        # dropout | latency | nan_points | clutter | absorbing
start_s = 5.0
end_s = 6.0
[sensor_mounts.kinect-v2] # where this cell has the sensor profile "kinect-v2" (optional)
xyz_m = [2.2, 0.0, 1.6]   # its [extrinsic] for runs of this script, robot base frame [m]
quat_xyzw = [0.624631, 0.624631, -0.331415, -0.331415]  # looking at the robot (a tripod)
```

The person's position is piecewise linear between waypoints (held before the first and after
the last); their heading follows the direction of travel.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

from ..files.loading import read_toml, resolve_path, validate
from .sensor_profile import Extrinsic, SensorProfile, check_unit_quaternion

FloatArray = NDArray[np.float64]
NonNegFloat = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
PositiveFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Waypoint(_Strict):
    t: NonNegFloat = Field(description="time [s] since the start of the run")
    xy: tuple[FiniteFloat, FiniteFloat] = Field(
        description="person's position in the robot base frame [m]"
    )


class Gesture(_Strict):
    """The person reaches toward a point with one arm between ``start_s`` and ``end_s``."""

    start_s: NonNegFloat
    end_s: NonNegFloat
    toward_xyz: tuple[FiniteFloat, FiniteFloat, FiniteFloat] = Field(
        description="target point, base frame [m]"
    )
    arm: Literal["left", "right"] = "right"


class HumanSpec(_Strict):
    model: Literal["urdf", "cylinder"] = Field(
        "urdf", description="posed example-robot-data human, or a simple cylinder"
    )
    height_m: PositiveFloat = Field(1.75, description="standing height [m]")
    shoulder_width_m: PositiveFloat = Field(0.45, description="footprint major axis [m]")
    body_depth_m: PositiveFloat = Field(0.28, description="footprint minor axis [m]")
    waypoints: list[Waypoint] = Field(min_length=1)
    gestures: list[Gesture] = Field(default_factory=list)

    @model_validator(mode="after")
    def _times_increase(self) -> HumanSpec:
        ts = [w.t for w in self.waypoints]
        for k in range(1, len(ts)):
            if not ts[k] > ts[k - 1]:
                raise ValueError(
                    f"waypoint times must increase: waypoint {k + 1} has t={ts[k]} "
                    f"after t={ts[k - 1]}"
                )
        return self


class Fault(_Strict):
    """A sensor fault between ``start_s`` and ``end_s``."""

    kind: Literal["dropout", "latency", "nan_points", "clutter", "absorbing"] = Field(
        description="absorbing: the people's surfaces return nothing (black clothing a "
        "time-of-flight sensor gets no return from): their points read NaN"
    )
    start_s: NonNegFloat
    end_s: NonNegFloat
    latency_s: NonNegFloat = Field(0.0, description="extra delay of each message (latency) [s]")
    fraction: float = Field(0.0, ge=0.0, le=1.0, description="share of points lost (nan_points)")
    points: int = Field(0, ge=0, description="spurious points per frame (clutter)")

    @model_validator(mode="after")
    def _ordered(self) -> Fault:
        if not self.end_s > self.start_s:
            raise ValueError(f"end_s ({self.end_s}) must be after start_s ({self.start_s})")
        return self

    def active(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.end_s


class SensorMount(_Strict):
    """Where a script's cell has a sensor: that profile's ``[extrinsic]`` for runs of the
    script (the sensor's intrinsics, rate, latency and Z_d stay the profile's)."""

    xyz_m: tuple[FiniteFloat, FiniteFloat, FiniteFloat] = Field(
        description="sensor origin in the robot base frame [m]"
    )
    quat_xyzw: tuple[FiniteFloat, FiniteFloat, FiniteFloat, FiniteFloat] = Field(
        description="sensor orientation in the robot base frame, unit quaternion (x, y, z, w)"
    )
    parent_frame: str | None = Field(
        None, min_length=1, description="frame the pose is in; none: the profile's own"
    )
    source: str = Field("", description="why there (e.g. a tripod beside the cell)")

    @model_validator(mode="after")
    def _unit_quaternion(self) -> SensorMount:
        check_unit_quaternion(self.quat_xyzw)
        return self

    def extrinsic(self, sensor: SensorProfile) -> Extrinsic:
        """``sensor``'s extrinsic moved here (its parent frame unless this names one)."""
        frame = self.parent_frame
        if frame is None:
            frame = sensor.extrinsic.parent_frame if sensor.extrinsic else "panda_link0"
        return Extrinsic(parent_frame=frame, xyz_m=self.xyz_m, quat_xyzw=self.quat_xyzw)


class ApproachScript(_Strict):
    name: str = Field(min_length=1)
    description: str = ""
    expect: str = Field("", description="the behaviour this script is expected to produce")
    duration_s: PositiveFloat = Field(
        le=3600.0, description="length of the run [s], at most an hour (stored at 1 kHz)"
    )
    human: HumanSpec | None = Field(None, description="no [human] table: nobody comes")
    humans: list[HumanSpec] = Field(
        default_factory=list,
        description="[[humans]]: more people, each a table like [human] (which is person 1)",
    )
    faults: list[Fault] = Field(default_factory=list)
    sensor_mounts: dict[Annotated[str, Field(min_length=1)], SensorMount] = Field(
        default_factory=dict,
        description="[sensor_mounts.NAME]: where this script's cell has the sensor profile "
        "named NAME (e.g. kinect-v2 on a tripod beside the cell); a run of the script with "
        "that sensor uses this pose, any other sensor keeps its profile's",
    )

    @property
    def people(self) -> list[HumanSpec]:
        """Everyone in the script: ``[human]`` first, then each ``[[humans]]`` table."""
        return ([self.human] if self.human is not None else []) + list(self.humans)

    def faults_at(self, t_s: float, kind: str) -> list[Fault]:
        return [f for f in self.faults if f.kind == kind and f.active(t_s)]


def human_xy(spec: HumanSpec, t_s: float) -> FloatArray:
    """The person's position [m] at time ``t_s``: piecewise linear through the waypoints."""
    ts = [w.t for w in spec.waypoints]
    xs = [w.xy[0] for w in spec.waypoints]
    ys = [w.xy[1] for w in spec.waypoints]
    return np.array([np.interp(t_s, ts, xs), np.interp(t_s, ts, ys)])


def human_velocity(spec: HumanSpec, t_s: float) -> FloatArray:
    """The person's velocity [m/s] at ``t_s`` (zero outside the waypoints' span)."""
    w = spec.waypoints
    for k in range(1, len(w)):
        if w[k - 1].t <= t_s < w[k].t:
            d = np.subtract(w[k].xy, w[k - 1].xy)
            return np.asarray(d / (w[k].t - w[k - 1].t), dtype=np.float64)
    return np.zeros(2)


def human_heading(spec: HumanSpec, t_s: float) -> float:
    """Facing direction [rad]: the direction of the current (or last) segment of travel."""
    w = spec.waypoints
    heading = math.pi  # default: facing -x, toward a robot at the origin from +x
    for k in range(1, len(w)):
        d = np.subtract(w[k].xy, w[k - 1].xy)
        if np.hypot(*d) > 1e-9:
            heading = math.atan2(d[1], d[0])
            if w[k].t > t_s:
                break
    return heading


def max_human_speed(spec: HumanSpec) -> float:
    """The fastest segment of the script [m/s]."""
    w = spec.waypoints
    return max(
        (
            float(np.hypot(*np.subtract(w[k].xy, w[k - 1].xy))) / (w[k].t - w[k - 1].t)
            for k in range(1, len(w))
        ),
        default=0.0,
    )


def parse_approach_script(data: dict[str, Any], file: str | Path | None = None) -> ApproachScript:
    return validate(ApproachScript, data, file)


def load_approach_script(path_or_name: str | Path) -> ApproachScript:
    """Load an approach script by bundled name (in ``recordings/``) or by path."""
    path = resolve_path(path_or_name, "svcctl.recordings", "approach script")
    return parse_approach_script(read_toml(path), path)
