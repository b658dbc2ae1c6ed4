"""The task as a pipeline file describes it: straight segments through waypoints, their
trapezoid's acceleration and speed, the end effector's orientation and the IK seed.

:func:`.task_placement.place_task` places a home-relative task on the robot when the pipeline
is resolved; :func:`svcctl.core.control.trajectory.build_trajectory` turns a placed one into the
trajectory the controller follows.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

PositiveFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = tuple[FiniteFloat, FiniteFloat, FiniteFloat]


class Strict(BaseModel):
    """Every table of a pipeline file: unknown keys are errors, values are frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class SegmentConfig(Strict):
    to_xyz_m: Vec3 = Field(description="end of this straight segment, base frame [m]")


class TrajectoryConfig(Strict):
    relative_to: Literal["base", "home"] = Field(
        "base",
        description="base: start_xyz_m and to_xyz_m are positions in the base frame; home: "
        "offsets [m] (base-frame axes) from the end effector at the robot's home configuration, "
        "whose orientation the task then keeps unless orientation_rpy_rad is given",
    )
    start_xyz_m: Vec3 = Field((0.45, -0.3, 0.4), description="start of the task [m]")
    segments: list[SegmentConfig] = Field(
        default_factory=lambda: [SegmentConfig(to_xyz_m=(0.45, 0.3, 0.4))],
        description="segments after the start; played forward then back when repeat > 0",
    )
    back_and_forth: bool = Field(True, description="play each pass forward then backward")
    repeat: int = Field(4, ge=1, le=10000, description="number of passes")
    acceleration_m_s2: PositiveFloat = Field(0.8, description="trapezoid acceleration [m/s^2]")
    velocity_m_s: PositiveFloat = Field(0.6, description="trapezoid cruise speed [m/s]")
    orientation_rpy_rad: Vec3 | None = Field(
        None,
        description="fixed end-effector orientation in the base frame, roll-pitch-yaw [rad] "
        "(default: the home end effector's with relative_to = 'home', else (pi, 0, 0))",
    )
    q_init_rad: list[float] | None = Field(
        None,
        description="IK seed for the start pose (default: the home configuration with "
        "relative_to = 'home', else mid-range of each joint)",
    )
