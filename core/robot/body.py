"""The robot's body as capsules, posed by forward kinematics.

The body is the collision geometry of the profile's URDF (or of ``[model] collision_urdf``, an
override), ``package://`` URIs resolved (:mod:`svcctl.core.robot.model`). Each geometry becomes
one capsule, stored in its parent joint's frame:

- a cylinder (axis = its local z, half-length h, radius r) is the segment
  ``a = T (0, 0, -h)``, ``b = T (0, 0, +h)`` with that radius (the capsule contains it), where
  ``T = oMi[parent joint] * placement`` is the geometry's pose in the base frame; a coal
  ``Capsule`` maps directly; a sphere whose center is a cylinder end with the same radius is that
  capsule's end cap (``panda_collision.urdf`` writes capsules that way), any other sphere is a
  degenerate capsule (a = b);
- a mesh (STL, DAE, ...), a box or a convex gets the capsule of
  :func:`svcctl.core.robot.capsule_fit.fit_capsule`, which contains every vertex.

Other coal shapes (cones, ellipsoids, planes) are refused naming the geometry. The capsule table
of a URDF is computed once per process and URDF version (:func:`_capsule_table_cached`): fitting
a UR5's seven meshes takes tens of milliseconds.

The finger joints (any joint not in the profile) are locked at the model's neutral
configuration with ``pinocchio.buildReducedModel``; ``q`` is given in the profile's joint order.
All positions are in the robot base frame (the URDF's root link) [m].
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..compiled import jit
from ..errors import InputError
from .capsule_fit import fit_capsule
from .kinematics import forward_kinematics_kernel, revolute_chain_tables
from .model import build_collision, build_model
from .profile import RobotProfile

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_SPHERE_MATCH_M = 1e-6  # same radius [m]
_CAP_MATCH_M = 2e-3  # a sphere this close to a cylinder end is its cap [m]


@dataclass(frozen=True)
class Capsules:
    """K capsules in the base frame: segments ``a[k]``-``b[k]`` (K, 3) [m], ``radius`` (K,) [m].

    Capsule k is the set of points within ``radius[k]`` of the segment ``[a[k], b[k]]``;
    ``names[k]`` is the URDF collision geometry it comes from (the cylinder's name).
    """

    a: FloatArray
    b: FloatArray
    radius: FloatArray
    names: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.names)

    def bounds(self, margin: float = 0.0) -> tuple[FloatArray, FloatArray]:
        """Axis-aligned box (lo (3,), hi (3,)) [m] containing every capsule grown by margin."""
        r = (self.radius + margin)[:, None]
        lo: FloatArray = np.minimum(self.a, self.b) - r
        hi: FloatArray = np.maximum(self.a, self.b) + r
        return lo.min(axis=0), hi.max(axis=0)


def segment_distances(points: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Distances (N, K) [m] from points (N, 3) to segments [a_k, b_k] (K, 3).

    ``t = clip((p - a) . (b - a) / |b - a|^2, 0, 1)``, ``d = |p - a - t (b - a)|``; a zero-length
    segment is its point.
    """
    p = np.asarray(points, dtype=np.float64)
    ab = b - a  # (K, 3)
    L2 = np.einsum("kj,kj->k", ab, ab)
    safe = np.where(L2 > 0.0, L2, 1.0)
    ap = p[:, None, :] - a[None, :, :]  # (N, K, 3)
    t = np.clip(np.einsum("nkj,kj->nk", ap, ab) / safe, 0.0, 1.0)
    t = np.where(L2 > 0.0, t, 0.0)
    diff = ap - t[:, :, None] * ab[None, :, :]
    out: FloatArray = np.sqrt(np.einsum("nkj,nkj->nk", diff, diff))
    return out


def points_inside(points: FloatArray, capsules: Capsules, margin: float = 0.0) -> BoolArray:
    """Mask (N,) of the points (N, 3) [m] within ``radius_k + margin`` [m] of some segment k.

    Points outside the capsules' joint bounding box (grown by margin) are rejected first; the
    others get the exact point-to-segment distance of :func:`segment_distances`, compiled
    (:func:`svcctl.core.robot.body.points_inside_kernel`).
    """
    p = np.asarray(points)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {p.shape}")
    mask = np.zeros(p.shape[0], dtype=bool)
    if len(capsules) == 0 or p.shape[0] == 0:
        return mask
    lim = np.ascontiguousarray(capsules.radius + margin, dtype=np.float64)
    lo, hi = capsules.bounds(margin)
    # The exact point-to-segment test of segment_distances, compiled (points_inside_kernel below).
    points_inside_kernel(
        np.ascontiguousarray(p, dtype=np.float64),
        np.ascontiguousarray(capsules.a),
        np.ascontiguousarray(capsules.b),
        lim, lo, hi, mask,
    )  # fmt: skip
    return mask


class RobotBody:
    """The robot's collision capsules as a function of q (profile joint order) [rad].

    Construction loads the collision URDF once, locks the non-profile joints, and stores each
    capsule's endpoints in its parent joint's frame; :meth:`capsules` then costs one forward
    kinematics pass plus a (K, 3, 3) product.
    """

    def __init__(self, profile: RobotProfile) -> None:
        field = "model.collision_urdf" if profile.model.collision_urdf else "model.urdf"
        urdf = profile.collision_urdf_path()
        wanted = tuple(profile.joint_names)
        try:
            stamp = urdf.stat().st_mtime_ns
        except OSError as exc:  # pragma: no cover - resolved just above
            raise InputError(f"cannot read {urdf}: {exc}", file=profile.file, field=field) from exc
        body = _body_model(urdf, stamp, wanted, profile.file, field)
        self.model = body.model
        self.data = body.model.createData()
        self.joint_names: tuple[str, ...] = wanted
        # q_model[idx_q[i]] = q_profile[i]
        self._idx_q = body.idx_q
        self._q_model = pin.neutral(body.model)
        self._parent, self._a_local, self._b_local, self._radius, self._names = (
            body.parent, body.a_local, body.b_local, body.radius, body.names
        )  # fmt: skip
        self.fitted = body.fitted
        self._joints = np.unique(self._parent)
        self._slot = np.searchsorted(self._joints, self._parent)
        self.radius = self._radius
        self.names = self._names
        #: :func:`svcctl.core.robot.kinematics.revolute_chain_tables` of the model (None: pinocchio
        #: only) and, per model joint, the profile joint whose q it takes (for compiled users)
        self.chain = revolute_chain_tables(self.model)
        self.model_order = np.argsort(self._idx_q)

    @property
    def n(self) -> int:
        """Number of profile joints (the length of q)."""
        return len(self.joint_names)

    def _model_q(self, q: FloatArray) -> FloatArray:
        qa = np.asarray(q, dtype=np.float64).reshape(-1)
        if qa.shape[0] != self.n or not np.all(np.isfinite(qa)):
            raise ValueError(f"q must be {self.n} finite joint positions [rad], got {qa.shape}")
        qm: FloatArray = self._q_model.copy()
        qm[self._idx_q] = qa
        return qm

    def joint_placements(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Rotations (J, 3, 3) and positions (J, 3) [m] of the capsules' parent joints at q."""
        pin.forwardKinematics(self.model, self.data, self._model_q(q))
        oMi = self.data.oMi
        R = np.stack([oMi[int(j)].rotation for j in self._joints])
        t = np.stack([oMi[int(j)].translation for j in self._joints])
        return R, t

    def capsules(self, q: FloatArray) -> Capsules:
        """The capsules at q (n,) [rad]: ``a = R_j a_local + p_j`` for each capsule's joint j.

        Compiled (:func:`capsules_kernel`, the same bits) for a model that
        :func:`~svcctl.core.robot.kinematics.forward_kinematics_kernel` handles; else
        :meth:`capsules_reference`."""
        if self.chain is None:
            return self.capsules_reference(q)
        qm = self._model_q(q)
        a, b = np.empty_like(self._a_local), np.empty_like(self._b_local)
        capsules_kernel(qm, *self.chain, self._parent, self._a_local, self._b_local, a, b)
        return Capsules(a=a, b=b, radius=self._radius, names=self._names)

    def capsules_reference(self, q: FloatArray) -> Capsules:
        """:meth:`capsules` with pinocchio's forward kinematics and numpy: the readable
        reference of :func:`svcctl.core.robot.body.capsules_kernel`."""
        R, t = self.joint_placements(q)
        Rs = R[self._slot]
        ts = t[self._slot]
        a = np.einsum("kij,kj->ki", Rs, self._a_local) + ts
        b = np.einsum("kij,kj->ki", Rs, self._b_local) + ts
        return Capsules(a=a, b=b, radius=self._radius, names=self._names)


@dataclass(frozen=True)
class _BodyModel:
    """A collision URDF reduced to the profile's joints and its capsule table (joint frames)."""

    model: pin.Model
    idx_q: NDArray[np.int64]
    parent: NDArray[np.int64]
    a_local: FloatArray
    b_local: FloatArray
    radius: FloatArray
    names: tuple[str, ...]
    fitted: int  # capsules fitted to meshes, boxes or convexes


@functools.lru_cache(maxsize=32)
def _body_model(
    urdf: Path, stamp: int, wanted: tuple[str, ...], file: str | None, field: str
) -> _BodyModel:
    """Load, reduce and fit once per (URDF, modification time, joints); ``stamp`` keys the cache
    so an edited URDF is read again. The returned arrays are read-only."""
    del stamp
    path = str(urdf)
    full = build_model(urdf, file=file, field=field)
    geom = build_collision(full, urdf, file=file, field=field)
    missing = [n for n in wanted if not full.existJointName(n)]
    if missing:
        raise InputError(
            f"joints {', '.join(missing)} are not in the collision URDF {path}",
            file=file,
            field=field,
        )
    lock = [
        j
        for j in range(1, full.njoints)
        if full.names[j] not in wanted  # the fingers, for the Panda
    ]
    if lock:
        model, geom = pin.buildReducedModel(full, geom, lock, pin.neutral(full))
    else:
        model = full
    for n in wanted:
        jid = model.getJointId(n)
        if model.joints[jid].nq != 1:
            raise InputError(
                f"joint {n} has {model.joints[jid].nq} position coordinates; only 1-dof "
                "joints are supported",
                file=file,
                field=field,
                joint=n,
            )
    if model.nq != len(wanted):
        raise InputError(
            f"the reduced model has nq={model.nq}, the profile {len(wanted)} joints",
            file=file,
            field=field,
        )
    idx_q = np.array([model.joints[model.getJointId(n)].idx_q for n in wanted], dtype=np.int64)
    parent, a, b, r, names, fitted = _capsule_table(geom, path, file, field)
    return _BodyModel(model, idx_q, parent, a, b, r, names, fitted)


def _vertices(g: object) -> FloatArray | None:
    """The vertices (N, 3) of a mesh, box or convex in its own frame; None for other shapes."""
    import coal

    if isinstance(g, coal.BVHModelBase):
        v: FloatArray = np.asarray(g.vertices(), dtype=np.float64).reshape(-1, 3)
        return v
    if isinstance(g, coal.Box):
        h = np.asarray(g.halfSide, dtype=np.float64)
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        corners: FloatArray = signs * h
        return corners
    if isinstance(g, coal.ConvexBase):
        pts: FloatArray = np.asarray(g.points(), dtype=np.float64).reshape(-1, 3)
        return pts
    return None


def _capsule_table(
    geom: pin.GeometryModel, path: str, file: str | None = None, field: str = "model.urdf"
) -> tuple[NDArray[np.int64], FloatArray, FloatArray, FloatArray, tuple[str, ...], int]:
    """Each capsule's parent joint, local endpoints (K, 3) [m], radius (K,) [m], name, and how
    many were fitted to vertices (module doc)."""
    import coal

    parents: list[int] = []
    a_loc: list[FloatArray] = []
    b_loc: list[FloatArray] = []
    radii: list[float] = []
    names: list[str] = []
    spheres: list[tuple[int, FloatArray, float, str]] = []
    fitted = 0
    for go in geom.geometryObjects:
        g = go.geometry
        M = go.placement
        if isinstance(g, coal.Cylinder | coal.Capsule):
            h = float(g.halfLength)
            axis = M.rotation[:, 2]
            parents.append(int(go.parentJoint))
            a_loc.append(M.translation - h * axis)
            b_loc.append(M.translation + h * axis)
            radii.append(float(g.radius))
            names.append(str(go.name))
        elif isinstance(g, coal.Sphere):
            spheres.append((int(go.parentJoint), M.translation.copy(), float(g.radius), go.name))
        else:
            v = _vertices(g)
            if v is None:
                raise InputError(
                    f"{path}: collision geometry {go.name!r} is a {type(g).__name__}; "
                    "supported: meshes (STL, DAE, ...), boxes, convexes, cylinders, spheres "
                    "and capsules",
                    file=file,
                    field=field,
                )
            if v.shape[0] == 0 or not np.all(np.isfinite(v)):
                raise InputError(
                    f"{path}: collision geometry {go.name!r} ({go.meshPath}) has no finite "
                    "vertices",
                    file=file,
                    field=field,
                )
            v_joint = v @ M.rotation.T + M.translation  # in the parent joint's frame
            a, b, r = fit_capsule(v_joint)
            parents.append(int(go.parentJoint))
            a_loc.append(a)
            b_loc.append(b)
            radii.append(r)
            names.append(str(go.name))
            fitted += 1
    # A sphere on a cylinder's end (same joint and radius) is that capsule's end cap. The URDF's
    # rounded rpy (1.57...) can tilt the cylinder axis by ~1e-3 rad off the caps, so the sphere
    # center becomes the endpoint and the mismatch delta is added to the radius: the capsule
    # (a, b, r + delta) then contains both the spheres and the cylinder.
    n_primitive = len(parents)
    grow = [0.0] * len(parents)
    for joint, center, r, name in spheres:
        best: tuple[float, int, int] | None = None
        for k in range(n_primitive):
            if parents[k] != joint or abs(radii[k] - r) > _SPHERE_MATCH_M:
                continue
            for end, pt in ((0, a_loc[k]), (1, b_loc[k])):
                dist = float(np.linalg.norm(pt - center))
                if dist <= _CAP_MATCH_M and (best is None or dist < best[0]):
                    best = (dist, k, end)
        if best is None:
            parents.append(joint)
            a_loc.append(center)
            b_loc.append(center.copy())
            radii.append(r)
            names.append(str(name))
            grow.append(0.0)
            continue
        dist, k, end = best
        (a_loc if end == 0 else b_loc)[k] = center
        grow[k] = max(grow[k], dist)
    radii = [r + g for r, g in zip(radii, grow, strict=True)]
    if not parents:
        raise InputError(f"{path} has no collision geometry", file=file, field=field)

    def frozen(x: FloatArray) -> FloatArray:
        x.setflags(write=False)
        return x

    parent_ids = np.array(parents, dtype=np.int64)
    parent_ids.setflags(write=False)
    return (
        parent_ids,
        frozen(np.array(a_loc, dtype=np.float64)),
        frozen(np.array(b_loc, dtype=np.float64)),
        frozen(np.array(radii, dtype=np.float64)),
        tuple(names),
        fitted,
    )


# Compiled kernels: each transcribes the readable reference its docstring names.


@jit
def points_inside_kernel(p: FloatArray, a: FloatArray, b: FloatArray, lim: FloatArray,
                         lo: FloatArray, hi: FloatArray, out: BoolArray) -> None:  # fmt: skip
    """:func:`svcctl.core.robot.body.points_inside`: ``out[n]`` = point n within ``lim[k]`` of
    segment ``[a_k, b_k]`` for some k (``t = clip((p-a).(b-a)/|b-a|^2, 0, 1)``). Points outside
    the box [lo, hi] (which holds every grown capsule) are outside without a distance."""
    K = a.shape[0]
    for n in range(p.shape[0]):
        px, py, pz = p[n, 0], p[n, 1], p[n, 2]
        hit = False
        if lo[0] <= px <= hi[0] and lo[1] <= py <= hi[1] and lo[2] <= pz <= hi[2]:
            for k in range(K):
                abx, aby, abz = b[k, 0] - a[k, 0], b[k, 1] - a[k, 1], b[k, 2] - a[k, 2]
                apx, apy, apz = px - a[k, 0], py - a[k, 1], pz - a[k, 2]
                L2 = abx * abx + aby * aby + abz * abz
                t = 0.0
                if L2 > 0.0:
                    t = min(max((apx * abx + apy * aby + apz * abz) / L2, 0.0), 1.0)
                dx, dy, dz = apx - t * abx, apy - t * aby, apz - t * abz
                if dx * dx + dy * dy + dz * dz <= lim[k] * lim[k]:
                    hit = True
                    break
        out[n] = hit


@jit
def capsules_kernel(
    q: FloatArray, R_joint: FloatArray, p_joint: FloatArray, axis: NDArray[np.int64],
    parent: NDArray[np.int64], a_local: FloatArray, b_local: FloatArray, a: FloatArray,
    b: FloatArray,
) -> None:  # fmt: skip
    """:meth:`svcctl.core.robot.body.RobotBody.capsules_reference` compiled: the joints' poses
    by :func:`~svcctl.core.robot.kinematics.forward_kinematics_kernel` (pinocchio's arithmetic)
    at q (n,) [rad] in model order, then capsule k's ends ``R_j a_local[k] + p_j`` (its parent
    joint j, 0 the base) into ``a``, ``b`` (K, 3) [m], summed as numpy's einsum sums."""
    n = q.shape[0]
    R_i, p_i, J_w = np.empty((n + 1, 3, 3)), np.empty((n + 1, 3)), np.empty((6, n))
    R_i[0] = np.eye(3)  # the base (pinocchio's universe joint)
    p_i[0] = 0.0
    forward_kinematics_kernel(q, R_joint, p_joint, axis, R_i[1:], p_i[1:], J_w)
    for c in range(a_local.shape[0]):
        R, t = R_i[parent[c]], p_i[parent[c]]
        for e in range(2):
            x = a_local[c] if e == 0 else b_local[c]
            out = a[c] if e == 0 else b[c]
            for r in range(3):
                # einsum("kij,kj->ki") sums R[r, 0] x0, R[r, 1] x1, R[r, 2] x2 left to right
                out[r] = ((R[r, 0] * x[0] + R[r, 1] * x[1]) + R[r, 2] * x[2]) + t[r]
