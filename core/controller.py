r"""The paper's optimisation-based controller (Section III, Eq. 7-10), one step per period.

Each period, from the robot's measured state (q, qd, qdd) and the assumed separation d_s:

1. Eq. 7: :math:`v_{des} = \mathrm{diag}(k_p)(x_{traj} \ominus x) + s\,v_{traj}`.
2. Eq. 9: :math:`\dot q_{reg} = k_{p,reg} (q_{reg} - q)`, :math:`q_{reg} = (q_{max}+q_{min})/2`.
3. :math:`t_{col} = d_s / v_h`, Eq. 4 :math:`t'_{stop} = \max(0, t_{col} - \Delta t)` (the
   measurement's age, Eq. 4's :math:`t_{acq}`, is already in d_s: see
   :mod:`svcctl.core.separation`), Eq. 5 :math:`|\dot q_{brake}|` (logged, the safe band), and
   the executable braking bounds of :mod:`svcctl.core.safe_bounds`.
4. Time scaling (the rule this implementation adds): Eq. 10's unconstrained minimiser is
   linear in :math:`v_{des}`, so it splits into a feedback part and the joint velocity
   :math:`u_{ff}` the trajectory's feed-forward twist needs. Then
   :math:`s = \min(1, \min_i |\dot q_{brake,i}| / |u_{ff,i}|)`: the share of the
   trajectory's speed that Eq. 5's band allows. :math:`s` may fall at once and rises at most
   :math:`\Delta t / 0.2` per period. The trajectory clock advances by :math:`s \Delta t`.
5. Eq. 10: if the minimiser with the scaled :math:`v_{des}` is inside the box it is the QP's
   solution; otherwise the box QP is solved (piqp by default). An infeasible box, a failed
   solver or a solution outside the box gives the fastest admissible deceleration instead.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from svcctl.core.braking import braking_velocity_limits
from svcctl.core.errors import SolverError
from svcctl.core.kinematics import Kinematics, Pose, pose_error
from svcctl.core.pipeline import ControllerConfig
from svcctl.core.qp import BoxQP, BoxSolver, build_qp, make_solver
from svcctl.core.robot_profile import RobotProfile
from svcctl.core.safe_bounds import braking_command, command_bounds
from svcctl.core.trajectory import Trajectory

FloatArray = NDArray[np.float64]

#: A baseline's rule (svcctl.core.baselines): separation [m], joint velocities -> s in [0, 1].
SpeedOverride = Callable[[float, FloatArray], float]

#: Time scaling recovers from 0 to 1 in no less than this [s] (it may fall at once).
TIME_SCALE_RISE_S = 0.2


@dataclass
class StepResult:
    """What one controller period produced (arrays are owned by the caller)."""

    command: FloatArray  # next joint velocity [rad/s], (n,)
    qd_brake: FloatArray  # Eq. 5 band [rad/s], (n,)
    lower: FloatArray  # box of Eq. 10 [rad/s], (n,)
    upper: FloatArray
    t_col_s: float
    t_stop_available_s: float
    time_scale: float
    tracking_error_m: float
    v_des_m_s: float  # |linear part of v_des| [m/s]
    safe_bound_binds: bool
    fallback: str | None  # why the braking fallback was used, or None


class Controller:
    """Eq. 7-10 with a reused QP workspace; ``tau`` is the trajectory clock [s]."""

    def __init__(
        self,
        profile: RobotProfile,
        kinematics: Kinematics,
        trajectory: Trajectory,
        config: ControllerConfig,
        solver: BoxSolver | None = None,
        speed_override: SpeedOverride | None = None,
    ) -> None:
        self.lim = profile.arrays()
        self.kin = kinematics
        self.traj = trajectory
        self.cfg = config
        self.dt = config.dt_s
        self.k_p = np.asarray(config.k_p, dtype=np.float64)
        self.q_reg = 0.5 * (self.lim.q_max + self.lim.q_min)
        self.solver = solver or make_solver(config.solver, self.lim.n)
        if config.mode != "adaptive" and speed_override is None:
            raise ValueError(f"controller mode {config.mode!r} needs its speed override")
        self.speed_override = speed_override
        self.tau = 0.0
        n = self.lim.n
        self._qp = BoxQP(np.zeros((n, n), order="F"), np.zeros(n), np.zeros(n), np.zeros(n))
        self._v_traj = np.zeros(6)
        self._rhs = np.zeros((n, 2))
        self.time_scale = 1.0
        self._target = Pose(trajectory.R, np.zeros(3))

    def step(
        self, q: FloatArray, qd: FloatArray, qdd: FloatArray, separation_m: float
    ) -> StepResult:
        cfg, lim, dt = self.cfg, self.lim, self.dt
        self.kin.update(q)
        pose = self.kin.pose()
        J = self.kin.jacobian()
        p_traj, v_lin, _ = self.traj.sample(self.tau)
        self._target = Pose(self.traj.R, p_traj)
        e = pose_error(self._target, pose)
        self._v_traj[:3] = v_lin

        # Eq. 4-5 (t_acq is already in the aged separation).
        t_col = separation_m / cfg.v_h_m_s if separation_m == separation_m else 0.0
        t_avail = max(0.0, t_col - dt)
        qd_brake = braking_velocity_limits(t_avail, lim)
        pinned_note: str | None = None
        adaptive = cfg.mode == "adaptive"
        safe = adaptive and cfg.safe_bounds and cfg.sabotage != "ignore-bounds"
        if cfg.sabotage == "misprinted-eq5" and safe:
            # The seed's Eq. 5, clipped naively: (t' - 2.5 / j) * a, no acceleration awareness.
            band = np.clip((t_avail - 2.5 / lim.qddd_max) * lim.qdd_max, 0.0, lim.qd_max)
            b = command_bounds(
                qd, qdd, np.inf, lim.qdd_max, lim.qddd_max, lim.qd_max, dt, safe=False
            )
            lower = np.maximum(b.lower, -band)
            upper = np.minimum(b.upper, band)
            feasible = bool(np.all(lower <= upper))
            safe_lo, safe_hi = -band, band
        else:
            b = command_bounds(
                qd,
                qdd,
                t_avail,
                lim.qdd_max,
                lim.qddd_max,
                lim.qd_max,
                dt,
                q=q,
                q_min=lim.q_min,
                q_max=lim.q_max,
                position_margin=cfg.position_margin_rad,
                safe=safe,
            )
            lower, upper, feasible = b.lower, b.upper, b.feasible
            safe_lo, safe_hi = b.safe_lower, b.safe_upper
            if b.pinned.any() and b.time_left_s > 2.0 * dt:
                pinned_note = "joints " + ",".join(str(i + 1) for i in np.flatnonzero(b.pinned))

        # Eq. 10 without bounds, split into its feedback and feed-forward parts (same H).
        qd_reg = cfg.k_p_reg * (self.q_reg - q)
        v_fb = self.k_p * e
        qp = build_qp(J, v_fb, qd_reg, cfg.w_reg, lower, upper, out=self._qp)
        self._rhs[:, 0] = -qp.g
        self._rhs[:, 1] = 2.0 * (J.T @ self._v_traj)
        X = np.linalg.solve(qp.H, self._rhs)
        u_fb, u_ff = X[:, 0], X[:, 1]
        # Time scaling: the share of the trajectory's joint speed that Eq. 5's band allows;
        # it falls at once and recovers at most 1 / TIME_SCALE_RISE_S per second.
        need = np.abs(u_ff)
        s_band = float(np.min(np.where(need > 1e-12, qd_brake / np.maximum(need, 1e-12), np.inf)))
        if not adaptive:  # a baseline: its speed override replaces the band (baselines.py)
            assert self.speed_override is not None
            s_band = self.speed_override(separation_m, qd)
        s = min(1.0, s_band, self.time_scale + dt / TIME_SCALE_RISE_S)
        s = max(s, 0.0)
        u: FloatArray = u_fb + s * u_ff
        qp.g -= s * self._rhs[:, 1]
        binds = s < 1.0 or bool(np.any(u > safe_hi) or np.any(u < safe_lo))
        self.time_scale = s
        fallback = None
        if pinned_note is not None:
            fallback = f"no admissible command for {pinned_note}: braking them at the limit"
        if not feasible:
            s = 0.0
            fallback = "infeasible bounds"
        elif np.all(u >= lower) and np.all(u <= upper) and np.all(np.isfinite(u)):
            command = u
        else:
            try:
                command = self.solver.solve(qp)
            except SolverError as exc:
                fallback = str(exc)
        if fallback is not None and (not feasible or pinned_note is None):
            command = braking_command(qd, qdd, lim.qdd_max, lim.qddd_max, dt)
        self.tau = min(self.tau + s * dt, self.traj.duration_s)
        return StepResult(
            command=command,
            qd_brake=qd_brake,
            lower=lower,
            upper=upper,
            t_col_s=t_col,
            t_stop_available_s=t_avail,
            time_scale=s,
            tracking_error_m=float(np.linalg.norm(e[:3])),
            v_des_m_s=float(np.linalg.norm(v_fb[:3] + s * self._v_traj[:3])),
            safe_bound_binds=binds,
            fallback=fallback,
        )
