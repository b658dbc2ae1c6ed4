r"""Forward kinematics, the end-effector Jacobian and the pose error of Eq. 7, with pinocchio.

The robot model is the profile's URDF with every joint that is not in the profile locked at zero
(the Panda's two finger joints): ``q`` has the profile's joints, in the profile's order.

Twists are :math:`[v; \omega]` [m/s, rad/s] of the end-effector frame origin, both expressed in
the base frame (pinocchio's ``LOCAL_WORLD_ALIGNED``), so :math:`v = J(q) \dot q` (Eq. 8).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..compiled import jit
from ..errors import InputError
from .model import build_model
from .profile import RobotProfile

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Pose:
    """A rigid pose in the base frame: rotation ``R`` (3, 3) and position ``p`` (3,) [m]."""

    R: FloatArray
    p: FloatArray


def pose_error(target: Pose, current: Pose) -> FloatArray:
    r"""Eq. 7's :math:`x_{traj} \ominus x`, shape (6,): ``[p_t - p; log3(R_t R^T)]`` [m, rad].

    The rotation part is the rotation vector that takes ``current`` to ``target``, expressed in
    the base frame, so that a proportional twist ``k_p * error`` drives the pose to the target.

    Compiled: :func:`pose_error_kernel`.
    """
    e = np.empty(6)
    e[:3] = target.p - current.p
    e[3:] = pin.log3(target.R @ current.R.T)
    return e


def link_names(model: pin.Model) -> list[str]:
    """The model's body (link) frames, in model order: the end-effector candidates."""
    return [f.name for f in model.frames if f.type == pin.FrameType.BODY]


def frame_id(model: pin.Model, name: str) -> int | None:
    """The id of the frame called ``name`` (a link before a joint or an operational frame of the
    same name: a URDF may name both alike); None when there is none."""
    for kind in (pin.FrameType.BODY, pin.FrameType.OP_FRAME, pin.FrameType.FIXED_JOINT):
        if model.existFrame(name, kind):
            return int(model.getFrameId(name, kind))
    if model.existFrame(name):
        return int(model.getFrameId(name))
    return None


class Kinematics:
    """Pinocchio model of a robot profile, reduced to the profile's joints.

    Compiled: :func:`forward_kinematics_kernel`.
    """

    def __init__(self, profile: RobotProfile) -> None:
        urdf = profile.urdf_path()
        file = profile.file
        full = build_model(urdf, file=file)
        names = profile.joint_names
        missing = [n for n in names if not full.existJointName(n)]
        if missing:
            raise InputError(
                f"joints not in the URDF {urdf}: {', '.join(missing)} (its joints: "
                f"{', '.join(full.names[1:])})",
                file=file,
                field="joints",
            )
        keep = set(names)
        lock = [
            full.getJointId(full.names[i])
            for i in range(1, full.njoints)
            if full.names[i] not in keep
        ]
        self.model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
        order = [self.model.names[i] for i in range(1, self.model.njoints)]
        if order != names:
            raise InputError(
                f"the profile's joint order {names} differs from the URDF's {order}",
                file=file,
                field="joints",
            )
        if self.model.nq != len(names):
            raise InputError(
                f"only 1-dof joints are supported; the URDF gives nq={self.model.nq} "
                f"for {len(names)} joints",
                file=file,
                field="joints",
            )
        ee = profile.model.end_effector
        fid = frame_id(self.model, ee)
        if fid is None:
            raise InputError(
                f"end-effector frame {ee!r} is not in the URDF {urdf} (its links: "
                f"{', '.join(link_names(self.model))})",
                file=file,
                field="model.end_effector",
            )
        self.frame_id = fid
        self.data = self.model.createData()
        self.n = len(names)
        self._fast = _fast_tables(self.model, fid)
        n = self.n
        self._R_i, self._p_i = np.zeros((n, 3, 3)), np.zeros((n, 3))
        self._J_world, self._J = np.zeros((6, n)), np.zeros((6, n))
        self._R, self._p = np.zeros((3, 3)), np.zeros(3)

    def update(self, q: FloatArray) -> None:
        """Forward kinematics and joint Jacobians at ``q``; read them with pose()/jacobian()."""
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacement(self.model, self.data, self.frame_id)

    def update_pose_jacobian(self, q: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The fast path's one call: R (3, 3), p (3,) and J (6, n) at ``q`` (arrays reused by
        the next call). A serial chain of axis-aligned revolute joints (every bundled robot)
        runs compiled (:func:`svcctl.core.robot.kinematics.frame_pose_jacobian_kernel`, pinocchio's
        arithmetic, the same bits as :meth:`update`, :meth:`pose` and :meth:`jacobian`); other
        models call pinocchio. ``data`` is not updated on the compiled path."""
        if self._fast is not None:
            R_joint, p_joint, axis, R_frame, p_frame = self._fast
            frame_pose_jacobian_kernel(
                np.ascontiguousarray(q, dtype=np.float64), R_joint, p_joint, axis, R_frame,
                p_frame, self._R_i, self._p_i, self._J_world, self._R, self._p, self._J,
            )  # fmt: skip
            return self._R, self._p, self._J
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacement(self.model, self.data, self.frame_id)
        M = self.data.oMf[self.frame_id]
        J: FloatArray = pin.getFrameJacobian(
            self.model, self.data, self.frame_id, pin.LOCAL_WORLD_ALIGNED
        )
        return M.rotation, M.translation, J

    def pose(self) -> Pose:
        """End-effector pose at the last :meth:`update`."""
        M = self.data.oMf[self.frame_id]
        return Pose(R=np.array(M.rotation), p=np.array(M.translation))

    def jacobian(self) -> FloatArray:
        """End-effector Jacobian J(q), shape (6, n), base-frame-aligned, at the last update."""
        J: FloatArray = pin.getFrameJacobian(
            self.model, self.data, self.frame_id, pin.LOCAL_WORLD_ALIGNED
        )
        return J

    def forward(self, q: FloatArray) -> Pose:
        """End-effector pose at ``q`` (convenience: update + pose)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        M = self.data.oMf[self.frame_id]
        return Pose(R=np.array(M.rotation), p=np.array(M.translation))

    def inverse(
        self, target: Pose, q0: FloatArray, q_min: FloatArray, q_max: FloatArray
    ) -> FloatArray:
        """Damped least-squares IK to ``target`` from ``q0``, kept inside [q_min, q_max].

        Used once, to put the robot at the start of its task. Raises InputError when the pose
        cannot be reached to 1e-6 m / rad.
        """
        q = np.array(q0, dtype=np.float64)
        err = np.full(6, np.inf)
        for _ in range(500):
            self.update(q)
            err = pose_error(target, self.pose())
            if np.linalg.norm(err) < 1e-9:
                return q
            J = self.jacobian()
            dq = J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), err)
            q = np.clip(q + dq, q_min, q_max)
        if np.linalg.norm(err) > 1e-6:
            raise InputError(
                f"the task's start pose {np.round(target.p, 4).tolist()} is out of reach "
                f"(residual {np.linalg.norm(err):.2e})",
                field="trajectory",
            )
        return q


#: pinocchio's revolute joints about a local axis, and the axis (x, y, z) of each.
_REVOLUTE_AXIS = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2}


def revolute_chain_tables(
    model: pin.Model,
) -> tuple[FloatArray, FloatArray, NDArray[np.int64]] | None:
    """The joint tables of :func:`svcctl.core.robot.kinematics.forward_kinematics_kernel`: each joint's
    placement in its parent (R (n, 3, 3), p (n, 3) [m]) and its axis (n,) (0, 1, 2: x, y, z);
    None unless the model is a serial chain of revolute joints about a local axis (then
    pinocchio is called)."""
    n = model.njoints - 1
    kinds = [model.joints[i].shortname() for i in range(1, model.njoints)]
    serial = all(int(model.parents[i]) == i - 1 for i in range(1, model.njoints))
    if n == 0 or not serial or model.nq != n or model.nv != n:
        return None
    if any(k not in _REVOLUTE_AXIS for k in kinds):
        return None
    placements = [model.jointPlacements[i] for i in range(1, model.njoints)]
    return (
        np.array([np.array(m.rotation) for m in placements]),
        np.array([np.array(m.translation) for m in placements]),
        np.array([_REVOLUTE_AXIS[k] for k in kinds], dtype=np.int64),
    )


def _fast_tables(
    model: pin.Model, frame_id: int
) -> tuple[FloatArray, FloatArray, NDArray[np.int64], FloatArray, FloatArray] | None:
    """The tables of :func:`svcctl.core.robot.kinematics.frame_pose_jacobian_kernel`: the joints'
    (:func:`revolute_chain_tables`) and the frame's placement in the last joint; None unless
    the chain ends at the frame's joint."""
    chain = revolute_chain_tables(model)
    frame = model.frames[frame_id]
    if chain is None or int(frame.parentJoint) != model.njoints - 1:
        return None
    return (
        *chain,
        np.ascontiguousarray(frame.placement.rotation, dtype=np.float64),
        np.array(frame.placement.translation, dtype=np.float64),
    )


def rpy_matrix(rpy: tuple[float, float, float]) -> FloatArray:
    """Rotation R = Rz(yaw) Ry(pitch) Rx(roll), shape (3, 3)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


# Compiled kernels: each transcribes the readable reference its docstring names.


@jit
def pose_error_kernel(
    R: FloatArray, p: FloatArray, R_t: FloatArray, p_t: FloatArray, e: FloatArray
) -> None:
    """:func:`svcctl.core.robot.kinematics.pose_error` into ``e`` (6,): ``[p_t - p; log3(R_t R^T)]``."""
    E = R_t @ R.T
    for i in range(3):
        e[i] = p_t[i] - p[i]
    vx = E[2, 1] - E[1, 2]
    vy = E[0, 2] - E[2, 0]
    vz = E[1, 0] - E[0, 1]
    c = min(max(0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0), -1.0), 1.0)
    theta = math.acos(c)
    if theta < 1e-6:
        k = 0.5 + theta * theta / 12.0  # theta / (2 sin theta), to second order
    elif theta < math.pi - 1e-6:
        k = theta / (2.0 * math.sin(theta))
    else:  # a half turn: (E + I) / 2 = u u^T, the axis from its largest column
        kk = 0
        for r in range(1, 3):
            if E[r, r] > E[kk, kk]:
                kk = r
        uk = math.sqrt(max(0.5 * (E[kk, kk] + 1.0), 1e-300))
        for r in range(3):
            e[3 + r] = theta * (0.5 * (E[r, kk] + E[kk, r]) / (2.0 * uk) if r != kk else uk)
        return
    e[3], e[4], e[5] = k * vx, k * vy, k * vz


@jit
def _rot_mul(A: FloatArray, B: FloatArray, out: FloatArray) -> None:
    """``out = A B`` for 3 x 3 rotations, summed in the order pinocchio's Eigen build does
    (rows 0 and 1 as two-lane packets, left to right; row 2 as a reduction, x0 + (x1 + x2)):
    the same bits as ``SE3 * SE3``."""
    for i in range(3):
        for j in range(3):
            x0, x1, x2 = A[i, 0] * B[0, j], A[i, 1] * B[1, j], A[i, 2] * B[2, j]
            out[i, j] = (x0 + x1) + x2 if i < 2 else x0 + (x1 + x2)


@jit
def _rot_apply(A: FloatArray, v: FloatArray, t: FloatArray, out: FloatArray) -> None:
    """``out = t + A v`` (3,), in the order of :func:`_rot_mul`."""
    for i in range(3):
        x0, x1, x2 = A[i, 0] * v[0], A[i, 1] * v[1], A[i, 2] * v[2]
        out[i] = t[i] + ((x0 + x1) + x2 if i < 2 else x0 + (x1 + x2))


@jit
def _cross_into(a: Any, b: Any, out: Any) -> None:
    """``out = a x b`` (3,) (Eigen's ``cross``)."""
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@jit
def forward_kinematics_kernel(
    q: FloatArray, R_joint: FloatArray, p_joint: FloatArray, axis: Any, R_i: FloatArray,
    p_i: FloatArray, J_world: FloatArray,
) -> None:  # fmt: skip
    """pinocchio's ``computeJointJacobians`` for a serial chain of revolute joints about their
    local x, y or z axis (:class:`svcctl.core.robot.kinematics.Kinematics` checks that the model is
    one): joint i's placement in its parent (``R_joint[i]`` (3, 3), ``p_joint[i]`` (3,) [m]),
    its ``axis[i]`` (0, 1, 2) and angle ``q[i]`` [rad] give its pose in the base frame
    ``R_i[i]``, ``p_i[i]`` and the world-frame Jacobian column ``J_world[:, i]`` =
    ``[p_i x z_i; z_i]``, with pinocchio's arithmetic (``TransformRevolute``: the rotated
    columns, the third as a cross product), so the same bits."""
    c0, c1, c2, w = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    L = np.empty((3, 3))
    for i in range(q.shape[0]):
        s, c = math.sin(q[i]), math.cos(q[i])
        P = R_joint[i]
        if axis[i] == 2:
            for r in range(3):
                c0[r] = c * P[r, 0] + s * P[r, 1]
                c2[r] = P[r, 2]
            _cross_into(c2, c0, c1)
        elif axis[i] == 0:
            for r in range(3):
                c0[r] = P[r, 0]
                c1[r] = c * P[r, 1] + s * P[r, 2]
            _cross_into(c0, c1, c2)
        else:
            for r in range(3):
                c1[r] = P[r, 1]
                c2[r] = c * P[r, 2] + s * P[r, 0]
            _cross_into(c1, c2, c0)
        for r in range(3):
            L[r, 0], L[r, 1], L[r, 2] = c0[r], c1[r], c2[r]
        if i == 0:
            R_i[0] = L
            p_i[0] = p_joint[0]
        else:
            _rot_mul(R_i[i - 1], L, R_i[i])
            _rot_apply(R_i[i - 1], p_joint[i], p_i[i - 1], p_i[i])
        for r in range(3):
            w[r] = R_i[i, r, axis[i]]
            J_world[3 + r, i] = w[r]
        _cross_into(p_i[i], w, c0)
        for r in range(3):
            J_world[r, i] = c0[r]


@jit
def frame_pose_jacobian_kernel(
    q: FloatArray, R_joint: FloatArray, p_joint: FloatArray, axis: Any, R_frame: FloatArray,
    p_frame: FloatArray, R_i: FloatArray, p_i: FloatArray, J_world: FloatArray, R: FloatArray,
    p: FloatArray, J: FloatArray,
) -> None:  # fmt: skip
    """:meth:`svcctl.core.robot.kinematics.Kinematics.update_pose_jacobian` compiled: the joints
    (:func:`forward_kinematics_kernel`), then the frame fixed in the last joint at
    (``R_frame``, ``p_frame``): its pose ``R`` (3, 3), ``p`` (3,) [m] (``updateFramePlacement``)
    and its Jacobian ``J`` (6, n) in ``LOCAL_WORLD_ALIGNED`` (``getFrameJacobian``:
    ``J = J_world`` with ``p x omega`` taken off the linear rows), the same bits."""
    n = q.shape[0]
    forward_kinematics_kernel(q, R_joint, p_joint, axis, R_i, p_i, J_world)
    _rot_mul(R_i[n - 1], R_frame, R)
    _rot_apply(R_i[n - 1], p_frame, p_i[n - 1], p)
    pw = np.empty(3)
    for i in range(n):
        _cross_into(p, J_world[3:, i], pw)
        for r in range(3):
            J[r, i] = J_world[r, i] - pw[r]
            J[3 + r, i] = J_world[3 + r, i]
