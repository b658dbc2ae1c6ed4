"""Persistence: a person seen walking into the static band does not vanish there.

A background reference takes every return within its tolerance of the background for static
structure (:mod:`svcctl.core.perception.background`): a leg against a wall (within
``0.10 m + 1 %``) is taken for the wall. For a person the scanner saw walk there that is a
fail-open, so a scan's people persist across frames (:class:`Persistence`, in the scan's plane,
one measured frame after the other):

1. *Tracks*: the people detected in the last measured frame, each its footprint ``E`` (centre
   ``c``, largest semi-axis ``R``) and the time ``t_E`` it was seen.
2. *Vanished into the band*: a person of the last frame whom no person of this frame (time
   ``t``) can be -- no centre ``c_j`` with ``|c_j - c| <= v_h (t - t_E) + R + R_j`` -- while
   some static return of this frame lies in their *reach disc*
   ``G(t) = disc(c, R + v_h (t - t_E))``: they are **held**, with ``E`` and ``t_E`` of their last
   detection. (Vanished anywhere else -- out of range, into free space the scan saw -- they are
   not; a shadow is the unobserved-floor rule's, :mod:`svcctl.core.perception.visibility`.)
3. *Held*: the footprint is the reach disc ``G(t)``, aged at ``v_h`` since the person was last
   seen (wherever they walked within the band, they are inside it). It stays while the static
   returns inside ``G(t)`` could hide a leg: a run of adjacent beams returning at least
   ``clear_tolerance_m`` (0.03 m) in front of their band's near edge (``lo``, the nearest
   reference of the beam and its two neighbours) and spanning at least ``hidden_leg_min_m``
   (0.035 m) across, ``sum r_k * angle_increment``, over at least
   :data:`HIDDEN_LEG_MIN_BEAMS` (3) beams. A leg as thick as the 70 mm test object of
   IEC 61496-3 (a safety scanner's leg detection) touching the background returns at least
   35 mm in front of it over its whole 70 mm width; so when no such run is left, the band there
   is the bare background (within 3 cm, the order of a scanner's range error) or was seen
   through: the region is observed free and the person is **released**.

The cost, stated: a person who reaches the band unseen (in a shadow, or before the first frame)
is not held, and one pressed into the band by less than ``clear_tolerance_m`` is released.
Frames whose view changed are no measurement: call nothing for them (the ages go on).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..robot.workspace import Circle
from .background import BackgroundCheck, BackgroundReference
from .ellipse import Ellipse, ellipse_circle_distance
from .pipeline import PerceptionResult, Person

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: A run that may hide a leg has at least this many beams: a scanner's cluster of people has 3
#: points (:func:`svcctl.core.sensing.synthetic.perception_settings`); fewer is one reading that some
#: scanners repeat over 2-3 message beams (the leg_tracker bags).
HIDDEN_LEG_MIN_BEAMS = 3

#: A placement is planar when its rotation's (z, z) entry is within this of 1.
PLANAR_TOLERANCE = 1e-6


def planar(T: FloatArray) -> bool:
    """Whether ``T`` (4, 4) is a rotation about z and a translation (a level scanner)."""
    return abs(float(T[2, 2]) - 1.0) <= PLANAR_TOLERANCE


def move_ellipse(e: Ellipse, T: FloatArray) -> Ellipse:
    """The ellipse moved by the planar part of ``T`` (4, 4): ``R_z c + t``, angle + yaw."""
    yaw = math.atan2(float(T[1, 0]), float(T[0, 0]))
    center = T[:2, :2] @ e.center + T[:2, 3]
    return Ellipse.from_axes(center, e.semi_axes, e.angle_rad + yaw)


def invert_planar(T: FloatArray) -> FloatArray:
    """``T^-1`` of a rigid transform (4, 4): ``[[R^T, -R^T t], [0, 1]]``."""
    out = np.eye(4)
    R = T[:3, :3]
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


@dataclass(frozen=True)
class Held:
    """A held person: ``center_xy`` (2,) and ``radius_m`` of the reach disc now [m], the time
    they were last seen ``last_seen_s`` and ``age_s`` = now - that [s]."""

    center_xy: FloatArray
    radius_m: float
    last_seen_s: float
    age_s: float

    @property
    def ellipse(self) -> Ellipse:
        """The reach disc as an ellipse (both semi-axes ``radius_m``)."""
        return Ellipse.from_axes(self.center_xy, np.array([self.radius_m] * 2), 0.0)


@dataclass(frozen=True)
class _Track:
    center_xy: FloatArray
    radius_m: float  # largest semi-axis of the last footprint [m]
    seen_s: float


class Persistence:
    """Holds a scan's people who walk into its reference's static band (module docstring).

    ``reference``: a scan reference (its ``lo`` band edges and scan angles, its settings'
    ``clear_tolerance_m`` and ``hidden_leg_min_m``); ``v_h_m_s``: the person speed [m/s].

    Raises:
        ValueError: an organized (pixel) reference or a non-positive speed.
    """

    def __init__(self, reference: BackgroundReference, v_h_m_s: float) -> None:
        if reference.doc.kind != "scan" or reference.doc.scan_angles_rad is None:
            raise ValueError("persistence needs a scan reference (beams in a plane)")
        if not (math.isfinite(v_h_m_s) and v_h_m_s > 0.0):
            raise ValueError(f"v_h_m_s must be positive and finite, got {v_h_m_s}")
        self.reference = reference
        self.v_h = float(v_h_m_s)
        a0, da = reference.doc.scan_angles_rad
        theta = a0 + da * np.arange(reference.shape[0])
        self._cos, self._sin = np.cos(theta), np.sin(theta)
        self._da = abs(da)
        self._tracks: list[_Track] = []
        self._held: list[_Track] = []

    def _in_disc(self, xy: FloatArray, center: FloatArray, radius: float) -> BoolArray:
        with np.errstate(invalid="ignore"):
            out: BoolArray = np.hypot(xy[:, 0] - center[0], xy[:, 1] - center[1]) <= radius
        return out

    def _hides_a_leg(self, beams: BoolArray, r: FloatArray) -> bool:
        """Whether the beams (mask) hold a run returning ``clear_tolerance_m`` in front of
        their band's near edge, ``hidden_leg_min_m`` wide (module docstring, rule 3)."""
        s = self.reference.settings
        with np.errstate(invalid="ignore"):
            front = beams & (r < self.reference.lo - s.clear_tolerance_m)
        if not front.any():
            return False
        width = np.where(front, r * self._da, 0.0)
        run, n = 0.0, 0
        for k in range(front.shape[0]):
            run, n = (run + width[k], n + 1) if front[k] else (0.0, 0)
            if run >= s.hidden_leg_min_m and n >= HIDDEN_LEG_MIN_BEAMS:
                return True
        return False

    def step(
        self, t_s: float, ranges_m: FloatArray, check: BackgroundCheck, people: Sequence[Ellipse]
    ) -> list[Held]:
        """One measured frame at ``t_s`` [s]: its beam ranges (n,) [m] (NaN: no return), its
        check against the reference, the people detected (scan frame). -> the held people."""
        r = np.asarray(ranges_m, dtype=np.float64)
        static = check.static
        with np.errstate(invalid="ignore"):
            xy = np.column_stack([r * self._cos, r * self._sin])
        current = [
            _Track(np.asarray(e.center, dtype=np.float64), float(e.semi_axes.max()), t_s)
            for e in people
        ]
        held: list[_Track] = []
        for p in self._tracks:  # rule 2: vanished into the band
            reach = self.v_h * max(0.0, t_s - p.seen_s)
            continued = any(
                float(np.hypot(*(q.center_xy - p.center_xy))) <= reach + p.radius_m + q.radius_m
                for q in current
            )
            if (
                not continued
                and (static & self._in_disc(xy, p.center_xy, p.radius_m + reach)).any()
            ):
                held.append(p)
        out: list[Held] = []
        keep: list[_Track] = []
        for h in [*self._held, *held]:  # rule 3: held while the band there may hide a leg
            radius = h.radius_m + self.v_h * max(0.0, t_s - h.seen_s)
            if self._hides_a_leg(static & self._in_disc(xy, h.center_xy, radius), r):
                keep.append(h)
                out.append(Held(h.center_xy, radius, h.seen_s, t_s - h.seen_s))
        self._held = keep
        self._tracks = current
        return out


def with_held(
    result: PerceptionResult, held: Sequence[Ellipse], workspace: Circle, margin_m: float
) -> PerceptionResult:
    """``result`` with the held people's footprints (base frame) as people (0 points):
    ``raw = min(raw, their distances to the workspace)``, ``separation = max(0, raw - margin)``
    (``margin_m`` = ``Z_d + C``, as perception takes them off)."""
    if not held or not result.valid:
        return result
    extra = []
    for e in held:
        d = ellipse_circle_distance(e, workspace)
        extra.append(
            Person(
                ellipse=e,
                distance_m=d.distance_m,
                closest_point_xy=d.closest_point_xy,
                n_points=0,
                centroid_xyz_m=np.array([*e.center, 0.0]),
            )
        )
    people = (*result.people, *extra)
    dists = [p.distance_m for p in people]
    k = int(np.argmin(dists))
    raw = min(dists[k], result.unobserved_separation_m)
    sep = max(0.0, raw - margin_m) if math.isfinite(raw) else math.inf
    return dataclasses.replace(
        result, people=people, nearest=k, raw_separation_m=raw, separation_m=sep
    )
