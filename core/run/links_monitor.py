r"""The monitor's criterion for ``adaptive-links``: the links' swept volume against the true body.

It does not trust the controller's envelope (:mod:`svcctl.core.control.links`: linearised zonotopes,
a separating-axis search, continuous stops with a period's slack). At every period, from the
robot's *actual* state :math:`(q, \dot q, \ddot q)`:

1. every joint's explicit braking roll-out, period by period through the rate limiter's own
   arithmetic (:func:`svcctl.core.braking.discrete.braking_accel_1`, the step of the controller's braking
   fallback, as the circle criterion rolls it out; positions
   :math:`q' = q + (\dot q + \dot q')\,h/2` as :class:`svcctl.core.robot.kinematic.KinematicRobot`
   integrates them), lasting :math:`D_j` (the larger of that roll-out's periods and the exact
   count :func:`svcctl.core.braking.discrete.stop_periods_1`, times :math:`h`); link k is at rest after
   :math:`D_k = \max_{j \in \mathcal{C}(k)} D_j`;
2. the links along it: forward kinematics at every period :math:`\tau_s = s\,h` of the
   roll-out (:math:`h` = the control period) and the exact floor distance :math:`d_k(\tau_s)`
   from each posed capsule to the person's *true* body at that period (its capsules' floor
   projections: segment-to-segment distance less both radii, the same column model as the
   paper's floor projection);
3. the person moving at :math:`v_h` from there. Within a period the acceleration is constant,
   so a point of link k moves at most
   :math:`\mu_s = h \sum_j \max(|\dot q_j(\tau_s)|, |\dot q_j(\tau_{s+1})|)\,\ell_{jk}`
   (:math:`\ell_{jk}`: :class:`svcctl.core.control.links.LinkChain`'s lever bound) from its pose at
   :math:`\tau_s`, and the period is a **violation** when for some link k and period with
   :math:`\tau_s < D_k`

   .. math:: d_k(\tau_s) - \mu_s < v_h \min(\tau_s + h, D_k),

   i.e. the person could touch a link before it is at rest.

Links that cannot be reached are skipped first, rigorously: if
:math:`d_k(0) - \sum_j s_j \ell_{jk} \ge v_h D_k` (:math:`s_j`: the roll-out's path length,
:math:`\sum_s h (|\dot q_s| + |\dot q_{s+1}|)/2`) no point of the link gets within reach
before it stops. A robot at rest is never a violation (the paper's criterion: stopped before
the person arrives).

:func:`judge_period_reference` is the readable version of one period (pinocchio's forward
kinematics, the braking module's Python roll-out); :func:`links_monitor_kernel` the compiled
one :func:`check_links_run` runs over a whole run; the tests compare them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numba
import numpy as np
from numpy.typing import NDArray

from ..braking.discrete import (
    ACCEL_TOLERANCE,
    REST_TOLERANCE,
    at_rest,
    braking_accel_1,
    discrete_braking_accel,
    discrete_stop_periods,
    stop_periods_1,
)
from ..control.links import LinkChain, capsule_ends_kernel, fk_kernel, link_chain, posed_links
from ..robot.body import RobotBody
from ..robot.profile import JointArrays
from ..sensing.human import CylinderHuman, UrdfHuman
from .monitor import TIME_TOLERANCE_S, MonitorResult

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@numba.njit(cache=True)
def _point_segment_2d(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    dx, dy = bx - ax, by - ay
    L2 = dx * dx + dy * dy
    t = 0.0
    if L2 > 0.0:
        t = min(max(((px - ax) * dx + (py - ay) * dy) / L2, 0.0), 1.0)
    return math.hypot(px - ax - t * dx, py - ay - t * dy)


@numba.njit(cache=True)
def segment_distance_2d(
    ax: float, ay: float, bx: float, by: float, cx: float, cy: float, ex: float, ey: float
) -> float:
    """Exact distance between the floor segments [a, b] and [c, e] [m] (0 when they cross):
    :func:`segment_distance` compiled."""
    d1x, d1y = bx - ax, by - ay
    d2x, d2y = ex - cx, ey - cy
    den = d1x * d2y - d1y * d2x
    if den != 0.0:
        t = ((cx - ax) * d2y - (cy - ay) * d2x) / den
        u = ((cx - ax) * d1y - (cy - ay) * d1x) / den
        if 0.0 <= t <= 1.0 and 0.0 <= u <= 1.0:
            return 0.0
    return min(
        _point_segment_2d(ax, ay, cx, cy, ex, ey),
        _point_segment_2d(bx, by, cx, cy, ex, ey),
        _point_segment_2d(cx, cy, ax, ay, bx, by),
        _point_segment_2d(ex, ey, ax, ay, bx, by),
    )


@numba.njit(cache=True)
def at_rest_1(v: float, a: float, J: float, h: float) -> bool:
    """The discrete joint is at rest: v = 0 and it can hold a = 0 next period
    (:func:`braking_states` stops there, through
    :func:`svcctl.core.braking.discrete.at_rest` with u = J h): at_rest_1 compiled."""
    return abs(v) <= REST_TOLERANCE and abs(a) <= J * h + ACCEL_TOLERANCE


@numba.njit(cache=True)
def brake_step_1(v: float, a: float, A: float, J: float, h: float) -> tuple[float, float, float]:
    """One period of the discrete time-optimal stop through the rate limiter's arithmetic:
    (v', a', q' - q) [rad/s, rad/s^2, rad] (no motion at rest): a step of
    :func:`braking_states`, compiled."""
    if at_rest_1(v, a, J, h):
        return v, a, 0.0
    u = J * h
    c = v + braking_accel_1(v, a, A, J, h) * h
    a_n = min(max(min(max((c - v) / h, a - u), a + u), -A), A)
    v_n = v + a_n * h
    return v_n, a_n, 0.5 * (v + v_n) * h


@numba.njit(cache=True)
def discrete_stop_1(v: float, a: float, A: float, J: float, h: float) -> tuple[int, float]:
    """The discrete stop from (v, a): (periods to rest, path length int |qd| [rad]); the
    periods are the larger of the roll-out's and :func:`svcctl.core.braking.discrete.stop_periods_1`'s.
    Readable: :func:`braking_states` (its length and path), inside
    :func:`judge_period_reference`."""
    n = 0
    path = 0.0
    while not at_rest_1(v, a, J, h) and n < 100_000_000:
        v_n, a, _ = brake_step_1(v, a, A, J, h)
        path += 0.5 * (abs(v) + abs(v_n)) * h
        v = v_n
        n += 1
    return n, path


@numba.njit(cache=True)
def _link_distances(
    Rw: FloatArray, pw: FloatArray, cap_joint: NDArray[np.int64], cap_a: FloatArray,
    cap_b: FloatArray, cap_r: FloatArray, ha: FloatArray, hb: FloatArray, hr: FloatArray,
    a: FloatArray, b: FloatArray, out: FloatArray,
) -> None:  # fmt: skip
    """Floor distance (K,) from each posed capsule to the body's capsules (P, 2) [m]."""
    capsule_ends_kernel(Rw, pw, cap_joint, cap_a, cap_b, a, b)
    for k in range(cap_r.shape[0]):
        best = math.inf
        for p in range(hr.shape[0]):
            d = segment_distance_2d(
                a[k, 0], a[k, 1], b[k, 0], b[k, 1], ha[p, 0], ha[p, 1], hb[p, 0], hb[p, 1]
            )
            best = min(best, d - cap_r[k] - hr[p])
        out[k] = best


@numba.njit(cache=True)
def links_monitor_kernel(
    q: FloatArray, qd: FloatArray, qdd: FloatArray, A: FloatArray, Jk: FloatArray,
    ha: FloatArray, hb: FloatArray, hr: FloatArray, v_h: float, h: float, tol: float,
    qidx: NDArray[np.int64], parent: NDArray[np.int64], place_R: FloatArray,
    place_p: FloatArray, axis: FloatArray, prismatic: BoolArray, cap_joint: NDArray[np.int64],
    cap_a: FloatArray, cap_b: FloatArray, cap_r: FloatArray, support: BoolArray,
    lever: FloatArray, violation: BoolArray, stop_s: FloatArray, ttc_s: FloatArray,
    worst_margin_m: FloatArray,
) -> None:  # fmt: skip
    """Module doc, for every period k: q, qd, qdd (T, n); the true body ha, hb (T, P, 2),
    hr (P,). Writes violation (T,), max_j D_j (T,), min_k d_k(0) / v_h (T,) and the smallest
    d_k(tau_s) - mu_s - v_h tau_{s+1} over the checked samples (T,) [m] (inf: none checked).
    One period of it, readable: :func:`judge_period_reference`."""
    T, n = q.shape
    K = cap_r.shape[0]
    nj = qidx.shape[0]
    Rw = np.empty((nj, 3, 3))
    pw = np.empty((nj, 3))
    a = np.empty((K, 3))
    b = np.empty((K, 3))
    d = np.empty(K)
    Dj = np.empty(n)
    path = np.empty(n)
    Dk = np.empty(K)
    need = np.zeros(K, dtype=np.bool_)
    qs = np.empty(n)
    vs = np.empty(n)
    acc = np.empty(n)
    vn = np.empty(n)
    an = np.empty(n)
    dq = np.empty(n)
    for t in range(T):
        violation[t] = False
        worst_margin_m[t] = math.inf
        d_max = 0.0
        for i in range(n):
            periods, path[i] = discrete_stop_1(qd[t, i], qdd[t, i], A[i], Jk[i], h)
            periods = max(periods, stop_periods_1(qd[t, i], qdd[t, i], A[i], Jk[i], h))
            Dj[i] = periods * h
            d_max = max(d_max, Dj[i])
        stop_s[t] = d_max
        fk_kernel(q[t], qidx, parent, place_R, place_p, axis, prismatic, Rw, pw)
        _link_distances(Rw, pw, cap_joint, cap_a, cap_b, cap_r, ha[t], hb[t], hr, a, b, d)
        dmin = math.inf
        any_need = False
        horizon = 0.0
        for k in range(K):
            dmin = min(dmin, d[k])
            Dk[k] = 0.0
            sweep = 0.0
            for i in range(n):
                if support[k, i]:
                    Dk[k] = max(Dk[k], Dj[i])
                    sweep += path[i] * lever[k, i]
            need[k] = Dk[k] > 0.0 and d[k] - sweep < v_h * Dk[k] + tol
            if need[k]:
                any_need = True
                horizon = max(horizon, Dk[k])
        ttc_s[t] = max(dmin, 0.0) / v_h
        if not any_need:
            continue
        # every joint's stop in lockstep, one period at a time
        for i in range(n):
            qs[i], vs[i], acc[i] = q[t, i], qd[t, i], qdd[t, i]
        s = 0
        while s * h < horizon:
            tau = s * h
            if s > 0:
                fk_kernel(qs, qidx, parent, place_R, place_p, axis, prismatic, Rw, pw)
                _link_distances(Rw, pw, cap_joint, cap_a, cap_b, cap_r, ha[t], hb[t], hr, a, b, d)
            for i in range(n):
                vn[i], an[i], dq[i] = brake_step_1(vs[i], acc[i], A[i], Jk[i], h)
            for k in range(K):
                if not need[k] or tau >= Dk[k]:
                    continue
                mu = 0.0
                for i in range(n):
                    if support[k, i]:
                        mu += max(abs(vs[i]), abs(vn[i])) * h * lever[k, i]
                margin = d[k] - mu - v_h * min(tau + h, Dk[k])
                worst_margin_m[t] = min(worst_margin_m[t], margin)
                if margin < -tol:
                    violation[t] = True
            if violation[t]:
                break
            for i in range(n):
                qs[i] += dq[i]
                vs[i], acc[i] = vn[i], an[i]
            s += 1


# --------------------------------------------------------------------------------------------
# readable references (numpy, pinocchio), for the tests


def segment_distance(a: FloatArray, b: FloatArray, c: FloatArray, e: FloatArray) -> float:
    """Distance [m] between the floor segments [a, b] and [c, e] (each (2,)): 0 when they
    cross, else the smallest distance from an end of one to the other segment.

    Compiled: :func:`segment_distance_2d`.
    """

    def to_segment(x: FloatArray, s0: FloatArray, s1: FloatArray) -> float:
        d = s1 - s0
        t = min(max(float((x - s0) @ d / (d @ d)), 0.0), 1.0) if d @ d > 0.0 else 0.0
        return float(np.linalg.norm(x - s0 - t * d))

    def cross(u: FloatArray, w: FloatArray) -> float:
        return float(u[0] * w[1] - u[1] * w[0])

    d1, d2 = b - a, e - c
    den = cross(d1, d2)
    if den != 0.0 and 0.0 <= cross(c - a, d2) / den <= 1.0 and 0.0 <= cross(c - a, d1) / den <= 1.0:
        return 0.0
    return min(to_segment(a, c, e), to_segment(b, c, e), to_segment(c, a, b), to_segment(e, a, b))


def braking_states(
    v: float, a: float, A: float, J: float, h: float
) -> tuple[FloatArray, FloatArray]:
    """A joint's discrete time-optimal stop from (v, a), period by period through the rate
    limiter's arithmetic (:func:`svcctl.core.braking.discrete.discrete_braking_accel`, the
    command clipped to one period's jerk and to A): the velocities (S+1,) [rad/s] and
    accelerations (S+1,) [rad/s^2], the first the current state, the last at rest.

    Compiled: one step :func:`brake_step_1`, its rest test :func:`at_rest_1`, the length and
    path :func:`discrete_stop_1`.
    """
    u = J * h
    vel, acc = [v], [a]
    while not at_rest(v, a, u) and len(vel) <= 100_000_000:
        command = v + discrete_braking_accel(v, a, A, J, h) * h
        a = min(max((command - v) / h, a - u, -A), a + u, A)
        v = v + a * h
        vel.append(v)
        acc.append(a)
    return np.array(vel), np.array(acc)


def judge_period_reference(
    body: RobotBody, limits: JointArrays, q: FloatArray, qd: FloatArray, qdd: FloatArray,
    ha: FloatArray, hb: FloatArray, hr: FloatArray, v_h: float, h: float, tol: float,
) -> tuple[bool, float, float, float]:  # fmt: skip
    """The monitor's criterion (module doc) for one period, readable: the robot's state q,
    qd, qdd (n,), the true body's floor capsules ha, hb (P, 2), hr (P,) [m]. Returns
    (violation, max_j D_j [s], min_k d_k(0) / v_h [s], the smallest margin
    d_k(tau_s) - mu_s - v_h min(tau_s + h, D_k) over the checked samples [m], inf: none).

    Compiled (a whole run): :func:`links_monitor_kernel`.
    """
    chain = link_chain(body, np.maximum(np.abs(limits.q_min), np.abs(limits.q_max)))
    A, Jk, n = limits.qdd_max, limits.qddd_max, limits.n
    stops = [
        braking_states(float(qd[i]), float(qdd[i]), float(A[i]), float(Jk[i]), h) for i in range(n)
    ]
    periods = [
        max(len(vel) - 1, discrete_stop_periods(float(qd[i]), float(qdd[i]), float(A[i]), float(Jk[i]), h))
        for i, (vel, _) in enumerate(stops)
    ]  # fmt: skip
    D = np.array(periods, dtype=np.float64) * h
    path = np.array([float(np.sum(0.5 * (np.abs(v[:-1]) + np.abs(v[1:])) * h)) for v, _ in stops])

    def clearances(x: FloatArray) -> FloatArray:
        """Floor distance of every posed capsule to the body [m] (inf: no body)."""
        _, _, a, b = posed_links(body, x)
        return np.array([
            min((segment_distance(a[k, :2], b[k, :2], ha[p], hb[p]) - chain.cap_r[k] - hr[p]
                 for p in range(len(hr))), default=math.inf)
            for k in range(chain.k)
        ])  # fmt: skip

    d = clearances(q)
    D_k = np.array([max(D[chain.support[k]], default=0.0) for k in range(chain.k)])
    sweep = (chain.support * chain.lever) @ path
    need = (D_k > 0.0) & (d - sweep < v_h * D_k + tol)  # links the person might reach
    ttc = max(float(np.min(d, initial=math.inf)), 0.0) / v_h
    if not need.any():
        return False, float(np.max(D, initial=0.0)), ttc, math.inf
    worst = math.inf
    x = np.array(q, dtype=np.float64)
    for s in range(math.ceil(float(D_k[need].max()) / h) + 1):
        tau = s * h
        if tau >= D_k[need].max():
            break
        if s > 0:
            d = clearances(x)
        v_now = np.array([vel[min(s, len(vel) - 1)] for vel, _ in stops])
        v_next = np.array([vel[min(s + 1, len(vel) - 1)] for vel, _ in stops])
        speed = np.maximum(np.abs(v_now), np.abs(v_next))  # |qd| bound over the period
        for k in np.flatnonzero(need & (tau < D_k)):
            sup = chain.support[k]
            mu = h * float(speed[sup] @ chain.lever[k][sup])  # how far link k moves in it
            margin = float(d[k] - mu - v_h * min(tau + h, D_k[k]))
            worst = min(worst, margin)
        if worst < -tol:
            return True, float(np.max(D)), ttc, worst
        moving = np.array([s < len(vel) - 1 for vel, _ in stops])  # at rest: no motion
        x = x + np.where(moving, 0.5 * (v_now + v_next) * h, 0.0)
    return False, float(np.max(D)), ttc, worst


def check_links_run(
    t_s: FloatArray,
    q: FloatArray,
    qd: FloatArray,
    qdd: FloatArray,
    human: UrdfHuman | CylinderHuman | Sequence[UrdfHuman | CylinderHuman],
    body: RobotBody,
    limits: JointArrays,
    v_h_m_s: float,
    dt_s: float | None = None,
    chain: LinkChain | None = None,
) -> MonitorResult:
    """Judge every period (module doc): t_s (T,), q, qd, qdd (T, n) actual, the true body.

    ``dt_s`` is the rate limiter's period h, the roll-out's step (default: the spacing of
    ``t_s``).
    """
    T = len(t_s)
    n = limits.n
    ch = chain or link_chain(body, np.maximum(np.abs(limits.q_min), np.abs(limits.q_max)))
    h = dt_s if dt_s is not None else (float(t_s[1] - t_s[0]) if T > 1 else 1e-3)
    if not (math.isfinite(h) and h > 0.0):
        raise ValueError(f"the roll-out's period must be > 0 s, got {h}")
    violation = np.zeros(T, dtype=np.bool_)
    stop_s, ttc_s, margin = np.zeros(T), np.full(T, np.inf), np.full(T, np.inf)
    if T:
        people = [human] if isinstance(human, UrdfHuman | CylinderHuman) else list(human)
        batches = [p.capsules_batch(np.maximum(t_s, 0.0)) for p in people]  # everyone's capsules
        ha = np.ascontiguousarray(np.concatenate([b[0][..., :2] for b in batches], axis=1))
        hb = np.ascontiguousarray(np.concatenate([b[1][..., :2] for b in batches], axis=1))
        hr = np.ascontiguousarray(
            np.concatenate([np.asarray(b[2], dtype=np.float64).reshape(-1) for b in batches])
        )
        links_monitor_kernel(
            np.ascontiguousarray(q.reshape(T, n)), np.ascontiguousarray(qd.reshape(T, n)),
            np.ascontiguousarray(qdd.reshape(T, n)), limits.qdd_max, limits.qddd_max,
            ha, hb, hr, v_h_m_s, h, v_h_m_s * TIME_TOLERANCE_S,
            ch.qidx, ch.parent, ch.place_R, ch.place_p, ch.axis, ch.prismatic, ch.cap_joint,
            ch.cap_a, ch.cap_b, ch.cap_r, ch.support, ch.lever,
            violation, stop_s, ttc_s, margin,
        )  # fmt: skip
    first = float(t_s[np.argmax(violation)]) if violation.any() else None
    return MonitorResult(stop_s, ttc_s, violation, first)
