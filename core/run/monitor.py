r"""The compliance monitor: an independent check of every control period.

It does not trust the controller's numbers. From the robot's *actual* state at each period
(velocity and the acceleration the rate limiter applied over the last period) it counts the
periods the discrete robot needs to rest, braking as fast as the rate limiter allows (the exact
count, checked against a linear program over every acceleration sequence and against Ruckig's
continuous stop; wherever the verdict is within two periods it also rolls the braking out period
by period through the rate limiter's arithmetic, :func:`svcctl.core.run.monitor.monitor_periods_kernel`),
and requires every joint to be at rest before a person walking at
:math:`v_h` from the *true* position (synthetic runs) or the measured one (replays) could reach
the workspace circle:

.. math:: \Delta t \max_i N^*_i(\dot q_i, \ddot q_i) \le d_{true} / v_h .

A joint at rest (v = 0, able to hold) needs no period, whatever its last acceleration was. Each
period where this fails is a violation. It also checks the run's assumptions, e.g. that the
scripted person never walks faster than :math:`v_h`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..braking.discrete import (
    discrete_rollout,
    discrete_stop_periods,
    rollout_periods_1,
    stop_periods_1,
)
from ..compiled import jit
from ..robot.kinematics import forward_kinematics_kernel
from ..robot.profile import JointArrays
from ..robot.workspace import Circle

if TYPE_CHECKING:
    from ..robot.body import RobotBody

FloatArray = NDArray[np.float64]

#: Slack on the time comparison [s] (floating-point round-off only).
TIME_TOLERANCE_S = 1e-9


@dataclass(frozen=True)
class MonitorResult:
    """Per-period braking duration [s] and the periods that could not stop in time."""

    stop_duration_s: FloatArray  # (T,) max over joints of the roll-out duration
    time_to_collision_s: FloatArray  # (T,) d_true / v_h
    violation: NDArray[np.bool_]  # (T,)
    first_violation_s: float | None
    assumption_violations: list[str] = field(default_factory=list)
    #: (T,) how far the robot reached beyond the workspace circle [m] (<= 0: inside; empty when
    #: no circle was judged); a breach is a violation.
    workspace_excess_m: FloatArray = field(default_factory=lambda: np.zeros(0))

    @property
    def breaches(self) -> int:
        return int(np.count_nonzero(self.workspace_excess_m > CONTAINMENT_TOLERANCE_M))

    @property
    def violations(self) -> int:
        return int(np.count_nonzero(self.violation))


def braking_rollout_s(
    qd: FloatArray,
    qdd: FloatArray,
    limits: JointArrays,
    dt_s: float,
    t_col_s: FloatArray | None = None,
) -> FloatArray:
    """Per row of qd, qdd (T, n): the discrete robot's time to rest [s], slowest joint (T,).

    The exact stop count everywhere; rows within two periods of ``t_col_s`` [s] (all rows when
    None) are also rolled out period by period (:func:`svcctl.core.run.monitor.monitor_periods_kernel`).
    """
    out = np.zeros(qd.shape[0])
    if qd.shape[0]:
        # without a time to collision every row is rolled out as well
        t_col = np.zeros(qd.shape[0]) if t_col_s is None else np.asarray(t_col_s, np.float64)
        monitor_periods_kernel(
            np.ascontiguousarray(qd, dtype=np.float64),
            np.ascontiguousarray(qdd, dtype=np.float64),
            limits.qdd_max, limits.qddd_max, dt_s, t_col, out,
        )  # fmt: skip
    return out * dt_s


def monitor_periods(v: float, a: float, A: float, J: float, dt: float, t_col: float) -> int:
    """The monitor's stop count for one joint from (v [rad/s], a [rad/s^2]): the exact count of
    :func:`svcctl.core.braking.discrete.discrete_stop_periods`, and within two periods of the
    time to collision ``t_col`` [s] the larger of it and the explicit roll-out's
    (:func:`svcctl.core.braking.discrete.discrete_rollout`). Compiled: :func:`monitor_periods_1`
    (one joint), :func:`monitor_periods_kernel` (every row and joint)."""
    k = discrete_stop_periods(v, a, A, J, dt)
    if k * dt >= t_col - 2.0 * dt:
        k = max(k, len(discrete_rollout(v, a, A, J, dt)) - 1)
    return k


def joint_braking_s(
    qd: FloatArray, qdd: FloatArray, limits: JointArrays, dt_s: float, t_col_s: float
) -> FloatArray:
    """One state (n,): each joint's discrete time to rest [s] (n,), as :func:`braking_rollout_s`
    judges it (the exact count, rolled out too within two periods of ``t_col_s`` [s])."""
    A, J = limits.qdd_max, limits.qddd_max
    return np.array(
        [
            monitor_periods_1(float(qd[i]), float(qdd[i]), float(A[i]), float(J[i]), dt_s, t_col_s)
            * dt_s
            for i in range(limits.n)
        ]
    )


def check_run(
    t_s: FloatArray,
    qd: FloatArray,
    qdd: FloatArray,
    separation_true_m: FloatArray,
    limits: JointArrays,
    v_h_m_s: float,
    dt_s: float,
) -> MonitorResult:
    """Check every period: t_s (T,), qd and qdd (T, n) actual, true separation (T,) [m];
    ``dt_s`` the rate limiter's period [s]."""
    sep = np.where(np.isnan(separation_true_m), 0.0, separation_true_m)
    t_col = sep / v_h_m_s
    D = braking_rollout_s(qd, qdd, limits, dt_s, t_col)
    violation = t_col + TIME_TOLERANCE_S < D
    first = float(t_s[np.argmax(violation)]) if violation.any() else None
    return MonitorResult(D, t_col, violation, first)


#: A capsule this far outside the workspace circle is a breach [m] (round-off only).
CONTAINMENT_TOLERANCE_M = 1e-9


def with_containment(result: MonitorResult, t_s: FloatArray, excess_m: FloatArray) -> MonitorResult:
    """``result`` with the workspace check: each period the robot leaves the circle (excess above
    :data:`CONTAINMENT_TOLERANCE_M`) is a violation too."""
    violation = result.violation | (excess_m > CONTAINMENT_TOLERANCE_M)
    first = float(t_s[np.argmax(violation)]) if violation.any() else None
    return MonitorResult(
        result.stop_duration_s,
        result.time_to_collision_s,
        violation,
        first,
        result.assumption_violations,
        excess_m,
    )


def body_excess_m(body: RobotBody, q: FloatArray, circle: Circle) -> float:
    """How far the robot's XY projection at q reaches beyond the circle [m] (<= 0: inside).

    A capsule (segment a-b, radius r) projects to the stadium of its endpoint discs, so its
    farthest point from the center c is ``max(|a_xy - c|, |b_xy - c|) + r``.
    """
    caps = body.capsules(q)
    c = circle.center
    da = np.hypot(caps.a[:, 0] - c[0], caps.a[:, 1] - c[1])
    db = np.hypot(caps.b[:, 0] - c[0], caps.b[:, 1] - c[1])
    return float((np.maximum(da, db) + caps.radius).max() - circle.radius_m)


def body_excess_rows(body: RobotBody, q: FloatArray, circle: Circle) -> FloatArray:
    """:func:`body_excess_m` at every row of q (M, n) [m] (M,), the same values: compiled
    (:func:`workspace_excess_kernel` with no row skipped) for a body it handles."""
    q = np.asarray(q, dtype=np.float64).reshape(-1, body.n)
    if body.chain is None or q.shape[0] == 0:
        return np.array([body_excess_m(body, x, circle) for x in q], dtype=np.float64)
    out = np.zeros(q.shape[0])
    R_joint, p_joint, axis = body.chain
    workspace_excess_kernel(
        np.ascontiguousarray(q[:, body.model_order]), np.full(q.shape[0], np.inf), R_joint,
        p_joint, axis, body._parent, body._a_local, body._b_local, body._radius,
        float(circle.center_xy[0]), float(circle.center_xy[1]), float(circle.radius_m), 1.0,
        out,
    )  # fmt: skip
    return out


def lever_arms_m(body: RobotBody) -> FloatArray:
    """Per profile joint i: an upper bound [m] on the distance from joint i's axis to any point
    of the bodies it moves, whatever q (the joint offsets along the chain plus the capsule's
    extent). A point then moves at most ``sum_i |qd_i| lever_i`` [m/s]."""
    model = body.model
    out = np.zeros(body.n)
    slot = {}
    for jid in range(1, model.njoints):
        iq = model.joints[jid].idx_q
        for i, k in enumerate(body._idx_q):
            if k == iq:
                slot[jid] = i
    ext = np.maximum(np.linalg.norm(body._a_local, axis=1), np.linalg.norm(body._b_local, axis=1))
    ext = ext + body.radius
    for k, jid in enumerate(body._parent):
        length, j = float(ext[k]), int(jid)
        while j > 0:
            if j in slot:
                out[slot[j]] = max(out[slot[j]], length)
            length += float(np.linalg.norm(model.jointPlacements[j].translation))
            j = int(model.parents[j])
    return out


def workspace_excess_m(
    q: FloatArray, qd: FloatArray, body: RobotBody, circle: Circle, dt_s: float
) -> FloatArray:
    """Per row of q, qd (T, n): how far the robot reaches beyond the workspace circle [m].

    Exact (:func:`body_excess_m`) at the rows it evaluates; a row is skipped only when the
    robot was far enough inside at the last evaluated row that it cannot have reached the circle
    since, at ``sum_i |qd_i| lever_i`` (:func:`lever_arms_m`); skipped rows hold that bound
    (negative). So every period is judged, at a fraction of the forward kinematics.

    Compiled: :func:`workspace_excess_kernel`.
    """
    rows = q.shape[0]
    out = np.zeros(rows)
    if rows == 0:
        return out
    speed = np.abs(qd) @ lever_arms_m(body)  # [m/s] bound per row
    if body.chain is not None:  # the loop below, compiled (the same bits)
        R_joint, p_joint, axis = body.chain
        workspace_excess_kernel(
            np.ascontiguousarray(np.asarray(q, dtype=np.float64)[:, body.model_order]),
            np.ascontiguousarray(speed, dtype=np.float64), R_joint, p_joint, axis,
            body._parent, body._a_local, body._b_local, body._radius,
            float(circle.center_xy[0]), float(circle.center_xy[1]), float(circle.radius_m),
            dt_s, out,
        )  # fmt: skip
        return out
    k = 0
    while k < rows:
        out[k] = body_excess_m(body, q[k], circle)
        margin = -out[k]
        k += 1
        while k < rows:
            margin -= dt_s * max(speed[k - 1], speed[k])
            if margin <= 1e-6:  # close enough to the circle: evaluate this row exactly
                break
            out[k] = -margin
            k += 1
    return out


# Compiled kernels: each transcribes the readable reference its docstring names.


@jit
def monitor_periods_kernel(
    qd: FloatArray,
    qdd: FloatArray,
    A: FloatArray,
    J: FloatArray,
    dt: float,
    t_col: FloatArray,
    out: FloatArray,
) -> None:
    """:func:`monitor_periods` per row (T, n), slowest joint -> ``out`` (T,): the exact count of
    :func:`stop_periods_1` for every joint, and wherever it comes within two periods of the time
    to collision ``t_col`` (T,) [s], also the explicit roll-out of :func:`rollout_periods_1` (the
    larger of the two is kept; they agree, tests/core/test_kernels.py)."""
    rows, n = qd.shape
    for r in range(rows):
        worst = 0
        for i in range(n):
            worst = max(worst, monitor_periods_1(qd[r, i], qdd[r, i], A[i], J[i], dt, t_col[r]))
        out[r] = worst


@jit
def monitor_periods_1(v: float, a: float, A: float, J: float, dt: float, t_col: float) -> int:
    """:func:`monitor_periods` compiled, for one joint: the exact count of
    :func:`stop_periods_1`, and within two periods of ``t_col`` [s] the larger of it and the
    roll-out's (:func:`rollout_periods_1`)."""
    k = stop_periods_1(v, a, A, J, dt)
    if k * dt >= t_col - 2.0 * dt:
        k = max(k, rollout_periods_1(v, a, A, J, dt))
    return k


@jit
def workspace_excess_kernel(
    q: FloatArray, speed: FloatArray, R_joint: FloatArray, p_joint: FloatArray, axis: Any,
    parent: Any, a_local: FloatArray, b_local: FloatArray, radius: FloatArray, cx: float,
    cy: float, r_circle: float, dt: float, out: FloatArray,
) -> int:  # fmt: skip
    """:func:`svcctl.core.run.monitor.workspace_excess_m` compiled, for a body whose model
    :func:`forward_kinematics_kernel` handles: per row of q (T, n) the robot's reach beyond the
    circle (centre (cx, cy), radius r_circle [m]) into ``out`` (T,), exact
    (:func:`svcctl.core.run.monitor.body_excess_m`: capsule k's ends ``R_j a_k + p_j`` in its
    parent joint j's frame, 0 the base) at the rows it evaluates, the lever-arm bound
    ``speed`` (T,) [m/s] at the rows it skips. Returns the rows evaluated exactly."""
    rows, n = q.shape
    R_i, p_i, J_w = np.empty((n + 1, 3, 3)), np.empty((n + 1, 3)), np.empty((6, n))
    R_i[0] = np.eye(3)  # the base (pinocchio's universe joint)
    p_i[0] = 0.0
    K = a_local.shape[0]
    evaluated = 0
    k = 0
    while k < rows:
        forward_kinematics_kernel(q[k], R_joint, p_joint, axis, R_i[1:], p_i[1:], J_w)
        worst = -math.inf
        for c in range(K):
            R, t = R_i[parent[c]], p_i[parent[c]]
            ends = 0.0
            for e in range(2):
                x = a_local[c] if e == 0 else b_local[c]
                # numpy's einsum sums R[i, 0] x0, R[i, 1] x1, R[i, 2] x2 left to right
                ex = ((R[0, 0] * x[0] + R[0, 1] * x[1]) + R[0, 2] * x[2]) + t[0]
                ey = ((R[1, 0] * x[0] + R[1, 1] * x[1]) + R[1, 2] * x[2]) + t[1]
                d = math.hypot(ex - cx, ey - cy)
                ends = d if e == 0 else max(ends, d)
            worst = max(worst, ends + radius[c])
        out[k] = worst - r_circle
        evaluated += 1
        margin = -out[k]
        k += 1
        while k < rows:
            margin -= dt * max(speed[k - 1], speed[k])
            if margin <= 1e-6:  # close enough to the circle: evaluate this row exactly
                break
            out[k] = -margin
            k += 1
    return evaluated
