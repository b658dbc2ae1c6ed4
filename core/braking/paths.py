"""The robot braking to rest as hard as it can, from many states at once: where its body goes.

The workspace circle grows to contain these paths (:func:`svcctl.core.run.simulation.nominal_workspace_circle`):
the controller's braking fallback (:func:`.safe_bounds.braking_command`) through the kinematic
robot's rate limiter (:mod:`svcctl.core.robot.kinematic`), period by period.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..robot.kinematic import CLIP_TOLERANCE, rate_limit_kernel
from ..robot.profile import JointArrays
from .discrete import rollout_periods_kernel
from .safe_bounds import braking_command_kernel

FloatArray = NDArray[np.float64]


def braking_paths(
    q: FloatArray,
    qd: FloatArray,
    qdd: FloatArray,
    limits: JointArrays,
    dt: float,
    points: int = 8,
) -> tuple[FloatArray, FloatArray]:
    """The robot braking to rest as hard as it can from each of M states (M, n) [rad, rad/s,
    rad/s^2]: every joint's time-optimal discrete stop (the command of the controller's braking
    fallback, :func:`svcctl.core.braking.safe_bounds.braking_command_kernel`) through this rate limiter, all
    states in lockstep.

    Returns (configurations, travel): the configurations (P, M, n) [rad] at ``points`` instants
    spread evenly over the longest of the stops (P <= points, the last one with every joint at
    rest), and how far each joint moves during its stop (M, n) [rad].
    """
    m, n = q.shape
    A, J = np.tile(limits.qdd_max, m), np.tile(limits.qddd_max, m)
    v_max = np.tile(limits.qd_max, m)
    p, v, a = (np.array(x, dtype=np.float64).ravel() for x in (q, qd, qdd))
    periods = np.zeros(m)
    rollout_periods_kernel(
        np.ascontiguousarray(qd, dtype=np.float64), np.ascontiguousarray(qdd, dtype=np.float64),
        limits.qdd_max, limits.qddd_max, dt, periods,
    )  # fmt: skip
    k_end = int(periods.max()) if m else 0
    picks = set(np.linspace(0, k_end, max(points, 1) + 1).round().astype(int)[1:].tolist())
    command, travel = np.empty_like(v), np.zeros_like(v)
    out: list[FloatArray] = []
    for k in range(1, k_end + 1):
        braking_command_kernel(v, a, A, J, dt, command)
        v_before = v.copy()
        rate_limit_kernel(command, p, v, a, v_max, A, J, dt, CLIP_TOLERANCE)
        travel += 0.5 * np.abs(v_before + v) * dt
        if k in picks:
            out.append(p.copy())
    if not out:
        out.append(p.copy())
    return np.stack(out).reshape(-1, m, n), travel.reshape(m, n)
