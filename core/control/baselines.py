r"""Baseline controller modes (issue #8): industrial safety zones and ISO/TS 15066 SSM.

Both act as a speed override ``s`` on the trajectory clock (the same time scaling the adaptive
mode uses), without the adaptive velocity bounds; ``s = 0`` is a protective stop. They are
judged by the same independent monitor as the adaptive controller.

**Which separation.** The override receives the controller's separation :math:`d_s`, the last
measurement aged at :math:`v_h` since it was *captured* (:mod:`svcctl.core.run.separation`), with
the sensor's position uncertainty :math:`Z_d` already subtracted by perception
(:class:`svcctl.core.perception.pipeline.Perception`, and the ideal source of
:mod:`svcctl.core.sensing.synthetic`). At arrival its age is :math:`t_{acq}`, so

.. math:: d_s \le d_{meas} - Z_d - v_h\, t_{acq},

i.e. the human's travel during :math:`t_{acq}` and :math:`Z_d` are in :math:`d_s` already.
Both rules below are stated the way an integrator configures them, on the measured distance
:math:`d_{meas}` (radii and :math:`S_p` include :math:`t_{acq}` and :math:`Z_d`), and applied
to :math:`d_{eq} = d_s + v_h t_{acq} + Z_d \le d_{meas}`, so neither is counted twice (and
between frames :math:`d_{eq}` keeps shrinking at :math:`v_h`, the worst case).

**Discrete robot.** A command computed at one period is reached at the next (the :math:`\Delta t`
of the reaction time), and the robot's acceleration is piecewise constant per period, so its
stop can last one period longer than the continuous profile (:mod:`svcctl.core.braking.safe_bounds`
uses the same two periods). Stops are time-optimal jerk-limited braking to rest
(the controller's braking bounds with :math:`t'_{stop} = 0`), whose duration from full speed
is :func:`svcctl.core.braking.capability.worst_case_rollout`'s (= Eq. 3 for the Panda's Table I).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..braking.capability import braking_rollout, stopping_time, worst_case_rollout
from ..config.pipeline import ResolvedPipeline
from ..errors import InputError
from ..robot.kinematics import Kinematics, Pose
from ..robot.profile import JointArrays
from ..robot.workspace import Circle
from .controller import FloatArray, SpeedOverride
from .trajectory import build_trajectory

#: Task samples (per pass) for the joint-speed envelope of the nominal task (iso-ssm).
ENVELOPE_SAMPLES = 200
#: The envelope is grown by this factor: the controller's null-space motion is not in it [-].
ENVELOPE_MARGIN = 1.25


# --------------------------------------------------------------------------------------------
# zones


@dataclass(frozen=True)
class ZoneRadii:
    """Protective-stop and reduced-speed radii beyond the workspace circle, on the measured
    distance :math:`d_{meas}` [m], and the times they were sized from [s]."""

    stop_m: float
    reduced_m: float
    speed_factor: float
    t_stop_worst_s: float  # worst-case stop from full joint speed (roll-out, Eq. 3)
    t_slow_s: float  # worst-case change from full to reduced joint speed
    t_stop_reduced_s: float  # worst-case stop from reduced joint speed
    derived: bool  # False when either radius was given explicitly


def zone_radii(
    limits: JointArrays,
    *,
    v_h_m_s: float,
    dt_s: float,
    t_acq_s: float,
    speed_factor: float,
    stop_m: float | None = None,
    reduced_m: float | None = None,
) -> ZoneRadii:
    r"""Zone radii, safe by construction (safety: the stop radius; comfort: the reduced one).

    - Stop: :math:`R_{stop} = v_h (t_{stop,worst} + \Delta t + t_{acq}) + v_h\, 2\Delta t`,
      with :math:`t_{stop,worst} = \max_i` the time-optimal jerk-limited stop of joint i from
      full speed while still accelerating away (:func:`worst_case_rollout`, the state of
      Eq. 3; at least Eq. 3 itself). The margin :math:`2\Delta t`: the person may cross the
      radius just after a period (up to :math:`v_h \Delta t` closer when the stop begins), and
      the discrete robot's stop can last one period longer than the continuous profile.
    - Reduced: :math:`R_{red} = R_{stop} + v_h (t_{slow} + t_{stop,red})`, with
      :math:`t_{slow} = \max_i` the time-optimal change from :math:`\dot q_{max,i}` (still
      accelerating) to :math:`f\,\dot q_{max,i}`, and :math:`t_{stop,red}` the stop from
      :math:`f\,\dot q_{max,i}` likewise: a robot that slows on entering the reduced zone is at
      the reduced speed, or stopped, before the person can reach the stop radius.

    Explicit ``stop_m`` / ``reduced_m`` [m] replace the derived values (the monitor then judges
    them); ``reduced_m`` below ``stop_m`` is an input error.
    """
    A, J, V = limits.qdd_max, limits.qddd_max, limits.qd_max
    t_roll = max(worst_case_rollout(i, limits).duration_s for i in range(limits.n))
    t_worst = max(t_roll, stopping_time(V, limits))
    t_slow = max(
        braking_rollout(
            float((1.0 - speed_factor) * V[i]), float(A[i]), float(A[i]), float(J[i])
        ).duration_s
        for i in range(limits.n)
    )
    t_red = max(
        braking_rollout(
            float(speed_factor * V[i]), float(A[i]), float(A[i]), float(J[i])
        ).duration_s
        for i in range(limits.n)
    )
    stop = v_h_m_s * (t_worst + dt_s + t_acq_s) + v_h_m_s * 2.0 * dt_s
    reduced = stop + v_h_m_s * (t_slow + t_red)
    derived = stop_m is None and reduced_m is None
    if stop_m is not None:
        stop = stop_m
        if reduced_m is None:
            reduced = stop + v_h_m_s * (t_slow + t_red)
    if reduced_m is not None:
        reduced = reduced_m
    if reduced < stop:
        raise InputError(
            f"zone_reduced_m = {reduced:g} m is inside the stop zone (zone_stop_m = {stop:g} m)",
            field="controller.zone_reduced_m",
        )
    return ZoneRadii(stop, reduced, speed_factor, t_worst, t_slow, t_red, derived)


def zones_override(radii: ZoneRadii, *, v_h_m_s: float, t_acq_s: float) -> SpeedOverride:
    r"""The zone rule on :math:`d_{eq} = d_s + v_h t_{acq}` (module doc; the radii are time
    budgets, so :math:`Z_d` stays subtracted): 0 (protective stop) when
    :math:`d_{eq} < R_{stop}`, the speed factor when :math:`d_{eq} < R_{red}`, 1 otherwise.
    An unknown (NaN) separation stops."""
    back = v_h_m_s * t_acq_s
    stop, reduced, f = radii.stop_m, radii.reduced_m, radii.speed_factor

    def zones(separation_m: float, qd: FloatArray) -> float:
        d_eq = separation_m + back
        if not d_eq >= stop:  # NaN too
            return 0.0
        return f if d_eq < reduced else 1.0

    return zones


# --------------------------------------------------------------------------------------------
# ISO/TS 15066 speed and separation monitoring


@dataclass(frozen=True)
class ProtectiveSeparation:
    r"""ISO/TS 15066 Eq. 1: :math:`S_p = S_h + S_r + S_s + C + Z_d + Z_r` [m]."""

    s_h_m: float  # v_h (T_r + T_s), the person's travel while the robot reacts and stops
    s_r_m: float  # v_r T_r, the robot's travel while it reacts
    s_s_m: float  # v_r T_s / 2, the robot's travel while it stops (linear deceleration)
    c_m: float  # intrusion distance C
    z_d_m: float  # sensor position uncertainty Z_d
    z_r_m: float  # robot position uncertainty Z_r
    t_r_s: float  # reaction time T_r
    t_s_s: float  # stopping time T_s

    @property
    def total_m(self) -> float:
        return self.s_h_m + self.s_r_m + self.s_s_m + self.c_m + self.z_d_m + self.z_r_m


def protective_separation(
    *,
    v_h_m_s: float,
    v_r_m_s: float,
    t_r_s: float,
    t_s_s: float,
    c_m: float,
    z_d_m: float,
    z_r_m: float,
) -> ProtectiveSeparation:
    r""":math:`S_p` from the person's speed :math:`v_h` [m/s], the robot's speed toward the
    person :math:`v_r` [m/s], reaction time :math:`T_r` [s], stopping time :math:`T_s` [s] and
    the margins C, Z_d, Z_r [m]: :math:`S_h = v_h (T_r + T_s)`, :math:`S_r = v_r T_r`,
    :math:`S_s = v_r T_s / 2`."""
    return ProtectiveSeparation(
        s_h_m=v_h_m_s * (t_r_s + t_s_s),
        s_r_m=v_r_m_s * t_r_s,
        s_s_m=0.5 * v_r_m_s * t_s_s,
        c_m=c_m,
        z_d_m=z_d_m,
        z_r_m=z_r_m,
        t_r_s=t_r_s,
        t_s_s=t_s_s,
    )


@dataclass(frozen=True)
class IsoSsmParameters:
    """Everything the ISO/TS 15066 rule needs; times [s], speeds [m/s], [rad/s], lengths [m]."""

    v_h_m_s: float
    dt_s: float
    t_acq_s: float
    v_r_m_s: float  # robot speed toward the person at full task speed (s = 1)
    qd_full: FloatArray  # (n,) joint-speed envelope of the task at full speed [rad/s]
    c_m: float
    z_d_m: float
    z_r_m: float

    @property
    def t_r_s(self) -> float:
        """Reaction time T_r = dt + t_acq [s]."""
        return self.dt_s + self.t_acq_s


def stop_time_iso(qd: FloatArray, limits: JointArrays, dt_s: float) -> float:
    """T_s: Eq. 3 at the joint velocities ``qd`` [rad/s], plus one period for the discrete
    robot (piecewise-constant acceleration) [s]."""
    return stopping_time(qd, limits) + dt_s


def iso_ssm_scale(d_eq_m: float, qd: FloatArray, p: IsoSsmParameters, limits: JointArrays) -> float:
    r"""The speed override of ISO/TS 15066 SSM on the measured-equivalent separation
    :math:`d_{eq}` [m] (module doc) with the robot at joint velocities ``qd``.

    1. Protective stop (0) when the robot's *current* state needs more than there is:
       :math:`S_p(v_r = \phi v_r^{full}, T_s = T_s(\dot q)) > d_{eq}`, with
       :math:`\phi = \max_i |\dot q_i| / \dot q^{full}_i` the share of full task speed it moves
       at. This is the safety condition: it implies the monitor's
       :math:`d/v_h \ge T_s \ge` the braking roll-out.
    2. Otherwise the largest :math:`s \in [0, 1]` with :math:`S_p(s) \le d_{eq}`, where at
       speed :math:`s` the joints move at :math:`s\,\dot q^{full}` (:math:`T_s(s)` = Eq. 3
       there, plus :math:`\Delta t`) and the robot at :math:`v_r = s\,v_r^{full}`. Per joint i,
       :math:`T_{s,i} = s\,k_i + c_i` with :math:`k_i = \dot q^{full}_i / a_i`,
       :math:`c_i = 2.5 a_i / j_i + \Delta t`, and :math:`S_p \le d` is the quadratic
       :math:`\tfrac{v_r k_i}{2} s^2 + (v_h k_i + v_r T_r + \tfrac{v_r c_i}{2}) s
       + v_h (T_r + c_i) + C + Z_d + Z_r - d \le 0`; s is the smallest positive root over i.
    """
    if not d_eq_m >= 0.0:  # NaN: unknown separation
        return 0.0
    lim = limits
    T_r = p.t_r_s
    margins = p.c_m + p.z_d_m + p.z_r_m
    phi = float(np.max(np.abs(qd) / np.maximum(p.qd_full, 1e-9)))
    now = protective_separation(
        v_h_m_s=p.v_h_m_s,
        v_r_m_s=phi * p.v_r_m_s,
        t_r_s=T_r,
        t_s_s=stop_time_iso(qd, lim, p.dt_s),
        c_m=p.c_m,
        z_d_m=p.z_d_m,
        z_r_m=p.z_r_m,
    )
    if now.total_m > d_eq_m:
        return 0.0
    k = p.qd_full / lim.qdd_max
    c = 2.5 * lim.qdd_max / lim.qddd_max + p.dt_s
    qa = 0.5 * p.v_r_m_s * k
    qb = p.v_h_m_s * k + p.v_r_m_s * T_r + 0.5 * p.v_r_m_s * c
    qc = p.v_h_m_s * (T_r + c) + margins - d_eq_m
    if np.any(qc > 0.0):
        return 0.0
    disc = np.sqrt(qb * qb - 4.0 * qa * qc)
    with np.errstate(divide="ignore", invalid="ignore"):
        roots = np.where(qa > 1e-15, (-qb + disc) / (2.0 * qa), -qc / np.maximum(qb, 1e-15))
    return float(min(1.0, max(0.0, float(np.min(roots)))))


def task_joint_speed_envelope(resolved: ResolvedPipeline) -> FloatArray:
    """Per joint, the largest speed the task needs at full time scale [rad/s], shape (n,).

    Sampled along one pass of the task: IK at each sample (seeded by the previous one, from
    the pipeline's start configuration), then the joint velocity of Eq. 10's unconstrained
    minimiser for the trajectory's twist, :math:`(J^T J + w_{reg} I)^{-1} J^T v_{traj}`; grown
    by :data:`ENVELOPE_MARGIN`. Only the *choice* of speed uses it; the stop decision uses the
    actual joint velocities.
    """
    cfg = resolved.config
    lim = resolved.robot.arrays()
    kin = Kinematics(resolved.robot)
    traj = build_trajectory(cfg.trajectory)
    per_pass = cfg.trajectory.repeat
    t_end = traj.duration_s / per_pass if per_pass > 0 else traj.duration_s
    seed = cfg.trajectory.q_init_rad
    q = np.array(seed) if seed else 0.5 * (lim.q_min + lim.q_max)
    env = np.zeros(lim.n)
    w = cfg.controller.w_reg
    for tau in np.linspace(0.0, t_end, ENVELOPE_SAMPLES + 1):
        p, v, _ = traj.sample(float(tau))
        q = kin.inverse(Pose(traj.R, p), q, lim.q_min, lim.q_max)
        kin.update(q)
        Jm = kin.jacobian()
        twist = np.concatenate([v, np.zeros(3)])
        qd = np.linalg.solve(Jm.T @ Jm + w * np.eye(lim.n), Jm.T @ twist)
        env = np.maximum(env, np.abs(qd))
    out: FloatArray = ENVELOPE_MARGIN * env
    return out


def iso_ssm_parameters(resolved: ResolvedPipeline) -> IsoSsmParameters:
    """The ISO/TS 15066 parameters of a pipeline (controller.iso_*, sensor, task)."""
    c = resolved.config.controller
    v_r = c.iso_v_r_m_s if c.iso_v_r_m_s is not None else resolved.config.trajectory.velocity_m_s
    return IsoSsmParameters(
        v_h_m_s=c.v_h_m_s,
        dt_s=c.dt_s,
        t_acq_s=resolved.sensor.t_acq_s,
        v_r_m_s=v_r,
        qd_full=task_joint_speed_envelope(resolved),
        c_m=c.iso_c_m,
        z_d_m=resolved.sensor.position_uncertainty_m,
        z_r_m=c.iso_z_r_m,
    )


def iso_ssm_override(p: IsoSsmParameters, limits: JointArrays) -> SpeedOverride:
    """:func:`iso_ssm_scale` on :math:`d_{eq} = d_s + v_h t_{acq} + Z_d` (module doc)."""
    back = p.v_h_m_s * p.t_acq_s + p.z_d_m

    def iso_ssm(separation_m: float, qd: FloatArray) -> float:
        return iso_ssm_scale(separation_m + back, qd, p, limits)

    return iso_ssm


# --------------------------------------------------------------------------------------------


def zone_radii_for(resolved: ResolvedPipeline) -> ZoneRadii:
    """The zone radii of a pipeline (derived, or controller.zone_stop_m / zone_reduced_m)."""
    c = resolved.config.controller
    return zone_radii(
        resolved.robot.arrays(),
        v_h_m_s=c.v_h_m_s,
        dt_s=c.dt_s,
        t_acq_s=resolved.sensor.t_acq_s,
        speed_factor=c.zone_speed_factor,
        stop_m=c.zone_stop_m,
        reduced_m=c.zone_reduced_m,
    )


def speed_override_for(resolved: ResolvedPipeline, circle: Circle) -> SpeedOverride | None:
    """The speed override of the pipeline's controller mode (None for ``adaptive``).

    ``circle`` is the workspace circle the separation is measured to; both rules are radial
    distances beyond it, so they need nothing else from it.
    """
    mode = resolved.config.controller.mode
    if mode in ("adaptive", "adaptive-links"):
        return None
    c = resolved.config.controller
    if mode == "zones":
        return zones_override(
            zone_radii_for(resolved),
            v_h_m_s=c.v_h_m_s,
            t_acq_s=resolved.sensor.t_acq_s,
        )
    if mode == "iso-ssm":
        return iso_ssm_override(iso_ssm_parameters(resolved), resolved.robot.arrays())
    raise InputError(f"unknown controller mode {mode!r}", field="controller.mode")
