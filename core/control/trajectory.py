r"""The task: linear Cartesian segments, each a trapezoidal velocity profile from rest to rest.

The paper's task is two segments parallel to the Y axis at 0.8 m/s^2 and 0.6 m/s, with a fixed
orientation. ``repeat`` runs the segments back and forth that many times.

Time scaling. The trajectory has its own clock :math:`\tau`. Each control period it advances by
:math:`s\,\Delta t`, :math:`s \in [0, 1]`; the desired pose is :math:`x_{traj}(\tau)` and the
feed-forward twist :math:`s\,v_{traj}(\tau)`. The controller chooses :math:`s` from the safe
bounds (see :mod:`svcctl.core.control.controller`), so that a constrained robot slows down *along* its
path instead of falling behind it.
"""

from __future__ import annotations

import bisect
import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..compiled import jit
from ..config.task import TrajectoryConfig
from ..robot.kinematics import rpy_matrix

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class TrapezoidSegment:
    """A straight line from ``start`` to ``end`` [m] with a rest-to-rest trapezoidal profile.

    Cruise speed ``v = min(vel_m_s, sqrt(L a))`` (a triangle when the segment is too short),
    acceleration phases of ``v / a`` [s], duration ``2 v / a + (L - v^2 / a) / v`` [s].
    """

    start: FloatArray
    end: FloatArray
    accel_m_s2: float
    vel_m_s: float
    length_m: float = field(init=False)
    peak_vel_m_s: float = field(init=False)
    duration_s: float = field(init=False)
    direction: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        L = float(np.linalg.norm(self.end - self.start))
        a = self.accel_m_s2
        v = min(self.vel_m_s, math.sqrt(L * a))
        T = 0.0 if L == 0.0 else 2.0 * v / a + (L - v * v / a) / v
        u = (self.end - self.start) / L if L > 0 else np.zeros(3)
        object.__setattr__(self, "length_m", L)
        object.__setattr__(self, "peak_vel_m_s", v)
        object.__setattr__(self, "duration_s", T)
        object.__setattr__(self, "direction", u)

    def arc(self, t: float) -> tuple[float, float]:
        """Distance along the segment [m] and speed [m/s] at local time ``t`` [s]."""
        a, v, T = self.accel_m_s2, self.peak_vel_m_s, self.duration_s
        t = min(max(t, 0.0), T)
        t_acc = v / a
        if t < t_acc:
            return 0.5 * a * t * t, a * t
        if t > T - t_acc:
            r = T - t
            return self.length_m - 0.5 * a * r * r, a * r
        return 0.5 * a * t_acc * t_acc + v * (t - t_acc), v


class Trajectory:
    """Segments played one after another; fixed orientation ``R`` (3, 3)."""

    def __init__(self, segments: list[TrapezoidSegment], R: FloatArray) -> None:
        if not segments:
            raise ValueError("a trajectory needs at least one segment")
        self.segments = segments
        self.R = np.array(R, dtype=np.float64)
        self._starts = np.cumsum([0.0] + [s.duration_s for s in segments])
        self.duration_s = float(self._starts[-1])
        self.path_length_m = float(sum(s.length_m for s in segments))
        self._len_starts = np.cumsum([0.0] + [s.length_m for s in segments])
        self._start_list = [float(x) for x in self._starts]
        self._len_list = [float(x) for x in self._len_starts]
        #: per segment, (start_i, direction_i) for i = x, y, z as Python floats
        self._lines = [
            [(float(a), float(u)) for a, u in zip(s.start, s.direction, strict=True)]
            for s in segments
        ]
        #: The same segments for :func:`svcctl.core.control.trajectory.trajectory_sample_kernel` (the
        #: controller's compiled call), one row per segment, (S, 12): start time [s], duration
        #: [s], acceleration [m/s^2], peak speed [m/s], length [m], path before it [m], start
        #: point (3,) [m], unit direction (3,).
        self.table = np.array(
            [
                [t0, s.duration_s, s.accel_m_s2, s.peak_vel_m_s, s.length_m, l0]
                + [a for a, _ in line]
                + [u for _, u in line]
                for s, t0, l0, line in zip(
                    segments, self._start_list, self._len_list, self._lines, strict=False
                )
            ]
        ).reshape(len(segments), 12)

    def sample(self, tau: float) -> tuple[FloatArray, FloatArray, float]:
        """Position (3,) [m], linear velocity (3,) [m/s] and path covered [m] at clock ``tau``."""
        p, v = np.empty(3), np.empty(3)
        return p, v, self.sample_into(tau, p, v)

    def sample_into(self, tau: float, p_out: FloatArray, v_out: FloatArray) -> float:
        """:meth:`sample` writing position [m] and velocity [m/s] into ``p_out``, ``v_out`` (3,)
        (the controller's per-period call: no arrays created); returns the path covered [m].

        Compiled: :func:`trajectory_sample_kernel`.
        """
        tau = min(max(tau, 0.0), self.duration_s)
        k = bisect.bisect_right(self._start_list, tau) - 1
        k = min(max(k, 0), len(self.segments) - 1)
        seg = self.segments[k]
        s, v = seg.arc(tau - self._start_list[k])
        for i, (a, u) in enumerate(self._lines[k]):  # p = start + s u, v = v u
            p_out[i] = a + s * u
            v_out[i] = v * u
        return self._len_list[k] + s

    def completion(self, tau: float) -> float:
        """Fraction of the path covered at clock ``tau``, in [0, 1]."""
        return self.sample(tau)[2] / self.path_length_m if self.path_length_m > 0 else 1.0


def back_and_forth(
    a: FloatArray, b: FloatArray, accel_m_s2: float, vel_m_s: float, repeat: int
) -> list[TrapezoidSegment]:
    """``repeat`` round trips a -> b -> a as segments (the paper's two Y-parallel segments)."""
    segs = []
    for _ in range(repeat):
        segs.append(TrapezoidSegment(a, b, accel_m_s2, vel_m_s))
        segs.append(TrapezoidSegment(b, a, accel_m_s2, vel_m_s))
    return segs


def build_trajectory(cfg: TrajectoryConfig) -> Trajectory:
    """The task of the pipeline: segments through the waypoints, back and forth ``repeat`` times.

    ``cfg`` is a resolved pipeline's trajectory (base-frame coordinates: a home-relative task is
    placed by :func:`svcctl.core.config.task_placement.place_task` when the pipeline is resolved).
    """
    if cfg.relative_to != "base":
        raise ValueError("build_trajectory needs a placed trajectory (resolve_pipeline does it)")
    pts = [np.array(cfg.start_xyz_m)] + [np.array(s.to_xyz_m) for s in cfg.segments]
    segs: list[TrapezoidSegment] = []
    if cfg.back_and_forth and len(pts) == 2:
        segs = back_and_forth(pts[0], pts[1], cfg.acceleration_m_s2, cfg.velocity_m_s, cfg.repeat)
    else:
        path = pts + (pts[-2::-1] if cfg.back_and_forth else [])
        for _ in range(cfg.repeat):
            for a, b in itertools.pairwise(path):
                segs.append(TrapezoidSegment(a, b, cfg.acceleration_m_s2, cfg.velocity_m_s))
    rpy = cfg.orientation_rpy_rad if cfg.orientation_rpy_rad is not None else (math.pi, 0.0, 0.0)
    return Trajectory(segs, rpy_matrix(rpy))


# Compiled kernels: each transcribes the readable reference its docstring names.


@jit
def trajectory_sample_kernel(
    table: FloatArray, tau: float, duration_s: float, p_out: FloatArray, v_out: FloatArray
) -> float:
    """:meth:`svcctl.core.control.trajectory.Trajectory.sample_into` on its ``table`` (S, 12): the
    position [m] and velocity [m/s] at clock ``tau`` [s] into ``p_out``, ``v_out`` (3,) and the
    path covered [m] (:meth:`svcctl.core.control.trajectory.TrapezoidSegment.arc`, the same arithmetic)."""
    tau = min(max(tau, 0.0), duration_s)
    k = 0
    for i in range(table.shape[0]):  # the last segment that started by tau (bisect_right)
        if table[i, 0] <= tau:
            k = i
    T, a, v, L = table[k, 1], table[k, 2], table[k, 3], table[k, 4]
    t = min(max(tau - table[k, 0], 0.0), T)
    t_acc = v / a
    if t < t_acc:
        s, speed = 0.5 * a * t * t, a * t
    elif t > T - t_acc:
        r = T - t
        s, speed = L - 0.5 * a * r * r, a * r
    else:
        s, speed = 0.5 * a * t_acc * t_acc + v * (t - t_acc), v
    for i in range(3):  # p = start + s u, v = speed u
        p_out[i] = table[k, 6 + i] + s * table[k, 9 + i]
        v_out[i] = speed * table[k, 9 + i]
    return float(table[k, 5] + s)
