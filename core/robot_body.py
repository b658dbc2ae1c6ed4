"""The robot's body as capsules, posed by forward kinematics.

``panda_collision.urdf`` models every link as a capsule written as a cylinder plus two spheres
on its end caps. :class:`RobotBody` turns each cylinder (axis = its local z, half-length h,
radius r) into the segment ``a = T (0, 0, -h)``, ``b = T (0, 0, +h)`` with that radius, where
``T = oMi[parent joint] * placement`` is the geometry's pose in the base frame. A sphere whose
center is a cylinder end with the same radius is already covered; any other sphere is a
degenerate capsule (a = b). coal ``Capsule`` geometries map directly. Other shapes (meshes,
boxes) are refused with a clear error: the self-filter and the workspace circle rely on the
capsule form.

The finger joints (any joint not in the profile) are locked at the model's neutral
configuration with ``pinocchio.buildReducedModel``; ``q`` is given in the profile's joint order.
All positions are in the robot base frame (the URDF's root link) [m].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from svcctl.core.errors import InputError
from svcctl.core.fast import points_inside_kernel
from svcctl.core.robot_profile import RobotProfile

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
    (:func:`svcctl.core.fast.points_inside_kernel`).
    """
    p = np.asarray(points)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {p.shape}")
    mask = np.zeros(p.shape[0], dtype=bool)
    if len(capsules) == 0 or p.shape[0] == 0:
        return mask
    lim = np.ascontiguousarray(capsules.radius + margin, dtype=np.float64)
    lo, hi = capsules.bounds(margin)
    # The exact point-to-segment test of segment_distances, compiled (svcctl.core.fast).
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
        path = str(profile.collision_urdf_path())
        full = pin.buildModelFromUrdf(path)
        geom = pin.buildGeomFromUrdf(full, path, pin.COLLISION)
        wanted = profile.joint_names
        missing = [n for n in wanted if not full.existJointName(n)]
        if missing:
            raise InputError(
                f"joints {', '.join(missing)} are not in the collision URDF {path}",
                field="model.collision_urdf",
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
                    field="model.collision_urdf",
                    joint=n,
                )
        if model.nq != len(wanted):
            raise InputError(
                f"the reduced model has nq={model.nq}, the profile {len(wanted)} joints",
                field="model.collision_urdf",
            )
        self.model = model
        self.data = model.createData()
        self.joint_names: tuple[str, ...] = tuple(wanted)
        # q_model[idx_q[i]] = q_profile[i]
        self._idx_q = np.array([model.joints[model.getJointId(n)].idx_q for n in wanted])
        self._q_model = pin.neutral(model)
        self._parent, self._a_local, self._b_local, self._radius, self._names = _capsule_table(
            geom, path
        )
        self._joints = np.unique(self._parent)
        self._slot = np.searchsorted(self._joints, self._parent)
        self.radius = self._radius
        self.names = self._names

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
        """The capsules at q (n,) [rad]: ``a = R_j a_local + p_j`` for each capsule's joint j."""
        R, t = self.joint_placements(q)
        Rs = R[self._slot]
        ts = t[self._slot]
        a = np.einsum("kij,kj->ki", Rs, self._a_local) + ts
        b = np.einsum("kij,kj->ki", Rs, self._b_local) + ts
        return Capsules(a=a, b=b, radius=self._radius, names=self._names)


def _capsule_table(
    geom: pin.GeometryModel, path: str
) -> tuple[NDArray[np.int64], FloatArray, FloatArray, FloatArray, tuple[str, ...]]:
    """Each capsule's parent joint, local endpoints (K, 3) [m], radius (K,) [m] and name."""
    import coal

    parents: list[int] = []
    a_loc: list[FloatArray] = []
    b_loc: list[FloatArray] = []
    radii: list[float] = []
    names: list[str] = []
    spheres: list[tuple[int, FloatArray, float, str]] = []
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
            raise InputError(
                f"collision geometry {go.name!r} is a {type(g).__name__}; only cylinders, "
                "spheres and capsules are supported",
                file=path,
            )
    # A sphere on a cylinder's end (same joint and radius) is that capsule's end cap. The URDF's
    # rounded rpy (1.57...) can tilt the cylinder axis by ~1e-3 rad off the caps, so the sphere
    # center becomes the endpoint and the mismatch delta is added to the radius: the capsule
    # (a, b, r + delta) then contains both the spheres and the cylinder.
    grow = [0.0] * len(parents)
    for joint, center, r, name in spheres:
        best: tuple[float, int, int] | None = None
        for k in range(len(parents)):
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
        raise InputError("the collision URDF has no collision geometry", file=path)

    def frozen(x: FloatArray) -> FloatArray:
        x.setflags(write=False)
        return x

    return (
        np.array(parents, dtype=np.int64),
        frozen(np.array(a_loc, dtype=np.float64)),
        frozen(np.array(b_loc, dtype=np.float64)),
        frozen(np.array(radii, dtype=np.float64)),
        tuple(names),
    )
