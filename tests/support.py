"""Helpers that several test modules share (on the test path via pytest's ``pythonpath``)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from ruckig import ControlInterface, InputParameter, Result, Ruckig, Trajectory

if TYPE_CHECKING:
    from svcctl.core.robot_body import RobotBody

#: The bundled Franka Panda limit sheet.
BUNDLED_PANDA = Path(__file__).parents[1] / "profiles" / "franka-panda.toml"


def capsule_end_speeds(body: RobotBody, q: np.ndarray, step: float = 1e-6) -> np.ndarray:
    """(n, K): how fast each capsule's faster end moves per unit of each joint at q [m/rad],
    by forward differences of ``step`` [rad]."""
    c0 = body.capsules(q)
    out = np.empty((len(q), len(c0.radius)))
    for i in range(len(q)):
        dq = np.zeros(len(q))
        dq[i] = step
        c1 = body.capsules(q + dq)
        out[i] = (
            np.maximum(np.linalg.norm(c1.a - c0.a, axis=1), np.linalg.norm(c1.b - c0.b, axis=1))
            / step
        )
    return out


def ruckig_stop_trajectory(qd: float, qdd: float, a_max: float, j_max: float) -> Trajectory | None:
    """Ruckig's time-optimal stop of one joint from (qd, qdd), velocity interface; None from
    rest."""
    if qd == 0.0 and qdd == 0.0:
        return None
    otg = Ruckig(1)
    inp = InputParameter(1)
    inp.control_interface = ControlInterface.Velocity
    inp.current_position = [0.0]
    inp.current_velocity = [qd]
    inp.current_acceleration = [qdd]
    inp.target_velocity = [0.0]
    inp.target_acceleration = [0.0]
    inp.max_velocity = [abs(qd) + 10.0]  # not binding in the velocity interface
    inp.max_acceleration = [a_max]
    inp.max_jerk = [j_max]
    traj = Trajectory(1)
    assert otg.calculate(inp, traj) == Result.Working
    return traj


def ruckig_stop(qd: float, qdd: float, a_max: float, j_max: float) -> tuple[float, float]:
    """Ruckig's time-optimal stop of one joint from (qd, qdd): (duration [s], travel [rad]),
    velocity interface; (0, 0) from rest."""
    traj = ruckig_stop_trajectory(qd, qdd, a_max, j_max)
    if traj is None:
        return 0.0, 0.0
    pos, vel, acc = traj.at_time(traj.duration)
    assert abs(vel[0]) < 1e-9
    assert abs(acc[0]) < 1e-6
    return float(traj.duration), float(pos[0])


def sheet(tmp_path: Path, *edits: tuple[str, str], name: str = "robot.toml") -> Path:
    """The bundled Panda sheet with each (old, new) replaced once, written to tmp_path."""
    text = BUNDLED_PANDA.read_text()
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    f = tmp_path / name
    f.write_text(text)
    return f


def cylinder_script(
    name: str, duration_s: float, waypoints: list[tuple[float, tuple[float, float]]]
) -> str:
    """An approach script (TOML text) of a cylinder person through (t [s], (x, y) [m])
    waypoints in the robot base frame."""
    lines = [f'name = "{name}"', f"duration_s = {duration_s!r}", "[human]", 'model = "cylinder"']
    for t, (x, y) in waypoints:
        lines += ["[[human.waypoints]]", f"t = {t!r}", f"xy = [{x!r}, {y!r}]"]
    return "\n".join(lines) + "\n"
