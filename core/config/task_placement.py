r"""Placing the task on the robot: home-relative waypoints, and a reachability check before the run.

A pipeline's ``[trajectory]`` with ``relative_to = "home"`` gives its waypoints as offsets from
the end effector at the robot's home configuration (:func:`svcctl.core.robot.model.home_configuration`),
along the base frame's axes, and keeps the home end effector's orientation unless
``orientation_rpy_rad`` is given. The bundled paper experiment is written that way (two 0.6 m
segments parallel to Y, centred on the home end effector), so it runs on any arm: the Panda's
home puts its hand at (0.45, 0, 0.4) m pointing down, the paper's geometry.

:func:`place_task` turns the trajectory into base-frame coordinates (``relative_to = "base"``,
the orientation and the IK seed filled in), so a resolved pipeline is absolute and the rest of
the code never sees offsets. It then checks, before anything runs, that every waypoint and the
straight path between consecutive ones can be reached inside the joint limits (less the
controller's ``position_margin_rad``): damped least-squares IK from the seed, continued along
the path every :data:`PATH_STEP_M`. A waypoint out of reach is an InputError (exit 2) naming it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..errors import InputError
from ..robot.kinematics import Kinematics, Pose, rpy_matrix
from ..robot.model import home_configuration
from ..robot.profile import RobotProfile
from .task import SegmentConfig, TrajectoryConfig

FloatArray = NDArray[np.float64]

#: Default orientation of a base-frame task: the tool pointing down (roll = pi).
DEFAULT_RPY_RAD = (math.pi, 0.0, 0.0)
#: Spacing of the reachability samples along each straight segment [m].
PATH_STEP_M = 0.05


def _fmt(v: FloatArray | tuple[float, ...]) -> str:
    return "(" + ", ".join(f"{float(x):.4f}" for x in v) + ")"


def place_task(
    traj: TrajectoryConfig, robot: RobotProfile, *, file: str | None, margin_rad: float = 0.0
) -> tuple[TrajectoryConfig, dict[str, Any] | None]:
    """The trajectory in base-frame coordinates, checked reachable; and how it was placed.

    Raises InputError naming ``model.home_rad`` (no home configuration) or the waypoint
    (``trajectory.start_xyz_m``, ``trajectory.segments[k].to_xyz_m``) the robot cannot reach.
    """
    kin = Kinematics(robot)
    lim = robot.arrays()
    placement: dict[str, Any] | None = None
    seed = np.array(traj.q_init_rad) if traj.q_init_rad else None
    if traj.relative_to == "home":
        home = home_configuration(robot)
        _check_home_in_limits(home.q, robot)
        pose = kin.forward(home.q)
        p0 = pose.p
        start = tuple(float(x) for x in p0 + np.array(traj.start_xyz_m))
        segments = [
            SegmentConfig(to_xyz_m=tuple(float(x) for x in p0 + np.array(s.to_xyz_m)))
            for s in traj.segments
        ]
        rpy = traj.orientation_rpy_rad
        if rpy is None:
            rpy = tuple(float(x) for x in pin.rpy.matrixToRpy(pose.R))  # type: ignore[assignment]
        if seed is None:
            seed = home.q
        placement = {
            "relative_to": "home",
            "home_rad": [float(x) for x in home.q],
            "home_source": home.source,
            "home_end_effector_xyz_m": [float(x) for x in p0],
        }
        traj = traj.model_copy(
            update={
                "relative_to": "base",
                "start_xyz_m": start,
                "segments": segments,
                "orientation_rpy_rad": rpy,
                "q_init_rad": [float(x) for x in seed],
            }
        )
    elif traj.orientation_rpy_rad is None:
        traj = traj.model_copy(update={"orientation_rpy_rad": DEFAULT_RPY_RAD})
    if seed is None:
        seed = 0.5 * (lim.q_min + lim.q_max)
    _check_reachable(traj, kin, robot, seed, file, margin_rad, placement is not None)
    return traj, placement


def _check_home_in_limits(q: FloatArray, robot: RobotProfile) -> None:
    lim = robot.arrays()
    for i, name in enumerate(robot.joint_names):
        if not lim.q_min[i] <= q[i] <= lim.q_max[i]:
            raise InputError(
                f"home configuration: {float(q[i])!r} rad is outside the joint's range "
                f"[{float(lim.q_min[i])!r}, {float(lim.q_max[i])!r}] rad",
                file=robot.file,
                field="model.home_rad",
                joint=name,
            )


def _check_reachable(
    traj: TrajectoryConfig,
    kin: Kinematics,
    robot: RobotProfile,
    seed: FloatArray,
    file: str | None,
    margin_rad: float,
    relative: bool,
) -> None:
    """IK through every waypoint and along each straight segment (module doc)."""
    lim = robot.arrays()
    lo = np.minimum(lim.q_min + margin_rad, 0.5 * (lim.q_min + lim.q_max))
    hi = np.maximum(lim.q_max - margin_rad, 0.5 * (lim.q_min + lim.q_max))
    R = rpy_matrix(traj.orientation_rpy_rad or DEFAULT_RPY_RAD)
    points = [np.array(traj.start_xyz_m)] + [np.array(s.to_xyz_m) for s in traj.segments]
    fields = ["trajectory.start_xyz_m"] + [
        f"trajectory.segments[{k}].to_xyz_m" for k in range(len(traj.segments))
    ]
    how = " (home end effector + offset)" if relative else ""
    q = np.array(seed, dtype=np.float64)
    prev: FloatArray | None = None
    for k, (p, field) in enumerate(zip(points, fields, strict=True)):
        samples = [p]
        if prev is not None:
            n = max(1, math.ceil(float(np.linalg.norm(p - prev)) / PATH_STEP_M))
            samples = [prev + (p - prev) * (i / n) for i in range(1, n + 1)]
        for x in samples:
            try:
                q = kin.inverse(Pose(R, x), q, lo, hi)
            except InputError:
                at = "" if x is p else f" on the straight path to it, at {_fmt(x)} m"
                raise InputError(
                    f"waypoint {k} {_fmt(p)} m{how} is out of reach of {robot.name}{at}: no "
                    f"configuration inside the joint limits (less {margin_rad:g} rad) puts "
                    f"{robot.model.end_effector} there with the task's orientation",
                    file=file,
                    field=field,
                ) from None
        prev = p
