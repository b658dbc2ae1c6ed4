r"""What ``simulate`` needs from a robot profile, checked by ``verify-limits`` beforehand.

A sheet ``verify-limits`` calls valid must run ``svcctl simulate --robot SHEET`` with the bundled
default pipeline. :func:`check_model` therefore builds what a run builds and reports what fails,
as problems instead of exceptions:

- the kinematic model (URDF, joint order, 1-dof joints) and the end-effector frame;
- the collision model (meshes found and readable, supported shapes) and its capsules, of which
  it reports the count and how many were fitted to meshes / boxes;
- the home configuration (``[model] home_rad`` or the SRDF's ``home`` / ``default`` state):
  present, inside the sheet's position limits, and not singular: the end-effector Jacobian's
  smallest singular value at home must be at least :data:`SINGULAR_VALUE_MIN`;
- the bundled paper experiment's task, placed on the home end effector, reachable
  (:func:`svcctl.core.config.task_placement.place_task`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError, Problem
from ..robot.profile import RobotProfile

#: Smallest singular value of the 6 x n end-effector Jacobian [m/rad, rad/rad] at home below which
#: the home configuration counts as singular (the task's first moves would need huge speeds).
SINGULAR_VALUE_MIN = 1e-2


@dataclass(frozen=True)
class ModelCheck:
    """The model checks' problems and what they found (None where they could not get to)."""

    problems: list[Problem] = field(default_factory=list)
    capsules: int | None = None
    fitted_capsules: int | None = None
    collision_urdf: str | None = None
    home_rad: list[float] | None = None
    home_source: str | None = None
    home_min_singular_value: float | None = None


def _problems(exc: InputError, file: str, field_name: str) -> list[Problem]:
    return [
        Problem(p.message, p.file or file, p.field or field_name, p.joint) for p in exc.problems
    ]


def check_model(profile: RobotProfile, file: str) -> ModelCheck:
    """Every check of the module doc on a schema-valid profile."""
    from ..config.pipeline import DEFAULT_PIPELINE, PipelineFile
    from ..config.task_placement import place_task
    from ..robot.body import RobotBody
    from ..robot.kinematics import Kinematics
    from ..robot.model import home_configuration

    problems: list[Problem] = []
    try:
        kin: Kinematics | None = Kinematics(profile)
    except InputError as exc:
        kin = None
        problems += _problems(exc, file, "model.urdf")
    capsules = fitted = None
    coll = None
    try:
        coll = str(profile.collision_urdf_path())
        body = RobotBody(profile)
        capsules, fitted = len(body.names), body.fitted
    except InputError as exc:
        problems += _problems(exc, file, "model.collision_urdf")
    try:
        home = home_configuration(profile)
    except InputError as exc:
        problems += _problems(exc, file, "model.home_rad")
        return ModelCheck(problems, capsules, fitted, coll)
    lim = profile.arrays()
    inside = True
    for i, name in enumerate(profile.joint_names):
        q = float(home.q[i])
        if not lim.q_min[i] <= q <= lim.q_max[i]:
            inside = False
            problems.append(
                Problem(
                    f"home configuration ({home.source}): {q!r} rad is outside the joint's "
                    f"range [{float(lim.q_min[i])!r}, {float(lim.q_max[i])!r}] rad",
                    file,
                    "model.home_rad",
                    name,
                )
            )
    sv_min = None
    if kin is not None:
        kin.update(home.q)
        sv_min = float(np.linalg.svd(kin.jacobian(), compute_uv=False).min())
        if sv_min < SINGULAR_VALUE_MIN:
            problems.append(
                Problem(
                    f"home configuration ({home.source}) is singular: the end-effector "
                    f"Jacobian's smallest singular value is {sv_min:.3g} (< "
                    f"{SINGULAR_VALUE_MIN:g}); set [model] home_rad away from the singularity",
                    file,
                    "model.home_rad",
                )
            )
        elif inside:
            from ..files.loading import read_toml, resolve_path

            path = resolve_path(DEFAULT_PIPELINE, "svcctl.profiles.pipelines", "pipeline")
            cfg = PipelineFile.model_validate(read_toml(path))
            try:
                place_task(
                    cfg.trajectory,
                    profile,
                    file=str(path),
                    margin_rad=cfg.controller.position_margin_rad,
                )
            except InputError as exc:
                problems += [
                    Problem(
                        f"the bundled {DEFAULT_PIPELINE} task, placed on the home end effector "
                        f"({home.source}), cannot run: {p.field}: {p.message}",
                        file,
                        "model.home_rad",
                    )
                    for p in exc.problems
                ]
    return ModelCheck(
        problems, capsules, fitted, coll, [float(x) for x in home.q], home.source, sv_min
    )
