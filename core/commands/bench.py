"""`svcctl bench`: measured speed on this machine (issue #6).

- ``controller_step_us``: one full controller period (kinematics + Jacobian, braking bounds,
  QP build and solve, time scaling) on states recorded from the default scenario (person
  approaching, bounds active and inactive), with the default solver; ``solvers``: the same
  with the box QP solved every period, for every installed qpsolvers backend;
- ``plain_step_us``, the baseline the speed-up is stated against: the same period written
  plainly and competently (:func:`plain_step`): pinocchio forward kinematics and Jacobian,
  Eq. 4-5's band as the box in numpy, Eq. 10 solved every period by piqp's
  dense solver with its workspace reused; ``minimal_step_us`` beside it (:func:`minimal_step`):
  kinematics and ``qpsolvers.solve_qp`` with no bounds at all, the floor of any implementation
  that solves a QP each period; ``speedup_vs_plain`` = plain / controller step (medians);
- ``loop_period_us``: one whole simulated period of ``svcctl simulate`` with the ideal sensor
  (sensor schedule, separation, controller, kinematic robot, events, logging), the mean over
  each block of 1000 periods of the default run (median and p99 over the blocks);
- ``case_s``: one default-scenario case with the ideal sensor in a warm process: the nominal
  reference run, the run and its report document (no plots, no CSV, nothing written);
- ``perception_ms``: a 512x424 organized Kinect v2 cloud with 30% NaN (person, robot, floor)
  to separation, with the default pipeline's perception settings;
- ``simulate_realtime_factor``: simulated seconds per wall second of the default pipeline with
  the ``ideal`` and ``kinect-v2`` sensors (one run, the nominal reference excluded);
- ``replay_realtime_factor``: replaying a Kinect v2 recording made by ``svcctl record``.

Medians and 99th percentiles over many repetitions after a warm-up; timing uses
``time.perf_counter``. No result is asserted anywhere: the numbers are reported.
"""

from __future__ import annotations

import math
import os
import platform
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..braking.capability import braking_velocity_limits
from ..config.pipeline import ResolvedPipeline, resolve_pipeline
from ..control.controller import Controller
from ..control.trajectory import build_trajectory
from ..perception.pipeline import Perception
from ..robot.body import RobotBody
from ..robot.kinematics import Kinematics, Pose, pose_error
from ..robot.workspace import Circle
from ..run.simulation import run_pipeline, simulate
from ..sensing.depth_camera import DepthCamera
from ..sensing.faults import drop_points
from ..sensing.human import CylinderHuman
from ..sensing.synthetic import perception_settings

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Timing:
    median: float
    p99: float

    def as_dict(self) -> dict[str, float]:
        return {"median": round(self.median, 3), "p99": round(self.p99, 3)}


def _time(fn: Callable[[int], object], n: int, warmup: int, scale: float) -> Timing:
    for k in range(warmup):
        fn(k)
    out = np.empty(n)
    for k in range(n):
        t0 = time.perf_counter()
        fn(k)
        out[k] = time.perf_counter() - t0
    return Timing(float(np.median(out)) * scale, float(np.percentile(out, 99)) * scale)


@dataclass(frozen=True)
class RecordedStates:
    q: FloatArray
    qd: FloatArray
    qdd: FloatArray
    separation_m: FloatArray
    tau: FloatArray


def recorded_states(resolved: ResolvedPipeline, n: int) -> RecordedStates:
    """The first ``n`` periods of the default scenario's run (ideal sensor): the robot's states
    and the separation the controller saw, in order, so a fresh controller fed with them goes
    through exactly that run (person far, approaching, close, leaving)."""
    ideal = resolve_pipeline(resolved.source, {"sensor": "ideal"})
    run = run_pipeline(ideal).run
    c = run.columns
    sl = slice(0, min(n, len(c["t_s"])))

    def cols(prefix: str) -> FloatArray:
        return np.column_stack([c[f"{prefix}_{i}"][sl] for i in range(1, resolved.robot.n + 1)])

    return RecordedStates(
        cols("q"), cols("qd"), cols("qdd"), c["separation_m"][sl], c["task_progress"][sl]
    )


def controller_timing(
    resolved: ResolvedPipeline, states: RecordedStates, solver: str, always_solve: bool, n: int
) -> Timing:
    cfg = resolved.config.controller.model_copy(update={"solver": solver})
    kin = Kinematics(resolved.robot)
    traj = build_trajectory(resolved.config.trajectory)
    ctl = Controller(resolved.robot, kin, traj, cfg)
    ctl.always_solve = always_solve
    m = len(states.separation_m)

    def one(k: int) -> None:
        i = k % m
        if i == 0:  # start the run again: a fresh trajectory clock and time scale
            ctl.tau, ctl.time_scale = 0.0, 1.0
        ctl.step(states.q[i], states.qd[i], states.qdd[i], float(states.separation_m[i]))

    return _time(one, n, warmup=min(200, n), scale=1e6)


class PlainStep:
    """The plain, competent controller period: the baseline ``speedup_vs_plain`` is measured to.

    What a careful engineer writes first, without numba: pinocchio's forward kinematics and
    frame Jacobian, the pose error on SE(3), Eq. 7 and Eq. 9, Eq. 4 and Eq. 5's band as the box
    (with the velocity limits and the rate limiter's one-period reach), the Hessian and gradient
    of Eq. 10, and piqp's dense solver set up once and updated in place every period. It solves
    the QP every period (it does not know when the box is inactive) and does less than
    :class:`Controller`: no executable braking bounds (the band alone), no position limits, no
    time scaling, so the speed-up against it understates the controller's.
    """

    def __init__(self, resolved: ResolvedPipeline) -> None:
        import piqp

        self.cfg = resolved.config.controller
        self.lim = resolved.robot.arrays()
        self.kin = Kinematics(resolved.robot)
        self.traj = build_trajectory(resolved.config.trajectory)
        self.k_p = np.array(self.cfg.k_p)
        self.q_reg = 0.5 * (self.lim.q_min + self.lim.q_max)  # Eq. 9 (erratum corrected)
        self.solver = piqp.DenseSolver()
        self.solver.settings.verbose = False
        self.solver.settings.eps_abs = 1e-10  # the controller's accuracy: a fair comparison
        self.solver.settings.eps_rel = 1e-10
        self.ready = False

    def step(
        self, q: FloatArray, qd: FloatArray, qdd: FloatArray, d_m: float, tau: float
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """One period from the state and the separation ``d_m`` [m] at trajectory phase ``tau``
        in [0, 1]; returns the QP (P, c, lower, upper) and piqp's solution [rad/s]."""
        cfg, lim = self.cfg, self.lim
        self.kin.update(q)
        J = self.kin.jacobian()  # (6, n)
        p_t, v_lin, _ = self.traj.sample(tau * self.traj.duration_s)
        e = pose_error(Pose(self.traj.R, p_t), self.kin.pose())
        v_des = self.k_p * e + np.concatenate([v_lin, np.zeros(3)])  # Eq. 7
        t_avail = max(0.0, d_m / cfg.v_h_m_s - cfg.dt_s)  # Eq. 4 (t_acq aged into d_m)
        qd_brake = braking_velocity_limits(t_avail, lim)  # Eq. 5's band [rad/s]
        # The box of Eq. 10: the band, the velocity limits and what the rate limiter reaches in
        # one period (acceleration and jerk), all in numpy.
        dt, A, Jm = cfg.dt_s, lim.qdd_max, lim.qddd_max
        lo = np.maximum(np.maximum(-qd_brake, -lim.qd_max), qd + np.maximum(-A, qdd - Jm * dt) * dt)
        hi = np.minimum(np.minimum(qd_brake, lim.qd_max), qd + np.minimum(A, qdd + Jm * dt) * dt)
        hi = np.maximum(hi, lo)
        qd_reg = cfg.k_p_reg * (self.q_reg - q)  # Eq. 9
        P = 2.0 * (J.T @ J + cfg.w_reg * np.eye(lim.n))  # Eq. 10, (n, n)
        c = -2.0 * (J.T @ v_des + cfg.w_reg * qd_reg)  # (n,)
        if not self.ready:
            self.solver.setup(P=P, c=c, x_l=lo, x_u=hi)
            self.ready = True
        else:
            self.solver.update(P=P, c=c, x_l=lo, x_u=hi)
        self.solver.solve()
        return P, c, lo, hi, np.asarray(self.solver.result.x, dtype=np.float64)


def plain_timing(resolved: ResolvedPipeline, states: RecordedStates, n: int) -> Timing:
    """:class:`PlainStep` fed the same recorded periods as the controller, in order."""
    plain = PlainStep(resolved)
    m = len(states.separation_m)

    def one(k: int) -> None:
        i = k % m
        plain.step(
            states.q[i], states.qd[i], states.qdd[i], float(states.separation_m[i]),
            float(states.tau[i]),
        )  # fmt: skip

    return _time(one, n, warmup=min(200, n), scale=1e6)


def minimal_timing(resolved: ResolvedPipeline, states: RecordedStates, n: int) -> Timing:
    """The floor: kinematics, Jacobian and ``qpsolvers.solve_qp`` with no bounds and nothing
    else (no braking math, no pose error): any controller that solves a QP costs at least this.
    """
    import qpsolvers

    cfg = resolved.config.controller
    kin = Kinematics(resolved.robot)
    n_q = resolved.robot.n
    v_des = np.zeros(6)
    m = len(states.separation_m)

    def one(k: int) -> None:
        kin.update(states.q[k % m])
        J = kin.jacobian()
        P = 2.0 * (J.T @ J + cfg.w_reg * np.eye(n_q))
        qpsolvers.solve_qp(P, -2.0 * (J.T @ v_des), solver="piqp")

    return _time(one, n, warmup=min(200, n), scale=1e6)


def loop_timing(resolved: ResolvedPipeline, duration_s: float | None) -> Timing:
    """One whole simulated period with the ideal sensor, block by block.

    ``simulate`` reports progress after every 1000th period; the time between two reports over
    the periods between them is the mean period of that block (sensor schedule, separation,
    controller, robot, events, logging: everything the loop does). Median and 99th percentile
    over the blocks (26 in the default run). Per-period stamps would need a Python call every
    period, which the loop's compiled common path (``common_periods_kernel``) does not make.
    """
    r = resolve_pipeline(resolved.source, {"sensor": "ideal"})
    circle = Circle((0.28, 0.0), 0.46)
    simulate(r, circle=circle, with_person=False, duration_s=1.0)  # compile and warm up
    stamps: list[tuple[int, float]] = []
    clock = time.perf_counter

    def report(done: int, _total: int) -> None:
        stamps.append((done, clock()))

    simulate(r, circle=circle, duration_s=duration_s, progress=report)
    k, t = np.array(stamps, dtype=np.float64).T
    keep = np.diff(k) > 0
    periods = (np.diff(t)[keep] / np.diff(k)[keep]) * 1e6
    return Timing(float(np.median(periods)), float(np.percentile(periods, 99)))


def case_seconds(resolved: ResolvedPipeline, repeat: int) -> float:
    """Wall time of one default-scenario case with the ideal sensor in a warm process: the
    nominal reference, the run, the report document (no plots, no CSV); the fastest of
    ``repeat`` after one warm-up case."""
    from ..report.writer import build_report

    r = resolve_pipeline(resolved.source, {"sensor": "ideal"})

    def case() -> None:
        out = run_pipeline(r)
        build_report(r, out.run, out.nominal.task_time_s)

    case()
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        case()
        best = min(best, time.perf_counter() - t0)
    return best


def perception_timing(resolved: ResolvedPipeline, n: int) -> Timing:
    sensor = resolved.sensor if resolved.sensor.kind == "depth_camera" else None
    if sensor is None:
        sensor = resolve_pipeline(resolved.source, {"sensor": "kinect-v2"}).sensor
    assert sensor.extrinsic is not None
    camera = DepthCamera(sensor, seed=0)
    body = RobotBody(resolved.robot)
    lim = resolved.robot.arrays()
    robot = body.capsules(0.5 * (lim.q_min + lim.q_max))
    spec = resolved.scenario.human
    assert spec is not None
    person = CylinderHuman(spec).capsules(4.0)
    cloud = camera.render_bodies(person, robot)
    cloud = drop_points(cloud, 0.3, np.random.default_rng(0))  # 30% NaN
    perception = Perception(
        perception_settings(resolved, sensor, resolved.config.perception.decimation),
        sensor.extrinsic.matrix(),
        Circle((0.28, 0.0), 0.46),
        sensor.position_uncertainty_m,
    )
    return _time(lambda _k: perception.process(cloud, robot), n, warmup=10, scale=1e3)


def simulate_rtf(resolved: ResolvedPipeline, sensor: str, duration_s: float | None) -> float:
    r = resolve_pipeline(resolved.source, {"sensor": sensor})
    circle = Circle((0.28, 0.0), 0.46)
    simulate(r, circle=circle, with_person=False, duration_s=1.0)  # compile and warm up
    t0 = time.perf_counter()
    run = simulate(r, circle=circle, duration_s=duration_s)
    wall = time.perf_counter() - t0
    return run.cycles * r.config.controller.dt_s / wall


def replay_rtf(resolved: ResolvedPipeline, duration_s: float) -> float | None:
    """Replay speed: run length / wall time of ``svcctl replay``'s code on a recording.

    The recording is a full-resolution Kinect v2 bag (512 x 424 organized clouds at 30 Hz, as
    a real driver publishes; :func:`svcctl.core.commands.record.bench_recording`) of ``duration_s``;
    the wall time is the whole :func:`svcctl.core.commands.replay.replay_bags`, nominal run included,
    after a warm-up replay of a 0.5 s recording (numba compiles or loads its kernels then).
    """
    try:
        from . import record as record_mod
        from . import replay as replay_mod
    except ImportError:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.bag"
        rec: Any = record_mod
        rep: Any = replay_mod
        warm = Path(tmp) / "warm-up.bag"
        rec.bench_recording(resolved, warm, 0.5)
        rep.bench_replay(resolved, warm)
        rec.bench_recording(resolved, path, duration_s)
        t0 = time.perf_counter()
        run = rep.bench_replay(resolved, path)
        wall = time.perf_counter() - t0
        return float(run.cycles * resolved.config.controller.dt_s / wall)


def machine_facts() -> dict[str, Any]:
    def version(name: str) -> str | None:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return None

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": version("numpy"),
        "numba": version("numba"),
        "pinocchio": version("pin"),
        "solvers": {n: version(n) for n in ("piqp", "daqp", "quadprog", "qpsolvers")},
        "platform": platform.platform(),
    }


def run_bench(
    solvers: list[str] | None = None, quick: bool = False, pipeline: str | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:  # fmt: skip
    """Every measurement of the module docstring; ``quick`` for a short run (smoke test)."""
    import qpsolvers

    say = progress or (lambda _s: None)
    resolved = resolve_pipeline(pipeline)
    n = 300 if quick else 26000
    say("recording controller states")
    states = recorded_states(resolved, 400 if quick else 26000)
    names = solvers or sorted(qpsolvers.available_solvers)
    say("controller step")
    default = resolved.config.controller.solver
    step = controller_timing(resolved, states, default, False, n)
    per_solver = {}
    for name in names:
        say(f"controller step, QP solved every period with {name}")
        per_solver[name] = controller_timing(resolved, states, name, True, n // 4).as_dict()
    say("plain competent step (pinocchio + numpy + piqp workspace)")
    plain = plain_timing(resolved, states, max(300, n // 4))
    say("minimal step (kinematics + solve_qp)")
    minimal = minimal_timing(resolved, states, max(300, n // 4))
    say("perception")
    perc = perception_timing(resolved, 30 if quick else 300)
    dur = 3.0 if quick else None
    say("simulate loop period (ideal)")
    loop = loop_timing(resolved, dur)
    say("one case (ideal, nominal reference and report)")
    case = case_seconds(resolved, 1 if quick else 3)
    say("simulate (ideal)")
    rtf_ideal = simulate_rtf(resolved, "ideal", dur)
    say("simulate (kinect-v2)")
    rtf_kinect = simulate_rtf(resolved, "kinect-v2", dur)
    say("replay")
    rtf_replay = replay_rtf(resolved, 3.0 if quick else 20.0)
    return {
        "controller_step_us": {**step.as_dict(), "solver": default},
        "solvers": per_solver,
        "plain_step_us": plain.as_dict(),
        "minimal_step_us": minimal.as_dict(),
        "speedup_vs_plain": round(plain.median / step.median, 2),
        "loop_period_us": loop.as_dict(),
        "case_s": round(case, 3),
        "perception_ms": perc.as_dict(),
        "simulate_realtime_factor": {
            "ideal": round(rtf_ideal, 2),
            "kinect-v2": round(rtf_kinect, 2),
        },
        "replay_realtime_factor": None if rtf_replay is None else round(rtf_replay, 2),
        "machine": machine_facts(),
        "quick": quick,
    }
