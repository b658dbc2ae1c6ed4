r"""The monitor's criterion for ``adaptive-links``: the links' swept volume against the true body.

It does not trust the controller's envelope (:mod:`svcctl.core.control.links`: linearised zonotopes,
a separating-axis search). At every period, from the robot's *actual* state
:math:`(q, \dot q, \ddot q)`:

1. every joint's explicit jerk-limited braking roll-out
   (:func:`svcctl.core.braking.capability.braking_rollout`'s phases, as the circle criterion uses), lasting
   :math:`D_j`; link k is at rest after :math:`D_k = \max_{j \in \mathcal{C}(k)} D_j`;
2. the links along it: forward kinematics at the roll-out's samples :math:`\tau_s = s\,h`
   (:math:`h` = one control period) and the exact floor distance :math:`d_k(\tau_s)` from each
   posed capsule to the person's *true* body at that period (its capsules' floor projections:
   segment-to-segment distance less both radii, the same column model as the paper's floor
   projection);
3. the person moving at :math:`v_h` from there. Between samples a point of link k moves at
   most :math:`\mu_s = h \sum_j (|\dot q_j(\tau_s)| + a_j h)\,\ell_{jk}` (:math:`\ell_{jk}`:
   :class:`svcctl.core.control.links.LinkChain`'s lever bound), so the period is a **violation** when
   for some link k and sample with :math:`\tau_s < D_k`

   .. math:: d_k(\tau_s) - \mu_s < v_h \min(\tau_s + h, D_k),

   i.e. the person could touch a link before it is at rest.

Links that cannot be reached are skipped first, rigorously: if
:math:`d_k(0) - \sum_j s_j \ell_{jk} \ge v_h D_k` (:math:`s_j`: the roll-out's path length) no
point of the link gets within reach before it stops. A robot at rest is never a violation
(the paper's criterion: stopped before the person arrives).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numba
import numpy as np
from numpy.typing import NDArray

from ..control.links import LinkChain, capsule_ends_kernel, excursion_1, fk_kernel, link_chain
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
    """Exact distance between the floor segments [a, b] and [c, e] [m] (0 when they cross)."""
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
def rollout_state_1(v: float, a: float, A: float, J: float, tau: float) -> tuple[float, float]:
    """(q(tau) - q(0) [rad], qd(tau) [rad/s]) on the time-optimal stop from (v, a) (the phases
    of :func:`svcctl.core.braking.capability.braking_rollout`; at rest after the stop)."""
    a = min(max(a, -A), A)
    sign = 1.0
    if v + a * abs(a) / (2.0 * J) < 0.0:
        sign, v, a = -1.0, -v, -a
    if v == 0.0 and a == 0.0:
        return 0.0, 0.0
    ap = math.sqrt(max(J * v + 0.5 * a * a, 0.0))
    cruise = ap > A
    p = 0.0
    left = tau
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
        st = min(t, left)
        p += v * st + 0.5 * a * st * st + jk * st * st * st / 6.0
        v += a * st + 0.5 * jk * st * st
        a += jk * st
        left -= st
        if left <= 0.0:
            return sign * p, sign * v
    return sign * p, 0.0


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
    d_k(tau_s) - mu_s - v_h tau_{s+1} over the checked samples (T,) [m] (inf: none checked)."""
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
    for t in range(T):
        violation[t] = False
        worst_margin_m[t] = math.inf
        d_max = 0.0
        for i in range(n):
            Dj[i], _, _, path[i] = excursion_1(qd[t, i], qdd[t, i], A[i], Jk[i])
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
        s = 0
        while s * h < horizon:
            tau = s * h
            if s > 0:
                for i in range(n):
                    dq, vs[i] = rollout_state_1(qd[t, i], qdd[t, i], A[i], Jk[i], tau)
                    qs[i] = q[t, i] + dq
                fk_kernel(qs, qidx, parent, place_R, place_p, axis, prismatic, Rw, pw)
                _link_distances(Rw, pw, cap_joint, cap_a, cap_b, cap_r, ha[t], hb[t], hr, a, b, d)
            else:
                for i in range(n):
                    vs[i] = qd[t, i]
            for k in range(K):
                if not need[k] or tau >= Dk[k]:
                    continue
                mu = 0.0
                for i in range(n):
                    if support[k, i]:
                        mu += (abs(vs[i]) + A[i] * h) * h * lever[k, i]
                margin = d[k] - mu - v_h * min(tau + h, Dk[k])
                worst_margin_m[t] = min(worst_margin_m[t], margin)
                if margin < -tol:
                    violation[t] = True
            if violation[t]:
                break
            s += 1


def check_links_run(
    t_s: FloatArray,
    q: FloatArray,
    qd: FloatArray,
    qdd: FloatArray,
    human: UrdfHuman | CylinderHuman | Sequence[UrdfHuman | CylinderHuman],
    body: RobotBody,
    limits: JointArrays,
    v_h_m_s: float,
    sample_s: float | None = None,
    chain: LinkChain | None = None,
) -> MonitorResult:
    """Judge every period (module doc): t_s (T,), q, qd, qdd (T, n) actual, the true body.

    ``sample_s`` is the roll-out's sample step h (default: the run's period).
    """
    T = len(t_s)
    n = limits.n
    ch = chain or link_chain(body, np.maximum(np.abs(limits.q_min), np.abs(limits.q_max)))
    h = sample_s if sample_s is not None else (float(t_s[1] - t_s[0]) if T > 1 else 1e-3)
    if not (math.isfinite(h) and h > 0.0):
        raise ValueError(f"the roll-out's sample step must be > 0 s, got {h}")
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
