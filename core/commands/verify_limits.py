r"""Auditing a robot limit sheet before it is used anywhere else (``svcctl verify-limits``).

:func:`check_robot_sheet` reads a robot profile and collects *every* problem at once, as
:class:`~svcctl.core.errors.Problem` records naming the joint and the field:

- schema problems (pydantic): unknown keys, non-positive limits, swapped ``position_min`` /
  ``position_max``, missing keys;
- physics against the URDF (pinocchio): the joint exists (and is not fixed), the position range
  lies inside the URDF's, ``velocity_max`` and ``torque_max`` are not above the URDF's
  ``velocityLimit`` / ``effortLimit``; the end effector frame exists;
- unit-mistake heuristics (:mod:`svcctl.core.commands.unit_checks`, thresholds in its table): limits in
  degrees (position, velocity, acceleration, jerk), a jerk limit below the acceleration limit
  (a jerk ramp :math:`t_{slope} = a_i / j_i` longer than 1 s, Eq. 2), and in each sensor
  profile a latency in milliseconds, a field of view in radians, a range in millimetres;
- what ``simulate`` needs (:mod:`svcctl.core.commands.model_checks`): the kinematic and collision
  models (meshes, capsules), the home configuration (inside the limits, not singular) and the
  bundled task reachable from it.

Comparisons with the URDF tolerate the rounding of published figures (:func:`urdf_tolerance`),
and every number printed is the shortest text that reads back as the same float.

The URDF checks also run when the schema fails, on the raw joint entries that can be read.

For the sheet's braking capability it gives, per joint, the worst-case stop time of Eq. 3 at
full speed, :math:`t_{stop,i} = \dot q_{max,i} / a_i + 2.5\, a_i / j_i` [s], and the braking
travel of that stop [rad] (:func:`~svcctl.core.braking.capability.worst_case_rollout`); the limiting
joint is the argmax. For each sensor, braking from full speed must begin when the person is
:math:`v_h (t_{stop} + \Delta t + t_{acq})` [m] from the workspace circle (Eq. 4 inverted).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from pydantic import ValidationError

from ..braking.capability import stopping_times, worst_case_rollout
from ..braking.discrete import discrete_worst_stop_s
from ..config.sensor_profile import load_sensor_profile
from ..errors import InputError, Problem
from ..files.loading import problems_from_validation, read_toml, resolve_path
from ..robot.model import build_model
from ..robot.profile import (
    JointArrays,
    JointSheet,
    RobotProfile,
    parse_robot_profile,
    resolve_urdf,
)
from .model_checks import ModelCheck, check_model
from .unit_checks import (
    POSITION_DEG_SUSPECT,
    VELOCITY_DEG_SUSPECT,
    exact,
    joint_unit_problems,
    sensor_unit_problems,
)

__all__ = [
    "POSITION_DEG_SUSPECT",
    "URDF_TOLERANCE",
    "VELOCITY_DEG_SUSPECT",
    "LimitReport",
    "check_robot_sheet",
]

#: Relative tolerance when comparing the sheet with the URDF: a URDF figure copied to 5
#: decimals (6.28319 for 6.28318530718) is the same figure.
URDF_TOLERANCE = 1e-5


def urdf_tolerance(limit: float) -> float:
    """How far a sheet value may pass the URDF's ``limit`` (round-off): 1e-5 max(1, |limit|)."""
    return URDF_TOLERANCE * max(1.0, abs(limit))


@dataclass(frozen=True)
class JointRow:
    """One joint of the sheet with its worst-case braking figures."""

    name: str
    position_min: float  # [rad]
    position_max: float  # [rad]
    velocity_max: float  # [rad/s]
    acceleration_max: float  # [rad/s^2]
    jerk_max: float  # [rad/s^3]
    torque_max: float | None  # [N m]
    torque_rate_max: float | None  # [N m/s]
    worst_case_stop_time_s: float  # Eq. 3 at full speed [s]
    braking_travel_rad: float  # displacement during that stop [rad]

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "position_min": self.position_min,
            "position_max": self.position_max,
            "velocity_max": self.velocity_max,
            "acceleration_max": self.acceleration_max,
            "jerk_max": self.jerk_max,
            "torque_max": self.torque_max,
            "torque_rate_max": self.torque_rate_max,
            "worst_case_stop_time_s": self.worst_case_stop_time_s,
            "braking_travel_rad": self.braking_travel_rad,
        }


@dataclass(frozen=True)
class SensorBraking:
    """Where braking from full speed must begin for one sensor."""

    name: str
    t_acq_s: float  # acquisition latency [s]
    braking_start_distance_m: float  # v_h (t_stop + dt + t_acq) [m]


@dataclass(frozen=True)
class LimitReport:
    """What :func:`check_robot_sheet` found. ``valid`` when no problem was found.

    ``worst_case_stop_time_s``, ``limiting_joint`` and ``sensors`` are only filled when every
    joint entry could be read (a stop time over a subset of the joints would understate it).
    """

    file: str
    robot: str | None
    problems: tuple[Problem, ...]
    joints: tuple[JointRow, ...]
    worst_case_stop_time_s: float | None
    limiting_joint: str | None
    sensors: tuple[SensorBraking, ...]
    v_h: float  # [m/s]
    dt: float  # [s]
    #: what simulate needs: collision capsules, home configuration (svcctl.core.commands.model_checks)
    model: ModelCheck = field(default_factory=ModelCheck)

    @property
    def valid(self) -> bool:
        return not self.problems

    def as_dict(self) -> dict[str, Any]:
        """The report as the JSON document of ``svcctl verify-limits --json``."""
        return {
            "file": self.file,
            "robot": self.robot,
            "valid": self.valid,
            "problems": [p.as_dict() for p in self.problems],
            "joints": [j.as_dict() for j in self.joints],
            "worst_case_stop_time_s": self.worst_case_stop_time_s,
            "limiting_joint": self.limiting_joint,
            "v_h_m_per_s": self.v_h,
            "dt_s": self.dt,
            "braking_start_distance_m": {s.name: s.braking_start_distance_m for s in self.sensors},
            "collision_capsules": self.model.capsules,
            "fitted_capsules": self.model.fitted_capsules,
            "collision_urdf": self.model.collision_urdf,
            "home_rad": self.model.home_rad,
            "home_source": self.model.home_source,
            "home_min_singular_value": self.model.home_min_singular_value,
        }


def _num(entry: dict[str, Any], key: str) -> float | None:
    """``entry[key]`` when it is a finite number (not a bool), else None."""
    v = entry.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        return None
    return float(v)


def _raw_joints(data: dict[str, Any]) -> list[dict[str, Any]]:
    joints = data.get("joints")
    if not isinstance(joints, list):
        return []
    return [j for j in joints if isinstance(j, dict)]


def _unit_problems(entry: dict[str, Any], joint: str, file: str) -> list[Problem]:
    """Heuristics for limits given in the wrong unit (:mod:`svcctl.core.commands.unit_checks`)."""
    return joint_unit_problems(entry, joint, file)


def _urdf_joint_problems(
    model: Any, entry: dict[str, Any], joint: str, file: str, urdf: str
) -> list[Problem]:
    """The sheet's limits of one joint against the URDF's."""
    if not model.existJointName(joint):
        if model.existFrame(joint, pin.FrameType.FIXED_JOINT):
            return [Problem(f"is a fixed joint in {urdf}, it cannot move", file, "name", joint)]
        known = ", ".join(model.names[1:])
        return [
            Problem(f"no joint of that name in {urdf} (its joints: {known})", file, "name", joint)
        ]
    jm = model.joints[model.getJointId(joint)]
    if jm.nq != 1 or jm.nv != 1:
        return []  # multi-dof joints have no scalar limits to compare
    iq, iv = jm.idx_q, jm.idx_v
    lower = float(model.lowerPositionLimit[iq])
    upper = float(model.upperPositionLimit[iq])
    out = []
    q_min, q_max = _num(entry, "position_min"), _num(entry, "position_max")
    if q_min is not None and math.isfinite(lower) and q_min < lower - urdf_tolerance(lower):
        out.append(
            Problem(
                f"{exact(q_min)} rad is below the URDF's lower limit {exact(lower)} rad",
                file,
                "position_min",
                joint,
            )
        )
    if q_max is not None and math.isfinite(upper) and q_max > upper + urdf_tolerance(upper):
        out.append(
            Problem(
                f"{exact(q_max)} rad is above the URDF's upper limit {exact(upper)} rad",
                file,
                "position_max",
                joint,
            )
        )
    for key, limit, what, unit in (
        ("velocity_max", float(model.velocityLimit[iv]), "velocity", "rad/s"),
        ("torque_max", float(model.effortLimit[iv]), "effort", "N m"),
    ):
        v = _num(entry, key)
        if (
            v is not None
            and math.isfinite(limit)
            and limit > 0.0
            and v > limit + urdf_tolerance(limit)
        ):
            out.append(
                Problem(
                    f"{exact(v)} {unit} is above the URDF's {what} limit {exact(limit)} {unit}",
                    file,
                    key,
                    joint,
                )
            )
    return out


def _urdf_problems(
    data: dict[str, Any], base_dir: Path, joints: list[dict[str, Any]], file: str
) -> list[Problem]:
    """Every check against the URDF the sheet names (none when it names none readable)."""
    model_ref = data.get("model")
    if not isinstance(model_ref, dict) or not isinstance(model_ref.get("urdf"), str):
        return []  # the schema check reports the missing model.urdf
    try:
        urdf = resolve_urdf(model_ref["urdf"], base_dir)
    except InputError as exc:
        return [Problem(exc.problems[0].message, file, "model.urdf")]
    try:
        model = build_model(urdf)
    except InputError as exc:
        return [Problem(exc.problems[0].message, file, "model.urdf")]
    out = []
    ee = model_ref.get("end_effector")
    if isinstance(ee, str) and ee and not model.existFrame(ee):
        out.append(Problem(f"no frame {ee!r} in {urdf.name}", file, "model.end_effector"))
    for entry in joints:
        name = entry.get("name")
        if isinstance(name, str) and name:
            out.extend(_urdf_joint_problems(model, entry, name, file, urdf.name))
    return out


#: Slack on the discrete stop against Eq. 3 [s] (round-off only).
DISCRETE_STOP_TOLERANCE_S = 1e-9
#: Jerk ramps a / j longer than this [s] are not rolled out period by period (see below).
MAX_CHECKED_RAMP_S = 1.0


def _discrete_stop_problems(sheets: list[JointSheet], dt: float, file: str) -> list[Problem]:
    """Eq. 3 must bound the stop of the robot as the controller drives it: the rate limiter holds
    the acceleration per period of ``dt`` (issue 14). When the period is long against a / j the
    discrete stop from Eq. 3's worst state outlasts Eq. 3, and every figure built on it (Eq. 5's
    band, the braking start distance) understates what the joint needs."""
    if dt <= 0.0:
        return []
    out = []
    for s in sheets:
        A, j = s.acceleration_max, s.jerk_max
        if A / j > MAX_CHECKED_RAMP_S:
            continue  # a jerk ramp of seconds: the unit heuristic reports it; Eq. 3's 2.5 a/j
            # margin then dwarfs the period (the discrete stop exceeds Eq. 3 only for a/j < dt)
        excess, speed = discrete_worst_stop_s(s.velocity_max, A, j, dt)
        if excess > DISCRETE_STOP_TOLERANCE_S:
            eq3 = speed / A + 2.5 * A / j
            out.append(
                Problem(
                    f"at the {dt * 1e3:g} ms control period the rate-limited joint needs "
                    f"{(eq3 + excess) * 1e3:.4g} ms to stop from {speed:.4g} rad/s still "
                    f"accelerating at {A:g} rad/s^2, longer than Eq. 3's {eq3 * 1e3:.4g} ms: "
                    f"the jerk ramp a/j = {A / j * 1e3:.3g} ms is too short against the period "
                    "for Eq. 3-5 to bound the discrete stop (is jerk_max too high?)",
                    file,
                    "jerk_max",
                    s.name,
                )
            )
    return out


def _rows(sheets: list[JointSheet]) -> tuple[JointRow, ...]:
    if not sheets:
        return ()
    lim = JointArrays.from_sheets(sheets)
    t_stop = stopping_times(lim.qd_max, lim)
    return tuple(
        JointRow(
            name=s.name,
            position_min=s.position_min,
            position_max=s.position_max,
            velocity_max=s.velocity_max,
            acceleration_max=s.acceleration_max,
            jerk_max=s.jerk_max,
            torque_max=s.torque_max,
            torque_rate_max=s.torque_rate_max,
            worst_case_stop_time_s=float(t_stop[i]),
            braking_travel_rad=worst_case_rollout(i, lim).travel_rad,
        )
        for i, s in enumerate(sheets)
    )


def check_robot_sheet(
    path_or_name: str | Path,
    sensors: list[str | Path],
    v_h: float = 1.6,
    dt: float = 0.001,
) -> LimitReport:
    """Audit a robot limit sheet (bundled name or path) and its braking capability.

    ``sensors`` are sensor profiles (bundled names or paths); ``v_h`` [m/s] is the person's
    assumed speed and ``dt`` [s] the controller period.

    Raises :class:`~svcctl.core.errors.InputError` (exit code 2) when the sheet or a sensor
    profile cannot be read (missing file, TOML syntax error with line and column) or when
    ``v_h`` / ``dt`` are out of range. Everything wrong *inside* a readable sheet is returned
    in :attr:`LimitReport.problems` instead.
    """
    if not (math.isfinite(v_h) and v_h > 0.0):
        raise InputError(f"must be a positive speed [m/s], got {v_h}", field="v_h")
    if not (math.isfinite(dt) and dt >= 0.0):
        raise InputError(f"must be a non-negative period [s], got {dt}", field="dt")
    path = resolve_path(path_or_name, "svcctl.profiles", "robot profile")
    data = read_toml(path)
    sensor_profiles = [load_sensor_profile(s) for s in sensors]
    file = str(path)

    problems: list[Problem] = []
    profile: RobotProfile | None = None
    try:
        RobotProfile.model_validate(data)
        profile = parse_robot_profile(data, path)
    except ValidationError as exc:
        problems.extend(problems_from_validation(exc, data, file))

    raw = _raw_joints(data)
    for entry in raw:
        name = entry.get("name")
        if isinstance(name, str) and name:
            problems.extend(_unit_problems(entry, name, file))
    urdf_problems = _urdf_problems(data, path.resolve().parent, raw, file)
    problems.extend(urdf_problems)
    model = _model_check(profile, file, urdf_problems)
    problems.extend(model.problems)
    problems.extend(_sensor_problems(sensors))

    # One joint's problems together, in file order; sheet-level problems first.
    # (a name that is not a string, e.g. a list, is reported by the validation above)
    order = {
        e["name"]: i for i, e in reversed(list(enumerate(raw))) if isinstance(e.get("name"), str)
    }
    problems.sort(key=lambda p: -1 if p.joint is None else order.get(p.joint, len(raw)))

    sheets: list[JointSheet] = []
    for entry in raw:
        try:
            sheets.append(JointSheet.model_validate(entry))
        except ValidationError:
            continue  # already reported by the whole-profile validation above
    rows = _rows(sheets)
    problems.extend(_discrete_stop_problems(sheets, dt, file))
    problems.sort(key=lambda p: -1 if p.joint is None else order.get(p.joint, len(raw)))
    name = data.get("name")
    robot = name if isinstance(name, str) else None

    entries = data.get("joints")
    if not (rows and isinstance(entries, list) and len(rows) == len(entries)):
        return LimitReport(file, robot, tuple(problems), rows, None, None, (), v_h, dt, model=model)
    t_stop = [r.worst_case_stop_time_s for r in rows]
    k = int(np.argmax(t_stop))
    sensors_out = tuple(
        SensorBraking(s.name, s.t_acq_s, v_h * (t_stop[k] + dt + s.t_acq_s))
        for s in sensor_profiles
    )
    return LimitReport(
        file=file,
        robot=robot,
        problems=tuple(problems),
        joints=rows,
        worst_case_stop_time_s=t_stop[k],
        limiting_joint=rows[k].name,
        sensors=sensors_out,
        v_h=v_h,
        dt=dt,
        model=model,
    )


def _model_check(
    profile: RobotProfile | None, file: str, urdf_problems: list[Problem]
) -> ModelCheck:
    """:func:`~svcctl.core.commands.model_checks.check_model` once the schema and the URDF checks pass
    (it needs a consistent model; before that it would repeat their problems)."""
    if profile is None or urdf_problems:
        return ModelCheck()
    return check_model(profile, file)


def _sensor_problems(sensors: list[str | Path]) -> list[Problem]:
    """Unit mistakes in each sensor profile (:func:`~svcctl.core.commands.unit_checks.sensor_unit_problems`)."""
    out = []
    for ref in sensors:
        path = resolve_path(ref, "svcctl.profiles", "sensor profile")
        out.extend(sensor_unit_problems(load_sensor_profile(path), str(path)))
    return out
