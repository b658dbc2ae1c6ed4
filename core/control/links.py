r"""Bounds from the robot's own links: controller mode ``adaptive-links`` (beyond the paper).

The paper (Sec. IV) keeps the person out of a static circle around the whole task. This mode
measures, at every period, the distance from the person to the robot's *stopping envelope*:
the volume each link can sweep while the robot brakes from its current state, and bounds each
joint by the links that joint moves. A link that is far from the person, or whose braking
motion points away from them, leaves its joints their speed.

**Person** (what perception delivers, DESIGN.md's person model). The last measurement,
captured at :math:`t_m`, is a set of convex pieces in the floor plane where a person may be:
ellipses (perception's footprints, body depth included) or stadiums (capsule projections, the
ideal sensor's true body), and the floor the frame did not observe (issue 13's unobserved
region, :mod:`svcctl.core.perception.visibility`: rectangles of unobserved cells grown by a
cell's diagonal :math:`h_c`, near the workspace; beyond that a *ring*, anyone outside a disc,
:func:`unobserved_floor`). Each piece has the support function
:math:`h_p(n) = \max(n\cdot a_p, n\cdot b_p) + |n\cdot g_p| + \sqrt{n^T S_p n} + r_p`
(segment :math:`[a_p, b_p]`, second half side :math:`g_p` of a rectangle, ellipse shape
:math:`S_p` = the inverse of perception's shape matrix, radius :math:`r_p`). The person is the
vertical column over the pieces (the paper's projection: a person may lean anywhere above
their footprint), grown by the same margin as the circle rule's, the sensor's :math:`Z_d` plus
the limb reach :math:`C` (:mod:`svcctl.core.perception.pipeline`), and by
:math:`v_h (t - t_m)` since capture (:mod:`svcctl.core.run.separation`'s rule, per piece). An
empty fresh frame with nothing unobserved means nobody closer than ``clear_distance_m``; no
data means a person touching every link (fail closed: every joint brakes to rest), and a frame
without enough returns is no measurement (the last one keeps ageing). Each valid measurement
so grown contains everyone, so a link's clearance is the largest over the measurements kept
(the latest and one older anchor; a seen person that contradicts the anchor drops it:
:class:`LinkBounds`).

**Robot.** Capsule :math:`k` (segment :math:`[a_k, b_k]`, radius :math:`r_k`) hangs on joint
:math:`p(k)`; the joints that move it are :math:`\mathcal{C}(k)`, its support chain. For a point
:math:`e` of the link, :math:`g_j(e) = \partial e / \partial q_j` is :math:`w_j \times (e - o_j)`
for a revolute joint (axis :math:`w_j` through :math:`o_j`) and :math:`w_j` for a prismatic one;
it is affine in :math:`e`. :math:`\ell_{jk}` bounds :math:`|g_j(e)|` over every configuration
(the chain length from joint j to the link's far end; 1 for a prismatic joint).

**Braking travel.** From state :math:`(\dot q_j, \ddot q_j)` joint j's time-optimal
jerk-limited stop (:func:`svcctl.core.braking.capability.braking_rollout`) lasts :math:`D_j` and moves
:math:`q_j` within the excursion interval :math:`[\lambda^-_j, \lambda^+_j] \ni 0`, over a path
of length :math:`s_j = \int |\dot q_j|`. So that the bound holds for *every* next state the
rate limiter can reach in one period (the command is chosen after the bound), the interval and
path cover the one-period move plus the stop from both extreme next states
:math:`(\dot q \pm \ldots, \ddot q \pm j\Delta t)` (assumption: a stop's excursion is monotone in
the state, checked by a property test).

**Stopping envelope.** Linearising each point at the current configuration,
:math:`e(\tau) = e + \sum_j g_j(e)\,\Delta q_j(\tau) + \rho(\tau)`, with the remainder
:math:`|\rho| \le R_k = \sum_j s_j \sum_m L_{jm} x_m` (:math:`x_m = \max|\Delta q_m|`;
:math:`L_{jm} = \ell_{jk}` for :math:`m \le j`, :math:`\ell_{mk}` for :math:`m > j`: the Lipschitz
constants of :math:`g_j` in :math:`q_m`). The linear part of the segment's sweep lies in the convex
hull of the zonotopes :math:`Z_e = e + \sum_j [\lambda^-_j, \lambda^+_j]\, g_j(e)` of its two ends
(multilinear in the segment parameter and the :math:`\Delta q_j`), so link k's swept volume is
inside :math:`E_k = \mathrm{conv}(Z_a \cup Z_b) \oplus B(r_k + R_k)`. Its lower support along a
unit floor direction n (pointing from the person to the robot) is

.. math:: m_k(n) = \min_{e \in \{a_k, b_k\}} \Big(n\cdot e + \sum_{j \in \mathcal{C}(k)}
          \min(\lambda^-_j\, n\cdot g_j(e),\ \lambda^+_j\, n\cdot g_j(e))\Big) - r_k - R_k,

direction-aware: a joint whose braking moves the link away from the person (:math:`n\cdot g\,
\lambda \ge 0`) costs nothing. For convex sets any direction gives a lower bound on their floor
distance (separating axis), so the clearance of link k is

.. math:: c_k = \min_p \max_{n} \big(m_k(n) - h_p(n)\big) - Z_d - C - v_h (t + \Delta t - t_m),

with n searched over 24 directions and refined around the best (any n is safe; the search only
makes the bound tighter). Two cheaper bounds stand beside it: the distance between the bounding
discs of :math:`E_k` and of a piece, and for the ring of radius :math:`\varrho` around
:math:`c` the room :math:`\varrho - |m - c| - \rho` left by :math:`E_k`'s bounding disc
(centre :math:`m`, radius :math:`\rho`). Each joint gets the time its links leave (Eq. 4's role):

.. math:: T_j = \min_{k:\ j \in \mathcal{C}(k)} c_k / v_h - 2\Delta t,

and the next command must satisfy :math:`D_j(\text{next state}) \le T_j`, the executable braking
bound of :mod:`svcctl.core.braking.safe_bounds` per joint (its two periods: the command is reached one
period later, and a discrete stop can last one period longer). Then link k's joints are at rest
before :math:`c_k / v_h`, and until then the person (growing at :math:`v_h`) cannot reach
:math:`E_k`, which contains every position of link k on the way.

**Why recursively feasible.** Following its stop profile for one period leaves a state whose
stop is the tail of the same stop: it ends :math:`\Delta t` sooner and sweeps a subset of the
same volume, while the person's region grows by :math:`v_h \Delta t`: the time left shrinks by
:math:`\Delta t` as the stop does, so braking stays admissible. Where the conservative
:math:`E_k` of the next state is not inside the previous one (the remainder :math:`R_k` is not
monotone), the bound may admit no command; that joint is then held to its fastest admissible
deceleration (:func:`svcctl.core.braking.safe_bounds.braking_command`), which continues the stop that
was admissible a period ago: safe by the same tail argument. The independent monitor
(:mod:`svcctl.core.run.links_monitor`) judges the result from the true body without any of this
linearisation.

:func:`envelope_clearance_reference` is the readable numpy version (pinocchio's forward
kinematics and Jacobians); :func:`envelope_kernel` the compiled one the controller runs at
1 kHz; the tests check them against each other.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..braking.capability import braking_rollout
from ..braking.discrete import accel_interval_1, next_accel_interval, stop_duration_1
from ..errors import InputError
from ..robot.body import RobotBody
from ..robot.kinematics import Pose, pose_error, pose_error_kernel
from ..robot.profile import JointArrays
from .objectives import desired_twist, regularisation_velocity
from .qp import qp_kernel

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

#: Fixed floor directions of the separating-axis search, refined around the best one.
N_DIRECTIONS = 24
#: Refinement steps of the direction search (each halves the angle step).
N_REFINE = 4


def _jit(fn: Any) -> Any:
    return numba.njit(cache=True)(fn)


# --------------------------------------------------------------------------------------------
# the person


@dataclass(frozen=True)
class PersonRegions:
    """Convex floor pieces where a person may be, from one measurement (module doc: Person).

    Piece p is the Minkowski sum of the segment ``[a_p, b_p]`` (P, 2) [m], the segment
    ``[-g_p, g_p]`` (P, 2) [m] (zero for people; a rectangle's second half side for
    unobserved floor), the ellipse of shape ``S_p`` (P, 2, 2) (covariance form: support
    ``sqrt(n^T S n)``) [m^2] and the disc of radius ``r_p`` (P,) [m]. ``captured_s``: when it
    was taken; ``z_d_m``: the margin taken off every piece, the sensor's Z_d plus the limb
    reach C [m]; ``clear_m``: nobody is closer than this to any link (the sensor's reach) [m];
    ``ring_center_xy`` / ``ring_radius_m``: besides the pieces, a person may stand anywhere
    outside this disc (unobserved floor too far away to list piece by piece; inf: nowhere);
    the last ``n_unobserved`` pieces are unobserved floor, the others people; ``error_m``:
    the sensor's Z_d alone (how far a seen person's true body may be from its piece, the
    tolerance of the consistency check of :class:`LinkBounds`; nan: ``z_d_m``) [m].
    """

    a: FloatArray
    b: FloatArray
    S: FloatArray
    r: FloatArray
    captured_s: float
    z_d_m: float
    clear_m: float = math.inf
    g: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    ring_center_xy: tuple[float, float] = (0.0, 0.0)
    ring_radius_m: float = math.inf
    n_unobserved: int = 0
    error_m: float = math.nan

    def __post_init__(self) -> None:
        if self.g.shape != self.a.shape:  # people only: no second generator
            object.__setattr__(self, "g", np.zeros_like(self.a))

    def __len__(self) -> int:
        return int(self.r.shape[0])

    @property
    def anywhere_near(self) -> bool:
        """False when the measurement places nobody anywhere (no piece, no ring)."""
        return len(self) > 0 or math.isfinite(self.ring_radius_m)

    @staticmethod
    def empty(captured_s: float, z_d_m: float, clear_m: float) -> PersonRegions:
        z = np.zeros((0, 2))
        return PersonRegions(
            z, z.copy(), np.zeros((0, 2, 2)), np.zeros(0), captured_s, z_d_m, clear_m
        )

    @staticmethod
    def from_ellipses(
        centers: FloatArray, shapes: FloatArray, captured_s: float, z_d_m: float, clear_m: float
    ) -> PersonRegions:
        """Perception's ellipses ``(x - c)^T A (x - c) <= 1``: centers (P, 2), A (P, 2, 2)."""
        c = np.asarray(centers, dtype=np.float64).reshape(-1, 2)
        A = np.asarray(shapes, dtype=np.float64).reshape(-1, 2, 2)
        S: FloatArray = (
            np.asarray(np.linalg.inv(A), dtype=np.float64) if len(c) else np.zeros((0, 2, 2))
        )
        return PersonRegions(c, c.copy(), S, np.zeros(len(c)), captured_s, z_d_m, clear_m)

    @staticmethod
    def from_capsules(
        a: FloatArray, b: FloatArray, radius: FloatArray, captured_s: float, z_d_m: float,
        clear_m: float,
    ) -> PersonRegions:  # fmt: skip
        """A body's capsules (K, 3): their floor projections (stadiums)."""
        a2 = np.ascontiguousarray(np.asarray(a, dtype=np.float64)[:, :2])
        b2 = np.ascontiguousarray(np.asarray(b, dtype=np.float64)[:, :2])
        r = np.asarray(radius, dtype=np.float64).reshape(-1)
        return PersonRegions(a2, b2, np.zeros((len(r), 2, 2)), r, captured_s, z_d_m, clear_m)

    def with_unobserved(self, floor: UnobservedFloor) -> PersonRegions:
        """These pieces plus the unobserved floor's rectangles and ring."""
        m = len(floor.r)
        return PersonRegions(
            np.vstack([self.a, floor.a]), np.vstack([self.b, floor.b]),
            np.concatenate([self.S, np.zeros((m, 2, 2))]), np.concatenate([self.r, floor.r]),
            self.captured_s, self.z_d_m, self.clear_m, np.vstack([self.g, floor.g]),
            floor.ring_center_xy, min(self.ring_radius_m, floor.ring_radius_m),
            self.n_unobserved + m, self.error_m,
        )  # fmt: skip

    def people_only(self) -> PersonRegions:
        """The seen people's pieces alone (no unobserved floor, no ring)."""
        n = len(self) - self.n_unobserved
        return PersonRegions(
            self.a[:n], self.b[:n], self.S[:n], self.r[:n], self.captured_s, self.z_d_m,
            self.clear_m, self.g[:n], error_m=self.error_m,
        )  # fmt: skip

    @property
    def error_bound_m(self) -> float:
        """The sensor's Z_d [m] (``error_m``, or the whole margin when it is not given)."""
        return self.z_d_m if math.isnan(self.error_m) else self.error_m


@dataclass(frozen=True)
class UnobservedFloor:
    """Where an unseen person may stand (issue 13's unobserved region), as convex pieces.

    Rectangles ``[a_p, b_p] + [-g_p, g_p]`` of cell centres grown by ``r`` (a cell's
    diagonal, :mod:`svcctl.core.perception.visibility`'s ``h_c``), and the ring: anywhere
    outside the disc ``ring_center_xy``, ``ring_radius_m`` [m].
    """

    a: FloatArray
    b: FloatArray
    g: FloatArray
    r: FloatArray
    ring_center_xy: tuple[float, float]
    ring_radius_m: float


def unobserved_floor(
    mask: BoolArray, x0: float, y0: float, cell_m: float, center_xy: tuple[float, float],
    radius_m: float, near_m: float, reach_m: float, block: int = 4,
) -> UnobservedFloor:  # fmt: skip
    """The unobserved cells ``mask`` (ny, nx) of a floor grid (lower corner ``x0``, ``y0``,
    square cells of ``cell_m`` [m]) as person pieces for ``adaptive-links``.

    Every unobserved cell stands for the disc of radius ``h_c = sqrt(2) cell_m`` around its
    centre (the same allowance as the circle rule's ``d_u``: a person may stand anywhere in
    the cell, and a ray that touched part of a cell marked all of it). Cells whose centre is
    within ``near_m`` of the workspace circle (``center_xy``, ``radius_m``) are grouped into
    blocks of ``block`` x ``block`` cells, one rectangle (the bounding box of the block's
    unobserved centres, grown by ``h_c``) per block; the farther ones, and the unsearched floor
    beyond ``reach_m`` from the circle (the grid's extent), are the ring: a person may stand
    anywhere outside the disc of radius ``radius_m + min(d) - h_c`` (d: their centres'
    distance to the circle), and never farther than ``reach_m``.
    """
    h_c = math.sqrt(2.0) * cell_m
    cx, cy = center_xy
    iy, ix = np.nonzero(mask)
    x = x0 + (ix + 0.5) * cell_m
    y = y0 + (iy + 0.5) * cell_m
    d = np.hypot(x - cx, y - cy) - radius_m
    near = d < near_m
    ring = radius_m + reach_m
    if np.any(~near):
        ring = min(ring, radius_m + float(d[~near].min()) - h_c)
    ix, iy, x, y = ix[near], iy[near], x[near], y[near]
    nbx = mask.shape[1] // block + 1
    key = (iy // block) * nbx + ix // block
    blocks, inv = np.unique(key, return_inverse=True)
    m = len(blocks)
    lo_x, lo_y = np.full(m, np.inf), np.full(m, np.inf)
    hi_x, hi_y = np.full(m, -np.inf), np.full(m, -np.inf)
    np.minimum.at(lo_x, inv, x)
    np.minimum.at(lo_y, inv, y)
    np.maximum.at(hi_x, inv, x)
    np.maximum.at(hi_y, inv, y)
    ym = 0.5 * (lo_y + hi_y)
    a = np.column_stack([lo_x, ym])
    b = np.column_stack([hi_x, ym])
    g = np.column_stack([np.zeros(m), 0.5 * (hi_y - lo_y)])
    return UnobservedFloor(a, b, g, np.full(m, h_c), (float(cx), float(cy)), float(ring))


# --------------------------------------------------------------------------------------------
# the robot's kinematic table


@dataclass(frozen=True)
class LinkChain:
    """The robot as capsules on a kinematic tree, for the compiled forward kinematics.

    Joints in pinocchio's order (parents first): ``qidx`` (N,) their index in the profile's q,
    ``parent`` (N,) parent joint (-1: the base), ``place_R`` (N, 3, 3) / ``place_p`` (N, 3) the
    joint placement in its parent's frame, ``axis`` (N, 3) unit axis in the joint frame,
    ``prismatic`` (N,). Capsules: ``cap_joint`` (K,) their joint (-1: fixed to the base),
    ``cap_a``, ``cap_b`` (K, 3) ends in that joint's frame [m], ``cap_r`` (K,) [m];
    ``support`` (K, n) joint i (profile order) moves capsule k; ``lever`` (K, n) the bound
    :math:`\\ell_{ik}` on ``|de/dq_i|`` over every configuration [m/rad] (1 for prismatic).
    """

    qidx: IntArray
    parent: IntArray
    place_R: FloatArray  # noqa: N815 (a rotation matrix: R, as everywhere here)
    place_p: FloatArray
    axis: FloatArray
    prismatic: BoolArray
    cap_joint: IntArray
    cap_a: FloatArray
    cap_b: FloatArray
    cap_r: FloatArray
    support: BoolArray
    lever: FloatArray
    names: tuple[str, ...] = field(default_factory=tuple)

    @property
    def n(self) -> int:
        return int(self.qidx.shape[0])

    @property
    def k(self) -> int:
        return int(self.cap_r.shape[0])


_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def _joint_axis(jm: Any, name: str) -> tuple[FloatArray, bool]:
    short = str(jm.shortname())
    for prefix, prismatic in (("JointModelR", False), ("JointModelP", True)):
        if short.startswith(prefix) and short[len(prefix) :] in _AXES:
            return np.array(_AXES[short[len(prefix) :]]), prismatic
    if short in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
        ax = np.asarray(jm.axis, dtype=np.float64).reshape(3)
        return ax / np.linalg.norm(ax), short.startswith("JointModelP")
    raise InputError(
        f"joint {name} is a {short}: adaptive-links supports revolute and prismatic joints",
        field="model.urdf",
        joint=name,
    )


def link_chain(body: RobotBody, q_max_abs: FloatArray | None = None) -> LinkChain:
    """The kinematic table of a :class:`RobotBody` (its reduced model and capsules).

    ``q_max_abs`` (n,) bounds |q| of prismatic joints [m] (their travel enters the chain
    lengths); revolute joints need nothing.
    """
    model = body.model
    names = body.joint_names
    n = len(names)
    nj = model.njoints - 1
    if nj != n:
        raise InputError(f"the collision model has {nj} joints, the profile {n}", field="joints")
    qidx = np.array([names.index(model.names[j]) for j in range(1, model.njoints)], dtype=np.int64)
    parent = np.array([model.parents[j] - 1 for j in range(1, model.njoints)], dtype=np.int64)
    place_R = np.array([model.jointPlacements[j].rotation for j in range(1, model.njoints)])
    place_p = np.array([model.jointPlacements[j].translation for j in range(1, model.njoints)])
    axes, prism = zip(
        *(_joint_axis(model.joints[j], model.names[j]) for j in range(1, model.njoints)),
        strict=True,
    )
    axis = np.array(axes, dtype=np.float64)
    prismatic = np.array(prism, dtype=np.bool_)
    # Capsules in their joint's frame (RobotBody's table: model joint ids, 0 = the base).
    cap_joint = np.asarray(body._parent, dtype=np.int64) - 1
    cap_a = np.array(body._a_local, dtype=np.float64)
    cap_b = np.array(body._b_local, dtype=np.float64)
    cap_r = np.array(body._radius, dtype=np.float64)
    K = len(cap_r)
    qabs = np.zeros(n) if q_max_abs is None else np.asarray(q_max_abs, dtype=np.float64)
    support = np.zeros((K, n), dtype=np.bool_)
    lever = np.zeros((K, n))
    for k in range(K):
        reach = float(max(np.linalg.norm(cap_a[k]), np.linalg.norm(cap_b[k])))
        j = int(cap_joint[k])
        # walk up the chain: the distance from joint j's origin to the link is at most reach
        while j >= 0:
            i = int(qidx[j])
            support[k, i] = True
            lever[k, i] = 1.0 if prismatic[j] else reach
            step = float(np.linalg.norm(place_p[j]))
            if prismatic[j]:
                step += float(qabs[i])
            reach += step
            j = int(parent[j])
    return LinkChain(
        qidx, parent, place_R, place_p, axis, prismatic, cap_joint, cap_a, cap_b, cap_r,
        support, lever, tuple(body.names),
    )  # fmt: skip


# --------------------------------------------------------------------------------------------
# braking excursions


def stop_excursion(qd: float, qdd: float, A: float, J: float) -> tuple[float, float, float, float]:
    """Joint stop from (qd, qdd): (duration [s], lowest and highest q - q0 on the way [rad],
    path length int |qd| dt [rad]), from :func:`svcctl.core.braking.capability.braking_rollout`'s phases
    (numpy reference of :func:`excursion_1`)."""
    roll = braking_rollout(qd, qdd, A, J)
    v, a = float(qd), min(max(float(qdd), -A), A)
    p, lo, hi, path = 0.0, 0.0, 0.0, 0.0
    for jerk, t in roll.phases:
        # times where the velocity v + a s + jerk s^2 / 2 crosses zero inside the phase
        cuts = [0.0]
        if jerk != 0.0:
            disc = a * a - 2.0 * jerk * v
            if disc >= 0.0:
                for sgn in (-1.0, 1.0):
                    s = (-a + sgn * math.sqrt(disc)) / jerk
                    if 0.0 < s < t:
                        cuts.append(s)
        elif a != 0.0:
            s = -v / a
            if 0.0 < s < t:
                cuts.append(s)
        cuts = [*sorted(cuts), t]
        for s0, s1 in itertools.pairwise(cuts):
            p0 = v * s0 + 0.5 * a * s0 * s0 + jerk * s0**3 / 6.0
            p1 = v * s1 + 0.5 * a * s1 * s1 + jerk * s1**3 / 6.0
            path += abs(p1 - p0)
            lo, hi = min(lo, p + p1), max(hi, p + p1)
        p += v * t + 0.5 * a * t * t + jerk * t**3 / 6.0
        v += a * t + 0.5 * jerk * t * t
        a += jerk * t
    return roll.duration_s, lo, hi, path


@_jit
def excursion_1(v: float, a: float, A: float, J: float) -> tuple[float, float, float, float]:
    """:func:`stop_excursion` compiled: (duration, lo, hi, path)."""
    a = min(max(a, -A), A)
    if v == 0.0 and a == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    sign = 1.0
    if v + a * abs(a) / (2.0 * J) < 0.0:
        sign, v, a = -1.0, -v, -a
    ap = math.sqrt(max(J * v + 0.5 * a * a, 0.0))
    cruise = ap > A
    p = 0.0
    lo = 0.0
    hi = 0.0
    path = 0.0
    dur = 0.0
    for ph in range(3):
        if cruise:
            if ph == 0:
                jk, t = -J, (a + A) / J
            elif ph == 1:
                jk, t = 0.0, max((v + 0.5 * a * a / J - A * A / J) / A, 0.0)
            else:
                jk, t = J, A / J
        elif ph == 0:
            jk, t = -J, (a + ap) / J
        elif ph == 1:
            jk, t = J, ap / J
        else:
            break
        if not t > 0.0:
            continue
        dur += t
        # zero crossings of the velocity inside the phase (at most two), then the phase end
        c1 = math.inf
        c2 = math.inf
        if jk != 0.0:
            disc = a * a - 2.0 * jk * v
            if disc >= 0.0:
                sq = math.sqrt(disc)
                s1 = (-a - sq) / jk
                s2 = (-a + sq) / jk
                if s1 > s2:
                    s1, s2 = s2, s1
                if 0.0 < s1 < t:
                    c1 = s1
                if 0.0 < s2 < t:
                    c2 = s2
        elif a != 0.0:
            s0 = -v / a
            if 0.0 < s0 < t:
                c1 = s0
        prev = 0.0
        for c in range(3):
            s = c1 if c == 0 else (c2 if c == 1 else t)
            if not math.isfinite(s):
                continue
            ps = v * s + 0.5 * a * s * s + jk * s * s * s / 6.0
            path += abs(ps - prev)
            prev = ps
            lo = min(lo, p + ps)
            hi = max(hi, p + ps)
        p += v * t + 0.5 * a * t * t + jk * t * t * t / 6.0
        v += a * t + 0.5 * jk * t * t
        a += jk * t
    if sign < 0.0:
        lo, hi = -hi, -lo
    return dur, lo, hi, path


def reach_excursion(
    v: float, a: float, A: float, J: float, vmax: float, dt: float
) -> tuple[float, float, float]:
    """Braking travel (module doc): (lo, hi, path) [rad] of q - q0 over the next period and
    the stop after it, from the two extreme next states the rate limiter can reach in one
    period, ``(v + a' dt, a')`` with ``a' = clip(a +- J dt, -A, A)`` and the speed clipped to
    ``vmax``; each stop is :func:`stop_excursion`'s continuous one, widened by one period at
    its speed (the discrete stop may last a period longer).

    Compiled: :func:`reach_excursion_1`.
    """
    lo = hi = path = 0.0
    for a_next in (min(A, a + J * dt), max(-A, a - J * dt)):
        v_next = min(max(v + a_next * dt, -vmax), vmax)
        a_next = (v_next - v) / dt
        move = 0.5 * (v + v_next) * dt
        _, stop_lo, stop_hi, stop_path = stop_excursion(v_next, a_next, A, J)
        slack = (abs(v_next) + A * dt) * dt
        lo = min(lo, move + stop_lo - slack, move)
        hi = max(hi, move + stop_hi + slack, move)
        path = max(path, abs(move) + stop_path + slack)
    return lo, hi, path


@_jit
def reach_excursion_1(
    v: float, a: float, A: float, J: float, vmax: float, dt: float, ignore_travel: bool
) -> tuple[float, float, float]:
    """:func:`reach_excursion` compiled: (lo, hi, path) [rad] of q - q0 over the next period
    and the stop after it, covering both extreme states the rate limiter can reach in one
    period (module doc). ``ignore_travel`` is the mutation tests' broken part."""
    if ignore_travel:  # sabotage for the mutation test: the links' braking travel ignored
        return 0.0, 0.0, 0.0
    lo = 0.0
    hi = 0.0
    path = 0.0
    for side in range(2):
        an = min(A, a + J * dt) if side == 0 else max(-A, a - J * dt)
        vn = min(max(v + an * dt, -vmax), vmax)
        an = (vn - v) / dt
        move = 0.5 * (v + vn) * dt
        _, elo, ehi, epath = excursion_1(vn, an, A, J)
        # the discrete stop can last a period longer: one more period at the stop's speed
        slack = (abs(vn) + A * dt) * dt
        lo = min(lo, move + elo - slack, move)
        hi = max(hi, move + ehi + slack, move)
        path = max(path, abs(move) + epath + slack)
    return lo, hi, path


# --------------------------------------------------------------------------------------------
# compiled forward kinematics and the envelope


def posed_links(
    body: RobotBody, q: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The robot posed at q (profile order): every joint frame's world rotation Rw (N, 3, 3)
    and origin pw (N, 3), in pinocchio's joint order (:class:`LinkChain`'s), and the capsule
    ends a, b (K, 3) [m], from pinocchio's forward kinematics and ``RobotBody.capsules``.

    Compiled: :func:`fk_kernel` (the frames) and :func:`capsule_ends_kernel` (the ends).
    """
    model, data = body.model, body.model.createData()
    names = body.joint_names
    qm = pin.neutral(model)
    for j in range(1, model.njoints):
        qm[model.joints[j].idx_q] = q[names.index(model.names[j])]
    pin.forwardKinematics(model, data, qm)
    Rw = np.array([data.oMi[j].rotation for j in range(1, model.njoints)]).reshape(-1, 3, 3)
    pw = np.array([data.oMi[j].translation for j in range(1, model.njoints)]).reshape(-1, 3)
    caps = body.capsules(q)
    return Rw, pw, np.asarray(caps.a, dtype=np.float64), np.asarray(caps.b, dtype=np.float64)


@_jit
def fk_kernel(
    q: FloatArray, qidx: IntArray, parent: IntArray, place_R: FloatArray, place_p: FloatArray,
    axis: FloatArray, prismatic: BoolArray, Rw: FloatArray, pw: FloatArray,
) -> None:  # fmt: skip
    """World rotation Rw (N, 3, 3) and origin pw (N, 3) of every joint frame at q (the
    frames of :func:`posed_links`, pinocchio's forward kinematics, compiled)."""
    for j in range(qidx.shape[0]):
        qj = q[qidx[j]]
        ux, uy, uz = axis[j, 0], axis[j, 1], axis[j, 2]
        M = np.empty((3, 3))
        m = np.zeros(3)
        if prismatic[j]:
            for r in range(3):
                for c in range(3):
                    M[r, c] = 1.0 if r == c else 0.0
            m[0], m[1], m[2] = ux * qj, uy * qj, uz * qj
        else:
            c_, s_ = math.cos(qj), math.sin(qj)
            C = 1.0 - c_
            M[0, 0] = c_ + ux * ux * C
            M[0, 1] = ux * uy * C - uz * s_
            M[0, 2] = ux * uz * C + uy * s_
            M[1, 0] = uy * ux * C + uz * s_
            M[1, 1] = c_ + uy * uy * C
            M[1, 2] = uy * uz * C - ux * s_
            M[2, 0] = uz * ux * C - uy * s_
            M[2, 1] = uz * uy * C + ux * s_
            M[2, 2] = c_ + uz * uz * C
        pj = parent[j]
        R0 = np.empty((3, 3))
        p0 = np.empty(3)
        if pj < 0:
            for r in range(3):
                p0[r] = place_p[j, r]
                for c in range(3):
                    R0[r, c] = place_R[j, r, c]
        else:
            for r in range(3):
                acc = pw[pj, r]
                for c in range(3):
                    acc += Rw[pj, r, c] * place_p[j, c]
                    s = 0.0
                    for k in range(3):
                        s += Rw[pj, r, k] * place_R[j, k, c]
                    R0[r, c] = s
                p0[r] = acc
        for r in range(3):
            acc = p0[r]
            for c in range(3):
                acc += R0[r, c] * m[c]
                s = 0.0
                for k in range(3):
                    s += R0[r, k] * M[k, c]
                Rw[j, r, c] = s
            pw[j, r] = acc


@_jit
def capsule_ends_kernel(
    Rw: FloatArray, pw: FloatArray, cap_joint: IntArray, cap_a: FloatArray, cap_b: FloatArray,
    a: FloatArray, b: FloatArray,
) -> None:  # fmt: skip
    """Capsule ends a, b (K, 3) in the base frame from the joint frames (the ends of
    :func:`posed_links`, i.e. ``RobotBody.capsules``, compiled)."""
    for k in range(cap_joint.shape[0]):
        j = cap_joint[k]
        for r in range(3):
            if j < 0:
                a[k, r] = cap_a[k, r]
                b[k, r] = cap_b[k, r]
            else:
                sa = pw[j, r]
                sb = pw[j, r]
                for c in range(3):
                    sa += Rw[j, r, c] * cap_a[k, c]
                    sb += Rw[j, r, c] * cap_b[k, c]
                a[k, r] = sa
                b[k, r] = sb


@_jit
def _piece_support(nx: float, ny: float, pa: FloatArray, pb: FloatArray, S: FloatArray,
                   r: FloatArray, pg: FloatArray, p: int) -> float:  # fmt: skip
    """h_p(n) = max(n.a, n.b) + |n.g| + sqrt(n^T S n) + r of person piece p."""
    da = nx * pa[p, 0] + ny * pa[p, 1]
    db = nx * pb[p, 0] + ny * pb[p, 1]
    q = nx * nx * S[p, 0, 0] + 2.0 * nx * ny * S[p, 0, 1] + ny * ny * S[p, 1, 1]
    return float(max(da, db) + abs(nx * pg[p, 0] + ny * pg[p, 1]) + math.sqrt(max(q, 0.0)) + r[p])


@_jit
def _link_support(nx: float, ny: float, k: int, ends: FloatArray, gen: FloatArray,
                  lo: FloatArray, hi: FloatArray, sup: BoolArray) -> float:  # fmt: skip
    """min over link k's end zonotopes of n . x (module doc: m_k before r_k + R_k)."""
    best = math.inf
    n = lo.shape[0]
    for e in range(2):
        v = nx * ends[k, e, 0] + ny * ends[k, e, 1]
        for i in range(n):
            if sup[k, i]:
                g = nx * gen[k, e, i, 0] + ny * gen[k, e, i, 1]
                v += min(lo[i] * g, hi[i] * g)
        best = min(best, v)
    return best


@_jit
def _link_generators(
    k: int, a: FloatArray, b: FloatArray, Rw: FloatArray, pw: FloatArray, axis: FloatArray,
    prismatic: BoolArray, qidx: IntArray, support: BoolArray, gen: FloatArray,
) -> None:  # fmt: skip
    """The floor part of g_i(e) at both ends e of link k into ``gen[k]`` (module doc)."""
    for e in range(2):
        P = a if e == 0 else b
        for j in range(qidx.shape[0]):
            i = qidx[j]
            if not support[k, i]:
                continue
            wx = Rw[j, 0, 0] * axis[j, 0] + Rw[j, 0, 1] * axis[j, 1] + Rw[j, 0, 2] * axis[j, 2]
            wy = Rw[j, 1, 0] * axis[j, 0] + Rw[j, 1, 1] * axis[j, 1] + Rw[j, 1, 2] * axis[j, 2]
            wz = Rw[j, 2, 0] * axis[j, 0] + Rw[j, 2, 1] * axis[j, 1] + Rw[j, 2, 2] * axis[j, 2]
            if prismatic[j]:
                gen[k, e, i, 0], gen[k, e, i, 1] = wx, wy
            else:
                rx, ry, rz = P[k, 0] - pw[j, 0], P[k, 1] - pw[j, 1], P[k, 2] - pw[j, 2]
                gen[k, e, i, 0] = wy * rz - wz * ry
                gen[k, e, i, 1] = wz * rx - wx * rz


@_jit
def envelope_kernel(
    q: FloatArray, qd: FloatArray, qdd: FloatArray, A: FloatArray, Jk: FloatArray,
    qd_max: FloatArray, dt: float, ignore_travel: bool,
    qidx: IntArray, parent: IntArray, place_R: FloatArray, place_p: FloatArray,
    axis: FloatArray, prismatic: BoolArray, cap_joint: IntArray, cap_a: FloatArray,
    cap_b: FloatArray, cap_r: FloatArray, support: BoolArray, lever: FloatArray,
    pa: FloatArray, pb: FloatArray, pS: FloatArray, pr: FloatArray, pg: FloatArray,
    ring_cx: float, ring_cy: float, ring_r: float, enough_m: float, dirs: FloatArray, Rw: FloatArray, pw: FloatArray, a: FloatArray, b: FloatArray,
    gen: FloatArray, msup: FloatArray, clearance: FloatArray,
) -> None:  # fmt: skip
    """Floor clearance (K,) [m] of every link's stopping envelope from the person pieces,
    before Z_d and the aging (module doc), from the pieces ``pa``, ``pb``, ``pS``, ``pr``,
    ``pg`` (:class:`PersonRegions`) and the ring (a person anywhere outside the disc
    ``ring_cx``, ``ring_cy``, ``ring_r``; the link's bounding disc must be inside it).
    ``dirs`` (D, 2): the fixed unit directions; ``Rw``, ``pw``, ``a``, ``b``, ``gen``
    (K, 2, n, 2), ``msup`` (K, D): scratch. A piece whose bounding-disc distance to the link's
    is at least ``enough_m`` [m] gives that lower bound without the direction search (it cannot
    limit any joint). Readable reference: :func:`envelope_clearance_reference`."""
    nj = qidx.shape[0]
    n = q.shape[0]
    K = cap_r.shape[0]
    D = dirs.shape[0]
    n_p = pr.shape[0]
    fk_kernel(q, qidx, parent, place_R, place_p, axis, prismatic, Rw, pw)
    capsule_ends_kernel(Rw, pw, cap_joint, cap_a, cap_b, a, b)
    lo = np.empty(n)
    hi = np.empty(n)
    x = np.empty(n)
    path = np.empty(n)
    for i in range(n):
        lo[i], hi[i], path[i] = reach_excursion_1(
            qd[i], qdd[i], A[i], Jk[i], qd_max[i], dt, ignore_travel
        )
        x[i] = max(-lo[i], hi[i])
    ends = np.empty((K, 2, 2))
    for k in range(K):
        ends[k, 0, 0], ends[k, 0, 1] = a[k, 0], a[k, 1]
        ends[k, 1, 0], ends[k, 1, 1] = b[k, 0], b[k, 1]
        # second-order remainder R_k (module doc); model order: on one support chain, a lower
        # index is an ancestor
        Rk = 0.0
        sweep = 0.0
        for j in range(nj):
            ij = qidx[j]
            if not support[k, ij]:
                continue
            sweep += x[ij] * lever[k, ij]
            acc = 0.0
            for m in range(nj):
                im = qidx[m]
                if support[k, im]:
                    L = lever[k, ij] if m <= j else lever[k, im]
                    acc += L * x[im]
            Rk += path[ij] * acc
        grow = cap_r[k] + Rk
        # cheap bounds: bounding discs of the envelope and of each piece; the ring
        mx, my = 0.5 * (a[k, 0] + b[k, 0]), 0.5 * (a[k, 1] + b[k, 1])
        rho = 0.5 * math.hypot(a[k, 0] - b[k, 0], a[k, 1] - b[k, 1]) + sweep + grow
        lb_k = ring_r - math.hypot(mx - ring_cx, my - ring_cy) - rho
        searched = False
        for p in range(n_p):
            cx, cy = 0.5 * (pa[p, 0] + pb[p, 0]), 0.5 * (pa[p, 1] + pb[p, 1])
            tr = pS[p, 0, 0] + pS[p, 1, 1]
            det = pS[p, 0, 0] * pS[p, 1, 1] - pS[p, 0, 1] * pS[p, 1, 0]
            lam = 0.5 * tr + math.sqrt(max(0.25 * tr * tr - det, 0.0))
            sig = 0.5 * math.hypot(pa[p, 0] - pb[p, 0], pa[p, 1] - pb[p, 1]) + math.sqrt(lam)
            sig += math.hypot(pg[p, 0], pg[p, 1])
            lb_p = math.hypot(mx - cx, my - cy) - rho - sig - pr[p]
            if lb_p >= enough_m or lb_p >= lb_k:
                lb_k = min(lb_k, lb_p)
                continue
            if not searched:
                searched = True
                _link_generators(k, a, b, Rw, pw, axis, prismatic, qidx, support, gen)
                for d in range(D):
                    msup[k, d] = _link_support(
                        dirs[d, 0], dirs[d, 1], k, ends, gen, lo, hi, support
                    )
            # separating axis: the fixed directions, then refined around the best one
            best = -math.inf
            th_best = 0.0
            for d in range(D):
                f = msup[k, d] - _piece_support(dirs[d, 0], dirs[d, 1], pa, pb, pS, pr, pg, p)
                if f > best:
                    best, th_best = f, 2.0 * math.pi * d / D
            step = math.pi / D
            for _ in range(N_REFINE):
                for sgn in (-1.0, 1.0):
                    th = th_best + sgn * step
                    nx, ny = math.cos(th), math.sin(th)
                    f = _link_support(nx, ny, k, ends, gen, lo, hi, support)
                    f -= _piece_support(nx, ny, pa, pb, pS, pr, pg, p)
                    if f > best:
                        best, th_best = f, th
                step *= 0.5
            lb_k = min(lb_k, max(best - grow, lb_p))
        clearance[k] = lb_k


def joint_times(
    clearance: FloatArray, support: BoolArray, v_h: float, dt: float
) -> tuple[FloatArray, float]:
    """Each joint's time budget (module doc, Eq. 4's role), T_j = min over the links k it
    moves of max(c_k / v_h - 2 dt, 0) [s] (inf: it moves none), and min_k c_k [m] (inf: no
    link), from the link clearances ``clearance`` (K,) [m] and ``support`` (K, n).

    Compiled: :func:`joint_times_kernel`.
    """
    per_link = np.maximum(clearance / v_h - 2.0 * dt, 0.0)[:, None]
    T: FloatArray = np.min(np.where(support, per_link, np.inf), axis=0, initial=np.inf)
    return T, float(np.min(clearance, initial=np.inf))


@_jit
def joint_times_kernel(
    clearance: FloatArray, support: BoolArray, v_h: float, dt: float, T: FloatArray
) -> float:
    """T_j = min over the links joint j moves of c_k / v_h - 2 dt, floored at 0 (inf when it
    moves none). Returns min_k c_k [m]. :func:`joint_times` compiled."""
    n = T.shape[0]
    c_min = math.inf
    for i in range(n):
        T[i] = math.inf
    for k in range(clearance.shape[0]):
        c = clearance[k]
        c_min = min(c_min, c)
        for i in range(n):
            if support[k, i]:
                T[i] = min(T[i], max(c / v_h - 2.0 * dt, 0.0))
    return c_min


@dataclass(frozen=True)
class LinksControlPeriod:
    """One ``adaptive-links`` period of :func:`links_control_period` (n,) arrays in [rad/s].

    ``lower``/``upper``: the command box (a pinned joint's box is left as computed: the
    caller replaces it by the braking command); ``safe_lower``/``safe_upper``: where the
    budget limits (+-inf elsewhere); ``qd_brake``: the band driving the time scaling; ``u``:
    Eq. 10's unconstrained optimum at the time scaling ``s``.
    """

    s: float
    inside: bool
    binds: bool
    any_pinned: bool
    time_left_s: float
    feasible: bool
    lower: FloatArray
    upper: FloatArray
    safe_lower: FloatArray
    safe_upper: FloatArray
    pinned: BoolArray
    qd_brake: FloatArray
    u: FloatArray


def links_control_period(
    R: FloatArray, p: FloatArray, R_t: FloatArray, p_t: FloatArray, v_traj: FloatArray,
    J: FloatArray, q: FloatArray, qd: FloatArray, qdd: FloatArray, T: FloatArray,
    lim: JointArrays, k_p: FloatArray, k_p_reg: float, w_reg: float, dt: float,
    margin: float, s_prev: float, s_rise: float,
) -> LinksControlPeriod:  # fmt: skip
    """One controller period of ``adaptive-links`` in numpy: as
    :func:`svcctl.core.control.controller.control_period` (Eq. 7, Eq. 9, Eq. 10 unconstrained,
    the time scaling), but each joint has its own budget ``T`` (n,) [s] (:func:`joint_times`):
    the discrete stop from the next state must end within ``floor(T_j / dt)`` periods
    (:func:`svcctl.core.braking.discrete.next_accel_interval`), the band is
    ``clip((T_j - a_j / j_j) a_j, 0, qd_max_j)``, and the position limits are the
    braking lines of :func:`svcctl.core.braking.safe_bounds.command_bounds`.

    Compiled: :func:`links_control_kernel`.
    """
    A, Jk, V = lim.qdd_max, lim.qddd_max, lim.qd_max
    n = lim.n
    e = pose_error(Pose(R_t, p_t), Pose(R, p))  # Eq. 7's x_traj - x
    v_fb = desired_twist(k_p, e, 0.0, v_traj)  # its feedback part
    qd_reg = regularisation_velocity(k_p_reg, lim.q_min, lim.q_max, q)  # Eq. 9
    budgeted = np.isfinite(T)
    qd_brake = np.where(budgeted, np.clip((T - A / Jk) * A, 0.0, V), V)
    time_left = float(np.max(T)) if n else -math.inf
    # the box: one period of the rate limiter, the speed limit and each joint's budget
    a_lo_reach, a_hi_reach = np.maximum(-A, qdd - Jk * dt), np.minimum(A, qdd + Jk * dt)
    lo = np.maximum(-V, qd + a_lo_reach * dt)
    hi = np.minimum(V, qd + a_hi_reach * dt)
    safe_lo, safe_hi = np.full(n, -np.inf), np.full(n, np.inf)
    pinned = np.zeros(n, dtype=np.bool_)
    for i in np.flatnonzero(budgeted):
        periods = max(math.floor(T[i] / dt + 1e-9), 0)
        a_lo, a_hi, ok = next_accel_interval(
            float(qd[i]), float(qdd[i]), periods, float(A[i]), float(Jk[i]), dt
        )
        if ok:
            lo[i] = max(lo[i], qd[i] + a_lo * dt)
            hi[i] = min(hi[i], qd[i] + a_hi * dt)
            if hi[i] < lo[i] <= hi[i] + 1e-12:
                hi[i] = lo[i]  # a box tight within round-off (riding a bound exactly)
        pinned[i] = not ok or lo[i] > hi[i]
        if pinned[i] or (ok and a_hi < a_hi_reach[i] - 1e-12):
            safe_hi[i] = hi[i]
        if pinned[i] or (ok and a_lo > a_lo_reach[i] + 1e-12):
            safe_lo[i] = lo[i]
    tau = A / Jk + dt
    room_hi = np.maximum(lim.q_max - margin - q, 0.0)
    room_lo = np.maximum(q - lim.q_min - margin, 0.0)
    hi = np.minimum(hi, -A * tau + np.sqrt((A * tau) ** 2 + 2.0 * A * room_hi))
    lo = np.maximum(lo, A * tau - np.sqrt((A * tau) ** 2 + 2.0 * A * room_lo))
    feasible = bool(np.all(lo <= hi + 1e-12))
    # Eq. 10 without the box, split into feedback and feed-forward; the time scaling
    H = 2.0 * (J.T @ J + w_reg * np.eye(n))
    u_fb = np.linalg.solve(H, 2.0 * (J.T @ v_fb + w_reg * qd_reg))
    u_ff = np.linalg.solve(H, 2.0 * (J.T @ v_traj))
    need = np.abs(u_ff)
    shares = qd_brake[need > 1e-12] / need[need > 1e-12]
    s_band = float(shares.min()) if shares.size else math.inf
    s = max(min(1.0, s_band, s_prev + s_rise), 0.0)
    u = u_fb + s * u_ff
    inside = feasible and bool(np.all((lo <= u) & (u <= hi)))
    binds = s < 1.0 or bool(np.any((u > safe_hi) | (u < safe_lo)))
    return LinksControlPeriod(
        s, inside, binds, bool(pinned.any()), time_left, feasible, lo, hi, safe_lo, safe_hi,
        pinned, qd_brake, u,
    )  # fmt: skip


@_jit
def links_control_kernel(
    R: FloatArray, p: FloatArray, R_t: FloatArray, p_t: FloatArray, v_traj: FloatArray,
    J: FloatArray, q: FloatArray, qd: FloatArray, qdd: FloatArray, T: FloatArray,
    q_min: FloatArray, q_max: FloatArray, qd_max: FloatArray, A: FloatArray, Jk: FloatArray,
    k_p: FloatArray, k_p_reg: float, w_reg: float, dt: float, margin: float,
    s_prev: float, s_rise: float,
    e: FloatArray, v_fb: FloatArray, qd_reg: FloatArray, qd_brake: FloatArray,
    lo: FloatArray, hi: FloatArray, safe_lo: FloatArray, safe_hi: FloatArray,
    pinned: BoolArray, H: FloatArray, g: FloatArray, u: FloatArray,
) -> tuple[float, bool, bool, bool, float, bool]:  # fmt: skip
    """:func:`svcctl.core.control.controller.control_kernel` with a time budget T_j per joint (the stop from
    the next state must end by T_j) instead of Eq. 4-5's one t'_stop. The band that drives the
    time scaling is ``clip((T_j - a_j / j_j) a_j, 0, qd_max_j)``. Same returns.
    :func:`links_control_period` is the readable reference."""
    n = q.shape[0]
    pose_error_kernel(R, p, R_t, p_t, e)
    for r in range(6):
        v_fb[r] = k_p[r] * e[r]
    t_left = -math.inf
    for i in range(n):
        qd_reg[i] = k_p_reg * (0.5 * (q_max[i] + q_min[i]) - q[i])
        Ti = T[i]
        reach_lo = qd[i] + max(-A[i], qdd[i] - Jk[i] * dt) * dt
        reach_hi = qd[i] + min(A[i], qdd[i] + Jk[i] * dt) * dt
        low = max(-qd_max[i], reach_lo)
        high = min(qd_max[i], reach_hi)
        pinned[i] = False
        safe_lo[i] = -math.inf
        safe_hi[i] = math.inf
        if math.isfinite(Ti):
            qd_brake[i] = min(max((Ti - A[i] / Jk[i]) * A[i], 0.0), qd_max[i])
            t_left = max(t_left, Ti)
            # the discrete stop from the next state ends within floor(T_j / dt) periods
            a_lo, a_hi, ok = accel_interval_1(
                qd[i], qdd[i], max(math.floor(Ti / dt + 1e-9), 0), A[i], Jk[i], dt
            )
            lim_lo = ok and a_lo > max(-A[i], qdd[i] - Jk[i] * dt) + 1e-12
            lim_hi = ok and a_hi < min(A[i], qdd[i] + Jk[i] * dt) - 1e-12
            if ok:
                low = max(low, qd[i] + a_lo * dt)
                high = min(high, qd[i] + a_hi * dt)
            if ok and high < low <= high + 1e-12:
                high = low  # a box tight within round-off (riding a bound exactly), as Eq. 5's
            if not ok or low > high:
                pinned[i] = True
            if lim_hi or pinned[i]:
                safe_hi[i] = high
            if lim_lo or pinned[i]:
                safe_lo[i] = low
        else:
            qd_brake[i] = qd_max[i]
            t_left = math.inf
        tau = A[i] / Jk[i] + dt
        room_hi = max(q_max[i] - margin - q[i], 0.0)
        room_lo = max(q[i] - q_min[i] - margin, 0.0)
        high = min(high, -A[i] * tau + math.sqrt((A[i] * tau) ** 2 + 2.0 * A[i] * room_hi))
        low = max(low, A[i] * tau - math.sqrt((A[i] * tau) ** 2 + 2.0 * A[i] * room_lo))
        lo[i] = low
        hi[i] = high
    any_pinned = False
    feasible = True
    for i in range(n):
        if pinned[i]:
            any_pinned = True
        if not lo[i] <= hi[i] + 1e-12:
            feasible = False
    s, inside, binds = qp_kernel(
        J, v_fb, v_traj, qd_reg, w_reg, qd_brake, math.nan, s_prev, s_rise,
        lo, hi, safe_lo, safe_hi, H, g, u,
    )  # fmt: skip
    return s, inside and feasible, binds, any_pinned, t_left, feasible


# --------------------------------------------------------------------------------------------
# the controller's side


class LinkBounds:
    r"""Per-joint time budgets T_j of ``adaptive-links`` from the person and the robot's state.

    :meth:`update` fills :attr:`T` (n,) [s] and :attr:`clearance` (K,) [m] and returns the
    smallest link clearance [m] (what the report logs as the separation).

    **Several measurements** (issue 14's tightest bound, per link). Every valid measurement's
    pieces, grown by its margin and by :math:`v_h` since its capture, contain everyone, so the
    clearance of link k may be the largest over the measurements,
    :math:`c_k = \max_m c_{k,m}` (the distance to an intersection is at least the distance to
    each set): a noisy frame, or a shadow that suddenly covers the floor next to the robot, then
    no longer makes the budgets drop faster than the person can walk (which left the rate
    limiter no admissible command: a fallback). Besides the latest measurement one older
    anchor is kept, the one that adds the most (the largest smallest-link clearance); one
    dominated on every link is dropped. Only a *seen* person can contradict an anchor: when a
    person piece of a new frame is closer to a link's envelope, by more than twice the sensor's
    error bound Z_d, than the anchor's aged clearance (the person moved faster than
    :math:`v_h`, or the error exceeded Z_d), the anchor is dropped (fail closed) and counted in
    :attr:`contradictions`. Unobserved floor bounds the truth from below only (whoever can be in
    newly hidden floor was in view, or in floor hidden then, at the anchor's capture), so it
    never contradicts. No data, or an unknown time, still means zero clearance.
    """

    def __init__(
        self, body: RobotBody, limits: JointArrays, v_h_m_s: float, dt_s: float,
        ignore_travel: bool = False,
    ) -> None:  # fmt: skip
        self.chain = link_chain(body, np.maximum(np.abs(limits.q_min), np.abs(limits.q_max)))
        self.lim = limits
        self.v_h = v_h_m_s
        self.dt = dt_s
        self.ignore_travel = ignore_travel
        self.T = np.zeros(limits.n)
        ch = self.chain
        self.clearance = np.zeros(ch.k)
        th = 2.0 * np.pi * np.arange(N_DIRECTIONS) / N_DIRECTIONS
        self._dirs = np.ascontiguousarray(np.stack([np.cos(th), np.sin(th)], axis=1))
        nj = ch.n
        self._scratch = (
            np.empty((nj, 3, 3)), np.empty((nj, 3)), np.empty((ch.k, 3)), np.empty((ch.k, 3)),
            np.zeros((ch.k, 2, limits.n, 2)), np.empty((ch.k, N_DIRECTIONS)),
        )  # fmt: skip
        # a link this clear (beyond Z_d and aging) cannot limit any joint: its stop from full
        # speed, plus the margins, takes less than the person needs to get there
        t_full = max(
            excursion_1(float(limits.qd_max[i]), float(limits.qdd_max[i]),
                        float(limits.qdd_max[i]), float(limits.qddd_max[i]))[0]
            for i in range(limits.n)
        )  # fmt: skip
        self.enough_m = v_h_m_s * (t_full + 4.0 * dt_s)
        #: the latest measurement and the older one kept beside it (class doc)
        self.latest: PersonRegions | None = None
        self.anchor: PersonRegions | None = None
        #: anchors dropped because a seen person contradicted them
        self.contradictions = 0
        self._other = np.zeros(ch.k)

    def aged_clearance(
        self, q: FloatArray, qd: FloatArray, qdd: FloatArray, person: PersonRegions,
        t_s: float, out: FloatArray,
    ) -> FloatArray:  # fmt: skip
        r"""Link clearances (K,) [m] from one measurement alone, less its margin and
        :math:`v_h (t + \Delta t - t_m)`, into ``out``."""
        ch, lim = self.chain, self.lim
        aging = person.z_d_m + self.v_h * (t_s + self.dt - person.captured_s)
        if not person.anywhere_near:
            out[:] = person.clear_m
        else:
            (rcx, rcy), rr = person.ring_center_xy, person.ring_radius_m
            envelope_kernel(
                q, qd, qdd, lim.qdd_max, lim.qddd_max, lim.qd_max, self.dt, self.ignore_travel,
                ch.qidx, ch.parent, ch.place_R, ch.place_p, ch.axis, ch.prismatic,
                ch.cap_joint, ch.cap_a, ch.cap_b, ch.cap_r, ch.support, ch.lever,
                person.a, person.b, person.S, person.r, person.g, rcx, rcy, rr,
                self.enough_m + aging, self._dirs, *self._scratch, out,
            )  # fmt: skip
            np.minimum(out, person.clear_m, out=out)
        out -= aging
        return out

    def _arrived(
        self, q: FloatArray, qd: FloatArray, qdd: FloatArray, new: PersonRegions, t_s: float
    ) -> None:
        """A new measurement (its clearances are in :attr:`clearance`): pick the anchor."""
        older = [m for m in (self.anchor, self.latest) if m is not None]
        self.latest, self.anchor = new, None
        older = [m for m in older if m.captured_s < new.captured_s]
        if not older:
            return
        seen = new.people_only()
        c_seen = None
        if len(seen):
            c_seen = self.aged_clearance(q, qd, qdd, seen, t_s, np.empty(self.chain.k))
        tol = 2.0 * new.error_bound_m + self.v_h * 1e-9
        best, best_gain = None, -math.inf
        for m in older:
            c_m = self.aged_clearance(q, qd, qdd, m, t_s, self._other)
            # (a link clearer than enough_m limits no joint on either reading)
            if c_seen is not None and bool(np.any((c_seen + tol < c_m) & (c_seen < self.enough_m))):
                self.contradictions += 1  # a seen person where m said nobody could be
                continue
            if not bool(np.any(c_m > self.clearance)):
                continue  # the new measurement is at least as tight on every link
            gain = float(np.min(np.maximum(c_m, self.clearance)))
            if gain > best_gain:
                best, best_gain = m, gain
        self.anchor = best

    def update(
        self, q: FloatArray, qd: FloatArray, qdd: FloatArray, person: PersonRegions | None,
        t_s: float,
    ) -> float:  # fmt: skip
        """The budgets for the command computed at ``t_s`` (reached at ``t_s + dt``)."""
        if person is None or not math.isfinite(t_s):  # no data yet: fail closed
            self.clearance[:] = 0.0
            self.latest = self.anchor = None
        else:
            self.aged_clearance(q, qd, qdd, person, t_s, self.clearance)
            if person is not self.latest:
                self._arrived(q, qd, qdd, person, t_s)
            if self.anchor is not None:
                c_a = self.aged_clearance(q, qd, qdd, self.anchor, t_s, self._other)
                np.maximum(self.clearance, c_a, out=self.clearance)
        return float(
            joint_times_kernel(self.clearance, self.chain.support, self.v_h, self.dt, self.T)
        )


# --------------------------------------------------------------------------------------------
# readable reference (pinocchio), for the tests


def envelope_clearance_reference(
    body: RobotBody, limits: JointArrays, q: FloatArray, qd: FloatArray, qdd: FloatArray,
    person: PersonRegions, dt: float, directions: int = 720, ignore_travel: bool = False,
) -> FloatArray:  # fmt: skip
    """:func:`envelope_kernel` in numpy with pinocchio's kinematics: clearance (K,) [m]
    before Z_d and aging: per piece the separating-axis maximum over ``directions`` uniform
    directions (0: the kernel's own search, 24 directions refined around the best), or the
    bounding discs' distance when larger; the ring's bound beside them."""
    chain = link_chain(body, np.maximum(np.abs(limits.q_min), np.abs(limits.q_max)))
    Rw, pw, cap_a, cap_b = posed_links(body, q)
    n, K = len(q), chain.k
    lo, hi, path = np.zeros(n), np.zeros(n), np.zeros(n)
    A, Jm, V = limits.qdd_max, limits.qddd_max, limits.qd_max
    if not ignore_travel:
        for i in range(n):
            lo[i], hi[i], path[i] = reach_excursion(
                float(qd[i]), float(qdd[i]), float(A[i]), float(Jm[i]), float(V[i]), dt
            )
    x = np.maximum(-lo, hi)
    order = np.argsort(chain.qidx)  # profile index -> position in the model's order
    anc = order[None, :] <= order[:, None]  # anc[j, m]: m is j or one of its ancestors
    out = np.empty(K)
    for k in range(K):
        sup = chain.support[k]
        L = np.where(anc, chain.lever[k][:, None], chain.lever[k][None, :])
        Rk = float(np.sum(np.where(sup, path, 0.0) * (L @ np.where(sup, x, 0.0))))
        gens = []
        for P in (cap_a[k], cap_b[k]):
            g_e = []
            for j in range(chain.n):
                i = int(chain.qidx[j])
                if sup[i]:
                    w = Rw[j] @ chain.axis[j]
                    g = w if chain.prismatic[j] else np.cross(w, P - pw[j])
                    g_e.append((i, g[:2]))
            gens.append((P[:2], g_e))

        def m_k(N: FloatArray, gens: list[Any] = gens) -> FloatArray:
            val = np.full(N.shape[0], np.inf)
            for P2, g_e in gens:
                v = N @ P2
                for i, g in g_e:
                    ng = N @ g
                    v = v + np.minimum(lo[i] * ng, hi[i] * ng)
                val = np.minimum(val, v)
            return val

        def h_p(N: FloatArray, p: int) -> FloatArray:
            quad = np.einsum("di,ij,dj->d", N, person.S[p], N)
            out_: FloatArray = (
                np.maximum(N @ person.a[p], N @ person.b[p])
                + np.abs(N @ person.g[p])
                + np.sqrt(np.maximum(quad, 0.0))
                + person.r[p]
            )
            return out_

        def unit(th: FloatArray) -> FloatArray:
            return np.stack([np.cos(th), np.sin(th)], axis=1)

        # bounding discs: the envelope's (centre m, radius rho) and each piece's (sig)
        m = 0.5 * (cap_a[k, :2] + cap_b[k, :2])
        grow = chain.cap_r[k] + Rk
        rho = 0.5 * np.linalg.norm(cap_a[k, :2] - cap_b[k, :2]) + x @ np.where(
            sup, chain.lever[k], 0.0
        ) + grow  # fmt: skip
        ring = person.ring_radius_m - np.linalg.norm(m - np.asarray(person.ring_center_xy)) - rho
        best = float(ring)
        for p in range(len(person)):
            sig = (
                0.5 * np.linalg.norm(person.a[p] - person.b[p])
                + np.sqrt(np.linalg.eigvalsh(person.S[p]).max())
                + np.linalg.norm(person.g[p])
                + person.r[p]
            )
            disc = float(np.linalg.norm(m - 0.5 * (person.a[p] + person.b[p])) - rho - sig)
            if directions > 0:
                th = 2.0 * np.pi * np.arange(directions) / directions
                val = float(np.max(m_k(unit(th)) - h_p(unit(th), p)))
            else:  # the kernel's search: N_DIRECTIONS fixed ones, refined around the best
                th = 2.0 * np.pi * np.arange(N_DIRECTIONS) / N_DIRECTIONS
                f = m_k(unit(th)) - h_p(unit(th), p)
                val, th_best, step = (
                    float(f.max()),
                    float(th[int(np.argmax(f))]),
                    np.pi / N_DIRECTIONS,
                )
                for _ in range(N_REFINE):
                    for sgn in (-1.0, 1.0):
                        t = np.array([th_best + sgn * step])
                        fv = float((m_k(unit(t)) - h_p(unit(t), p))[0])
                        if fv > val:
                            val, th_best = fv, float(t[0])
                    step *= 0.5
            best = min(best, max(val - grow, disc))
        out[k] = best
    return out


_ = stop_duration_1  # the closed form the excursion's duration agrees with (tests)
