r"""The paper's optimisation-based controller (Section III, Eq. 7-10), one step per period.

Each period, from the robot's measured state (q, qd, qdd) and the assumed separation d_s:

1. Eq. 7: :math:`v_{des} = \mathrm{diag}(k_p)(x_{traj} \ominus x) + s\,v_{traj}`.
2. Eq. 9: :math:`\dot q_{reg} = k_{p,reg} (q_{reg} - q)`, :math:`q_{reg} = (q_{max}+q_{min})/2`.
3. :math:`t_{col} = d_s / v_h`, Eq. 4 :math:`t'_{stop} = \max(0, t_{col} - \Delta t)` (the
   measurement's age, Eq. 4's :math:`t_{acq}`, is already in d_s: see
   :mod:`svcctl.core.run.separation`), Eq. 5 :math:`|\dot q_{brake}|` (logged, the safe band), and
   the executable braking bounds of :mod:`svcctl.core.braking.safe_bounds`.
4. Time scaling (the rule this implementation adds): Eq. 10's unconstrained minimiser is
   linear in :math:`v_{des}`, so it splits into a feedback part and the joint velocity
   :math:`u_{ff}` the trajectory's feed-forward twist needs. Then
   :math:`s = \min(1, \min_i b_i / |u_{ff,i}|)`: the share of the trajectory's speed that
   the bounds allow, with :math:`b_i` the smaller of Eq. 5's band and the steady speed from
   which the discrete joint still rests within the executable box's deadline (issue 14: with a
   long a/j the box sits about a^2/j below the band, and a reference scaled by the band alone
   ran ahead of a robot held in the box). :math:`s` may fall at once and rises at most
   :math:`\Delta t / 0.2` per period. The trajectory clock advances by :math:`s \Delta t`.
5. Eq. 10: if the minimiser with the scaled :math:`v_{des}` is inside the box it is the QP's
   solution; otherwise the box QP is solved (piqp by default). An infeasible box, a failed
   solver or a solution outside the box gives the fastest admissible deceleration instead.

Feedback bandwidth (issue 14; a rule this implementation adds). The command is a velocity that
the rate limiter reaches only with the jerk limit: a joint needs :math:`a_{max,i}/j_{max,i}` to
build up or release its full acceleration. A proportional loop (Eq. 7's :math:`k_p`, Eq. 9's
:math:`k_{p,reg}`) much faster than that drives the jerk-limited joints into a limit cycle: the
acceleration swings between :math:`\pm a_{max}` at full jerk, the tracking error grows without
bound and the hand leaves the workspace circle. Measured on one joint (a P-loop on a moving
reference through the rate limiter, a/j from 10 to 60 ms) the cycle starts between
:math:`k\,\tau = 0.3` and 0.5, with :math:`\tau = a/j`; on the Panda with ``jerk_max = 500``
(:math:`\tau` = 41 ms) the paper's gains (20 and 40 s^-1) give tracking errors of 0.25 m. A
reference that itself asks for most of the acceleration limit can still start the cycle at
lower gains (not handled here: the reference is not planned with the jerk limits).
Both gains are therefore used as

.. math:: k \leftarrow \min(k, \kappa / \tau), \quad
          \tau = \max_i a_{max,i} / j_{max,i} + \Delta t, \quad \kappa = 0.25

(:func:`feedback_gain_cap`). With every bundled robot (a/j = 2 ms) the cap is 83 s^-1, above
the paper's gains: nothing changes there.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..braking.capability import (
    available_stop_time,
    braking_velocity_limit_1,
    braking_velocity_limits,
    time_to_collision,
)
from ..braking.discrete import (
    deadline_periods_1,
    discrete_deadline_periods,
    discrete_stop_sum,
    stop_sum_1,
)
from ..braking.safe_bounds import (
    CommandBounds,
    bounds_kernel,
    braking_command_kernel,
    command_bounds,
)
from ..compiled import jit
from ..config.pipeline import ControllerConfig
from ..errors import SolverError
from ..robot.kinematic import one_period_reach
from ..robot.kinematics import (
    Kinematics,
    Pose,
    frame_pose_jacobian_kernel,
    pose_error,
    pose_error_kernel,
)
from ..robot.profile import JointArrays, RobotProfile
from .links import LinkBounds, PersonRegions, links_control_kernel
from .objectives import (
    desired_twist,
    feedback_twist_kernel,
    regularisation_velocity,
    regularisation_velocity_1,
)
from .qp import BoxQP, BoxSolver, build_qp, make_solver, qp_kernel
from .trajectory import Trajectory, trajectory_sample_kernel

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: A baseline's rule (svcctl.core.control.baselines): separation [m], joint velocities -> s in [0, 1].
SpeedOverride = Callable[[float, FloatArray], float]

#: Time scaling recovers from 0 to 1 in no less than this [s] (it may fall at once).
TIME_SCALE_RISE_S = 0.2

#: kappa: the feedback gains stay below this share of the joints' acceleration build-up rate.
FEEDBACK_BANDWIDTH = 0.25


def feedback_gain_cap(qdd_max: FloatArray, qddd_max: FloatArray, dt_s: float) -> float:
    """The largest gain of Eq. 7 and Eq. 9 the jerk-limited joints follow without a limit
    cycle (module docstring): kappa / (max_i a_max,i / j_max,i + dt) [1/s]."""
    return FEEDBACK_BANDWIDTH / (float(np.max(qdd_max / qddd_max)) + dt_s)


@dataclass(slots=True)
class StepResult:
    """What one controller period produced; :meth:`Controller.step` refills the same one each
    period (``command`` is a new array each period, the other arrays are the controller's)."""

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


def step_tables_dtype(n: int) -> np.dtype[Any]:
    """The layout of :class:`Controller`'s compiled-period record for ``n`` joints: its
    constant tables and its workspaces, one numpy record, so that :func:`common_step_kernel`
    takes them as one argument (numba unboxes each array argument on every call: ~18 arrays
    cost ~1.3 us of a ~8 us period). Fields, in :func:`controller_period_kernel`'s terms:

    - kinematics (:func:`frame_pose_jacobian_kernel`): ``R_joint`` (n, 3, 3), ``p_joint`` (n, 3)
      [m], ``axis`` (n,), ``R_frame`` (3, 3), ``p_frame`` (3,) [m]; its scratch ``R_i``,
      ``p_i``, ``J_world`` and the frame's pose and Jacobian ``R``, ``p``, ``J`` (6, n);
    - the task: ``R_t`` (3, 3), ``duration_s`` [s], its sample at tau ``p_t`` [m], ``v_traj``
      (6,) [m/s, rad/s];
    - ``lim`` (5, n) = q_min, q_max [rad], qd_max [rad/s], qdd_max [rad/s^2], qddd_max
      [rad/s^3]; ``k_p`` (6,) [1/s]; ``gains`` = k_p_reg [1/s], w_reg, dt [s], position margin
      [rad], time-scale rise per period;
    - outputs: ``e``, ``v_fb`` (6,), ``ws`` (8, n) = qd_reg, qd_brake, lo, hi, safe_lo,
      safe_hi, u, g.
    """
    f8 = np.float64
    return np.dtype(
        [
            ("R_joint", f8, (n, 3, 3)), ("p_joint", f8, (n, 3)), ("axis", np.int64, (n,)),
            ("R_frame", f8, (3, 3)), ("p_frame", f8, (3,)),
            ("R_i", f8, (n, 3, 3)), ("p_i", f8, (n, 3)), ("J_world", f8, (6, n)),
            ("R", f8, (3, 3)), ("p", f8, (3,)), ("J", f8, (6, n)),
            ("R_t", f8, (3, 3)), ("duration_s", f8), ("p_t", f8, (3,)), ("v_traj", f8, (6,)),
            ("lim", f8, (5, n)), ("k_p", f8, (6,)), ("gains", f8, (5,)),
            ("e", f8, (6,)), ("v_fb", f8, (6,)), ("ws", f8, (8, n)),
        ]
    )  # fmt: skip


class Controller:
    """Eq. 7-10 with a reused QP workspace; ``tau`` is the trajectory clock [s]."""

    #: False: the box of Eq. 10 comes from :meth:`fill_box` instead of Eq. 5-6 (a broken
    #: controller of the mutation tests, tests/mutants.py; never a shipped one).
    box_from_kernel = True

    def __init__(
        self,
        profile: RobotProfile,
        kinematics: Kinematics,
        trajectory: Trajectory,
        config: ControllerConfig,
        solver: BoxSolver | None = None,
        speed_override: SpeedOverride | None = None,
        links: LinkBounds | None = None,
    ) -> None:
        self.lim = profile.arrays()
        self.kin = kinematics
        self.traj = trajectory
        self.cfg = config
        self.dt = config.dt_s
        #: Eq. 7's and Eq. 9's gains as used: the configured ones below the joints' bandwidth.
        self.gain_cap = feedback_gain_cap(self.lim.qdd_max, self.lim.qddd_max, self.dt)
        self.k_p = np.minimum(np.asarray(config.k_p, dtype=np.float64), self.gain_cap)
        self.k_p_reg = min(config.k_p_reg, self.gain_cap)
        self.gains_capped = bool(
            np.any(self.k_p < np.asarray(config.k_p)) or self.k_p_reg < config.k_p_reg
        )
        self.q_reg = 0.5 * (self.lim.q_max + self.lim.q_min)
        self.solver = solver or make_solver(config.solver, self.lim.n)
        if config.mode not in ("adaptive", "adaptive-links") and speed_override is None:
            raise ValueError(f"controller mode {config.mode!r} needs its speed override")
        self.speed_override = speed_override
        if config.mode == "adaptive-links" and links is None:
            raise ValueError("controller mode 'adaptive-links' needs its link bounds")
        #: adaptive-links: per-joint time budgets from the links (svcctl.core.control.links)
        self.links = links if config.mode == "adaptive-links" else None
        self.tau = 0.0
        n = self.lim.n
        self._qp = BoxQP(np.zeros((n, n), order="F"), np.zeros(n), np.zeros(n), np.zeros(n))
        # The compiled period's tables and workspaces in one record (step_tables_dtype): numba
        # takes one argument instead of ~18 arrays each period. The named arrays are its views.
        self._tables = np.zeros(1, dtype=step_tables_dtype(n))
        field = self._field
        self._v_traj = field("v_traj")
        self._p_traj, self._v_lin = field("p_t"), self._v_traj[:3]  # the task at tau
        # The per-joint outputs, packed for controller_period_kernel (rows are the views).
        self._ws = field("ws")
        self._qd_reg, self._qd_brake, self._lo, self._hi = self._ws[:4]
        self._safe_lo, self._safe_hi, self._u = self._ws[4:7]
        self._qp.g = self._ws[7]
        self._pinned = np.zeros(n, dtype=np.bool_)
        self._e, self._v_fb = field("e"), field("v_fb")
        lim = self.lim
        self._lim = field("lim")
        self._lim[:] = np.vstack([lim.q_min, lim.q_max, lim.qd_max, lim.qdd_max, lim.qddd_max])
        self._gains = field("gains")
        self._gains[:] = (
            self.k_p_reg, config.w_reg, self.dt, config.position_margin_rad,
            self.dt / TIME_SCALE_RISE_S,
        )  # fmt: skip
        field("k_p")[:] = self.k_p
        field("R_t")[:] = trajectory.R
        self._tables["duration_s"] = trajectory.duration_s
        #: the compiled period (controller_period_kernel) needs the compiled kinematics
        self._chain = kinematics._fast
        if self._chain is not None:
            names = ("R_joint", "p_joint", "axis", "R_frame", "p_frame")
            for name, table in zip(names, self._chain, strict=True):
                field(name)[:] = table
        self._safe = config.mode == "adaptive" and config.safe_bounds
        self.time_scale = 1.0
        # The one result, refilled every period (its arrays are the controller's own).
        self._result = StepResult(
            np.zeros(n), self._qd_brake, self._lo, self._hi, 0.0, 0.0, 1.0, 0.0, 0.0, False, None
        )
        self._always_solve = False
        #: a solver failure of this period already met (:meth:`solve_box`)
        self.failed_solve: SolverError | None = None
        self._compiled = self.compiled_step_args()  # the one-call period (common_step_kernel)
        self._v_des_xyz = np.zeros(3)

    def _field(self, name: str) -> Any:
        """The view of one field of the compiled period's record (:func:`step_tables_dtype`)."""
        return self._tables[name][0]

    @property
    def always_solve(self) -> bool:
        """Solve the box QP even when the unconstrained optimum is inside (benchmarks only);
        setting it decides again whether :meth:`step` takes the one-call period."""
        return self._always_solve

    @always_solve.setter
    def always_solve(self, value: bool) -> None:
        self._always_solve = bool(value)
        self._compiled = self.compiled_step_args()

    def compiled_step_args(self) -> tuple[Any, ...] | None:
        """What :func:`common_step_kernel` needs besides the state (the controller's tables and
        workspaces: the record of :func:`step_tables_dtype`, the task's table, the pinned
        joints, Eq. 10's H), or None when :meth:`step` needs Python on every period
        (``adaptive-links``, a baseline's speed override, a robot the compiled kinematics
        cannot handle, ``always_solve``, or a class other than this one: a subclass may
        change any method, the compiled period transcribes these)."""
        if (
            self._chain is None
            or self.links is not None
            or self.speed_override is not None
            or type(self) is not Controller
            or not self.box_from_kernel
            or self.always_solve
        ):
            return None
        return self._tables, self.traj.table, self._pinned, self._qp.H

    def step(
        self,
        q: FloatArray,
        qd: FloatArray,
        qdd: FloatArray,
        separation_m: float,
        person: PersonRegions | None = None,
        t_s: float = math.nan,
    ) -> StepResult:
        """One period (module docstring). The result and its arrays (except ``command``) are
        refilled next period: read them before the next call.

        ``adaptive-links`` uses ``person`` (the last measurement's regions, None before any)
        at time ``t_s`` instead of ``separation_m``.

        Compiled: :func:`controller_period_kernel`; the common path (no pinned joint, a
        feasible box holding the unconstrained optimum) with Eq. 4 and the clock, for the
        simulation's compiled loop: :func:`common_step_kernel`.
        """
        cfg = self.cfg
        if self._compiled is not None:  # Eq. 4 and the period at once (always_solve False)
            tables, table, pinned, H = self._compiled
            (
                ok, s, t_col, t_avail, binds, tracking, tau, inside, any_pinned, time_left,
                feasible,
            ) = common_step_kernel(
                q, qd, qdd, separation_m, cfg.v_h_m_s, self.dt, self._safe, self.tau,
                self.time_scale, tables, table, pinned, H, self._v_des_xyz,
            )  # fmt: skip
            if not ok:
                return self._finish(
                    qd, qdd, s, inside, binds, any_pinned, time_left, feasible, t_col, t_avail
                )
            self.time_scale, self.tau = s, tau  # _finish's common path: u is the command
            v, out = self._v_des_xyz, self._result
            out.command = self._u.copy()
            out.t_col_s, out.t_stop_available_s, out.time_scale = t_col, t_avail, s
            out.tracking_error_m, out.v_des_m_s = tracking, math.hypot(v[0], v[1], v[2])
            out.safe_bound_binds, out.fallback = bool(binds), None
            return out
        lim, dt = self.lim, self.dt
        if self.links is not None:
            R, p, J = self.kin.update_pose_jacobian(q)
            self._sample_task()
            return self._step_links(R, p, J, q, qd, qdd, person, t_s)
        # Eq. 4 (t_acq is already in the aged separation); NaN fails closed to 0.
        t_col = time_to_collision(separation_m, cfg.v_h_m_s)
        t_avail = available_stop_time(t_col, dt, 0.0)
        own_box = self.box_from_kernel
        if not own_box:
            self.fill_box(qd, qdd, t_avail)
        s_override = math.nan
        safe, t_box = self._safe, t_avail
        if self.speed_override is not None:  # a baseline mode (baselines.py)
            s_override = self.speed_override(separation_m, qd)
            if s_override <= 0.0:  # protective stop: brake to rest at once and hold there
                safe, t_box = True, 0.0
        qp = self._qp
        if self._chain is not None:  # the same period in one compiled call
            s, inside, binds, any_pinned, time_left, feasible = controller_period_kernel(
                q, qd, qdd, self.tau, t_box, safe, own_box, s_override, self.time_scale,
                *self._chain, self.traj.table, self.traj.duration_s, self.traj.R, self._lim,
                self.k_p, self._gains, self._p_traj, self._v_traj, self._e, self._v_fb,
                self._ws, self._pinned, qp.H,
            )  # fmt: skip
            return self._finish(
                qd, qdd, s, inside, binds, any_pinned, time_left, feasible, t_col, t_avail
            )
        R, p, J = self.kin.update_pose_jacobian(q)
        self._sample_task()
        s, inside, binds, any_pinned, time_left, feasible = control_kernel(
            R, p, self.traj.R, self._p_traj, self._v_traj, J, q, qd, qdd, t_box,
            lim.q_min, lim.q_max, lim.qd_max, lim.qdd_max, lim.qddd_max,
            self.k_p, self.k_p_reg, cfg.w_reg, dt, cfg.position_margin_rad, safe,
            own_box, s_override, self.time_scale, dt / TIME_SCALE_RISE_S,
            self._e, self._v_fb, self._qd_reg, self._qd_brake,
            self._lo, self._hi, self._safe_lo, self._safe_hi, self._pinned,
            qp.H, qp.g, self._u,
        )  # fmt: skip
        return self._finish(
            qd, qdd, s, inside, binds, any_pinned, time_left, feasible, t_col, t_avail
        )

    def solve_box(self) -> FloatArray:
        """Eq. 10's box QP as the last period left it (H, g, the box ``_lo``, ``_hi``): the
        solver's checked solution [rad/s], or SolverError. :attr:`failed_solve`, when set,
        is raised instead, once: the simulation's compiled periods solved this period's QP
        already and it failed (the loop's period then takes the fallback without a second
        solver call)."""
        if self.failed_solve is not None:
            exc, self.failed_solve = self.failed_solve, None
            raise exc
        qp = self._qp
        qp.lb[:] = self._lo
        qp.ub[:] = self._hi
        return self.solver.solve(qp)

    def _sample_task(self) -> None:
        """The task at the clock ``tau``: position and velocity into ``_p_traj``, ``_v_lin``
        (:meth:`Trajectory.sample_into`, compiled: svcctl.core.control.trajectory.trajectory_sample_kernel)."""
        trajectory_sample_kernel(
            self.traj.table, self.tau, self.traj.duration_s, self._p_traj, self._v_lin
        )

    def _finish(
        self, qd: FloatArray, qdd: FloatArray, s: float, inside: bool, binds: bool,
        any_pinned: bool, time_left: float, feasible: bool, t_col: float, t_avail: float,
    ) -> StepResult:  # fmt: skip
        """The rare paths (pinned joints, infeasible box, the box QP) and the result."""
        dt = self.dt
        fallback = None
        if any_pinned:  # rare: brake those joints at their limit, then solve the box QP
            self._pin_to_braking(qd, qdd)
            inside = False
            if time_left > 2.0 * dt:
                joints = ",".join(str(i + 1) for i in np.flatnonzero(self._pinned))
                fallback = f"no admissible command for joints {joints}: braking them at the limit"
            feasible = bool(np.all(self._lo <= self._hi + 1e-12))
        if not feasible:
            s = 0.0
            fallback = "infeasible bounds"
            command = self._braking_command(qd, qdd)
        elif inside and not self.always_solve:
            command = self._u.copy()
        else:
            try:
                command = self.solve_box()
            except SolverError as exc:
                s = 0.0
                fallback = str(exc)
                command = self._braking_command(qd, qdd)
        self.time_scale = s
        self.tau = min(self.tau + s * dt, self.traj.duration_s)
        e, f, v = self._e, self._v_fb, self._v_lin
        e0, e1, e2, f0, f1, f2, t0, t1, t2 = e[0], e[1], e[2], f[0], f[1], f[2], v[0], v[1], v[2]
        out = self._result
        out.command = command
        out.t_col_s = t_col
        out.t_stop_available_s = t_avail
        out.time_scale = s
        out.tracking_error_m = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        out.v_des_m_s = math.hypot(f0 + s * t0, f1 + s * t1, f2 + s * t2)
        out.safe_bound_binds = bool(binds)
        out.fallback = fallback
        return out

    def _step_links(
        self, R: FloatArray, p: FloatArray, J: FloatArray, q: FloatArray, qd: FloatArray,
        qdd: FloatArray, person: PersonRegions | None, t_s: float,
    ) -> StepResult:  # fmt: skip
        """``adaptive-links``: per-joint budgets from the links' stopping envelopes."""
        assert self.links is not None
        cfg, lim, dt, qp = self.cfg, self.lim, self.dt, self._qp
        clearance_m = self.links.update(q, qd, qdd, person, t_s)
        T = self.links.T
        s, inside, binds, any_pinned, time_left, feasible = links_control_kernel(
            R, p, self.traj.R, self._p_traj, self._v_traj, J, q, qd, qdd, T,
            lim.q_min, lim.q_max, lim.qd_max, lim.qdd_max, lim.qddd_max,
            self.k_p, self.k_p_reg, cfg.w_reg, dt, cfg.position_margin_rad,
            self.time_scale, dt / TIME_SCALE_RISE_S,
            self._e, self._v_fb, self._qd_reg, self._qd_brake,
            self._lo, self._hi, self._safe_lo, self._safe_hi, self._pinned,
            qp.H, qp.g, self._u,
        )  # fmt: skip
        t_col = max(clearance_m, 0.0) / cfg.v_h_m_s if clearance_m == clearance_m else 0.0
        return self._finish(
            qd, qdd, s, inside, binds, any_pinned, time_left, feasible, t_col, float(T.min())
        )

    def _pin_to_braking(self, qd: FloatArray, qdd: FloatArray) -> None:
        """Joints with no admissible command brake at their limit (their box is one point)."""
        lim, dt, p = self.lim, self.dt, self._pinned
        reach_lo, reach_hi = one_period_reach(qd, qdd, lim.qdd_max, lim.qddd_max, dt)
        brake = np.clip(self._braking_command(qd, qdd), reach_lo, reach_hi)
        for arr in (self._lo, self._hi, self._safe_lo, self._safe_hi):
            arr[p] = brake[p]

    def _braking_command(self, qd: FloatArray, qdd: FloatArray) -> FloatArray:
        """The discrete robot's time-optimal braking step for every joint
        (:func:`svcctl.core.braking.safe_bounds.braking_command`, compiled)."""
        out = np.empty_like(qd)
        braking_command_kernel(qd, qdd, self.lim.qdd_max, self.lim.qddd_max, self.dt, out)
        return out

    def fill_box(self, qd: FloatArray, qdd: FloatArray, t_avail: float) -> None:
        """With :attr:`box_from_kernel` False: fill the box (``_lo``, ``_hi``, ``_safe_lo``,
        ``_safe_hi``, ``_pinned``) for ``t_avail`` [s]. Only broken controllers do
        (tests/mutants.py); the shipped one takes Eq. 5-6 from the compiled kernel."""
        raise NotImplementedError("the shipped controller takes its box from Eq. 5-6")


@dataclass(frozen=True)
class ControlPeriod:
    """:func:`control_period`: one period's time scale, box, QP and unconstrained optimum."""

    s: float  # time scale in [0, 1]
    inside: bool  # u lies in the box (and the box is not empty)
    binds: bool  # a safe bound binds: s < 1, or u outside the person-dependent bounds
    e: FloatArray  # Eq. 7's pose error x_traj - x (6,)
    v_fb: FloatArray  # Eq. 7's feedback part diag(k_p) e (6,)
    qd_reg: FloatArray  # Eq. 9 [rad/s] (n,)
    qd_brake: FloatArray  # Eq. 5's band [rad/s] (n,)
    bounds: CommandBounds  # the executable box of Eq. 10 (position limits included)
    qp: BoxQP  # Eq. 10 in standard form with v_des = v_fb + s v_traj
    u: FloatArray  # its unconstrained optimum -H^-1 g [rad/s] (n,)


def control_period(
    R: FloatArray, p: FloatArray, R_t: FloatArray, p_t: FloatArray, v_traj: FloatArray,
    J: FloatArray, q: FloatArray, qd: FloatArray, qdd: FloatArray, t_avail: float,
    lim: JointArrays, k_p: FloatArray, k_p_reg: float, w_reg: float, dt: float, margin: float,
    safe: bool, s_prev: float, s_rise: float, s_override: float = math.nan,
) -> ControlPeriod:  # fmt: skip
    """One controller period without the rare paths, in numpy (module docstring, steps 1-5 up
    to the box QP): the pose (R (3, 3), p (3,)) against the task's (R_t, p_t) and its twist
    ``v_traj`` (6,), J (6, n); Eq. 7's pose error and feedback, Eq. 9, Eq. 5's band, the
    executable box (:func:`svcctl.core.braking.safe_bounds.command_bounds`), the time scaling
    and Eq. 10's unconstrained optimum. Eq. 10's minimiser is linear in v_des, so it splits into
    ``u_fb`` (feedback and regularisation) and ``u_ff`` (the task's feed-forward twist):
    ``s = max(0, min(1, min_i b_i / |u_ff,i|, s_prev + s_rise))`` with b_i the smaller of the
    band and the steady speed from which the discrete joint rests within the box's deadline
    (``s_override`` replaces the band's share when not NaN: the baselines), and
    ``u = u_fb + s u_ff``.

    Compiled: :func:`control_kernel` (which leaves the pinned joints' box to the caller).
    """
    A, Jk = lim.qdd_max, lim.qddd_max
    e = pose_error(Pose(R_t, p_t), Pose(R, p))
    v_fb = desired_twist(k_p, e, 0.0, v_traj)
    qd_reg = regularisation_velocity(k_p_reg, lim.q_min, lim.q_max, q)
    qd_brake = braking_velocity_limits(t_avail, lim)
    bounds = command_bounds(
        qd, qdd, t_avail, A, Jk, lim.qd_max, dt, q, lim.q_min, lim.q_max, margin, safe
    )
    qd_scale = qd_brake.copy()
    if safe and math.isfinite(t_avail):  # the box's deadline: below the band when a/j is long
        for i in range(lim.n):
            periods = discrete_deadline_periods(max(t_avail, 0.0), A[i], Jk[i], dt)
            steady = -dt * discrete_stop_sum(0.0, periods, A[i], Jk[i] * dt)
            qd_scale[i] = min(qd_scale[i], max(steady, 0.0))
    n = lim.n
    H = 2.0 * (J.T @ J + w_reg * np.eye(n))  # Eq. 10 (n, n)
    u_fb = np.linalg.solve(H, 2.0 * (J.T @ v_fb + w_reg * qd_reg))
    u_ff = np.linalg.solve(H, 2.0 * (J.T @ v_traj))
    if math.isnan(s_override):
        need = np.abs(u_ff)
        shares = qd_scale[need > 1e-12] / need[need > 1e-12]
        s_band = float(shares.min()) if shares.size else math.inf
    else:
        s_band = s_override
    s = max(min(1.0, s_band, s_prev + s_rise), 0.0)
    u = u_fb + s * u_ff
    qp = build_qp(J, v_fb + s * v_traj, qd_reg, w_reg, bounds.lower, bounds.upper)
    inside = bounds.feasible and bool(np.all((bounds.lower <= u) & (u <= bounds.upper)))
    binds = s < 1.0 or bool(np.any((u > bounds.safe_upper) | (u < bounds.safe_lower)))
    return ControlPeriod(s, inside, binds, e, v_fb, qd_reg, qd_brake, bounds, qp, u)


# Compiled kernels: each transcribes the readable reference its docstring names.


@jit
def control_kernel(
    R: FloatArray,
    p: FloatArray,
    R_t: FloatArray,
    p_t: FloatArray,
    v_traj: FloatArray,
    J: FloatArray,
    q: FloatArray,
    qd: FloatArray,
    qdd: FloatArray,
    t_avail: float,
    q_min: FloatArray,
    q_max: FloatArray,
    qd_max: FloatArray,
    A: FloatArray,
    Jk: FloatArray,
    k_p: FloatArray,
    k_p_reg: float,
    w_reg: float,
    dt: float,
    margin: float,
    safe: bool,
    band_from_box: bool,
    s_override: float,
    s_prev: float,
    s_rise: float,
    e: FloatArray,
    v_fb: FloatArray,
    qd_reg: FloatArray,
    qd_brake: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    safe_lo: FloatArray,
    safe_hi: FloatArray,
    pinned: BoolArray,
    H: FloatArray,
    g: FloatArray,
    u: FloatArray,
) -> tuple[float, bool, bool, bool, float, bool]:
    """One controller period without the rare paths: pose error (Eq. 7), Eq. 9, Eq. 5, the
    executable braking box, Eq. 10 unconstrained and the time scaling
    (:func:`control_period`, the numpy reference).

    Returns (s, u inside the box, a safe bound binds, any joint pinned, max_i T_i, the box is
    not empty). With
    ``band_from_box`` False the box is left as the caller filled it (``Controller.fill_box``).
    """
    n = q.shape[0]
    pose_error_kernel(R, p, R_t, p_t, e)  # Eq. 7's x_traj - x
    feedback_twist_kernel(k_p, e, v_fb)  # Eq. 7's feedback part
    for i in range(n):
        qd_reg[i] = regularisation_velocity_1(k_p_reg, q_min[i], q_max[i], q[i])  # Eq. 9
        qd_brake[i] = braking_velocity_limit_1(t_avail, A[i], Jk[i], qd_max[i])  # Eq. 5
    t_left = math.inf
    if band_from_box:
        t_left = bounds_kernel(
            qd, qdd, t_avail, A, Jk, qd_max, dt, q, q_min, q_max, margin, safe, True,
            lo, hi, safe_lo, safe_hi, pinned,
        )  # fmt: skip
    any_pinned = False
    feasible = True
    for i in range(n):
        if pinned[i]:
            any_pinned = True
        if not lo[i] <= hi[i] + 1e-12:
            feasible = False
    # The time scaling follows the bound the box enforces: the steady speed from which the
    # discrete joint still rests within the deadline (below Eq. 5's band when a/j is long).
    qd_scale = qd_brake.copy()
    if safe and band_from_box and math.isfinite(t_avail):
        for i in range(n):
            periods = deadline_periods_1(max(t_avail, 0.0), A[i], Jk[i], dt)
            steady = -dt * stop_sum_1(0.0, periods, A[i], Jk[i] * dt)
            qd_scale[i] = min(qd_scale[i], max(steady, 0.0))
    s, inside, binds = qp_kernel(
        J, v_fb, v_traj, qd_reg, w_reg, qd_scale, s_override, s_prev, s_rise,
        lo, hi, safe_lo, safe_hi, H, g, u,
    )  # fmt: skip
    return s, inside and feasible, binds, any_pinned, t_left, feasible


@jit
def controller_period_kernel(
    q: FloatArray, qd: FloatArray, qdd: FloatArray, tau: float, t_avail: float, safe: bool,
    band_from_box: bool, s_override: float, s_prev: float, R_joint: FloatArray,
    p_joint: FloatArray, axis: Any, R_frame: FloatArray, p_frame: FloatArray,
    table: FloatArray, duration_s: float, R_t: FloatArray, lim: FloatArray, k_p: FloatArray,
    gains: FloatArray, p_t: FloatArray, v_traj: FloatArray, e: FloatArray, v_fb: FloatArray,
    ws: FloatArray, pinned: BoolArray, H: FloatArray,
) -> tuple[float, bool, bool, bool, float, bool]:  # fmt: skip
    """:meth:`svcctl.core.control.controller.Controller.step`'s compiled period in one call: the
    kinematics (:func:`frame_pose_jacobian_kernel`), the task at clock ``tau``
    (:func:`trajectory_sample_kernel` into ``p_t`` and ``v_traj[:3]``) and
    :func:`control_kernel`. The arrays are packed: ``lim`` (5, n) = q_min, q_max, qd_max,
    qdd_max, qddd_max; ``gains`` = k_p_reg, w_reg, dt, position margin, time-scale rise per
    period; ``ws`` (8, n) = qd_reg, qd_brake, lo, hi, safe_lo, safe_hi, u, g (the outputs).
    Returns what :func:`control_kernel` returns."""
    n = q.shape[0]
    R, p, J = np.empty((3, 3)), np.empty(3), np.empty((6, n))
    R_i, p_i, J_w = np.empty((n, 3, 3)), np.empty((n, 3)), np.empty((6, n))
    frame_pose_jacobian_kernel(q, R_joint, p_joint, axis, R_frame, p_frame, R_i, p_i, J_w, R, p, J)
    trajectory_sample_kernel(table, tau, duration_s, p_t, v_traj[:3])
    return control_kernel(
        R, p, R_t, p_t, v_traj, J, q, qd, qdd, t_avail,
        lim[0], lim[1], lim[2], lim[3], lim[4], k_p, gains[0], gains[1], gains[2], gains[3],
        safe, band_from_box, s_override, s_prev, gains[4],
        e, v_fb, ws[0], ws[1], ws[2], ws[3], ws[4], ws[5], pinned, H, ws[7], ws[6],
    )  # fmt: skip


@jit
def common_step_kernel(
    q: FloatArray, qd: FloatArray, qdd: FloatArray, separation_m: float, v_h: float, dt: float,
    safe: bool, tau: float, s_prev: float, tables: Any, table: FloatArray, pinned: BoolArray,
    H: FloatArray, v_des_xyz: FloatArray,
) -> tuple[bool, float, float, float, bool, float, float, bool, bool, float, bool]:  # fmt: skip
    """:meth:`svcctl.core.control.controller.Controller.step` in the modes its
    :meth:`~svcctl.core.control.controller.Controller.compiled_step_args` allows, when the
    period takes the common path: Eq. 4 (:func:`time_to_collision`,
    :func:`available_stop_time` with t_acq 0), :func:`controller_period_kernel`, and, when no
    joint is pinned, the box is feasible and the unconstrained optimum ``u`` (``ws[6]``) is
    inside it, ``_finish``'s clock and tracking error. ``tables`` .. ``H``:
    ``compiled_step_args()`` (the record of :func:`step_tables_dtype`, the task's table, the
    pinned joints, Eq. 10's H; separate arguments: numba types a record inside a tuple slowly).

    Returns (common path, s, t_col [s], t'_stop [s], a safe bound binds, tracking error [m],
    the new clock tau [s], then :func:`controller_period_kernel`'s u inside, any pinned,
    time left and feasible) and the linear part of v_des into ``v_des_xyz`` (3,) (its norm,
    ``v_des_m_s``, is Python's ``math.hypot``: the caller takes it). Not the common path: the
    controller's state is untouched (``tau``, ``time_scale``); ``_finish`` takes the rare
    path from these outputs (or a caller redoes the period: they are all rewritten)."""
    c = tables[0]  # the record (step_tables_dtype); [:] views it as plain arrays
    duration, e, v_fb, v_traj = c.duration_s, c.e[:], c.v_fb[:], c.v_traj[:]
    t_col = separation_m / v_h if separation_m == separation_m else 0.0  # time_to_collision
    t_avail = 0.0
    if not math.isnan(t_col):  # available_stop_time(t_col, dt, 0.0): Python's max(0.0, x)
        x = t_col - dt - 0.0
        t_avail = x if x > 0.0 else 0.0
    # controller_period_kernel, with the record's scratch for the kinematics
    R, p, J = c.R[:], c.p[:], c.J[:]
    frame_pose_jacobian_kernel(
        q, c.R_joint[:], c.p_joint[:], c.axis[:], c.R_frame[:], c.p_frame[:], c.R_i[:],
        c.p_i[:], c.J_world[:], R, p, J,
    )  # fmt: skip
    trajectory_sample_kernel(table, tau, duration, c.p_t[:], v_traj[:3])
    lim, gains, ws = c.lim[:], c.gains[:], c.ws[:]
    s, inside, binds, any_pinned, time_left, feasible = control_kernel(
        R, p, c.R_t[:], c.p_t[:], v_traj, J, q, qd, qdd, t_avail,
        lim[0], lim[1], lim[2], lim[3], lim[4], c.k_p[:], gains[0], gains[1], gains[2],
        gains[3], safe, True, math.nan, s_prev, gains[4],
        e, v_fb, ws[0], ws[1], ws[2], ws[3], ws[4], ws[5], pinned, H, ws[7], ws[6],
    )  # fmt: skip
    if any_pinned or not feasible or not inside:
        return False, s, t_col, t_avail, binds, 0.0, tau, inside, any_pinned, time_left, feasible
    advanced = tau + s * dt  # min(tau + s dt, duration): Python's min keeps the first on ties
    tau_new = duration if duration < advanced else advanced
    tracking = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
    for i in range(3):
        v_des_xyz[i] = v_fb[i] + s * v_traj[i]
    return (
        True,
        s,
        t_col,
        t_avail,
        binds,
        tracking,
        tau_new,
        inside,
        any_pinned,
        time_left,
        feasible,
    )
