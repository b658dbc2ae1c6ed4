"""The scripted person as capsules in the robot base frame, and their true footprint.

Two models of the same :class:`~svcctl.core.scenario.HumanSpec`:

- :class:`UrdfHuman`: the 36-dof human of ``example-robot-data``
  (``human_description/robots/human.urdf``). One capsule per link is fitted once to the
  vertices of the link's STL meshes (principal axis, radius = a robust percentile of the
  vertices' distances to it). The model is scaled to ``height_m`` and posed at time ``t``:
  root at ``human_xy(t)`` facing ``human_heading(t)``, a walking gait whose phase is the
  distance walked, and the script's reach gestures. Only forward kinematics runs per frame.
- :class:`CylinderHuman`: one vertical capsule, cheap.

The URDF's body frame is x forward, y up, z to the person's right; its joints ``*_hip_Z``,
``*_knee_Z``, ``*_shoulder_Z``, ``*_elbow_Z`` bend in the sagittal plane (positive = hip and
shoulder flexion forward, knee flexion backward, elbow flexion) and ``*_shoulder_X`` abducts the
arm (positive = away from the body).

Footprint rule (:func:`body_footprint`): the true footprint is the nominal ellipse of
``shoulder_width_m`` x ``body_depth_m`` centered at the scripted position, major axis
perpendicular to the heading, if it contains the XY projection of every capsule; otherwise it
is the ellipse with the same center and axes, each semi-axis at least the nominal one, of
(nearly) smallest area that contains that projection (a swinging foot or a reaching arm
widens it along the direction it sticks out). Either way no part of the body lies outside the
footprint, so a separation measured to it is never larger than the body's.
"""

from __future__ import annotations

import importlib.metadata
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from svcctl.core.errors import InputError
from svcctl.core.scenario import Gesture, HumanSpec, human_heading, human_xy
from svcctl.core.sensing.capsules import CapsuleSet

FloatArray = NDArray[np.float64]

HUMAN_URDF = "robots/human_description/robots/human.urdf"

# Gait and fit constants.
RADIUS_PERCENTILE = 90.0  # vertex distance to the axis kept as the capsule radius [%]
STRIDE_PER_HEIGHT = 0.8  # full gait cycle (two steps) per metre of height [m/m]
SPEED_FULL_GAIT = 0.6  # speed at which the gait reaches its full amplitude [m/s]
SPEED_WINDOW_S = 0.2  # half window of the centered speed estimate [s]
HIP_SWING = 0.40  # hip flexion amplitude [rad]
KNEE_SWING = 0.60  # knee flexion peak in swing [rad]
ARM_SWING = 0.30  # shoulder flexion amplitude, counter-phase to the same-side leg [rad]
ELBOW_REST = 0.15  # elbow flexion standing [rad]
ARM_ABDUCTION = 0.06  # arms held slightly away from the body [rad]
GESTURE_RAMP_S = 0.4  # time to raise or lower the arm [s]
_POLY_SIDES = 16  # polygon circumscribing each projected sphere (footprint)
_ANG = np.arange(_POLY_SIDES) * (2 * np.pi / _POLY_SIDES)
_RING = np.stack([np.cos(_ANG), np.sin(_ANG)], axis=1) / math.cos(math.pi / _POLY_SIDES)
_COARSE = np.geomspace(1.0, 3.0, 48)
_FINE = np.linspace(0.95, 1.05, 24)


@dataclass(frozen=True)
class Footprint:
    """An ellipse on the floor (base frame XY) [m].

    ``semi_axes[0]`` lies along the direction ``angle_rad`` (from the base x axis) and
    ``semi_axes[1]`` across it; for the nominal footprint ``angle_rad`` is the heading
    + pi/2, so ``semi_axes = (shoulder_width_m / 2, body_depth_m / 2)``.
    """

    center_xy: tuple[float, float]
    semi_axes: tuple[float, float]
    angle_rad: float

    def level(self, points_xy: FloatArray) -> FloatArray:
        """``(p_1 / s_1)^2 + (p_2 / s_2)^2`` in the ellipse's axes: <= 1 inside, (N,)."""
        p = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2) - self.center_xy
        c, s = math.cos(self.angle_rad), math.sin(self.angle_rad)
        e1 = p[:, 0] * c + p[:, 1] * s
        e2 = -p[:, 0] * s + p[:, 1] * c
        out: FloatArray = (e1 / self.semi_axes[0]) ** 2 + (e2 / self.semi_axes[1]) ** 2
        return out

    def contains(self, points_xy: FloatArray, tol: float = 1e-9) -> bool:
        """True when every point (N, 2) lies inside (or on) the ellipse."""
        return bool(np.all(self.level(points_xy) <= 1.0 + tol))


def capsule_outline_xy(a: FloatArray, b: FloatArray, radius: FloatArray) -> FloatArray:
    """Points (2K * 16, 2) whose convex hull contains the XY projection of every capsule.

    A capsule is the hull of its two end spheres; each sphere projects to a disk, and each
    disk is inside the 16-gon that circumscribes it (vertices at ``r / cos(pi / 16)``).
    """
    ring = _RING
    centers = np.concatenate([a[:, :2], b[:, :2]])  # (2K, 2)
    rr = np.concatenate([radius, radius])[:, None, None]
    out: FloatArray = (centers[:, None, :] + rr * ring[None, :, :]).reshape(-1, 2)
    return out


def body_footprint(
    center_xy: FloatArray,
    heading: float,
    shoulder_width: float,
    body_depth: float,
    capsules: CapsuleSet | None,
) -> Footprint:
    """The true footprint (module docstring: footprint rule).

    In the heading frame (f forward, l lateral) the ellipse ``(f / s_f)^2 + (l / s_l)^2 <= 1``
    contains the points ``(f_i, l_i)`` iff ``s_f >= |f_i| / sqrt(1 - l_i^2 / s_l^2)`` for all
    i. The smallest area ``pi s_f s_l`` is found over a grid of ``s_l`` with ``s_f`` exact for
    each, so containment holds exactly whatever the grid.
    """
    s_l0, s_f0 = shoulder_width / 2.0, body_depth / 2.0
    angle = heading + math.pi / 2.0
    nominal = Footprint((float(center_xy[0]), float(center_xy[1])), (s_l0, s_f0), angle)
    if capsules is None or len(capsules) == 0:
        return nominal
    c, s = math.cos(heading), math.sin(heading)
    rot = np.array([[c, -s], [s, c]])  # columns: forward, lateral axes in the base frame
    # Sphere centers in the heading frame; a sphere whose center is at level lam of the
    # nominal ellipse is inside it if (1 - sqrt(lam)) min(s_l0, s_f0) >= r (support functions).
    ctr = (np.concatenate([capsules.a[:, :2], capsules.b[:, :2]]) - center_xy) @ rot
    rr = np.concatenate([capsules.radius, capsules.radius])
    lam = (ctr[:, 0] / s_f0) ** 2 + (ctr[:, 1] / s_l0) ** 2
    maybe_out = (1.0 - np.sqrt(lam)) * min(s_l0, s_f0) < rr
    if not maybe_out.any():
        return nominal
    pts = (ctr[maybe_out, None, :] + rr[maybe_out, None, None] * _RING[None]).reshape(-1, 2)
    f, lat = pts[:, 0], pts[:, 1]
    out = (f / s_f0) ** 2 + (lat / s_l0) ** 2 > 1.0
    if not out.any():
        return nominal
    # Points inside the nominal ellipse are inside every larger one: only the others bind.
    f2, l2 = f[out] ** 2, lat[out] ** 2
    lo = max(s_l0, math.sqrt(float(l2.max())) * (1.0 + 1e-9))
    best = (math.inf, lo, s_f0)
    for grid in (lo * _COARSE, None):
        if grid is None:  # refine around the best of the coarse grid
            grid = np.maximum(lo, best[1] * _FINE)
        denom = np.maximum(1.0 - l2[None, :] / grid[:, None] ** 2, 1e-300)
        s_fwd = np.maximum(s_f0, np.sqrt(np.max(f2[None, :] / denom, axis=1)))
        k = int(np.argmin(grid * s_fwd))
        if grid[k] * s_fwd[k] < best[0]:
            best = (float(grid[k] * s_fwd[k]), float(grid[k]), float(s_fwd[k]))
    return Footprint(nominal.center_xy, (best[1], best[2]), angle)


def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


def gesture_weight(g: Gesture, t_s: float) -> float:
    """0 -> 1 -> 0 blend of a gesture: smooth rise over ``GESTURE_RAMP_S`` after ``start_s``,
    smooth fall over the same before ``end_s`` (shorter ramps for short gestures)."""
    ramp = min(GESTURE_RAMP_S, (g.end_s - g.start_s) / 2.0)
    if ramp <= 0.0:
        return 0.0
    return _smoothstep((t_s - g.start_s) / ramp) * _smoothstep((g.end_s - t_s) / ramp)


class _Path:
    """Distance walked along the waypoints [m] as a function of time."""

    def __init__(self, spec: HumanSpec) -> None:
        self.ts = np.array([w.t for w in spec.waypoints])
        xy = np.array([w.xy for w in spec.waypoints], dtype=np.float64).reshape(-1, 2)
        seg = np.hypot(*np.diff(xy, axis=0).T) if len(xy) > 1 else np.zeros(0)
        self.s = np.concatenate([[0.0], np.cumsum(seg)])

    def distance(self, t_s: float) -> float:
        return float(np.interp(t_s, self.ts, self.s))

    def speed(self, t_s: float) -> float:
        """Centered average speed over ``t -+ SPEED_WINDOW_S`` [m/s] (continuous in t)."""
        w = SPEED_WINDOW_S
        return (self.distance(t_s + w) - self.distance(t_s - w)) / (2.0 * w)


def _root_transform(xy: FloatArray, heading: float, z: float) -> tuple[FloatArray, FloatArray]:
    """Rotation (3, 3) and translation (3,) from the URDF body frame to the base frame.

    Body x (forward) -> heading direction, body y (up) -> base z, body z (right) -> heading -
    pi/2.
    """
    c, s = math.cos(heading), math.sin(heading)
    fwd = np.array([c, s, 0.0])
    up = np.array([0.0, 0.0, 1.0])
    right = np.array([s, -c, 0.0])
    R = np.stack([fwd, up, right], axis=1)
    return R, np.array([xy[0], xy[1], z])


class CylinderHuman:
    """The person as one vertical capsule from the floor to ``height_m``.

    Radius ``sqrt(shoulder_width_m / 2 * body_depth_m / 2)``: the circle with the area of
    the nominal footprint ellipse.
    """

    def __init__(self, spec: HumanSpec) -> None:
        self.spec = spec
        self.radius = math.sqrt(spec.shoulder_width_m / 2.0 * spec.body_depth_m / 2.0)

    def capsules(self, t_s: float) -> CapsuleSet:
        """One capsule (base frame) at the scripted position at ``t_s`` [s]."""
        x, y = human_xy(self.spec, t_s)
        r = min(self.radius, self.spec.height_m / 2.0)
        return CapsuleSet(
            np.array([[x, y, r]]),
            np.array([[x, y, self.spec.height_m - r]]),
            np.array([r]),
            ("body",),
        )

    def footprint(self, t_s: float) -> Footprint:
        """True footprint at ``t_s`` (module docstring: footprint rule)."""
        return body_footprint(
            human_xy(self.spec, t_s),
            human_heading(self.spec, t_s),
            self.spec.shoulder_width_m,
            self.spec.body_depth_m,
            self.capsules(t_s),
        )


def human_urdf_path() -> Path:
    """The example-robot-data human URDF shipped in the ``example-robot-data`` wheel."""
    share = importlib.metadata.distribution("example-robot-data").locate_file(
        "cmeel.prefix/share/example-robot-data"
    )
    return Path(str(share)) / HUMAN_URDF


@dataclass(frozen=True)
class _LinkCapsule:
    name: str
    joint: int  # pinocchio joint id the link moves with
    a: FloatArray  # (3,) in the joint frame [m], unscaled
    b: FloatArray
    radius: float


def fit_capsule(
    points: FloatArray, percentile: float = RADIUS_PERCENTILE
) -> tuple[FloatArray, FloatArray, float]:
    """Capsule ``(a, b, r)`` fitted to points (N, 3).

    Axis: the principal direction of the points (largest singular vector). The axis passes
    through the middle of the points' extent across it, ``r`` is the ``percentile`` of the
    points' distances to it, and the segment spans the points' extent along it shrunk by
    ``r`` at each end (a sphere at the middle if the extent is shorter than ``2 r``).
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    mean = p.mean(axis=0)
    _, _, Vt = np.linalg.svd(p - mean, full_matrices=False)
    axis, e1, e2 = Vt[0], Vt[1], Vt[2]
    q = p - mean
    s, x1, x2 = q @ axis, q @ e1, q @ e2
    center = mean + e1 * (x1.max() + x1.min()) / 2.0 + e2 * (x2.max() + x2.min()) / 2.0
    q = p - center
    s = q @ axis
    radial = np.linalg.norm(q - s[:, None] * axis[None, :], axis=1)
    r = float(np.percentile(radial, percentile))
    lo, hi = float(s.min()) + r, float(s.max()) - r
    if lo > hi:
        lo = hi = (lo + hi) / 2.0
    return center + lo * axis, center + hi * axis, r


class UrdfHuman:
    """The example-robot-data human, posed by the script (module docstring).

    Built once per run (loading and fitting take ~0.5 s); :meth:`capsules` then costs one
    forward kinematics pass. Instances hold no global state.
    """

    def __init__(self, spec: HumanSpec, urdf: str | Path | None = None) -> None:
        self.spec = spec
        path = Path(urdf) if urdf is not None else human_urdf_path()
        if not path.is_file():
            raise InputError(f"human URDF not found: {path}", file=path)
        share = path.parents[3]  # .../share (package://example-robot-data/... resolves here)
        self.model = pin.buildModelFromUrdf(str(path))
        geom = pin.buildGeomFromUrdf(
            self.model, str(path), pin.GeometryType.VISUAL, package_dirs=[str(share.parent)]
        )
        self.data = self.model.createData()
        self._links = self._fit_links(geom)
        self._link_joints = [c.joint for c in self._links]
        self._link_ends = np.array([[c.a, c.b] for c in self._links])  # (K, 2, 3)
        self._link_radius = np.array([c.radius for c in self._links])
        self._q0 = pin.neutral(self.model)
        self._jid = {name: self.model.getJointId(name) for name in self.model.names}
        self._idx = {name: self.model.joints[j].idx_q for name, j in self._jid.items()}
        # Scale to height_m from the neutral pose's capsule extent (feet to crown).
        a, b, r = self._pose_local(self._q0)
        z_lo = float(np.min(np.minimum(a[:, 1], b[:, 1]) - r))
        z_hi = float(np.max(np.maximum(a[:, 1], b[:, 1]) + r))
        self.model_height = z_hi - z_lo
        self.scale = spec.height_m / self.model_height
        self._path = _Path(spec)
        self._shoulder = {
            side: self._joint_origin(self._q0, f"{side}_shoulder_Z") for side in ("left", "right")
        }
        self._cache: tuple[float, CapsuleSet] | None = None

    # -- construction ----------------------------------------------------------------------

    def _fit_links(self, geom: pin.GeometryModel) -> list[_LinkCapsule]:
        by_link: dict[str, tuple[int, list[FloatArray]]] = {}
        for go in geom.geometryObjects:
            verts = np.asarray(go.geometry.vertices(), dtype=np.float64)
            M = go.placement
            pts = verts @ np.asarray(M.rotation).T + np.asarray(M.translation)
            link = self.model.frames[go.parentFrame].name
            by_link.setdefault(link, (int(go.parentJoint), []))[1].append(pts)
        links = []
        for name, (joint, parts) in by_link.items():
            a, b, r = fit_capsule(np.concatenate(parts))
            links.append(_LinkCapsule(name, joint, a, b, r))
        return links

    def _joint_origin(self, q: FloatArray, joint: str) -> FloatArray:
        pin.forwardKinematics(self.model, self.data, q)
        return np.asarray(self.data.oMi[self._jid[joint]].translation, dtype=np.float64).copy()

    # -- posing -----------------------------------------------------------------------------

    def _pose_local(self, q: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Capsules (unscaled) in the URDF root frame for configuration q."""
        pin.forwardKinematics(self.model, self.data, q)
        oMi = self.data.oMi
        T = np.array([oMi[j].homogeneous for j in self._link_joints])  # (K, 4, 4)
        ends = np.einsum("kij,kej->kei", T[:, :3, :3], self._link_ends) + T[:, None, :3, 3]
        return ends[:, 0], ends[:, 1], self._link_radius

    def configuration(self, t_s: float) -> FloatArray:
        """Joint configuration (36,) [rad] at ``t_s``: gait blended with the gestures."""
        q: FloatArray = np.array(self._q0, dtype=np.float64)
        i = self._idx
        amp = min(max(self._path.speed(t_s) / SPEED_FULL_GAIT, 0.0), 1.0)
        stride = STRIDE_PER_HEIGHT * self.spec.height_m
        phi = 2.0 * math.pi * self._path.distance(t_s) / stride
        for side, ph in (("left", phi), ("right", phi + math.pi)):
            hip = amp * HIP_SWING * math.sin(ph)
            knee = amp * KNEE_SWING * max(0.0, math.cos(ph + math.pi / 4))
            q[i[f"{side}_hip_Z"]] = hip
            q[i[f"{side}_knee_Z"]] = knee
            # Foot pitch = hip - knee + ankle: keep the sole level (within the ankle's range).
            q[i[f"{side}_ankle_Z"]] = min(max(knee - hip, -1.5), 0.78)
            q[i[f"{side}_shoulder_Z"]] = -amp * ARM_SWING * math.sin(ph)
            q[i[f"{side}_shoulder_X"]] = ARM_ABDUCTION
            q[i[f"{side}_elbow_Z"]] = ELBOW_REST + amp * 0.2
        for side in ("left", "right"):
            gs = [g for g in self.spec.gestures if g.arm == side]
            if not gs:
                continue
            g = max(gs, key=lambda g: gesture_weight(g, t_s))
            w = gesture_weight(g, t_s)
            if w <= 0.0:
                continue
            flex, abd = self._reach_angles(side, g.toward_xyz, t_s)
            for name, target in (("shoulder_Z", flex), ("shoulder_X", abd), ("elbow_Z", 0.0)):
                j = i[f"{side}_{name}"]
                q[j] = (1.0 - w) * q[j] + w * target
        return q

    def _reach_angles(
        self, side: str, toward_xyz: tuple[float, float, float], t_s: float
    ) -> tuple[float, float]:
        """Shoulder flexion and abduction [rad] pointing the straight arm at the target.

        The straight arm's direction in the body frame is
        ``(sin f cos b, -cos f cos b, -+ sin b)`` (minus for the left arm, whose abduction
        axis is +x); solve for ``(f, b)`` given the unit direction to the target.
        """
        R, p = _root_transform(human_xy(self.spec, t_s), human_heading(self.spec, t_s), 0.0)
        target_body = R.T @ (np.asarray(toward_xyz) - p) / self.scale
        target_body[1] -= self._root_height / self.scale
        d = target_body - self._shoulder[side]
        n = float(np.linalg.norm(d))
        if n < 1e-9:
            return 0.0, ARM_ABDUCTION
        dx, dy, dz = d / n
        sin_b = -dz if side == "left" else dz
        abd = math.asin(min(max(sin_b, -1.0), 1.0))
        abd = min(max(abd, -1.0), 3.0)
        flex = math.atan2(dx, -dy)
        return flex, abd

    @property
    def _root_height(self) -> float:
        """Height of the URDF root above the floor when standing [m] (scaled)."""
        a, b, r = self._pose_local(self._q0)
        return -float(np.min(np.minimum(a[:, 1], b[:, 1]) - r)) * self.scale

    def capsules(self, t_s: float) -> CapsuleSet:
        """The posed body (one capsule per link) in the base frame at ``t_s`` [s].

        The lowest point of the body touches the floor ``z = 0``.
        """
        if self._cache is not None and self._cache[0] == t_s:
            return self._cache[1]
        q = self.configuration(t_s)
        a, b, r = self._pose_local(q)
        s = self.scale
        R, p = _root_transform(human_xy(self.spec, t_s), human_heading(self.spec, t_s), 0.0)
        A = (a * s) @ R.T + p
        B = (b * s) @ R.T + p
        rs = r * s
        z0 = float(np.min(np.minimum(A[:, 2], B[:, 2]) - rs))
        A[:, 2] -= z0
        B[:, 2] -= z0
        out = CapsuleSet(A, B, rs, tuple(c.name for c in self._links))
        self._cache = (t_s, out)
        return out

    def footprint(self, t_s: float) -> Footprint:
        """True footprint at ``t_s`` (module docstring: footprint rule)."""
        return body_footprint(
            human_xy(self.spec, t_s),
            human_heading(self.spec, t_s),
            self.spec.shoulder_width_m,
            self.spec.body_depth_m,
            self.capsules(t_s),
        )
