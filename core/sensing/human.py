"""The scripted person as capsules in the robot base frame, and their true footprint.

Two models of the same :class:`~svcctl.core.config.scenario.HumanSpec`:

- :class:`UrdfHuman`: the 36-dof human of ``example-robot-data``
  (``human_description/robots/human.urdf``). One capsule per link is fitted once to the
  vertices of the link's STL meshes (principal axis, radius = a robust percentile of the
  vertices' distances to it). The model is scaled to ``height_m`` and posed at time ``t``:
  root at ``human_xy(t)`` facing ``human_heading(t)``, a walking gait whose phase is the
  distance walked, and the script's reach gestures. Only forward kinematics runs per frame.
- :class:`CylinderHuman`: one vertical capsule, cheap.

For per-control-cycle ground truth (1 kHz), :meth:`UrdfHuman.capsules_batch` poses the body
at many times at once (forward kinematics vectorised over time, ~10 us per time against
~70 us for :meth:`UrdfHuman.capsules`), and :meth:`UrdfHuman.body_clearance` gives the
distance from the body's floor projection to a disc (the workspace circle) from it.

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

import functools
import importlib.metadata
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from ..config.scenario import Gesture, HumanSpec, human_heading, human_xy
from ..errors import InputError
from .capsules import CapsuleSet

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
_BATCH = 2048  # times per block in UrdfHuman.capsules_batch
_FOOTPRINT_BATCH = 1024  # times per block in body_footprints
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


@dataclass(frozen=True)
class FootprintTrack:
    """Footprints at T times: ``center_xy`` (T, 2), ``semi_axes`` (T, 2) [m], ``angle_rad``
    (T,) [rad], with the meaning of :class:`Footprint`'s fields."""

    t_s: FloatArray
    center_xy: FloatArray
    semi_axes: FloatArray
    angle_rad: FloatArray

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    def __getitem__(self, k: int) -> Footprint:
        c, s = self.center_xy[k], self.semi_axes[k]
        return Footprint(
            (float(c[0]), float(c[1])), (float(s[0]), float(s[1])), float(self.angle_rad[k])
        )


def body_footprints(
    center_xy: FloatArray,
    heading: FloatArray,
    shoulder_width: float,
    body_depth: float,
    a: FloatArray,
    b: FloatArray,
    radius: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """:func:`body_footprint` at T times at once: semi-axes (T, 2) and angles (T,).

    ``center_xy`` (T, 2), ``heading`` (T,), capsules ``a``, ``b`` (T, K, 3), ``radius`` (K,).
    Same rule and grids; per time only the polygon points outside the nominal ellipse enter
    the search (as many columns as the worst time of the batch needs).
    """
    T = heading.shape[0]
    if T > _FOOTPRINT_BATCH:
        parts = [
            body_footprints(
                center_xy[k : k + _FOOTPRINT_BATCH],
                heading[k : k + _FOOTPRINT_BATCH],
                shoulder_width,
                body_depth,
                a[k : k + _FOOTPRINT_BATCH],
                b[k : k + _FOOTPRINT_BATCH],
                radius,
            )
            for k in range(0, T, _FOOTPRINT_BATCH)
        ]
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
    s_l0, s_f0 = shoulder_width / 2.0, body_depth / 2.0
    angle = heading + math.pi / 2.0
    semi = np.tile([s_l0, s_f0], (T, 1)).astype(np.float64)
    if a.shape[1] == 0:
        return semi, angle
    c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
    rel = np.concatenate([a[..., :2], b[..., :2]], axis=1) - center_xy[:, None, :]  # (T, 2K, 2)
    fc = rel[..., 0] * c + rel[..., 1] * s
    lc = -rel[..., 0] * s + rel[..., 1] * c
    rr = np.concatenate([radius, radius])
    lam = (fc / s_f0) ** 2 + (lc / s_l0) ** 2
    maybe_out = (1.0 - np.sqrt(lam)) * min(s_l0, s_f0) < rr[None, :]
    if not maybe_out.any():
        return semi, angle
    f = (fc[:, :, None] + rr[None, :, None] * _RING[None, None, :, 0]).reshape(T, -1)
    lat = (lc[:, :, None] + rr[None, :, None] * _RING[None, None, :, 1]).reshape(T, -1)
    lev = (f / s_f0) ** 2 + (lat / s_l0) ** 2
    out = (lev > 1.0) & np.repeat(maybe_out, _POLY_SIDES, axis=1)
    n_out = out.sum(axis=1)
    rows = np.flatnonzero(n_out > 0)
    if rows.size == 0:
        return semi, angle
    P = int(n_out.max())
    pick = np.argpartition(np.where(out[rows], -lev[rows], np.inf), P - 1, axis=1)[:, :P]
    keep = np.take_along_axis(out[rows], pick, axis=1)
    f2 = np.where(keep, np.take_along_axis(f[rows], pick, axis=1) ** 2, 0.0)  # (R, P)
    l2 = np.where(keep, np.take_along_axis(lat[rows], pick, axis=1) ** 2, 0.0)
    # Only the Pareto front of (f^2, l^2) binds: a point with both coordinates below another's
    # is inside every centered axis-aligned ellipse that contains the other.
    order = np.argsort(-f2, axis=1)
    f2, l2 = np.take_along_axis(f2, order, axis=1), np.take_along_axis(l2, order, axis=1)
    prev = np.concatenate(
        [np.full((l2.shape[0], 1), -1.0), np.maximum.accumulate(l2, axis=1)[:, :-1]], axis=1
    )
    front = (l2 > prev) & ((f2 > 0.0) | (l2 > 0.0))
    P2 = int(front.sum(axis=1).max())
    pick = np.argsort(~front, axis=1, kind="stable")[:, :P2]
    keep = np.take_along_axis(front, pick, axis=1)
    f2 = np.where(keep, np.take_along_axis(f2, pick, axis=1), 0.0)
    l2 = np.where(keep, np.take_along_axis(l2, pick, axis=1), 0.0)
    lo = np.maximum(s_l0, np.sqrt(l2.max(axis=1)) * (1.0 + 1e-9))  # (R,)

    def search(grid: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        denom = np.maximum(1.0 - l2[:, None, :] / grid[:, :, None] ** 2, 1e-300)
        s_fwd = np.maximum(s_f0, np.sqrt(np.max(f2[:, None, :] / denom, axis=2)))
        area = grid * s_fwd
        k = np.argmin(area, axis=1)
        i = np.arange(grid.shape[0])
        return area[i, k], grid[i, k], s_fwd[i, k]

    area1, sl1, sf1 = search(lo[:, None] * _COARSE[None, :])
    area2, sl2, sf2 = search(np.maximum(lo[:, None], sl1[:, None] * _FINE[None, :]))
    better = area2 < area1
    semi[rows, 0] = np.where(better, sl2, sl1)
    semi[rows, 1] = np.where(better, sf2, sf1)
    return semi, angle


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


def gesture_weights(g: Gesture, ts: ArrayLike) -> FloatArray:
    """:func:`gesture_weight` at times ``ts`` (T,)."""
    t = np.asarray(ts, dtype=np.float64)
    ramp = min(GESTURE_RAMP_S, (g.end_s - g.start_s) / 2.0)
    if ramp <= 0.0:
        return np.zeros_like(t)

    def smooth(x: FloatArray) -> FloatArray:
        x = np.clip(x, 0.0, 1.0)
        out: FloatArray = x * x * (3.0 - 2.0 * x)
        return out

    out: FloatArray = smooth((t - g.start_s) / ramp) * smooth((g.end_s - t) / ramp)
    return out


class _Path:
    """Distance walked along the waypoints [m] as a function of time."""

    def __init__(self, spec: HumanSpec) -> None:
        self.ts = np.array([w.t for w in spec.waypoints])
        xy = np.array([w.xy for w in spec.waypoints], dtype=np.float64).reshape(-1, 2)
        seg = np.hypot(*np.diff(xy, axis=0).T) if len(xy) > 1 else np.zeros(0)
        self.s = np.concatenate([[0.0], np.cumsum(seg)])
        self.xy = xy
        moving = seg > 1e-9
        d = np.diff(xy, axis=0)[moving] if len(xy) > 1 else np.zeros((0, 2))
        self.move_end = self.ts[1:][moving]
        self.move_heading = np.arctan2(d[:, 1], d[:, 0])

    def distances(self, t: FloatArray) -> FloatArray:
        out: FloatArray = np.interp(t, self.ts, self.s)
        return out

    def speeds(self, t: FloatArray) -> FloatArray:
        """Centered average speed over ``t -+ SPEED_WINDOW_S`` [m/s] (continuous in t)."""
        w = SPEED_WINDOW_S
        return (self.distances(t + w) - self.distances(t - w)) / (2.0 * w)

    def positions(self, t: FloatArray) -> FloatArray:
        """:func:`~svcctl.core.config.scenario.human_xy` at times t (T,) -> (T, 2)."""
        return np.column_stack(
            [np.interp(t, self.ts, self.xy[:, 0]), np.interp(t, self.ts, self.xy[:, 1])]
        )

    def headings(self, t: FloatArray) -> FloatArray:
        """:func:`~svcctl.core.config.scenario.human_heading` at times t (T,): the first moving
        segment ending after t, else the last moving one, else pi."""
        if self.move_end.size == 0:
            return np.full(t.shape, math.pi)
        k = np.minimum(np.searchsorted(self.move_end, t, side="right"), self.move_end.size - 1)
        out: FloatArray = self.move_heading[k]
        return out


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


class _ScriptedPerson:
    """What every person model shares: the scripted path, and the footprint and floor
    clearance derived from the model's own capsules (:meth:`capsules`,
    :meth:`capsules_batch`)."""

    spec: HumanSpec
    _path: _Path

    def capsules(self, t_s: float) -> CapsuleSet:
        raise NotImplementedError

    def capsules_batch(self, ts: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        raise NotImplementedError

    def footprint(self, t_s: float) -> Footprint:
        """True footprint at ``t_s`` (module docstring: footprint rule)."""
        return body_footprint(
            human_xy(self.spec, t_s),
            human_heading(self.spec, t_s),
            self.spec.shoulder_width_m,
            self.spec.body_depth_m,
            self.capsules(t_s),
        )

    def footprints(self, ts: ArrayLike) -> FootprintTrack:
        """:meth:`footprint` at many times (T,) at once (vectorised)."""
        t = np.asarray(ts, dtype=np.float64).reshape(-1)
        A, B, r = self.capsules_batch(t)
        xy, heading = self._path.positions(t), self._path.headings(t)
        sw, bd = self.spec.shoulder_width_m, self.spec.body_depth_m
        semi, angle = body_footprints(xy, heading, sw, bd, A, B, r)
        return FootprintTrack(t, xy, semi, angle)

    def body_clearance(self, ts: ArrayLike, center_xy: ArrayLike, radius: float) -> FloatArray:
        """Distance (T,) [m] on the floor from the body's XY projection to a disc, 0 if they
        overlap: ``max(0, min_k (|c - seg_k| - r_k) - radius)`` over the capsules' projected
        segments (a capsule projects to the stadium of its projected segment)."""
        A, B, r = self.capsules_batch(ts)
        return _stadium_disc_distance(A[..., :2], B[..., :2], r, center_xy, radius)

    #: Indices of the capsules that are the body proper (trunk and head), not limbs; None: all.
    torso_capsules: tuple[int, ...] | None = None
    #: Radius [m] of the body: the vertical cylinder about the scripted position that holds
    #: the trunk and head in every pose (they are rigid in the model's root frame, which only
    #: translates along the script and turns with the heading).
    body_radius_m: float = 0.0

    def body_disc_clearance(self, ts: ArrayLike, center_xy: ArrayLike, radius: float) -> FloatArray:
        """Distance (T,) [m] on the floor from the body (the disc of ``body_radius_m`` about
        the scripted position) to a disc, 0 if they overlap.

        This is the body of the person model's approach-speed assumption (issue 13): turning
        on the spot moves no part of it, so it closes in on any disc no faster than the script
        walks, ``|d/dt| <= |xy'(t)|``, whatever the heading, gait and gestures do (a script at
        <= v_h never breaks the assumption). It contains the trunk and head
        (:meth:`torso_clearance` >= this), so a limb within C of the trunk is within C of it.
        """
        t = np.asarray(ts, dtype=np.float64).reshape(-1)
        xy = self._path.positions(t)
        c = np.asarray(center_xy, dtype=np.float64).reshape(2)
        d = np.hypot(xy[:, 0] - c[0], xy[:, 1] - c[1]) - self.body_radius_m - radius
        out: FloatArray = np.maximum(d, 0.0)
        return out

    def torso_clearance(self, ts: ArrayLike, center_xy: ArrayLike, radius: float) -> FloatArray:
        """:meth:`body_clearance` of the trunk and head alone (the person model's body, issue
        13: it moves at no more than v_h; the limbs may reach up to C beyond it)."""
        A, B, r = self.capsules_batch(ts)
        k = self.torso_capsules
        if k is not None:
            A, B, r = A[:, list(k)], B[:, list(k)], r[list(k)]
        return _stadium_disc_distance(A[..., :2], B[..., :2], r, center_xy, radius)


class CylinderHuman(_ScriptedPerson):
    """The person as one vertical capsule from the floor to ``height_m``.

    Radius ``sqrt(shoulder_width_m / 2 * body_depth_m / 2)``: the circle with the area of
    the nominal footprint ellipse.
    """

    def __init__(self, spec: HumanSpec) -> None:
        self.spec = spec
        self.radius = math.sqrt(spec.shoulder_width_m / 2.0 * spec.body_depth_m / 2.0)
        self.body_radius_m = min(self.radius, spec.height_m / 2.0)  # the capsule itself
        self._path = _Path(spec)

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

    def capsules_batch(self, ts: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The capsule at many times: ``a`` (T, 1, 3), ``b`` (T, 1, 3) [m], ``radius`` (1,)."""
        t = np.asarray(ts, dtype=np.float64).reshape(-1)
        xy = self._path.positions(t)
        r = min(self.radius, self.spec.height_m / 2.0)
        a = np.column_stack([xy, np.full(t.shape, r)])[:, None, :]
        b = np.column_stack([xy, np.full(t.shape, self.spec.height_m - r)])[:, None, :]
        return a, b, np.array([r])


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


@functools.lru_cache(maxsize=4)
def _fitted_human(path: str) -> tuple[Any, list[_LinkCapsule]]:
    """The human URDF's model and one capsule fitted per link mesh, loaded once per process
    (several people share them; each :class:`UrdfHuman` has its own pinocchio data). Neither is
    modified after this."""
    share = Path(path).parents[3]  # .../share (package://example-robot-data/... resolves here)
    model = pin.buildModelFromUrdf(path)
    geom = pin.buildGeomFromUrdf(
        model, path, pin.GeometryType.VISUAL, package_dirs=[str(share.parent)]
    )
    by_link: dict[str, tuple[int, list[FloatArray]]] = {}
    for go in geom.geometryObjects:
        verts = np.asarray(go.geometry.vertices(), dtype=np.float64)
        M = go.placement
        pts = verts @ np.asarray(M.rotation).T + np.asarray(M.translation)
        link = model.frames[go.parentFrame].name
        by_link.setdefault(link, (int(go.parentJoint), []))[1].append(pts)
    links = []
    for name, (joint, parts) in by_link.items():
        a, b, r = fit_capsule(np.concatenate(parts))
        links.append(_LinkCapsule(name, joint, a, b, r))
    return model, links


class UrdfHuman(_ScriptedPerson):
    """The example-robot-data human, posed by the script (module docstring).

    Built once per run (loading and fitting take ~0.5 s); :meth:`capsules` then costs one
    forward kinematics pass. Instances hold no global state.
    """

    def __init__(self, spec: HumanSpec, urdf: str | Path | None = None) -> None:
        self.spec = spec
        path = Path(urdf) if urdf is not None else human_urdf_path()
        if not path.is_file():
            raise InputError(f"human URDF not found: {path}", file=path)
        self.model, self._links = _fitted_human(str(path.resolve()))
        self.data = self.model.createData()
        self.torso_capsules = tuple(
            k for k, c in enumerate(self._links) if c.name.startswith("middle_")
        )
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
        self._root_height = -z_lo * self.scale  # the URDF root above the floor, standing [m]
        # The trunk and head never move in the root frame (the pose moves legs and arms only):
        # their farthest reach from the root's vertical axis (body x forward, z right) [m].
        k = list(self.torso_capsules)
        horiz = np.hypot(np.stack([a[k], b[k]])[..., 0], np.stack([a[k], b[k]])[..., 2])
        self.body_radius_m = float(np.max(horiz + r[k][None, :])) * self.scale
        self._path = _Path(spec)
        self._shoulder = {
            side: self._joint_origin(self._q0, f"{side}_shoulder_Z") for side in ("left", "right")
        }
        self._cache: tuple[float, CapsuleSet] | None = None
        self._joint_table = self._build_joint_table()

    # -- construction ----------------------------------------------------------------------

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
        out: FloatArray = self.configurations(np.array([t_s]))[0]
        return out

    def configurations(self, ts: ArrayLike) -> FloatArray:
        """Joint configurations (T, 36) [rad] at times ``ts`` (T,) [s].

        Gait, per side (right in counter-phase, ``ph = phi + pi``), with
        ``phi = 2 pi s(t) / (STRIDE_PER_HEIGHT * height)`` (s = distance walked) and
        ``amp = clip(v(t) / SPEED_FULL_GAIT, 0, 1)``: hip ``amp HIP_SWING sin ph``, knee
        ``amp KNEE_SWING max(0, cos(ph + pi/4))``, ankle ``knee - hip`` (sole level), shoulder
        ``-amp ARM_SWING sin ph``; then each arm's strongest gesture blends shoulder and elbow
        toward pointing the straight arm at its target.
        """
        t = np.asarray(ts, dtype=np.float64).reshape(-1)
        T = t.shape[0]
        Q: FloatArray = np.tile(np.asarray(self._q0, dtype=np.float64), (T, 1))
        i = self._idx
        amp = np.clip(self._path.speeds(t) / SPEED_FULL_GAIT, 0.0, 1.0)
        stride = STRIDE_PER_HEIGHT * self.spec.height_m
        phi = 2.0 * np.pi * self._path.distances(t) / stride
        for side, ph in (("left", phi), ("right", phi + np.pi)):
            hip = amp * HIP_SWING * np.sin(ph)
            knee = amp * KNEE_SWING * np.maximum(0.0, np.cos(ph + np.pi / 4))
            Q[:, i[f"{side}_hip_Z"]] = hip
            Q[:, i[f"{side}_knee_Z"]] = knee
            # Foot pitch = hip - knee + ankle: keep the sole level (within the ankle's range).
            Q[:, i[f"{side}_ankle_Z"]] = np.clip(knee - hip, -1.5, 0.78)
            Q[:, i[f"{side}_shoulder_Z"]] = -amp * ARM_SWING * np.sin(ph)
            Q[:, i[f"{side}_shoulder_X"]] = ARM_ABDUCTION
            Q[:, i[f"{side}_elbow_Z"]] = ELBOW_REST + amp * 0.2
        if not self.spec.gestures:
            return Q
        xy = self._path.positions(t)
        heading = self._path.headings(t)
        for side in ("left", "right"):
            gs = [g for g in self.spec.gestures if g.arm == side]
            if not gs:
                continue
            W = np.stack([gesture_weights(g, t) for g in gs])  # (G, T)
            k = np.argmax(W, axis=0)
            w = W[k, np.arange(T)]
            targets = np.array([g.toward_xyz for g in gs], dtype=np.float64)[k]  # (T, 3)
            flex, abd = self._reach_angles(side, targets, xy, heading)
            for name, target in (("shoulder_Z", flex), ("shoulder_X", abd), ("elbow_Z", 0.0)):
                j = i[f"{side}_{name}"]
                Q[:, j] = (1.0 - w) * Q[:, j] + w * target
        return Q

    def _reach_angles(
        self, side: str, targets: FloatArray, xy: FloatArray, heading: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Shoulder flexion and abduction (T,) [rad] pointing the straight arm at the targets.

        The straight arm's direction in the body frame is
        ``(sin f cos b, -cos f cos b, -+ sin b)`` (minus for the left arm, whose abduction
        axis is +x); solve for ``(f, b)`` given the unit direction to the target. Targets
        (T, 3) in the base frame; the person at ``xy`` (T, 2) facing ``heading`` (T,).
        """
        c, s = np.cos(heading), np.sin(heading)
        rel = targets - np.column_stack([xy, np.zeros_like(c)])
        # Body frame: x forward (c, s, 0), y up, z right (s, -c, 0); unscaled, from the root.
        body = (
            np.stack(
                [
                    rel[:, 0] * c + rel[:, 1] * s,
                    rel[:, 2] - self._root_height,
                    rel[:, 0] * s - rel[:, 1] * c,
                ],
                axis=1,
            )
            / self.scale
        )
        d = body - self._shoulder[side]
        n = np.maximum(np.linalg.norm(d, axis=1), 1e-12)
        dx, dy, dz = (d / n[:, None]).T
        sin_b = -dz if side == "left" else dz
        abd = np.clip(np.arcsin(np.clip(sin_b, -1.0, 1.0)), -1.0, 3.0)
        flex = np.arctan2(dx, -dy)
        return flex, abd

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

    # -- many times at once -----------------------------------------------------------------

    def _build_joint_table(
        self,
    ) -> tuple[list[int], list[int], FloatArray, FloatArray, FloatArray]:
        """Per joint: parent, q index, placement rotation (J, 3, 3) and translation (J, 3),
        and its unit axis (J, 3) (read off pinocchio's joint motion at q = 1 rad)."""
        m = self.model
        parents, idx_q = [], []
        Rp, pp, axes = [np.eye(3)], [np.zeros(3)], [np.zeros(3)]
        data = m.createData()
        for j in range(1, m.njoints):
            jm = m.joints[j]
            if jm.nq != 1:
                raise InputError(f"human joint {m.names[j]} is not a 1-dof joint", joint=m.names[j])
            parents.append(int(m.parents[j]))
            idx_q.append(int(jm.idx_q))
            P = m.jointPlacements[j]
            q = np.array(self._q0, dtype=np.float64)
            q[jm.idx_q] = 1.0
            pin.forwardKinematics(m, data, q)
            rel = np.asarray(P.rotation).T @ np.asarray(data.liMi[j].rotation)
            Rp.append(np.asarray(P.rotation, dtype=np.float64))
            pp.append(np.asarray(P.translation, dtype=np.float64))
            axes.append(np.asarray(pin.log3(rel), dtype=np.float64))  # angle 1 rad: the axis
        return [0, *parents], [0, *idx_q], np.array(Rp), np.array(pp), np.array(axes)

    def capsules_batch(self, ts: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The posed body at many times: ``a`` (T, K, 3), ``b`` (T, K, 3) [m], ``radius`` (K,).

        Same result as :meth:`capsules` at each time (names as there), by forward kinematics
        vectorised over time in numpy: ``oR_j = oR_parent R_place exp([u_j] q_j)``,
        ``op_j = op_parent + oR_parent p_place``, with Rodrigues'
        ``exp([u] q) = I + sin q [u] + (1 - cos q) [u]^2``.
        """
        t = np.asarray(ts, dtype=np.float64).reshape(-1)
        if t.shape[0] > _BATCH:  # bounded memory: (joints, T, 3, 3) per block
            parts = [self.capsules_batch(t[k : k + _BATCH]) for k in range(0, t.shape[0], _BATCH)]
            return (
                np.concatenate([p[0] for p in parts]),
                np.concatenate([p[1] for p in parts]),
                parts[0][2],
            )
        T = t.shape[0]
        Q = self.configurations(t)
        parents, idx_q, Rp, pp, axes = self._joint_table
        nj = len(parents)
        oR = np.empty((nj, T, 3, 3))
        op = np.empty((nj, T, 3))
        oR[0] = np.eye(3)
        op[0] = 0.0
        eye = np.eye(3)
        for j in range(1, nj):
            par = parents[j]
            op[j] = op[par] + np.einsum("tij,j->ti", oR[par], pp[j])
            Rpar = oR[par] if np.array_equal(Rp[j], eye) else _matmul(oR[par], Rp[j])
            q = Q[:, idx_q[j]]
            if not q.any():  # a joint the pose never moves
                oR[j] = Rpar
                continue
            u = axes[j]
            K = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
            Rq = eye + np.sin(q)[:, None, None] * K + (1.0 - np.cos(q))[:, None, None] * (K @ K)
            oR[j] = _matmul(Rpar, Rq)
        jk = np.array(self._link_joints)
        ends = (
            np.einsum("ktij,kej->tkei", oR[jk], self._link_ends)
            + op[jk].transpose(1, 0, 2)[:, :, None, :]
        )  # (T, K, 2, 3), URDF root frame, unscaled
        heading = self._path.headings(t)
        xy = self._path.positions(t)
        c, s_ = np.cos(heading), np.sin(heading)
        # Body (x forward, y up, z right) -> base: columns fwd (c, s, 0), up, right (s, -c, 0).
        e = ends * self.scale
        base = np.empty_like(e)
        base[..., 0] = c[:, None, None] * e[..., 0] + s_[:, None, None] * e[..., 2]
        base[..., 1] = s_[:, None, None] * e[..., 0] - c[:, None, None] * e[..., 2]
        base[..., 2] = e[..., 1]
        base[..., :2] += xy[:, None, None, :]
        rs = self._link_radius * self.scale
        z0 = np.min(base[..., 2].min(axis=2) - rs[None, :], axis=1)  # lowest point, (T,)
        base[..., 2] -= z0[:, None, None]
        return base[:, :, 0], base[:, :, 1], rs


def _matmul(A: FloatArray, B: FloatArray) -> FloatArray:
    """Stacked 3x3 products ``A @ B`` (T, 3, 3), as three broadcast multiply-adds (numpy's
    matmul is slow on stacks of tiny matrices)."""
    Bb = np.broadcast_to(B, A.shape)
    out: FloatArray = (
        A[..., :, 0, None] * Bb[..., None, 0, :]
        + A[..., :, 1, None] * Bb[..., None, 1, :]
        + A[..., :, 2, None] * Bb[..., None, 2, :]
    )
    return out


def _stadium_disc_distance(
    a: FloatArray, b: FloatArray, r: FloatArray, center_xy: ArrayLike, radius: float
) -> FloatArray:
    """min over k of the distance from a disc to stadiums (a, b: (T, K, 2), r: (K,)), >= 0."""
    c = np.asarray(center_xy, dtype=np.float64).reshape(2)
    w = b - a
    ww = np.maximum(np.sum(w * w, axis=-1), 1e-300)
    s = np.clip(np.sum((c - a) * w, axis=-1) / ww, 0.0, 1.0)
    d = np.linalg.norm(a + s[..., None] * w - c, axis=-1) - r  # (T, K)
    out: FloatArray = np.maximum(d.min(axis=-1) - radius, 0.0)
    return out
