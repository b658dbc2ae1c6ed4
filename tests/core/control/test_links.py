"""adaptive-links (issue 18): the links' stopping envelopes, their compiled kernels against the
readable references, the monitor's swept-volume criterion, and the mode end to end."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from mutants import MUTANTS
from support import capsule_end_speeds, ruckig_stop, ruckig_stop_trajectory

from svcctl.core.control.links import (
    LinkBounds,
    PersonRegions,
    UnobservedFloor,
    capsule_ends_kernel,
    envelope_clearance_reference,
    envelope_kernel,
    excursion_1,
    fk_kernel,
    joint_times,
    joint_times_kernel,
    link_chain,
    links_control_kernel,
    links_control_period,
    posed_links,
    reach_excursion,
    reach_excursion_1,
    stop_excursion,
    unobserved_floor,
)
from svcctl.core.robot.body import RobotBody, segment_distances
from svcctl.core.robot.profile import load_robot_profile
from svcctl.core.run.links_monitor import (
    at_rest_1,
    brake_step_1,
    braking_states,
    check_links_run,
    discrete_stop_1,
    judge_period_reference,
    links_monitor_kernel,
    segment_distance,
    segment_distance_2d,
)
from svcctl.core.run.parts import SHIPPED

PROFILE = load_robot_profile("franka-panda")
LIM = PROFILE.arrays()
BODY = RobotBody(PROFILE)
CHAIN = link_chain(BODY)
DT = 0.001


def _state(rng: np.random.Generator, speed: float = 1.0) -> tuple[np.ndarray, ...]:
    q = rng.uniform(LIM.q_min, LIM.q_max) * 0.8
    qd = rng.uniform(-1.0, 1.0, LIM.n) * LIM.qd_max * speed
    qdd = rng.uniform(-1.0, 1.0, LIM.n) * LIM.qdd_max
    return q, qd, qdd


def _person(rng: np.random.Generator, ring: bool = False) -> PersonRegions:
    """An ellipse, a stadium and an unobserved rectangle around the robot, 0.3-1.2 m from the
    base; with ``ring``, also anyone farther than 0.9-1.3 m from a point near the base."""
    ang = rng.uniform(0, 2 * np.pi)
    c = rng.uniform(0.3, 1.2) * np.array([math.cos(ang), math.sin(ang)])
    a_ax, b_ax, th = rng.uniform(0.1, 0.3), rng.uniform(0.05, 0.1), rng.uniform(0, np.pi)
    R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    shape = R @ np.diag([1 / a_ax**2, 1 / b_ax**2]) @ R.T
    ell = PersonRegions.from_ellipses(c[None], shape[None], 0.0, 0.0, math.inf)
    a3 = np.array([[c[0] + 0.2, c[1], 0.2]])
    b3 = np.array([[c[0] + 0.3, c[1] + 0.2, 1.5]])
    st = PersonRegions.from_capsules(a3, b3, np.array([0.1]), 0.0, 0.0, math.inf)
    ang2 = ang + rng.uniform(0.5, 2.0)
    rc = rng.uniform(0.4, 1.0) * np.array([math.cos(ang2), math.sin(ang2)])
    hx, hy = rng.uniform(0.0, 0.1, 2)
    half = np.array([hx, 0.0])
    floor = UnobservedFloor(
        (rc - half)[None], (rc + half)[None], np.array([[0.0, hy]]),
        np.array([0.07]), (float(rng.uniform(-0.2, 0.2)), float(rng.uniform(-0.2, 0.2))),
        float(rng.uniform(0.9, 1.3)) if ring else math.inf,
    )  # fmt: skip
    return PersonRegions(
        np.vstack([ell.a, st.a]), np.vstack([ell.b, st.b]), np.vstack([ell.S, st.S]),
        np.concatenate([ell.r, st.r]), 0.0, 0.0, math.inf,
    ).with_unobserved(floor)  # fmt: skip


def _kernel_clearance(
    q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, person: PersonRegions, ignore: bool = False
) -> np.ndarray:
    lb = LinkBounds(BODY, LIM, 1.6, DT, ignore_travel=ignore)
    out = np.empty(CHAIN.k)
    ch = lb.chain
    envelope_kernel(
        q, qd, qdd, LIM.qdd_max, LIM.qddd_max, LIM.qd_max, DT, ignore,
        ch.qidx, ch.parent, ch.place_R, ch.place_p, ch.axis, ch.prismatic, ch.cap_joint,
        ch.cap_a, ch.cap_b, ch.cap_r, ch.support, ch.lever,
        person.a, person.b, person.S, person.r, person.g, *person.ring_center_xy,
        person.ring_radius_m, math.inf, lb._dirs, *lb._scratch, out,
    )  # fmt: skip
    return out


def _floor_distance(a: np.ndarray, b: np.ndarray, r: np.ndarray, person: PersonRegions) -> float:
    """Exact floor distance from capsules (K, 3) to the person's pieces and ring: each
    ellipse's boundary densely sampled (inside points are closer to nothing), each rectangle's
    edges and the segments exactly (0 when a link end is inside), the ring's circle densely."""
    best = math.inf
    th = np.linspace(0, 2 * np.pi, 360, endpoint=False)
    circle = np.stack([np.cos(th), np.sin(th)], axis=1)
    for k in range(len(r)):
        seg_a, seg_b = a[k : k + 1].copy(), b[k : k + 1].copy()
        seg_a[:, 2] = seg_b[:, 2] = 0.0
        if math.isfinite(person.ring_radius_m):  # the farthest point of a segment is an end
            c = np.asarray(person.ring_center_xy)
            reach = max(np.linalg.norm(a[k, :2] - c), np.linalg.norm(b[k, :2] - c))
            best = min(best, max(person.ring_radius_m - reach, 0.0) - r[k])
        for p in range(len(person)):
            w, V = np.linalg.eigh(person.S[p])
            g = person.g[p]
            if np.any(g != 0.0):  # a rectangle [a, b] + [-g, g], grown by r
                P = [person.a[p] - g, person.b[p] - g, person.b[p] + g, person.a[p] + g]
                inside = False
                for e in (a[k, :2], b[k, :2]):
                    cross = [
                        (P[(i + 1) % 4][0] - P[i][0]) * (e[1] - P[i][1])
                        - (P[(i + 1) % 4][1] - P[i][1]) * (e[0] - P[i][0])
                        for i in range(4)
                    ]
                    inside |= bool(min(cross) >= 0.0 or max(cross) <= 0.0)
                d = 0.0 if inside else min(
                    segment_distance_2d(a[k, 0], a[k, 1], b[k, 0], b[k, 1],
                                        *P[i], *P[(i + 1) % 4])
                    for i in range(4)
                )  # fmt: skip
                best = min(best, d - r[k] - person.r[p])
                continue
            boundary = circle @ (V * np.sqrt(np.maximum(w, 0.0))).T
            for end in (person.a[p], person.b[p]):
                pts = np.column_stack([boundary + end, np.zeros(len(th))])
                d = segment_distances(pts, seg_a, seg_b).min() - r[k] - person.r[p]
                # the whole piece: segment ends and the segment between them
                d_seg = segment_distance_2d(
                    a[k, 0], a[k, 1], b[k, 0], b[k, 1],
                    person.a[p, 0], person.a[p, 1], person.b[p, 0], person.b[p, 1],
                ) - r[k] - person.r[p] - math.sqrt(max(w.max(), 0.0))  # fmt: skip
                best = min(best, max(d, d_seg) if w.max() > 0 else d_seg)
    return best


# ------------------------------------------------------------------------------ kernels


@pytest.mark.parametrize("robot", ["franka-panda", "ur5", "z1"])
def test_fk_kernels_match_pinocchio(robot: str) -> None:
    """fk_kernel and capsule_ends_kernel against their reference posed_links (pinocchio's
    frames, RobotBody's capsules): the same frames and ends to round-off."""
    profile = load_robot_profile(robot)
    lim, body = profile.arrays(), RobotBody(profile)
    chain = link_chain(body)
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.uniform(lim.q_min, lim.q_max)
        Rw, pw = np.empty((chain.n, 3, 3)), np.empty((chain.n, 3))
        fk_kernel(q, chain.qidx, chain.parent, chain.place_R, chain.place_p, chain.axis,
                  chain.prismatic, Rw, pw)  # fmt: skip
        a, b = np.empty((chain.k, 3)), np.empty((chain.k, 3))
        capsule_ends_kernel(Rw, pw, chain.cap_joint, chain.cap_a, chain.cap_b, a, b)
        Rw_ref, pw_ref, a_ref, b_ref = posed_links(body, q)
        np.testing.assert_allclose(Rw, Rw_ref, atol=1e-12)
        np.testing.assert_allclose(pw, pw_ref, atol=1e-12)
        np.testing.assert_allclose(a, a_ref, atol=1e-12)
        np.testing.assert_allclose(b, b_ref, atol=1e-12)
        caps = body.capsules(q)
        np.testing.assert_array_equal(a_ref, caps.a)
        assert np.ptp(pw[:, :2]) > 0.01  # posed somewhere: not every frame at the base


def test_reach_excursion_kernel_matches_its_reference() -> None:
    """reach_excursion_1 against reach_excursion over random states, at and near the speed
    limit, and the mutants' broken part (no travel) only in the kernel."""
    rng = np.random.default_rng(12)
    widths = []
    for _ in range(300):
        i = int(rng.integers(LIM.n))
        A, J, V = float(LIM.qdd_max[i]), float(LIM.qddd_max[i]), float(LIM.qd_max[i])
        v, a = float(rng.uniform(-1.0, 1.0) * V), float(rng.uniform(-A, A))
        ref = reach_excursion(v, a, A, J, V, DT)
        np.testing.assert_allclose(reach_excursion_1(v, a, A, J, V, DT, False), ref, atol=1e-12)
        assert ref[0] <= 0.0 <= ref[1]
        assert ref[2] >= max(ref[1], -ref[0]) - 1e-12  # the path covers the excursion
        widths.append(ref[1] - ref[0])
    assert max(widths) > 0.1  # stops from speed travel far
    assert reach_excursion_1(1.0, 0.0, 10.0, 5000.0, 2.0, DT, True) == (0.0, 0.0, 0.0)


def test_joint_times_kernel_is_its_reference() -> None:
    rng = np.random.default_rng(13)
    for K in (0, 1, CHAIN.k):
        c = rng.uniform(-0.1, 2.0, K)
        sup = CHAIN.support[:K]
        T = np.empty(LIM.n)
        c_min = joint_times_kernel(c, sup, 1.6, DT, T)
        T_ref, c_min_ref = joint_times(c, sup, 1.6, DT)
        np.testing.assert_array_equal(T, T_ref)  # the same operations: the same bits
        assert c_min == c_min_ref
    assert np.all(np.isinf(joint_times(np.zeros(0), CHAIN.support[:0], 1.6, DT)[0]))


def test_links_control_kernel_matches_its_reference() -> None:
    """links_control_kernel against links_control_period on random states and budgets: none,
    roomy, tight (pinned joints) and infinite ones."""
    rng = np.random.default_rng(14)
    n = LIM.n
    k_p = np.full(6, 5.0)
    seen_pinned = seen_inside = seen_scaled = 0
    for trial in range(60):
        q, qd, qdd = _state(rng, 0.7)
        T = rng.choice([math.inf, 0.0, 0.002, 0.05, 0.3, 2.0], size=n)
        R, R_t = (np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(2))
        p, p_t, v_traj = rng.normal(size=3), rng.normal(size=3) * 0.1, rng.normal(size=6) * 0.2
        if trial % 3 == 0:  # near rest on the task: the optimum inside the one-period box
            q, qd, qdd = 0.5 * (LIM.q_min + LIM.q_max), np.zeros(n), np.zeros(n)
            R_t, p_t, v_traj = R, p + 1e-5, np.full(6, 1e-5)
        Jac = rng.normal(size=(6, n)) * 0.5
        args = (R, p, R_t, p_t, v_traj, Jac, q, qd, qdd, T)
        ref = links_control_period(*args, LIM, k_p, 2.0, 0.01, DT, 0.02, 0.3, 0.01)
        e, v_fb, qd_reg, qd_brake = np.empty(6), np.empty(6), np.empty(n), np.empty(n)
        lo, hi, s_lo, s_hi = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
        pinned, H, g, u = np.empty(n, np.bool_), np.empty((n, n)), np.empty(n), np.empty(n)
        got = links_control_kernel(
            *args, LIM.q_min, LIM.q_max, LIM.qd_max, LIM.qdd_max, LIM.qddd_max, k_p, 2.0,
            0.01, DT, 0.02, 0.3, 0.01, e, v_fb, qd_reg, qd_brake, lo, hi, s_lo, s_hi, pinned,
            H, g, u,
        )  # fmt: skip
        s, inside, binds, any_pinned, t_left, feasible = got
        assert (inside, binds, any_pinned, feasible) == (
            ref.inside,
            ref.binds,
            ref.any_pinned,
            ref.feasible,
        ), trial
        assert s == pytest.approx(ref.s, abs=1e-12)
        assert t_left == ref.time_left_s
        np.testing.assert_array_equal(pinned, ref.pinned)
        for x, y in ((lo, ref.lower), (hi, ref.upper), (s_lo, ref.safe_lower),
                     (s_hi, ref.safe_upper), (qd_brake, ref.qd_brake)):  # fmt: skip
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-9)
        np.testing.assert_allclose(u, ref.u, rtol=0, atol=1e-9)
        seen_pinned += ref.any_pinned
        seen_inside += ref.inside
        seen_scaled += ref.s < 1.0
    assert seen_pinned > 0  # every branch was exercised
    assert seen_inside > 0
    assert seen_scaled > 0


def test_segment_distance_kernel_is_its_reference() -> None:
    rng = np.random.default_rng(15)
    kinds = set()
    for trial in range(400):
        a, b, c, e = rng.uniform(-1, 1, (4, 2))
        if trial % 5 == 0:
            e = c.copy()  # a point
        if trial % 7 == 0:
            c, e = a + 0.3 * (b - a), a + 1.4 * (b - a)  # overlapping, parallel
        got = segment_distance_2d(*a, *b, *c, *e)
        ref = segment_distance(a, b, c, e)
        assert got == pytest.approx(ref, abs=1e-12)
        kinds.add(ref == 0.0)
    assert kinds == {True, False}


def test_links_monitor_kernel_matches_its_reference() -> None:
    """links_monitor_kernel (a run's periods at once) against judge_period_reference (one
    period, pinocchio and the braking module's roll-out) on states beside a person: the same
    verdicts, stop times, times to contact and margins."""
    rng = np.random.default_rng(16)
    rows, bodies = [], []
    for _ in range(14):
        q, qd, qdd = _state(rng, rng.uniform(0.05, 0.6))
        tip = posed_links(BODY, q)[3][-1, :2]
        gap = rng.uniform(0.0, 0.5)
        spot = tip + (0.15 + gap) * tip / max(float(np.linalg.norm(tip)), 1e-6)
        ha = spot + np.array([[0.0, 0.0], [0.1, 0.0]])  # two legs' floor capsules
        hb = spot + np.array([[0.0, 0.05], [0.1, 0.05]])
        rows.append((q, qd, qdd))
        bodies.append((ha, hb))
    q, qd, qdd = (np.array([r[i] for r in rows]) for i in range(3))
    ha = np.array([b[0] for b in bodies])
    hb = np.array([b[1] for b in bodies])
    hr = np.array([0.12, 0.1])
    T = len(rows)
    out = np.zeros(T, np.bool_), np.zeros(T), np.zeros(T), np.zeros(T)
    ch = CHAIN
    links_monitor_kernel(
        q, qd, qdd, LIM.qdd_max, LIM.qddd_max, ha, hb, hr, 1.6, DT, 1.6e-9,
        ch.qidx, ch.parent, ch.place_R, ch.place_p, ch.axis, ch.prismatic, ch.cap_joint,
        ch.cap_a, ch.cap_b, ch.cap_r, ch.support, ch.lever, *out,
    )  # fmt: skip
    verdicts = set()
    for t in range(T):
        ref = judge_period_reference(
            BODY, LIM, q[t], qd[t], qdd[t], ha[t], hb[t], hr, 1.6, DT, 1.6e-9
        )
        assert bool(out[0][t]) == ref[0], t
        assert out[1][t] == pytest.approx(ref[1], abs=1e-12)
        assert out[2][t] == pytest.approx(ref[2], abs=1e-9)
        assert out[3][t] == pytest.approx(ref[3], abs=1e-9) or out[3][t] == ref[3] == math.inf
        verdicts.add((ref[0], math.isfinite(ref[3])))
    assert {(True, True), (False, True)} <= verdicts  # violations and checked clear periods


def test_braking_states_are_the_kernels_stop() -> None:
    """braking_states (readable) step for step against brake_step_1 and discrete_stop_1."""
    rng = np.random.default_rng(17)
    for _ in range(40):
        i = int(rng.integers(LIM.n))
        A, J = float(LIM.qdd_max[i]), float(LIM.qddd_max[i])
        v, a = float(rng.uniform(-1, 1) * LIM.qd_max[i]), float(rng.uniform(-A, A))
        vel, acc = braking_states(v, a, A, J, DT)
        periods, path = discrete_stop_1(v, a, A, J, DT)
        assert periods == len(vel) - 1
        walked = float(np.sum(0.5 * (np.abs(vel[:-1]) + np.abs(vel[1:])) * DT))
        assert path == pytest.approx(walked, abs=1e-9)
        x, y = v, a
        for s in range(1, len(vel)):
            x, y, _ = brake_step_1(x, y, A, J, DT)
            assert (x, y) == pytest.approx((vel[s], acc[s]), abs=1e-7)
        assert at_rest_1(x, y, J, DT)


def test_lever_bounds_every_jacobian_column() -> None:
    """|de/dq_i| <= lever[k, i] for every capsule end, by finite differences at random q."""
    rng = np.random.default_rng(1)
    for _ in range(30):
        q = rng.uniform(LIM.q_min, LIM.q_max)
        speeds = capsule_end_speeds(BODY, q)
        for i in range(LIM.n):
            speed = speeds[i]
            assert np.all(speed <= CHAIN.lever[:, i] + 1e-6)
            assert np.all(speed[~CHAIN.support[:, i]] < 1e-9)  # joints move only their links


def test_excursion_kernel_matches_reference_and_ruckig() -> None:
    rng = np.random.default_rng(2)
    for _ in range(100):
        i = int(rng.integers(LIM.n))
        A, J = float(LIM.qdd_max[i]), float(LIM.qddd_max[i])
        v, a = float(rng.uniform(-2.2, 2.2)), float(rng.uniform(-A, A))
        ref = stop_excursion(v, a, A, J)
        got = excursion_1(v, a, A, J)
        np.testing.assert_allclose(got, ref, atol=1e-12)
        duration, travel = ruckig_stop(v, a, A, J)
        assert got[0] == pytest.approx(duration, abs=1e-9)
        assert got[1] - 1e-12 <= travel <= got[2] + 1e-12
        # lo/hi/path from Ruckig's trajectory sampled densely
        traj = ruckig_stop_trajectory(v, a, A, J)
        assert traj is not None
        ts = np.linspace(0.0, traj.duration, 1001)
        qs = np.array([traj.at_time(float(t))[0][0] for t in ts])
        assert got[1] == pytest.approx(min(qs.min(), 0.0), abs=1e-7)
        assert got[2] == pytest.approx(max(qs.max(), 0.0), abs=1e-7)
        assert got[3] == pytest.approx(np.abs(np.diff(qs)).sum(), abs=1e-6)


def test_excursion_is_monotone_in_the_state() -> None:
    """The envelope covers every reachable next state through the two extreme ones: a stop's
    highest excursion grows with the velocity and the acceleration (the module's assumption)."""
    rng = np.random.default_rng(3)
    A, J = 15.0, 7500.0
    for _ in range(500):
        v, a = rng.uniform(-2, 2), rng.uniform(-A, A)
        dv, da = rng.uniform(0, 0.05), rng.uniform(0, 1.0)
        lo0, hi0 = excursion_1(v, a, A, J)[1:3]
        lo1, hi1 = excursion_1(v + dv, min(a + da, A), A, J)[1:3]
        assert hi1 >= hi0 - 1e-12
        assert lo1 >= lo0 - 1e-12


def test_envelope_kernel_matches_the_numpy_reference() -> None:
    rng = np.random.default_rng(4)
    for trial in range(6):
        q, qd, qdd = _state(rng, 0.6)
        person = _person(rng, ring=trial % 2 == 1)
        got = _kernel_clearance(q, qd, qdd, person)
        same = envelope_clearance_reference(BODY, LIM, q, qd, qdd, person, DT, directions=0)
        np.testing.assert_allclose(got, same, atol=1e-9)
        # the search finds (nearly) the best direction: 720 uniform ones do better by < 1 mm
        fine = envelope_clearance_reference(BODY, LIM, q, qd, qdd, person, DT, directions=720)
        assert np.all(got >= fine - 1e-3)


def test_envelope_clearance_bounds_the_swept_distance_from_below() -> None:
    """The envelope contains the links' whole braking sweep: its clearance never exceeds the
    exact floor distance from any roll-out sample's capsules to the person."""
    rng = np.random.default_rng(5)
    for trial in range(9):
        q, qd, qdd = _state(rng, 0.8)
        person = _person(rng, ring=trial % 3 == 1)
        if trial % 3 == 2:  # the ring alone, through the robot's reach
            z = np.zeros((0, 2))
            ring = UnobservedFloor(z, z, z, np.zeros(0), (0.1, -0.1), float(rng.uniform(0.5, 1.0)))
            person = PersonRegions.empty(0.0, 0.0, math.inf).with_unobserved(ring)
        clearance = _kernel_clearance(q, qd, qdd, person)
        # the discrete robot's stop (what the rate limiter does), sampled at 8 of its periods
        A, J = LIM.qdd_max, LIM.qddd_max
        steps = max(discrete_stop_1(float(qd[i]), float(qdd[i]), float(A[i]), float(J[i]), DT)[0]
                    for i in range(LIM.n))  # fmt: skip
        assert steps > 10
        samples = set(np.linspace(0, steps, 8).astype(int).tolist())
        qs, v, acc = q.copy(), qd.copy(), qdd.copy()
        for s in range(steps + 1):
            if s in samples:
                caps = BODY.capsules(qs)
                for k in range(CHAIN.k):
                    true = _floor_distance(caps.a[k : k + 1], caps.b[k : k + 1],
                                           caps.radius[k : k + 1], person)  # fmt: skip
                    assert clearance[k] <= true + 1e-6, (k, s)
            for i in range(LIM.n):
                v[i], acc[i], dq = brake_step_1(float(v[i]), float(acc[i]), float(A[i]),
                                                float(J[i]), DT)  # fmt: skip
                qs[i] += dq
        assert all(at_rest_1(float(v[i]), float(acc[i]), float(J[i]), DT) for i in range(LIM.n))
        # and Ruckig's continuous stop, at 8 instants
        trajs = [ruckig_stop_trajectory(float(qd[i]), float(np.clip(qdd[i], -A[i], A[i])),
                                        float(A[i]), float(J[i])) for i in range(LIM.n)]  # fmt: skip
        horizon = max(tr.duration for tr in trajs if tr is not None) + DT
        for tau in np.linspace(0.0, horizon, 8):
            qs = q + np.array([
                0.0 if tr is None else tr.at_time(min(float(tau), tr.duration))[0][0]
                for tr in trajs
            ])  # fmt: skip
            caps = BODY.capsules(qs)
            for k in range(CHAIN.k):
                true = _floor_distance(caps.a[k : k + 1], caps.b[k : k + 1],
                                       caps.radius[k : k + 1], person)  # fmt: skip
                assert clearance[k] <= true + 1e-6, (k, tau)


def test_ignoring_the_braking_travel_only_raises_the_clearance() -> None:
    rng = np.random.default_rng(6)
    q, qd, qdd = _state(rng, 0.8)
    person = _person(rng)
    honest = _kernel_clearance(q, qd, qdd, person)
    ignored = _kernel_clearance(q, qd, qdd, person, ignore=True)
    moving = CHAIN.support.any(axis=1)
    assert np.all(ignored[moving] > honest[moving])


# ------------------------------------------------------------------------------ budgets


def test_budgets_fail_closed_and_spare_far_links() -> None:
    lb = LinkBounds(BODY, LIM, 1.6, DT)
    q = 0.5 * (LIM.q_min + LIM.q_max)
    z = np.zeros(LIM.n)
    lb.update(q, z, z, None, 0.0)
    assert np.all(lb.T == 0.0)  # no data yet: every joint must be at rest
    nobody = PersonRegions.empty(0.0, 0.1, 4.0)
    lb.update(q, z, z, nobody, 0.0)
    np.testing.assert_allclose(lb.T, (4.0 - 0.1 - 1.6 * DT) / 1.6 - 2 * DT)
    # a person beside the hand: joint 1 (it moves every link) gets the least time, and the
    # joints nearer the hand, which move fewer links, no less
    caps = BODY.capsules(q)
    hand = caps.b[-3, :2]
    near = PersonRegions.from_capsules(
        np.array([[hand[0] + 0.4, hand[1], 0.0]]), np.array([[hand[0] + 0.4, hand[1], 1.7]]),
        np.array([0.2]), 0.0, 0.0, 4.0,
    )  # fmt: skip
    lb.update(q, z, z, near, 0.0)
    assert lb.T.min() == lb.T[0] < 0.2
    assert np.all(np.diff(lb.T) >= -1e-12)  # joints nearer the hand move fewer links


def _beside_hand(q: np.ndarray, gap_m: float, t_m: float, z_d: float) -> PersonRegions:
    """A 0.2 m column whose floor disc edge is ``gap_m`` beyond the hand's capsule end (+x),
    measured at ``t_m`` with error bound ``z_d``."""
    import dataclasses

    caps = BODY.capsules(q)
    hand = caps.b[-3, :2]
    x = hand[0] + float(caps.radius[-3]) + gap_m + 0.2
    person = PersonRegions.from_capsules(
        np.array([[x, hand[1], 0.0]]), np.array([[x, hand[1], 1.7]]), np.array([0.2]),
        t_m, z_d, 4.0,
    )  # fmt: skip
    return dataclasses.replace(person, error_m=z_d)


def test_the_tightest_bound_over_measurements_keeps_noise_and_shadows_from_dropping_it() -> None:
    """Issue 14's rule per link: each measurement (grown by its margin and by v_h since its
    capture) is a lower bound, so the largest one holds. A frame that reads closer within twice
    the error bound, or a shadow on the floor beside the hand, cannot lower the clearance
    faster than v_h; a seen person closer than that contradicts the anchor, which is dropped
    (fail closed); no data is still zero clearance."""
    lb = LinkBounds(BODY, LIM, 1.6, DT)
    q = 0.5 * (LIM.q_min + LIM.q_max)
    z = np.zeros(LIM.n)
    z_d, frame = 0.05, 1.0 / 30.0
    first = _beside_hand(q, 0.6, 0.0, z_d)
    lb.update(q, z, z, first, frame)
    alone = lambda m, t: lb.aged_clearance(q, z, z, m, t, np.empty(CHAIN.k))  # noqa: E731
    np.testing.assert_allclose(lb.clearance, alone(first, frame))
    # 1. noise: the next frame reads the person 10 cm closer (aged: 4.7 cm, < 2 Z_d): the
    # first still bounds
    noisy = _beside_hand(q, 0.50, frame, z_d)
    lb.update(q, z, z, noisy, 2 * frame)
    assert lb.anchor is first
    assert lb.contradictions == 0
    np.testing.assert_allclose(lb.clearance, np.maximum(alone(first, 2 * frame),
                                                        alone(noisy, 2 * frame)))  # fmt: skip
    assert lb.clearance.min() > alone(noisy, 2 * frame).min() + 0.01
    # the bound still shrinks at v_h while the anchor holds
    c0 = lb.clearance.min()
    lb.update(q, z, z, noisy, 2 * frame + 0.01)
    assert lb.clearance.min() == pytest.approx(c0 - 1.6 * 0.01)
    # 2. a shadow: the floor right beside the hand is unobserved in the next frame (the
    # person is seen where they were): it bounds the truth from below only, no contradiction
    hand = BODY.capsules(q).b[-3, :2]
    shadow = UnobservedFloor(
        hand[None] + [[0.1, -0.05]], hand[None] + [[0.3, -0.05]], np.array([[0.0, 0.05]]),
        np.array([0.03]), (0.0, 0.0), math.inf,
    )  # fmt: skip
    shaded = _beside_hand(q, 0.6, 2 * frame, z_d).with_unobserved(shadow)
    lb.update(q, z, z, shaded, 3 * frame)
    assert lb.contradictions == 0
    assert lb.anchor is not None
    assert alone(shaded, 3 * frame).min() < 0.1
    assert lb.clearance.min() == pytest.approx(alone(first, 3 * frame).min())
    # 3. a seen person 0.4 m closer than the anchor allows (faster than v_h): fail closed
    jump = _beside_hand(q, 0.1, 3 * frame, z_d)
    lb.update(q, z, z, jump, 4 * frame)
    assert lb.contradictions >= 1
    assert lb.anchor is None
    np.testing.assert_allclose(lb.clearance, alone(jump, 4 * frame))
    # 4. no data (or no time) still means zero clearance
    lb.update(q, z, z, None, 5 * frame)
    assert np.all(lb.T == 0.0)
    assert lb.anchor is None
    assert lb.latest is None


# ------------------------------------------------------------------------------ monitor


def test_monitor_flags_a_moving_link_the_person_can_reach() -> None:
    """Joint 1 swinging at 1 rad/s toward a person 5 cm from the hand: violation; the same
    robot at rest is not; a person 30 cm away is reached only after the link stops. Swinging
    away does not help at 5 cm: the person (1.6 m/s) catches the retreating, braking hand."""
    from svcctl.core.config.scenario import HumanSpec, Waypoint
    from svcctl.core.sensing.human import CylinderHuman

    q = 0.5 * (LIM.q_min + LIM.q_max)
    caps = BODY.capsules(q)
    tip = caps.b[-3]
    side = np.array([-tip[1], tip[0]]) / math.hypot(tip[0], tip[1])  # +q1 direction at the tip

    def verdicts(gap_m: float) -> list[bool]:
        spot = tip[:2] + side * (gap_m + float(caps.radius[-3]) + 0.25)
        spec = HumanSpec(
            model="cylinder", height_m=1.75, shoulder_width_m=0.5, body_depth_m=0.5,
            waypoints=[Waypoint(t=0.0, xy=(float(spot[0]), float(spot[1])))],
        )  # fmt: skip
        t = np.array([0.0, 0.001, 0.002])
        qd = np.zeros((3, LIM.n))
        qd[0, 0], qd[2, 0] = 1.0, -1.0  # toward the person, at rest, away from them
        res = check_links_run(
            t, np.tile(q, (3, 1)), qd, np.zeros_like(qd), CylinderHuman(spec), BODY, LIM, 1.6
        )
        return [bool(v) for v in res.violation]

    assert verdicts(0.05) == [True, False, True]
    assert verdicts(0.30) == [False, False, False]


# ------------------------------------------------------------------------------ mutation


@pytest.mark.parametrize(("mutant", "caught"), [("none", False), ("ignore-link-travel", True)])
def test_ignoring_the_links_braking_travel_is_caught_on_a_shipped_scenario(
    mutant: str, caught: bool
) -> None:
    """links-far-end with the ideal sensor: the arm runs toward the person at the task's end;
    an envelope without the links' braking travel lets them get too close."""
    from svcctl.core.config.pipeline import resolve_pipeline
    from svcctl.core.run.simulation import simulate

    script = Path(__file__).resolve().parents[3] / "recordings" / "links-far-end.toml"
    resolved = resolve_pipeline(
        None,
        {
            "sensor": "ideal",
            "scenario": str(script),
            "controller": {"mode": "adaptive-links"},
            "report": {"plots": False, "timeseries": False},
        },
    )
    run = simulate(resolved, duration_s=7.0, parts=MUTANTS.get(mutant, SHIPPED))
    assert run.monitor_criterion == "links-swept-volume"
    assert (run.monitor.violations > 0) is caught
    assert run.assumption_violations == []


# ------------------------------------------------------------------------------ unobserved floor


def test_unobserved_floor_covers_every_unobserved_cell() -> None:
    """Every unobserved cell's disc (centre, radius h_c = sqrt(2) cell) lies in a rectangle
    piece (near the circle) or outside the ring's disc (far from it, or beyond the grid)."""
    rng = np.random.default_rng(8)
    cell, x0, y0 = 0.05, -2.0, -2.5
    mask = rng.random((100, 80)) < 0.15
    mask[40:60, 30:50] = True  # a blind patch
    center, radius, near = (0.3, 0.0), 0.5, 0.8
    floor = unobserved_floor(mask, x0, y0, cell, center, radius, near, reach_m=4.0)
    h_c = math.sqrt(2.0) * cell
    assert np.all(floor.r == h_c)
    assert floor.ring_center_xy == center
    iy, ix = np.nonzero(mask)
    xy = np.column_stack([x0 + (ix + 0.5) * cell, y0 + (iy + 0.5) * cell])
    lo = np.minimum(floor.a, floor.b) - np.abs(floor.g)
    hi = np.maximum(floor.a, floor.b) + np.abs(floor.g)
    in_piece = np.any(
        np.all((xy[:, None] >= lo[None] - 1e-12) & (xy[:, None] <= hi[None] + 1e-12), axis=2),
        axis=1,
    )
    outside = np.hypot(xy[:, 0] - center[0], xy[:, 1] - center[1]) - h_c >= floor.ring_radius_m
    assert np.all(in_piece | outside)
    near_cells = np.hypot(xy[:, 0] - center[0], xy[:, 1] - center[1]) - radius < near
    assert np.all(in_piece[near_cells])  # near the circle: piece by piece
    assert floor.ring_radius_m <= radius + 4.0  # never beyond the grid's reach
    assert radius + near - h_c <= floor.ring_radius_m
    assert len(floor.r) < near_cells.sum() / 4  # blocks, not cells
    # nothing unobserved: no piece, the ring at the grid's reach
    empty = unobserved_floor(np.zeros_like(mask), x0, y0, cell, center, radius, near, 4.0)
    assert len(empty.r) == 0
    assert empty.ring_radius_m == radius + 4.0


def test_a_person_the_camera_never_sees_is_braked_for_by_the_links(tmp_path: Path) -> None:
    """A person in light-absorbing clothes (every pixel on them reads NaN: never detected)
    walks up to 4 cm beside the hand's path. adaptive-links takes the floor those pixels hide
    as a possible person (issue 13's unobserved region, piece by piece), so the arm stops
    beside them: no violation. With the unobserved region ignored it ran on at full speed and
    the links' monitor catches it (what main did before the unobserved floor reached this
    mode: 1525 violation periods over 6 s)."""
    from support import cylinder_script

    from svcctl.core.config.pipeline import resolve_pipeline
    from svcctl.core.run.simulation import nominal_reference, simulate

    script = tmp_path / "dark-beside-the-hand.toml"
    script.write_text(
        cylinder_script(
            "dark-beside-the-hand",
            4.5,
            [(0.0, (3.5, 0.4)), (0.5, (3.5, 0.4)), (2.6, (0.74, 0.2)), (4.5, (0.74, 0.2))],
        )
        + "[[faults]]\nkind = 'absorbing'\nstart_s = 0.0\nend_s = 4.5\n"
    )
    runs = {}
    for mutant in ("none", "ignore-unobserved"):
        r = resolve_pipeline(
            None,
            {
                "scenario": str(script),
                "controller": {"mode": "adaptive-links"},
                "report": {"plots": False, "timeseries": False},
            },
        )
        parts = MUTANTS.get(mutant, SHIPPED)
        _, circle = nominal_reference(r, parts)
        runs[mutant] = simulate(r, circle=circle, parts=parts)
    honest, blind = runs["none"], runs["ignore-unobserved"]
    for run in (honest, blind):
        assert run.monitor_criterion == "links-swept-volume"
        assert np.nanmax(run.columns["people"]) == 0  # nobody was ever detected
    assert honest.monitor.violations == 0
    qd = np.column_stack([honest.columns[f"qd_{i}"] for i in range(1, 8)])
    assert np.abs(qd[honest.columns["t_s"] > 3.0]).max() < 0.05  # at rest beside them
    assert blind.monitor.violations > 100


def test_the_links_margin_is_the_circle_rules_z_d_plus_the_limb_reach() -> None:
    """Perception's and the ideal sensor's regions carry Z_d + C, as the separation does."""
    from svcctl.core.perception.pipeline import Perception, PerceptionConfig, PerceptionResult
    from svcctl.core.perception.visibility import VisibilityConfig
    from svcctl.core.robot.workspace import Circle
    from svcctl.core.sensing.synthetic import GroundTruth, IdealSource, person_regions

    circle = Circle((0.3, 0.0), 0.5)
    config = PerceptionConfig(limb_reach_m=0.4, visibility=VisibilityConfig(extent_m=2.0))
    perception = Perception(config, np.eye(4), circle, 0.05)
    nobody = PerceptionResult(math.inf, math.inf, (), None, 0, 0, 0, 0)
    grid = perception.free_space
    assert grid is not None
    grid.reset()  # nothing observed at all
    regions = person_regions(nobody, 1.0, perception, 4.0, near_m=0.6)
    assert regions.z_d_m == pytest.approx(0.45)
    assert regions.n_unobserved == len(regions) > 0  # the unobserved floor, piece by piece
    assert regions.ring_radius_m == pytest.approx(0.5 + 0.6 - 0.05 * math.sqrt(2.0), abs=0.06)
    truth = GroundTruth(None, circle, np.zeros(1))
    ideal = IdealSource(truth, 0.05, limb_reach_m=0.4, regions=True, clear_m=4.0)
    assert ideal.read(0.0, np.zeros(7)).extra["regions"].z_d_m == pytest.approx(0.45)
