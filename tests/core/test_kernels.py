"""The compiled fast path against its readable numpy references, and the pairs naming each other.

Every kernel sits at the end of its concept's module (issue 17); the pairs are found by walking
the package, not listed by hand.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
from types import ModuleType
from typing import Any

import numba
import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import cho_solve

import svcctl.core
from svcctl.core.braking import discrete as braking
from svcctl.core.braking.capability import braking_rollout
from svcctl.core.braking.discrete import (
    _cap_search_1,
    accel_interval_1,
    braking_accel_1,
    cap_upper_1,
    deadline_periods_1,
    release_accel_1,
    release_sum_1,
    rollout_periods_kernel,
    stop_duration_1,
    stop_periods_1,
    stop_sum_1,
)
from svcctl.core.braking.safe_bounds import (
    bounds_kernel,
    braking_command,
    braking_command_kernel,
    command_bounds,
)
from svcctl.core.control.controller import control_kernel, control_period
from svcctl.core.control.qp import (
    build_qp,
    cholesky_factor,
    cholesky_kernel,
    cholesky_solve,
    cholesky_solve_kernel,
    qp_kernel,
)
from svcctl.core.control.trajectory import (
    Trajectory,
    TrapezoidSegment,
    back_and_forth,
    trajectory_sample_kernel,
)
from svcctl.core.robot.kinematic import rate_limit_kernel
from svcctl.core.robot.kinematics import (
    Kinematics,
    Pose,
    pose_error,
    pose_error_kernel,
    revolute_chain_tables,
    rpy_matrix,
)
from svcctl.core.robot.profile import load_robot_profile
from svcctl.core.run.monitor import monitor_periods_kernel

LIM = load_robot_profile("franka-panda").arrays()
DT = 1e-3
unit = st.floats(-1, 1)


@settings(max_examples=500, deadline=None)
@given(v=st.floats(-3, 3), a=unit, i=st.integers(0, 6))
def test_stop_duration_kernel_is_the_rollouts_duration(v: float, a: float, i: int) -> None:
    A, J = float(LIM.qdd_max[i]), float(LIM.qddd_max[i])
    assert stop_duration_1(v, a * A, A, J) == braking_rollout(v, a * A, A, J).duration_s


@settings(max_examples=200, deadline=None)
@given(
    A=st.floats(1.0, 30.0),
    J=st.floats(100.0, 20000.0),
    v=st.floats(-3, 3),
    scale=st.sampled_from([0.1, 0.01, 0.001]),
    a=unit,
    n=st.integers(0, 300),
)
def test_discrete_braking_kernels_match_the_references(
    A: float, J: float, v: float, scale: float, a: float, n: int
) -> None:
    """Closed forms and Newton (fast) against explicit sums and bisection (braking.py); short
    stops (scaled speeds) keep the references quick."""
    v, acc, u = v * scale, a * A, J * DT
    x = acc - 0.7 * u
    assert stop_sum_1(x, n, A, u) == pytest.approx(braking.discrete_stop_sum(x, n, A, u), abs=1e-9)
    assert release_sum_1(x, u) == pytest.approx(braking.release_sum(x, u), abs=1e-9)
    assert release_accel_1(v, u, DT) == pytest.approx(braking.release_accel(v, u, DT), abs=1e-7)
    periods = stop_periods_1(v, acc, A, J, DT)
    assert periods == braking.discrete_stop_periods(v, acc, A, J, DT)
    assert braking_accel_1(v, acc, A, J, DT) == pytest.approx(
        braking.discrete_braking_accel(v, acc, A, J, DT), abs=1e-7
    )
    lo, hi, ok = accel_interval_1(v, acc, n, A, J, DT)
    lo_r, hi_r, ok_r = braking.next_accel_interval(v, acc, n, A, J, DT)
    assert ok == ok_r
    if ok:
        assert (lo, hi) == pytest.approx((lo_r, hi_r), abs=1e-7)
    assert len(braking.discrete_rollout(v, acc, A, J, DT)) - 1 == periods
    cmd = np.zeros(1)
    braking_command_kernel(np.array([v]), np.array([acc]), np.array([A]), np.array([J]), DT, cmd)
    ref = braking_command(np.array([v]), np.array([acc]), np.array([A]), np.array([J]), DT)
    assert cmd[0] == pytest.approx(ref[0], abs=1e-10)


def test_a_joint_at_rest_without_periods_left_takes_the_searchs_bits_at_once() -> None:
    """cap_upper_1 answers a joint at rest with no period left (n = 0, v = 0, lo = +-0: a
    joint stopped near the person, both ends of accel_interval_1) without its search: the
    same bits as the search (_cap_search_1), which takes ~46 bisections there; and every
    other state goes through the search unchanged."""
    rng = np.random.default_rng(7)
    at_rest = 0
    for k in range(3000):
        A, J = rng.uniform(1.0, 30.0), rng.uniform(100.0, 20000.0)
        u = J * DT
        if k % 2 == 0:  # at rest, no period left: lo is release_accel(0) = -0.0 or its mirror
            v, lo, hi, n = float(rng.choice([0.0, -0.0])), float(rng.choice([0.0, -0.0])), 0.0, 0
            hi = rng.uniform(1e-12, 1.0) * min(A, u)
        else:
            v = rng.uniform(-3.0, 3.0) * float(rng.choice([1.0, 1e-3, 0.0]))
            lo = rng.uniform(-A, A) * float(rng.choice([1.0, 0.0]))
            hi = lo + rng.uniform(0.0, 2.0 * u)
            n = deadline_periods_1(rng.uniform(0.0, 0.05), A, J, DT) * int(rng.integers(0, 2))
        got = cap_upper_1(v, lo, hi, n, A, J, DT)
        h_lo, h_hi = (v + x * DT + DT * stop_sum_1(x, n, A, u) for x in (lo, hi))
        if lo > hi or h_hi <= 0.0 or h_lo > 0.0:
            continue  # answered before the search
        at_rest += n == 0 and v == 0.0 and lo == 0.0
        want = (lo, _cap_search_1(v, lo, hi, h_hi, n, A, J, DT))
        assert np.array(got).tobytes() == np.array(want).tobytes()
    assert at_rest > 1000


def test_the_monitor_rollout_counts_the_exact_stop_of_every_joint() -> None:
    """rollout_periods_kernel (the monitor) rolls the braking step through the rate limiter's
    arithmetic; its count is the exact stop count, full speeds and sheets included."""
    rng = np.random.default_rng(5)
    rows = 300
    A, J = rng.uniform(1, 30, 7), rng.uniform(100, 20000, 7)
    qd = rng.uniform(-3, 3, (rows, 7)) * rng.choice([1.0, 0.01], (rows, 1))
    qdd = rng.uniform(-1, 1, (rows, 7)) * A
    qd[rng.random((rows, 7)) < 0.1] = 0.0
    out = np.zeros(rows)
    rollout_periods_kernel(qd, qdd, A, J, DT, out)
    counted = np.zeros(rows)
    monitor_periods_kernel(qd, qdd, A, J, DT, np.zeros(rows), counted)  # every row rolled out
    np.testing.assert_array_equal(counted, out)
    monitor_periods_kernel(qd, qdd, A, J, DT, np.full(rows, np.inf), counted)  # counts only
    np.testing.assert_array_equal(counted, out)
    want = [
        max(stop_periods_1(qd[r, i], qdd[r, i], A[i], J[i], DT) for i in range(7))
        for r in range(rows)
    ]
    np.testing.assert_array_equal(out, want)


@settings(max_examples=500, deadline=None)
@given(
    qd=st.lists(unit, min_size=7, max_size=7),
    qdd=st.lists(unit, min_size=7, max_size=7),
    qf=st.lists(st.floats(0, 1), min_size=7, max_size=7),
    t_avail=st.one_of(st.floats(0, 0.5), st.just(float("inf"))),
)
def test_bounds_kernel_matches_command_bounds(
    qd: list[float], qdd: list[float], qf: list[float], t_avail: float
) -> None:
    v = np.array(qd) * LIM.qd_max * 0.99
    a = np.array(qdd) * LIM.qdd_max
    q = LIM.q_min + np.array(qf) * (LIM.q_max - LIM.q_min)
    ref = command_bounds(
        v, a, t_avail, LIM.qdd_max, LIM.qddd_max, LIM.qd_max, DT,
        q=q, q_min=LIM.q_min, q_max=LIM.q_max, position_margin=0.01,
    )  # fmt: skip
    lo, hi, slo, shi = (np.zeros(7) for _ in range(4))
    pinned = np.zeros(7, dtype=np.bool_)
    bounds_kernel(
        v, a, t_avail, LIM.qdd_max, LIM.qddd_max, LIM.qd_max, DT,
        q, LIM.q_min, LIM.q_max, 0.01, True, True, lo, hi, slo, shi, pinned,
    )  # fmt: skip
    np.testing.assert_array_equal(pinned, ref.pinned)
    free = ~pinned
    np.testing.assert_allclose(lo[free], ref.lower[free], atol=1e-12)
    np.testing.assert_allclose(hi[free], ref.upper[free], atol=1e-12)


def test_qp_kernel_is_the_unconstrained_optimum_with_time_scaling() -> None:
    rng = np.random.default_rng(0)
    for _ in range(200):
        J = rng.normal(size=(6, 7))
        v_fb, v_tr, reg = rng.normal(size=6), rng.normal(size=6), rng.normal(size=7)
        band = rng.uniform(0.0, 2.0, 7)
        lo, hi = -np.full(7, 10.0), np.full(7, 10.0)
        H, g, u = np.zeros((7, 7)), np.zeros(7), np.zeros(7)
        s, inside, _ = qp_kernel(
            J, v_fb, v_tr, reg, 1e-3, band, np.nan, 1.0, 1.0, lo, hi, lo, hi, H, g, u
        )
        qp = build_qp(J, v_fb + s * v_tr, reg, 1e-3, lo, hi)
        np.testing.assert_allclose(H, qp.H, atol=1e-10)
        np.testing.assert_allclose(g, qp.g, atol=1e-10)
        np.testing.assert_allclose(u, np.linalg.solve(qp.H, -qp.g), atol=1e-8)
        u_ff = np.linalg.solve(qp.H, 2 * J.T @ v_tr)
        need = np.abs(u_ff)
        assert s == pytest.approx(min(1.0, float(np.min(band / need))), rel=1e-9)
        assert inside == bool(np.all(np.abs(u) <= 10.0))


def test_control_kernel_is_the_numpy_control_period() -> None:
    """control_kernel against control_period on random states of the Panda, near and far."""
    profile = load_robot_profile("franka-panda")
    kin = Kinematics(profile)
    rng = np.random.default_rng(7)
    k_p = np.array([20.0, 20.0, 20.0, 40.0, 40.0, 40.0])
    seen_binds = seen_inside = 0
    for _ in range(300):
        q = LIM.q_min + rng.uniform(0.05, 0.95, 7) * (LIM.q_max - LIM.q_min)
        qd = rng.uniform(-0.9, 0.9, 7) * LIM.qd_max * rng.choice([0.01, 0.3, 1.0])
        qdd = rng.uniform(-1.0, 1.0, 7) * LIM.qdd_max * rng.choice([0.0, 0.1, 1.0])
        t_avail = float(rng.choice([np.inf, rng.uniform(0.0, 0.6)]))
        R, p, J = (np.array(x) for x in kin.update_pose_jacobian(q))
        R_t = R @ rpy_matrix(tuple(rng.normal(scale=0.02, size=3)))
        p_t, v_traj = p + rng.normal(scale=0.01, size=3), rng.normal(scale=0.3, size=6)
        s_prev = float(rng.uniform(0.0, 1.0))
        args = (LIM, k_p, 5.0, 1e-7, DT, 0.01, True, s_prev, 0.005)
        ref = control_period(R, p, R_t, p_t, v_traj, J, q, qd, qdd, t_avail, *args)
        if rng.uniform() < 0.5:  # a robot already moving at the optimum: u inside its box
            qd, qdd = np.clip(ref.u, -0.9 * LIM.qd_max, 0.9 * LIM.qd_max), np.zeros(7)
            ref = control_period(R, p, R_t, p_t, v_traj, J, q, qd, qdd, t_avail, *args)
        e, v_fb = np.zeros(6), np.zeros(6)
        out = [np.zeros(7) for _ in range(8)]  # qd_reg, qd_brake, lo, hi, safe lo/hi, g, u
        pinned, H = np.zeros(7, dtype=np.bool_), np.zeros((7, 7))
        s, inside, binds, any_pinned, _, feasible = control_kernel(
            R, p, R_t, p_t, v_traj, J, q, qd, qdd, t_avail, LIM.q_min, LIM.q_max, LIM.qd_max,
            LIM.qdd_max, LIM.qddd_max, k_p, 5.0, 1e-7, DT, 0.01, True, True, np.nan, s_prev,
            0.005, e, v_fb, out[0], out[1], out[2], out[3], out[4], out[5], pinned, H, out[6],
            out[7],
        )  # fmt: skip
        np.testing.assert_array_equal(pinned, ref.bounds.pinned)
        if any_pinned:  # the kernel leaves those joints' box to the caller
            continue
        assert s == pytest.approx(ref.s, abs=1e-9)
        assert (inside, binds, feasible) == (ref.inside, ref.binds, ref.bounds.feasible)
        seen_binds += binds
        seen_inside += inside
        for got, want in [
            (e, ref.e), (v_fb, ref.v_fb), (out[0], ref.qd_reg), (out[1], ref.qd_brake),
            (out[2], ref.bounds.lower), (out[3], ref.bounds.upper), (H, ref.qp.H),
            (out[6], ref.qp.g),
        ]:  # fmt: skip
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(out[7], ref.u, rtol=1e-7, atol=1e-7)
    assert seen_binds > 30  # the states do reach the bounds
    assert seen_inside > 10  # and hold the optimum inside the box


def test_pose_error_kernel_matches_pinocchio() -> None:
    rng = np.random.default_rng(1)
    e = np.zeros(6)
    for k in range(2000):
        w = rng.normal(size=3)
        w *= (rng.uniform(0, 3.1) if k % 2 else rng.uniform(0, 1e-5)) / np.linalg.norm(w)
        R_t = pin.exp3(rng.normal(size=3))
        R = pin.exp3(w).T @ R_t
        p, p_t = rng.normal(size=3), rng.normal(size=3)
        pose_error_kernel(R, p, R_t, p_t, e)
        np.testing.assert_allclose(e, pose_error(Pose(R_t, p_t), Pose(R, p)), atol=1e-9)
    pose_error_kernel(pin.exp3(np.array([0, 0, np.pi])).T, p, np.eye(3), p, e)
    np.testing.assert_allclose(np.abs(e[3:]), [0, 0, np.pi], atol=1e-9)


def test_trajectory_kernel_is_sample_into_bit_for_bit() -> None:
    """Every clock value, the segment boundaries, zero-length and triangle segments, before
    the start and after the end: the compiled sample equals :meth:`Trajectory.sample_into`."""
    a, b, c = np.array([0.4, -0.3, 0.4]), np.array([0.4, 0.3, 0.4]), np.array([0.5, 0.31, 0.2])
    segs = [
        *back_and_forth(a, b, 0.8, 0.6, 2),
        TrapezoidSegment(a, a, 0.8, 0.6),  # zero length
        TrapezoidSegment(a, c, 2.0, 5.0),  # never reaches its cruise speed
    ]
    traj = Trajectory(segs, np.eye(3))
    rng = np.random.default_rng(3)
    edges = np.concatenate([[0.0], np.cumsum([s.duration_s for s in segs])])
    taus = np.concatenate(
        [rng.uniform(-1.0, traj.duration_s + 1.0, 3000), edges, np.nextafter(edges, -1.0),
         np.nextafter(edges, 99.0), np.arange(0.0, traj.duration_s, 1e-3)]
    )  # fmt: skip
    p, v, p_ref, v_ref = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)
    for tau in taus:
        covered = trajectory_sample_kernel(traj.table, float(tau), traj.duration_s, p, v)
        assert covered == traj.sample_into(float(tau), p_ref, v_ref)
        np.testing.assert_array_equal(p, p_ref)
        np.testing.assert_array_equal(v, v_ref)


def test_rate_limit_kernel_enforces_jerk_acceleration_velocity() -> None:
    q, qd, qdd = np.zeros(7), np.zeros(7), np.zeros(7)
    assert rate_limit_kernel(
        np.full(7, 9.0), q, qd, qdd, LIM.qd_max, LIM.qdd_max, LIM.qddd_max, DT, 1e-9
    )
    np.testing.assert_allclose(qdd, LIM.qddd_max * DT)
    np.testing.assert_allclose(qd, LIM.qddd_max * DT * DT)


def test_ellipse_kernel_matches_the_numpy_active_set() -> None:
    from scipy.spatial import ConvexHull

    from svcctl.core.perception.ellipse import (
        _INNER_TOL,
        _MAX_ITERATIONS,
        _NEWTON_DECREMENT_TOL,
        _dual_active_set,
        ellipse_dual_kernel,
    )

    rng = np.random.default_rng(3)
    for _ in range(300):
        p = rng.normal(size=(int(rng.integers(5, 80)), 2)) * rng.uniform(0.1, 2.0, 2)
        v = p[ConvexHull(p).vertices]
        c_ref, A_ref = _dual_active_set(v, 1e-7)
        c, A = ellipse_dual_kernel(v, 1e-7, _MAX_ITERATIONS, _INNER_TOL, _NEWTON_DECREMENT_TOL)
        np.testing.assert_allclose(c, c_ref, atol=1e-6)
        np.testing.assert_allclose(A, A_ref, atol=1e-6 * np.abs(A_ref).max())
        # the area agrees to well within the 0.5% the acceptance allows
        assert np.linalg.det(A) == pytest.approx(np.linalg.det(A_ref), rel=1e-5)


def random_cloud(rng: np.random.Generator, shape: tuple[int, ...], dtype: type) -> np.ndarray:
    """Points in a few metres, with NaN, +-Inf and (0, 0, 0) no-returns mixed in."""
    c = rng.uniform(-4.0, 4.0, (*shape, 3)).astype(dtype)
    flat = c.reshape(-1, 3)
    n = flat.shape[0]
    for value in (np.nan, np.inf, -np.inf):
        flat[rng.choice(n, n // 10, replace=False), rng.integers(0, 3)] = value
    flat[rng.choice(n, n // 10, replace=False)] = 0.0
    return c


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("decimation", [1, 3])
def test_crop_kernel_matches_the_numpy_filter(dtype: type, decimation: int) -> None:
    from scipy.spatial.transform import Rotation

    from svcctl.core.perception.pipeline import Perception, PerceptionConfig
    from svcctl.core.robot.workspace import Circle

    rng = np.random.default_rng(11)
    for trial in range(40):
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
        T[:3, 3] = rng.uniform(-1.0, 1.0, 3)
        cfg = PerceptionConfig(
            roi_min_xyz_m=(-2.0, -1.5, -0.5),
            roi_max_xyz_m=(2.5, 1.0, 2.0),
            floor_height_m=float(rng.uniform(-0.5, 0.5)),
            range_min_m=0.5 if trial % 2 else 0.0,
            range_max_m=4.5,
            decimation=decimation,
        )
        perception = Perception(cfg, T, Circle((0.0, 0.0), 0.3), 0.0)
        organized = trial % 3 != 0
        cloud = random_cloud(rng, (48, 64) if organized else (2000,), dtype)
        grid, _ = perception._grid(cloud)  # a strided view when decimated
        got, n_valid = perception._crop(grid)
        ref, n_valid_ref = perception._crop_reference(grid)
        assert n_valid == n_valid_ref
        assert got.shape == ref.shape
        assert got.shape[0] > 0
        np.testing.assert_allclose(got, ref, rtol=0.0, atol=1e-12)


def test_decode_kernel_copies_and_marks_no_returns() -> None:
    from svcctl.core.bags.pointcloud2 import decode_xyz_kernel

    rng = np.random.default_rng(5)
    c = random_cloud(rng, (30, 40), np.float32)
    view = c[::2, 1::3]  # strided, as decode_xyz's view of a message buffer
    out = np.empty(view.shape, dtype=np.float32)
    decode_xyz_kernel(view, out)
    no_return = ~np.isfinite(view).all(axis=-1) | (view == 0.0).all(axis=-1)
    assert no_return.any()
    assert (~no_return).any()
    assert np.isnan(out[no_return]).all()
    np.testing.assert_array_equal(out[~no_return], view[~no_return])


def test_max_level_kernel_matches_the_ellipse_level() -> None:
    from svcctl.core.perception.ellipse import Ellipse, max_level_kernel

    rng = np.random.default_rng(2)
    for _ in range(200):
        ell = Ellipse.from_axes(rng.normal(size=2), rng.uniform(0.05, 2.0, 2), rng.uniform(-3, 3))
        p = rng.normal(size=(int(rng.integers(1, 500)), 2)) * 2.0
        assert max_level_kernel(p, ell.center, ell.shape) == float(np.max(ell.level(p)))


@pytest.mark.parametrize("shift", [0, 1, 3])
@pytest.mark.parametrize("point_step", [12, 15, 16])
def test_decode_bytes_kernel_reads_any_alignment(shift: int, point_step: int) -> None:
    from svcctl.core.bags.pointcloud2 import decode_xyz_bytes_kernel, decode_xyz_kernel

    rng = np.random.default_rng(point_step + shift)
    h, w = 9, 14
    pts = random_cloud(rng, (h, w), np.float32)
    records = np.zeros((h * w, point_step), dtype=np.uint8)
    records[:, :12] = pts.reshape(-1, 3).astype("<f4").view(np.uint8).reshape(-1, 12)
    raw = np.zeros(records.size + shift, dtype=np.uint8)
    raw[shift:] = records.reshape(-1)
    buf = raw[shift:]  # message data at an arbitrary address, as rosbags hands ROS 1 data over
    k = 2
    out = np.empty((-(-h // k), -(-w // k), 3), dtype=np.float32)
    decode_xyz_bytes_kernel(buf, 0, k * w * point_step, k * point_step, out)
    want = np.empty_like(out)
    decode_xyz_kernel(np.ascontiguousarray(pts[::k, ::k]), want)
    np.testing.assert_array_equal(out, want)


def test_the_depth_camera_kernels_render_the_numpy_references_bit_for_bit() -> None:
    from svcctl.core.config.pipeline import resolve_pipeline
    from svcctl.core.robot.body import RobotBody
    from svcctl.core.sensing.depth_camera import DepthCamera
    from svcctl.core.sensing.human import UrdfHuman

    r = resolve_pipeline(None)
    body, human = RobotBody(r.robot), UrdfHuman(r.scenario.human)  # type: ignore[arg-type]
    rng = np.random.default_rng(7)
    lens = r.sensor.extrinsic.matrix()[:3, 3]  # type: ignore[union-attr]
    hits = too_close = 0
    for trial in range(24):
        robot = body.capsules(rng.uniform(LIM.q_min, LIM.q_max))
        person = human.capsules(float(rng.uniform(0.0, 26.0)))
        a = np.concatenate([person.a, robot.a])
        b = np.concatenate([person.b, robot.b])
        rad = np.concatenate([person.radius, robot.radius])
        if trial % 3 == 0:  # capsules near the lens, some crossing the camera plane
            a = np.concatenate([a, lens + rng.uniform(-0.8, 0.8, (4, 3)) - [0.0, 0.0, 0.6]])
            b = np.concatenate([b, lens + rng.uniform(-0.8, 0.8, (4, 3)) - [0.0, 0.0, 0.3]])
            rad = np.concatenate([rad, rng.uniform(0.01, 0.3, 4)])
        fast, ref = DepthCamera(r.sensor, seed=trial), DepthCamera(r.sensor, seed=trial)
        ref.compiled = False
        for noise in (True, False):
            got, want = fast.render(a, b, rad, noise=noise), ref.render(a, b, rad, noise=noise)
            np.testing.assert_array_equal(got.view(np.uint32), want.view(np.uint32))
        depth = fast.render_depth(a, b, rad, floor=False)
        np.testing.assert_array_equal(depth, ref.render_depth(a, b, rad, floor=False))
        hits += int(np.isfinite(depth).sum())
        too_close += int(np.isnan(fast.render(a, b, rad, noise=False)[..., 2]).sum())
    assert hits > 10_000
    assert too_close > 0


def test_the_rects_kernel_bounds_capsules_as_screen_rects_does() -> None:
    from svcctl.core.config.pipeline import resolve_pipeline
    from svcctl.core.sensing.depth_camera import DepthCamera

    r = resolve_pipeline(None)
    cam = DepthCamera(r.sensor, seed=0)
    lens = r.sensor.extrinsic.matrix()[:3, 3]  # type: ignore[union-attr]
    rng = np.random.default_rng(1)
    near = whole = 0
    for _ in range(600):
        k = int(rng.integers(1, 12))
        a = lens + rng.uniform(-3.0, 3.0, (k, 3)) - [0.0, 0.0, rng.uniform(0.0, 3.5)]
        b = a + rng.uniform(-1.0, 1.0, (k, 3))
        a_s, b_s, rad = cam.to_sensor(a), cam.to_sensor(b), rng.uniform(0.0, 0.4, k)
        want, got = cam.screen_rects(a_s, b_s, rad), cam._rects_fast(a_s, b_s, rad)
        for f in ("capsule", "r0", "r1", "c0", "c1"):
            np.testing.assert_array_equal(getattr(got, f), getattr(want, f))
        near += bool((np.minimum(a_s[:, 2], b_s[:, 2]) - rad < cam._eps).any())
        whole += int(np.sum((got.r1 - got.r0) * (got.c1 - got.c0) == cam.width * cam.height))
    assert near > 50
    assert whole > 20


def test_the_observe_kernel_marks_the_cells_of_the_ray_by_ray_reference() -> None:
    from svcctl.core.config.pipeline import resolve_pipeline
    from svcctl.core.robot.body import RobotBody
    from svcctl.core.robot.workspace import Circle
    from svcctl.core.sensing.synthetic import RenderedSource, make_people

    r = resolve_pipeline(None)
    src = RenderedSource(r, make_people(r.scenario.people), Circle((0.28, 0.0), 0.46), 0)
    grid, T, cfg = src.perception.free_space, src.perception.base_T_sensor, src.perception.config
    assert grid is not None
    assert src.camera is not None
    body, rng = RobotBody(r.robot), np.random.default_rng(4)
    for trial in range(12):
        robot = body.capsules(rng.uniform(LIM.q_min, LIM.q_max))
        person = src.human[0].capsules(float(rng.uniform(0.0, 26.0)))  # type: ignore[index]
        cloud = src.camera.render(
            np.concatenate([person.a, robot.a]), np.concatenate([person.b, robot.b]),
            np.concatenate([person.radius, robot.radius]),
        )  # fmt: skip
        if trial % 2:  # holes, and rays beyond the range ("nothing within range")
            flat = cloud.reshape(-1, 3)
            flat[rng.choice(flat.shape[0], flat.shape[0] // 4, replace=False)] = np.nan
            flat[rng.choice(flat.shape[0], 500, replace=False)] *= 3.0
        for shape in (cloud, cloud.reshape(-1, 3)[::7]):  # organized (ray stride) and flat
            grid.reset()
            got = grid.observe(shape, T, cfg.range_min_m, cfg.range_max_m)
            fast = grid.grid.copy()
            grid.reset()
            want = grid.observe_reference(shape, T, cfg.range_min_m, cfg.range_max_m)
            assert got == want
            np.testing.assert_array_equal(fast, grid.grid)
            assert 0 < int(np.count_nonzero(fast)) < fast.size


def test_the_free_space_halves_on_two_threads_mark_the_grid_of_one_pass(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """FreeSpaceGrid.observe splits a frame's rows between two threads (a union of marks):
    the grid and counts equal the single pass's, at every split size and stride."""
    from svcctl.core.config.pipeline import resolve_pipeline
    from svcctl.core.perception import visibility
    from svcctl.core.robot.workspace import Circle
    from svcctl.core.sensing.synthetic import RenderedSource, make_people

    r = resolve_pipeline(None)
    src = RenderedSource(r, make_people(r.scenario.people), Circle((0.28, 0.0), 0.46), 0)
    grid, T, cfg = src.perception.free_space, src.perception.base_T_sensor, src.perception.config
    assert grid is not None
    assert src.camera is not None
    vis = grid.config
    monkeypatch.setattr(visibility, "_idle_core", lambda: True)  # split even on a busy machine
    person = src.human[0].capsules(6.0)  # type: ignore[index]
    cloud = src.camera.render(person.a, person.b, person.radius)
    rng = np.random.default_rng(5)
    flat = cloud.reshape(-1, 3)
    flat[rng.choice(flat.shape[0], flat.shape[0] // 5, replace=False)] = np.nan
    for rows in (cloud, cloud[:3], cloud[:, :40], cloud[1:]):  # odd and tiny heights too
        for stride in (1, 2, 3):
            grid.config = vis.model_copy(update={"ray_stride": stride})
            monkeypatch.setattr(visibility, "SPLIT_RAYS", 0)
            grid.reset()
            one = grid.observe(rows, T, cfg.range_min_m, cfg.range_max_m)
            want = grid.grid.copy()
            monkeypatch.setattr(visibility, "SPLIT_RAYS", 1)
            grid.reset()
            two = grid.observe(rows, T, cfg.range_min_m, cfg.range_max_m)
            assert two == one
            np.testing.assert_array_equal(grid.grid, want)
            assert np.count_nonzero(want) > 0
    assert visibility._second is not None  # the second thread did run
    grid.config = vis


def test_the_free_space_splits_only_when_another_core_is_idle(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from svcctl.core.perception import visibility

    monkeypatch.setattr(visibility, "_cores", lambda: 2)
    monkeypatch.setattr(visibility.os, "getloadavg", lambda: (0.9, 1.0, 1.0))
    assert visibility._second_thread() is not None  # one busy process: the other core is idle
    monkeypatch.setattr(visibility.os, "getloadavg", lambda: (1.8, 1.0, 1.0))
    assert visibility._second_thread() is None  # two busy processes (a campaign's workers)
    monkeypatch.setattr(visibility, "_cores", lambda: 1)
    monkeypatch.setattr(visibility.os, "getloadavg", lambda: (0.0, 0.0, 0.0))
    assert visibility._second_thread() is None  # one core
    monkeypatch.setattr(visibility, "_cores", lambda: 2)
    monkeypatch.setattr(visibility, "SPLIT_RAYS", 0)
    assert visibility._second_thread() is None  # switched off


def test_the_columns_kernel_finds_the_robot_columns_of_the_numpy_reference() -> None:
    from svcctl.core.config.pipeline import resolve_pipeline
    from svcctl.core.perception.visibility import FreeSpaceGrid, VisibilityConfig
    from svcctl.core.robot.body import RobotBody
    from svcctl.core.robot.workspace import Circle

    r = resolve_pipeline(None)
    grid = FreeSpaceGrid(VisibilityConfig(), Circle((0.28, 0.0), 0.9))
    body, rng = RobotBody(r.robot), np.random.default_rng(9)
    cells = np.arange(grid.shape[0] * grid.shape[1], dtype=np.int64)
    found = 0
    for _ in range(20):
        robot = body.capsules(rng.uniform(LIM.q_min, LIM.q_max))
        grid.compiled = True
        got = grid.robot_columns(cells, robot)
        grid.compiled = False
        want = grid.robot_columns(cells, robot)
        np.testing.assert_array_equal(got, want)
        found += int(got.sum())
    assert found > 100


def test_the_near_kernel_is_carry_inside_s_distance_test() -> None:
    from svcctl.core.perception.visibility import near_kernel

    rng = np.random.default_rng(10)
    hits = 0
    for _ in range(300):
        xy = rng.uniform(-1.0, 1.0, (int(rng.integers(1, 300)), 2))
        kept = rng.uniform(-1.0, 1.0, (int(rng.integers(1, 300)), 2))
        if rng.random() < 0.3:  # cells exactly on the reach
            kept[0] = xy[0] + [0.3, 0.4]
        reach = float(rng.choice([0.05, 0.5, float(np.hypot(0.3, 0.4))]))
        near = np.zeros(xy.shape[0], dtype=bool)
        near_kernel(xy, kept, reach, near)
        d = xy[:, None, :] - kept[None, :, :]
        want = np.min(np.einsum("ijk,ijk->ij", d, d), axis=1) <= reach * reach
        np.testing.assert_array_equal(near, want)
        hits += int(near.sum())
    assert hits > 1000


def test_the_hull_prefilter_kernel_keeps_the_points_of_its_reference() -> None:
    from svcctl.core.perception.ellipse import hull_prefilter_kernel, hull_prefilter_reference

    rng = np.random.default_rng(12)
    dropped = 0
    for trial in range(60):
        n = int(rng.integers(1, 800))
        p = rng.normal(size=(n, 2)) * rng.uniform(0.05, 1.0, 2)
        if trial % 4 == 0:  # a grid: ties in x and y, vertical hull edges
            p = np.round(p * 20.0) / 20.0
        cols = int(rng.integers(1, 130))
        keep = np.empty(n, dtype=np.bool_)
        m = hull_prefilter_kernel(p, cols, keep)
        want = hull_prefilter_reference(p, cols)
        np.testing.assert_array_equal(keep, want)
        assert m == int(want.sum())
        dropped += n - m
    assert dropped > 3_000
    one = np.zeros((5, 2))  # no width: everything kept
    np.testing.assert_array_equal(hull_prefilter_reference(one, 8), np.ones(5, dtype=bool))


def test_the_clustering_kernel_labels_as_the_numpy_reference() -> None:
    from svcctl.core.perception.clustering import cluster_xy, cluster_xy_reference

    rng = np.random.default_rng(8)
    for trial in range(200):
        n = int(rng.integers(1, 400))
        blobs = rng.normal(size=(int(rng.integers(1, 6)), 2)) * 2.0
        p = blobs[rng.integers(0, blobs.shape[0], n)] + rng.normal(size=(n, 2)) * 0.2
        p = np.column_stack([p, rng.normal(size=n)])
        if trial % 5 == 0:  # exact cell edges and duplicated points
            p[: n // 2, :2] = np.round(p[: n // 2, :2] / 0.15) * 0.15
        tol, k = float(rng.choice([0.05, 0.15, 0.4])), int(rng.integers(1, 8))
        got, want = cluster_xy(p, tol, k), cluster_xy_reference(p, tol, k)
        np.testing.assert_array_equal(got.labels, want.labels)
        np.testing.assert_array_equal(got.sizes, want.sizes)
    with pytest.raises(ValueError, match="too far from the origin"):
        cluster_xy(np.array([[1e12, 0.0, 0.0]]), 0.1)


@pytest.mark.parametrize("robot", ["franka-panda", "ur5"])
def test_workspace_excess_kernel_is_the_python_loop(robot: str) -> None:
    """svcctl.core.run.monitor.workspace_excess_m compiled (the robot's own forward kinematics)
    against its Python loop over body_excess_m (pinocchio): rows near, across and far from the
    circle, so both the exact rows and the skipped ones are compared."""
    from svcctl.core.robot.body import RobotBody
    from svcctl.core.robot.workspace import Circle
    from svcctl.core.run.monitor import workspace_excess_m

    profile = load_robot_profile(robot)
    lim, body = profile.arrays(), RobotBody(profile)
    assert body.chain is not None
    rng = np.random.default_rng(0)
    q = np.cumsum(rng.normal(scale=2e-3, size=(1500, lim.n)), axis=0) + 0.5 * (
        lim.q_min + lim.q_max
    )
    qd = np.gradient(q, axis=0) / DT
    for circle in (Circle((0.1, 0.0), 0.6), Circle((0.3, 0.1), 1.5), Circle((0.0, 0.0), 0.2)):
        fast = workspace_excess_m(q, qd, body, circle, DT)
        body.chain = None  # the reference: the same loop in Python, pinocchio's kinematics
        ref = workspace_excess_m(q, qd, body, circle, DT)
        body.chain = revolute_chain_tables(body.model)
        np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("robot", ["franka-panda", "xarm7"])
def test_body_excess_rows_is_body_excess_m_at_every_row(robot: str) -> None:
    """The compiled rows (workspace_excess_kernel, no row skipped) against body_excess_m
    (pinocchio) row by row, inside and outside the circle: the same bits on this build."""
    from svcctl.core.robot.body import RobotBody
    from svcctl.core.robot.workspace import Circle
    from svcctl.core.run.monitor import body_excess_m, body_excess_rows

    profile = load_robot_profile(robot)
    lim, body = profile.arrays(), RobotBody(profile)
    q = lim.q_min + np.random.default_rng(1).uniform(size=(400, lim.n)) * (lim.q_max - lim.q_min)
    signs = set()
    for circle in (Circle((0.28, 0.01), 0.46), Circle((0.1, 0.0), 0.9)):
        ref = np.array([body_excess_m(body, x, circle) for x in q])
        got = body_excess_rows(body, q, circle)
        signs |= set(np.sign(ref).tolist())
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)  # round-off only
    assert signs == {-1.0, 1.0}  # rows inside and outside a circle
    assert body_excess_rows(body, q[:0], circle).shape == (0,)


@pytest.mark.parametrize("robot", ["franka-panda", "ur5", "xarm7", "z1"])
def test_the_capsules_kernel_poses_the_body_as_pinocchio_and_numpy_do(robot: str) -> None:
    """RobotBody.capsules (capsules_kernel: the compiled forward kinematics) against
    capsules_reference (pinocchio, einsum) at random configurations: the same bits."""
    from svcctl.core.robot.body import RobotBody

    profile = load_robot_profile(robot)
    lim, body = profile.arrays(), RobotBody(profile)
    assert body.chain is not None  # every bundled robot is a serial revolute chain
    q = lim.q_min + np.random.default_rng(2).uniform(size=(500, lim.n)) * (lim.q_max - lim.q_min)
    for x in q:
        got, ref = body.capsules(x), body.capsules_reference(x)
        assert got.a.tobytes() == ref.a.tobytes()
        assert got.b.tobytes() == ref.b.tobytes()
        assert got.radius is ref.radius
        assert got.names == ref.names
    assert np.ptp(got.a, axis=0).min() > 0.0  # the capsules are not all at one place
    with pytest.raises(ValueError, match="finite joint positions"):
        body.capsules(np.full(lim.n, np.nan))


def test_the_one_cholesky_matches_its_references_and_refuses_an_indefinite_matrix() -> None:
    rng = np.random.default_rng(3)
    for n in (1, 3, 7):
        B = rng.normal(size=(n, n))
        M = B @ B.T + 0.1 * np.eye(n)
        L = np.zeros((n, n))
        assert cholesky_kernel(M, L)
        ref = cholesky_factor(M)
        assert ref is not None
        np.testing.assert_allclose(L, ref, atol=1e-12)
        b, x = rng.normal(size=n), np.zeros(n)
        cholesky_solve_kernel(L, b, x)
        np.testing.assert_allclose(x, cholesky_solve(ref, b), atol=1e-10)
        np.testing.assert_allclose(x, cho_solve((ref, True), b), atol=1e-10)  # and scipy's
        np.testing.assert_allclose(M @ x, b, atol=1e-9)
    indefinite = np.array([[1.0, 2.0], [2.0, 1.0]])
    assert not cholesky_kernel(indefinite, np.zeros((2, 2)))
    assert cholesky_factor(indefinite) is None


REF = re.compile(r":(?:func|meth|class):`~?([\w.]+)`")

#: Kernels without a readable svcctl reference, with what their tests compare them with.
WITHOUT_REFERENCE: dict[str, str] = {}


def _kernels() -> list[tuple[ModuleType, str, Any]]:
    found = []
    for info in pkgutil.walk_packages(svcctl.core.__path__, "svcctl.core."):
        mod = importlib.import_module(info.name)
        for name, obj in vars(mod).items():
            if (
                isinstance(obj, numba.core.registry.CPUDispatcher)
                and obj.py_func.__module__ == mod.__name__
                and not name.startswith("_")
            ):
                found.append((mod, name, obj))
    return found


def _resolve(ref: str, mod: ModuleType) -> Any:
    parts = ref.split(".")
    if parts[0] == "svcctl":
        for i in range(len(parts), 1, -1):
            try:
                obj: Any = importlib.import_module(".".join(parts[:i]))
            except ImportError:
                continue
            for p in parts[i:]:
                obj = getattr(obj, p, None)
            return obj
        return None
    obj = mod
    for p in parts:
        obj = getattr(obj, p, None)
    return obj


def test_every_kernel_and_its_reference_name_each_other() -> None:
    kernels = _kernels()
    assert len(kernels) > 30  # the walk found the package's kernels
    unpaired = []
    for mod, name, kernel in kernels:
        full = f"{mod.__name__}.{name}"
        if full in WITHOUT_REFERENCE:
            continue
        refs = [_resolve(r, mod) for r in REF.findall(kernel.py_func.__doc__ or "")]
        refs = [
            r for r in refs if callable(r) and not isinstance(r, numba.core.registry.CPUDispatcher)
        ]
        if not any(name in (inspect.getdoc(r) or "") for r in refs):
            unpaired.append(full)
    assert unpaired == []
    assert set(WITHOUT_REFERENCE) <= {f"{m.__name__}.{n}" for m, n, _ in kernels}


def test_no_module_is_named_for_a_technique() -> None:
    """The kernels live with their concepts: no ``fast``/``kernels`` module groups them."""
    names = {
        info.name.rsplit(".", 1)[-1]
        for info in pkgutil.walk_packages(svcctl.core.__path__, "svcctl.core.")
    }
    assert names & {"fast", "kernels", "numba_kernels", "jit_kernels"} == set()
