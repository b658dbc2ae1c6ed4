r"""Where a person could be that the sensor did not see: the unobserved floor (issue 13).

A fresh frame says "nobody" only about the space it observed. This module turns one frame's
rays into an occupancy statement on a floor grid around the workspace circle, and gives the
distance from the circle to the nearest place a person could stand unseen.

Person model. A person standing at floor point ``p`` fills the vertical segment
``p x [band_min_z_m, band_max_z_m]`` (the *person band*, default 0.1-1.6 m: shins to head,
which every standing adult fills within their footprint). A person there is therefore seen by
any ray that crosses that segment before its return; conversely a ray whose return lies beyond
the segment has *observed it free*.

Grid. Square cells of side ``cell_m`` cover the annulus from the workspace circle out to
``extent_m`` beyond it. Per frame each cell is one of

- *free*: some ray crossed its column within the band before its return (minus
  ``free_margin_m``, the depth noise allowance);
- *body*: within ``body_depth_m`` behind the return of a point of a detected person along its
  ray (that person's own body, which the footprint includes, :func:`extend_by_body_depth`);
- *unobserved*: anything else: outside the field of view or the range, behind the robot,
  behind a person beyond their body depth, behind an obstacle, behind a pixel without return.

Rays: every valid point of the cloud (sensor frame) is a ray from the sensor origin; a point
at or beyond the range limit (a scanner's "no return within range") observes free space up to
the range limit; NaN, Inf and (0, 0, 0) points observe nothing. Each ray is clipped to the
band's heights and marched across the grid in steps of half a cell (a cell grazed between
two samples stays unobserved).

Separation to the unobserved region:

.. math:: d_u = \min_{c\ \text{unobserved, not fenced}} \max(0, |x_c - c_w| - r_w) - h_c,

with ``h_c`` twice the half-diagonal of a cell (a ray that touches part of a cell marks all of
it, and the person may stand anywhere in an unobserved cell: one diagonal covers both). A cell
whose four corners each lie inside a fence polygon (a wall, a guard: ``[[cell.fences]]``) is no
hiding place. Beyond ``extent_m`` nothing is searched (the controller's clear distance caps the
separation there anyway).

Inside the workspace circle (cells whose corners each lie in the disc or a fence) a frame alone
says nothing: a person reaches them only by crossing the ring, so they are searched with the
frames before (:meth:`FreeSpaceGrid.carry_inside`, a reachable set). With ``M`` the places a
person could be at the previous valid frame, captured ``dt`` earlier (its detected footprints
grown by Z_d, its unobserved cells near the circle, and its possible inside cells), an inside
cell is *possible* now when it is not observed free in this frame, the robot's body does not
fill its column, and it lies within ``v_h dt + h_c`` of ``M``. Any possible inside cell makes ``d_u = 0``: someone who crossed the
ring while seen and is then hidden inside (by the robot, by dark clothes, by anything) is not
"nobody". A possible cell stays possible while it stays unobserved (no automatic restart while
someone may be inside, as ISO 13849's restart interlock demands); an unknown ``dt`` reaches
every cell. The first frame assumes nobody inside the circle (a run starts with the workspace
clear).
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Annotated

import numba
import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

from ..config.cell import Fence, points_in_polygon
from ..robot.body import Capsules
from ..robot.workspace import Circle

FloatArray = NDArray[np.float64]
NonNeg = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]

#: A ray is sampled every this many cells along the floor (a cell it only grazes between two
#: samples stays unobserved: fail closed).
_STEP_CELLS = 0.5

#: The unobserved floor kept for the next frame's inside memory reaches this far beyond the
#: circle [m]; a longer gap between valid frames (v_h dt + h_c beyond it) reaches every cell.
_MEMORY_BAND_M = 1.0

#: Spheres per robot capsule when testing which columns the robot fills.
_ROBOT_SAMPLES = 9

#: Cell states of the grid.
UNOBSERVED, FREE, BODY = 0, 1, 2

#: :meth:`FreeSpaceGrid.observe` marches a frame's rows in two halves at once, one on a second
#: thread, when it has at least this many rays and another core is idle (:func:`_idle_core`).
#: Marking is a union (a cell once FREE stays FREE, and observing writes nothing else: the grid
#: is the cell-wise maximum of its marks), so the grid and the counts are those of one pass.
#: 0: always one pass.
SPLIT_RAYS = 4000
_second: tuple[int, ThreadPoolExecutor] | None = None  # (its process, the thread)


def _cores() -> int:
    """The cores this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def _idle_core() -> bool:
    """Whether another core looks idle: the 1-minute load average leaves one free (a lone
    process such as ``svcctl bench``; not a campaign's workers, nor a loaded machine, where a
    second thread only waits for a core and adds ~0.2 ms of hand-over a frame)."""
    cores = _cores()
    return cores > 1 and os.getloadavg()[0] < cores - 0.5


def _second_thread() -> ThreadPoolExecutor | None:
    """The second thread of :meth:`FreeSpaceGrid.observe` (one per process, started on first
    use; a forked child starts its own), or None when no other core is idle."""
    global _second
    if not SPLIT_RAYS or not _idle_core():
        return None
    if _second is None or _second[0] != os.getpid():
        _second = (os.getpid(), ThreadPoolExecutor(1, thread_name_prefix="svcctl-free-space"))
    return _second[1]


class VisibilityConfig(BaseModel):
    """The unobserved-region rule's settings (module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    cell_m: Positive = Field(0.05, le=0.5, description="grid cell side [m]")
    extent_m: Positive = Field(
        4.0, le=20.0, description="the grid reaches this far beyond the workspace circle [m]"
    )
    band_min_z_m: float = Field(
        0.1, allow_inf_nan=False, description="lowest height a standing person fills [m]"
    )
    band_max_z_m: float = Field(
        1.6, allow_inf_nan=False, description="highest height a standing person fills [m]"
    )
    free_margin_m: NonNeg = Field(
        0.05, description="the last stretch of a ray before its return is not counted free [m]"
    )
    ray_stride: int = Field(
        1, ge=1, le=16, description="organized clouds: every k-th row and column is a ray"
    )
    fences: tuple[Fence, ...] = Field((), description="regions no person can come from")
    v_h_m_s: Positive = Field(
        1.6, description="a person's body moves no faster (inside the circle's memory) [m/s]"
    )
    inside_memory: bool = Field(
        True, description="false only for a sabotaged pipeline: the circle's inside unsearched"
    )

    @model_validator(mode="after")
    def _band(self) -> VisibilityConfig:
        if not self.band_min_z_m < self.band_max_z_m:
            raise ValueError("band_min_z_m must be below band_max_z_m")
        return self


@numba.njit(cache=True)
def _ray_samples(
    ox: float, oy: float, oz: float,
    dx: float, dy: float, dz: float,
    s0: float, s1: float,
    zlo: float, zhi: float,
    x0: float, y0: float, cell: float,
) -> tuple[float, float, float, float, int]:  # fmt: skip
    """Where :func:`_march` samples a ray ``o + s d``, ``s`` in [s0, s1], clipped to the band:
    the first sample in grid units ``(fx, fy)``, the step ``(dfx, dfy)`` and the number of
    samples (0: the ray misses the band)."""
    if abs(dz) > 1e-12:
        sa = (zlo - oz) / dz
        sb = (zhi - oz) / dz
        if sa > sb:
            sa, sb = sb, sa
        s0 = max(s0, sa)
        s1 = min(s1, sb)
    elif oz < zlo or oz > zhi:
        return 0.0, 0.0, 0.0, 0.0, 0
    if not s1 > s0:
        return 0.0, 0.0, 0.0, 0.0, 0
    dxy = math.sqrt(dx * dx + dy * dy)
    n = 0 if dxy < 1e-12 else int((s1 - s0) * dxy / (_STEP_CELLS * cell)) + 1
    fx = (ox + s0 * dx - x0) / cell
    fy = (oy + s0 * dy - y0) / cell
    dfx = (s1 - s0) * dx / (cell * max(n, 1))
    dfy = (s1 - s0) * dy / (cell * max(n, 1))
    return fx, fy, dfx, dfy, n + 1


@numba.njit(cache=True)
def _march(
    grid: NDArray[np.uint8],
    ox: float, oy: float, oz: float,
    dx: float, dy: float, dz: float,
    s0: float, s1: float,
    zlo: float, zhi: float,
    x0: float, y0: float, cell: float, value: np.uint8,
) -> None:  # fmt: skip
    """Mark the cells a ray ``o + s d`` crosses for ``s`` in [s0, s1] within the band: every
    sample of :func:`_ray_samples` (half a cell apart) raises its cell to ``value``."""
    fx, fy, dfx, dfy, count = _ray_samples(ox, oy, oz, dx, dy, dz, s0, s1, zlo, zhi, x0, y0, cell)
    ny, nx = grid.shape
    for _ in range(count):
        if fx >= 0.0 and fy >= 0.0:
            ix = int(fx)
            iy = int(fy)
            if ix < nx and iy < ny and grid[iy, ix] < value:
                grid[iy, ix] = value
        fx += dfx
        fy += dfy


@numba.njit(cache=True)
def _ray(
    pts: NDArray[np.floating], i: int, j: int, R: FloatArray, r2min: float, r2max: float,
    range_max: float, margin: float,
) -> tuple[int, float, float, float, float]:  # fmt: skip
    """Ray (i, j) of a sensor-frame grid: (0, ...) no information (NaN, Inf, (0, 0, 0), too
    close); (1, 0, ...) information but nothing free; (2, free length [m], base-frame unit
    direction (dx, dy, dz)) otherwise."""
    x = float(pts[i, j, 0])
    y = float(pts[i, j, 1])
    z = float(pts[i, j, 2])
    r2 = x * x + y * y + z * z
    if not (r2 > r2min) or not math.isfinite(r2):
        return 0, 0.0, 0.0, 0.0, 0.0  # this ray observed nothing
    r = math.sqrt(r2)
    free = range_max if r2 >= r2max else r - margin
    if free <= 0.0:
        return 1, 0.0, 0.0, 0.0, 0.0
    ux, uy, uz = x / r, y / r, z / r
    dx = R[0, 0] * ux + R[0, 1] * uy + R[0, 2] * uz
    dy = R[1, 0] * ux + R[1, 1] * uy + R[1, 2] * uz
    dz = R[2, 0] * ux + R[2, 1] * uy + R[2, 2] * uz
    return 2, free, dx, dy, dz


@numba.njit(cache=True)
def _observe_kernel(
    pts: NDArray[np.floating],
    R: FloatArray,
    t: FloatArray,
    r2min: float,
    r2max: float,
    range_max: float,
    margin: float,
    zlo: float,
    zhi: float,
    x0: float,
    y0: float,
    cell: float,
    stride: int,
    grid: NDArray[np.uint8],
) -> tuple[int, int]:
    """Every ray of the (H, W, 3) sensor-frame grid (every ``stride``-th row and column) marks
    the cells it observed free, one ray after the other (:func:`_march`). -> (rays examined,
    rays with information). The reference of :func:`observe_kernel`."""
    H, W = pts.shape[0], pts.shape[1]
    n_rays = 0
    n_info = 0
    for i in range(0, H, stride):
        for j in range(0, W, stride):
            n_rays += 1
            kind, free, dx, dy, dz = _ray(pts, i, j, R, r2min, r2max, range_max, margin)
            n_info += kind > 0
            if kind == 2:
                _march(
                    grid, t[0], t[1], t[2], dx, dy, dz, 0.0, free,
                    zlo, zhi, x0, y0, cell, np.uint8(FREE),
                )  # fmt: skip
    return n_rays, n_info


@numba.njit(cache=True)
def _claim_kernel(
    pts: FloatArray,
    o: FloatArray,
    depth: float,
    zlo: float,
    zhi: float,
    x0: float,
    y0: float,
    cell: float,
    grid: NDArray[np.uint8],
) -> None:
    """Cells within ``depth`` behind each point (N, 3), base frame, along its ray: BODY."""
    for k in range(pts.shape[0]):
        dx = pts[k, 0] - o[0]
        dy = pts[k, 1] - o[1]
        dz = pts[k, 2] - o[2]
        r = math.sqrt(dx * dx + dy * dy + dz * dz)
        if r < 1e-9:
            continue
        _march(
            grid, o[0], o[1], o[2], dx / r, dy / r, dz / r, r, r + depth,
            zlo, zhi, x0, y0, cell, np.uint8(2),
        )  # fmt: skip


@numba.njit(cache=True)
def _nearest_kernel(flat: NDArray[np.uint8], order: NDArray[np.int64], dist: FloatArray) -> float:
    for k in range(order.shape[0]):
        if flat[order[k]] == 0:
            return float(dist[k])
    return math.inf


def extend_by_body_depth(points: FloatArray, origin: FloatArray, depth_m: float) -> FloatArray:
    """The footprint's hidden side: each point (N, 3) [m], base frame, moved ``depth_m`` [m]
    farther along its viewing ray from ``origin`` (3,). -> (N, 3)."""
    d = points - origin
    r = np.linalg.norm(d, axis=1, keepdims=True)
    out: FloatArray = points + depth_m * d / np.maximum(r, 1e-9)
    return out


class FreeSpaceGrid:
    """One sensor's floor grid around the workspace circle (module docstring).

    ``sensor_xyz_m`` is the ray origin in the base frame. Per frame: :meth:`reset`,
    :meth:`observe`, :meth:`claim`, then :meth:`nearest_unobserved_m`.
    """

    def __init__(self, config: VisibilityConfig, workspace: Circle) -> None:
        self.config = config
        self.workspace = workspace
        c = config.cell_m
        cx, cy = workspace.center_xy
        reach = workspace.radius_m + config.extent_m
        n = math.ceil(2.0 * reach / c)
        self.x0, self.y0 = cx - reach, cy - reach
        self.shape = (n, n)
        self.grid = np.zeros(self.shape, dtype=np.uint8)
        ix = np.arange(n)
        xc = self.x0 + (ix + 0.5) * c
        yc = self.y0 + (ix + 0.5) * c
        X, Y = np.meshgrid(xc, yc)  # (ny, nx)
        rho = np.hypot(X - cx, Y - cy).reshape(-1)
        half_diag = c / math.sqrt(2.0)
        dist = np.maximum(rho - workspace.radius_m, 0.0) - 2.0 * half_diag
        dist = np.maximum(dist, 0.0)
        # A cell is searched unless each of its corners lies in the workspace disc or in a
        # fence (corners tested: a sliver thinner than a cell between the two is not searched).
        covered = np.ones(n * n, dtype=bool)
        centers = np.column_stack([X.reshape(-1), Y.reshape(-1)])
        polys = [np.asarray(f.polygon_xy_m, dtype=np.float64) for f in config.fences]
        self.fenced = np.ones(n * n, dtype=bool) if polys else np.zeros(n * n, dtype=bool)
        for ox, oy in ((-0.5, -0.5), (-0.5, 0.5), (0.5, -0.5), (0.5, 0.5)):
            corner = centers + np.array([ox * c, oy * c])
            in_fence = np.zeros(n * n, dtype=bool)
            for poly in polys:
                in_fence |= points_in_polygon(corner, poly)
            if polys:
                self.fenced &= in_fence
            in_disc = np.hypot(corner[:, 0] - cx, corner[:, 1] - cy) <= workspace.radius_m
            covered &= in_disc | in_fence
        candidate = ~covered & (dist <= config.extent_m)
        idx = np.flatnonzero(candidate)
        order = np.argsort(dist[idx], kind="stable")
        self._order = idx[order].astype(np.int64)
        self._dist = dist[idx][order].astype(np.float64)
        #: searched cells' centre distance beyond the circle [m], in ``_order``'s order
        self._gap = (rho[idx] - workspace.radius_m)[order]
        self._centers = centers
        self.h_c = 2.0 * half_diag
        #: cells inside the circle (not searched frame by frame) that are not fenced
        self._inside = np.flatnonzero(covered & ~self.fenced).astype(np.int64)
        #: inside cells a person may occupy in the last frame (flat indices)
        self.inside_possible = np.zeros(0, dtype=np.int64)
        self._memory: _Memory | None = None
        self._rays: FloatArray = np.empty((0, 5))  # observe_kernel's scratch
        self._second_grid: NDArray[np.uint8] | None = None  # the second thread's marks
        #: False: :meth:`robot_columns` in numpy (the reference of its kernel; for tests)
        self.compiled = True

    def reset(self) -> None:
        self.grid.fill(UNOBSERVED)

    def observe(
        self,
        grid_sensor: NDArray[np.floating],
        base_T_sensor: FloatArray,
        range_min_m: float,
        range_max_m: float,
    ) -> tuple[int, int]:
        """Mark what the rays of a sensor-frame cloud (H, W, 3) or (N, 3) observed free.

        -> (rays examined, rays that carry information: a return or "nothing within range").
        Compiled (:func:`observe_kernel`); a large organized frame's rows on two threads
        when another core is idle (:data:`SPLIT_RAYS`), the same grid.
        """
        g = grid_sensor if grid_sensor.ndim == 3 else grid_sensor[None]
        cfg = self.config
        R = np.ascontiguousarray(base_T_sensor[:3, :3])
        t = np.ascontiguousarray(base_T_sensor[:3, 3])
        stride = cfg.ray_stride if grid_sensor.ndim == 3 else 1
        rows, cols = -(-g.shape[0] // stride), -(-g.shape[1] // stride)
        if self._rays.shape[0] < rows * cols:
            self._rays = np.empty((rows * cols, 5))
        args = (
            R, t, range_min_m**2, range_max_m**2, range_max_m, cfg.free_margin_m,
            cfg.band_min_z_m, cfg.band_max_z_m, self.x0, self.y0, cfg.cell_m,
        )  # fmt: skip
        second = _second_thread() if rows >= 2 and rows * cols >= SPLIT_RAYS else None
        if second is None:
            n_rays, n_info = observe_kernel(g, *args, stride, self.grid, self._rays)
            return int(n_rays), int(n_info)
        # the same rays, the sampled rows taken alternately: every other one here, the others
        # on the second thread (near and far rows alike on both) into a grid of its own (no
        # cache line shared while marking), then the union of the two
        s = stride
        if self._second_grid is None:
            self._second_grid = np.zeros_like(self.grid)
        other = self._second_grid
        other.fill(UNOBSERVED)
        later = second.submit(
            observe_kernel, g[s :: 2 * s, ::s], *args, 1, other,
            self._rays[-(-rows // 2) * cols :],
        )  # fmt: skip
        n1, i1 = observe_kernel(g[:: 2 * s, ::s], *args, 1, self.grid, self._rays)
        n2, i2 = later.result()
        np.maximum(self.grid, other, out=self.grid)  # FREE where either marked it
        return int(n1 + n2), int(i1 + i2)

    def observe_reference(
        self,
        grid_sensor: NDArray[np.floating],
        base_T_sensor: FloatArray,
        range_min_m: float,
        range_max_m: float,
    ) -> tuple[int, int]:
        """:meth:`observe` one ray after the other (:func:`_observe_kernel`): the readable
        reference of :func:`svcctl.core.perception.visibility.observe_kernel`."""
        g = grid_sensor if grid_sensor.ndim == 3 else grid_sensor[None]
        cfg = self.config
        R = np.ascontiguousarray(base_T_sensor[:3, :3])
        t = np.ascontiguousarray(base_T_sensor[:3, 3])
        stride = cfg.ray_stride if grid_sensor.ndim == 3 else 1
        n_rays, n_info = _observe_kernel(
            g, R, t, range_min_m**2, range_max_m**2, range_max_m, cfg.free_margin_m,
            cfg.band_min_z_m, cfg.band_max_z_m, self.x0, self.y0, cfg.cell_m, stride, self.grid,
        )  # fmt: skip
        return int(n_rays), int(n_info)

    def claim(self, points_base: FloatArray, origin: FloatArray, depth_m: float) -> None:
        """The body behind detected people's points (N, 3) [m]: not a hiding place."""
        if points_base.shape[0] == 0 or depth_m <= 0.0:
            return
        cfg = self.config
        _claim_kernel(
            np.ascontiguousarray(points_base, dtype=np.float64), np.asarray(origin, np.float64),
            depth_m, cfg.band_min_z_m, cfg.band_max_z_m, self.x0, self.y0, cfg.cell_m, self.grid,
        )  # fmt: skip

    def see_through(self, points_base: FloatArray, origin: FloatArray) -> None:
        """Sabotage ``no-body-depth`` only (a naive pipeline): the floor behind detected
        people's points (N, 3) [m] along their rays, out to the grid's reach, counted free."""
        if points_base.shape[0] == 0:
            return
        cfg = self.config
        far = 2.0 * (self.workspace.radius_m + cfg.extent_m) + 10.0
        pts = np.ascontiguousarray(points_base, dtype=np.float64)
        o = np.asarray(origin, np.float64)
        for k in range(pts.shape[0]):
            d = pts[k] - o
            r = float(np.linalg.norm(d))
            if r < 1e-9:
                continue
            _march(
                self.grid, o[0], o[1], o[2], d[0] / r, d[1] / r, d[2] / r, r, r + far,
                cfg.band_min_z_m, cfg.band_max_z_m, self.x0, self.y0, cfg.cell_m, np.uint8(FREE),
            )  # fmt: skip

    def robot_columns(self, cells: NDArray[np.int64], robot: Capsules | None) -> NDArray[np.bool_]:
        """Which cells (flat indices) have their centre's column, within the person band,
        inside the robot's body: no standing person fits there. Each capsule is sampled as
        spheres along its axis (inside the capsule, so fewer cells are excluded: fail closed).

        Compiled (unless ``compiled`` is false, then this numpy is the reference):
        :func:`svcctl.core.perception.visibility.columns_kernel`."""
        out = np.zeros(cells.size, dtype=bool)
        if robot is None or len(robot.radius) == 0 or cells.size == 0:
            return out
        cfg = self.config
        xy = self._centers[cells]  # (C, 2)
        s = np.linspace(0.0, 1.0, _ROBOT_SAMPLES)[:, None, None]
        p = (robot.a[None] + s * (robot.b - robot.a)[None]).reshape(-1, 3)  # (S K, 3)
        r = np.broadcast_to(robot.radius[None], (_ROBOT_SAMPLES, len(robot.radius))).reshape(-1)
        if self.compiled:
            columns_kernel(
                np.ascontiguousarray(xy), p, np.ascontiguousarray(r), cfg.band_min_z_m,
                cfg.band_max_z_m, out,
            )  # fmt: skip
            return out
        h2 = np.sum((xy[:, None, :] - p[None, :, :2]) ** 2, axis=2)  # (C, S K)
        half = np.sqrt(np.maximum(r[None] ** 2 - h2, 0.0))  # the chord's half height
        hit = (h2 < r[None] ** 2) & (p[None, :, 2] + half >= cfg.band_min_z_m)
        hit &= p[None, :, 2] - half <= cfg.band_max_z_m
        out |= hit.any(axis=1)
        return out

    def carry_inside(
        self,
        captured_s: float | None,
        footprints: list[tuple[FloatArray, FloatArray]],
        z_d_m: float,
        robot: Capsules | None = None,
    ) -> int:
        """The possible inside cells of this frame (module docstring), then this frame kept
        for the next. ``captured_s`` [s] (None: unknown, so any time may have passed);
        ``footprints``: each detected person's ellipse as (center (2,), shape (2, 2) [m^-2]);
        ``z_d_m`` [m]; ``robot`` the robot's capsules (base frame): a cell whose column the
        robot fills holds nobody. Call after :meth:`observe` and :meth:`claim`. -> how many possible
        cells are unobserved (:attr:`inside_possible`; a possible cell a detected person's body
        claims is kept for the next frame but left to that person's ellipse).

        Compiled: the distance test to the kept cells,
        :func:`svcctl.core.perception.visibility.near_kernel` (this numpy when ``compiled`` is
        false)."""
        flat = self.grid.reshape(-1)
        cand = self._inside[flat[self._inside] != FREE]
        cand = cand[~self.robot_columns(cand, robot)]
        mem = self._memory if self.config.inside_memory else None
        possible = np.zeros(0, dtype=np.int64)
        if mem is not None and cand.size:
            if captured_s is None or not math.isfinite(mem.t_s):
                dt = math.inf
            else:
                dt = max(0.0, captured_s - mem.t_s)
            reach = self.config.v_h_m_s * dt + self.h_c
            if reach >= mem.band_m:  # beyond what was kept: anyone could be anywhere
                possible = cand
            else:
                xy = self._centers[cand]
                near = np.zeros(cand.size, dtype=bool)
                if mem.cells.size and self.compiled:
                    near_kernel(xy, np.ascontiguousarray(self._centers[mem.cells]), reach, near)
                elif mem.cells.size:  # the reference of near_kernel
                    d = xy[:, None, :] - self._centers[mem.cells][None, :, :]
                    near |= np.min(np.einsum("ijk,ijk->ij", d, d), axis=1) <= reach * reach
                for center, semi, R in mem.ellipses:
                    # the ellipse grown by m lies inside itself scaled by 1 + m / (minor
                    # semi-axis): support functions, h(u) >= minor semi-axis in every u
                    g = semi * (1.0 + (reach + mem.z_d_m) / float(semi.min()))
                    e = (xy - center) @ R
                    near |= (e[:, 0] / g[0]) ** 2 + (e[:, 1] / g[1]) ** 2 <= 1.0
                possible = cand[near]
        # a possible cell some detected person's points claim is theirs: their ellipse says it
        self.inside_possible = possible[flat[possible] == UNOBSERVED]
        # this frame, for the next: its unobserved cells near the circle, its people, `possible`
        k = int(np.searchsorted(self._gap, _MEMORY_BAND_M, side="right"))
        ring = self._order[:k]
        ring = ring[flat[ring] == UNOBSERVED]
        ellipses = []
        for center, shape in footprints:
            w, V = np.linalg.eigh(np.asarray(shape, dtype=np.float64))
            ellipses.append((np.asarray(center, np.float64), 1.0 / np.sqrt(w), V))
        self._memory = _Memory(
            math.nan if captured_s is None else float(captured_s),
            np.concatenate([ring, possible]), _MEMORY_BAND_M, tuple(ellipses), z_d_m,
        )  # fmt: skip
        return int(self.inside_possible.size)

    def forget(self) -> None:
        """Drop the frames before (a new run starts, the workspace clear)."""
        self._memory = None
        self.inside_possible = np.zeros(0, dtype=np.int64)

    def nearest_unobserved_m(self) -> float:
        """``d_u`` [m] (module docstring): 0 when a person may be inside the circle, +inf when
        every searched cell was observed."""
        if self.inside_possible.size:
            return 0.0
        return float(_nearest_kernel(self.grid.reshape(-1), self._order, self._dist))

    def unobserved_mask(self) -> NDArray[np.bool_]:
        """(ny, nx) cells searched and unobserved in the last frame, and the inside cells a
        person may occupy (for ``adaptive-links``, plots and tests)."""
        m = np.zeros(self.shape[0] * self.shape[1], dtype=bool)
        m[self._order] = True
        m &= self.grid.reshape(-1) == UNOBSERVED
        m[self.inside_possible] = True
        out: NDArray[np.bool_] = m.reshape(self.shape)
        return out


@dataclass(frozen=True)
class _Memory:
    """What :meth:`FreeSpaceGrid.carry_inside` keeps of a frame: capture time [s] (NaN:
    unknown), the cells a person may occupy near the circle (flat indices: unobserved ones
    within ``band_m`` of it, and possible inside ones), the detected people's ellipses
    (center, semi-axes, axes (2, 2)) and Z_d [m]."""

    t_s: float
    cells: NDArray[np.int64]
    band_m: float
    ellipses: tuple[tuple[FloatArray, FloatArray, FloatArray], ...]
    z_d_m: float


# Compiled kernels: each transcribes the readable reference its docstring names.


@numba.njit(cache=True, inline="always")
def _mark_free(flat: NDArray[np.uint8], nx: int, fnx: float, fny: float, fx: float,
               fy: float) -> None:  # fmt: skip
    """One sample of :func:`_march` with value FREE, on the flat grid ``flat`` (ny nx)."""
    if 0.0 <= fx < fnx and 0.0 <= fy < fny:  # as fx >= 0, int(fx) < nx (and for y)
        k = int(fy) * nx + int(fx)
        if flat[k] < FREE:
            flat[k] = FREE


@numba.njit(cache=True, nogil=True)
def observe_kernel(
    pts: NDArray[np.floating], R: FloatArray, t: FloatArray, r2min: float, r2max: float,
    range_max: float, margin: float, zlo: float, zhi: float, x0: float, y0: float,
    cell: float, stride: int, grid: NDArray[np.uint8], rays: FloatArray,
) -> tuple[int, int]:  # fmt: skip
    """:meth:`svcctl.core.perception.visibility.FreeSpaceGrid.observe_reference` (the kernel
    :func:`_observe_kernel`) with the same samples, two rays at a time: first every ray's
    samples (:func:`_ray_samples`) into ``rays`` (n, 5), then the rays marched in pairs, whose
    two independent chains of additions overlap in the processor. Marking is a union (a cell
    once FREE stays FREE), so the order of the rays does not change the grid."""
    H, W = pts.shape[0], pts.shape[1]
    n_rays = 0
    n_info = 0
    m = 0
    for i in range(0, H, stride):
        for j in range(0, W, stride):
            n_rays += 1
            kind, free, dx, dy, dz = _ray(pts, i, j, R, r2min, r2max, range_max, margin)
            n_info += kind > 0
            if kind == 2:
                fx, fy, dfx, dfy, count = _ray_samples(
                    t[0], t[1], t[2], dx, dy, dz, 0.0, free, zlo, zhi, x0, y0, cell
                )
                if count > 0:
                    rays[m, 0], rays[m, 1], rays[m, 2], rays[m, 3] = fx, fy, dfx, dfy
                    rays[m, 4] = count
                    m += 1
    ny, nx = grid.shape
    fnx, fny = float(nx), float(ny)
    flat = grid.reshape(-1)
    for p in range(0, m - 1, 2):
        a0, b0, da0, db0, n0 = rays[p, 0], rays[p, 1], rays[p, 2], rays[p, 3], int(rays[p, 4])
        a1, b1, da1, db1 = rays[p + 1, 0], rays[p + 1, 1], rays[p + 1, 2], rays[p + 1, 3]
        n1 = int(rays[p + 1, 4])
        both = min(n0, n1)
        for _ in range(both):
            _mark_free(flat, nx, fnx, fny, a0, b0)
            _mark_free(flat, nx, fnx, fny, a1, b1)
            a0 += da0
            b0 += db0
            a1 += da1
            b1 += db1
        for _ in range(both, n0):
            _mark_free(flat, nx, fnx, fny, a0, b0)
            a0 += da0
            b0 += db0
        for _ in range(both, n1):
            _mark_free(flat, nx, fnx, fny, a1, b1)
            a1 += da1
            b1 += db1
    if m % 2:
        a0, b0, da0, db0, n0 = (
            rays[m - 1, 0],
            rays[m - 1, 1],
            rays[m - 1, 2],
            rays[m - 1, 3],
            int(rays[m - 1, 4]),
        )
        for _ in range(n0):
            _mark_free(flat, nx, fnx, fny, a0, b0)
            a0 += da0
            b0 += db0
    return n_rays, n_info


@numba.njit(cache=True)
def columns_kernel(
    xy: FloatArray, p: FloatArray, r: FloatArray, zlo: float, zhi: float,
    out: NDArray[np.bool_],
) -> None:  # fmt: skip
    """:meth:`svcctl.core.perception.visibility.FreeSpaceGrid.robot_columns` cell by cell, in
    its operations: ``out[c]`` when some sphere (centre ``p[k]`` (S K, 3), radius ``r[k]``)
    holds cell c's column ``xy[c]`` (C, 2) over a chord reaching into ``[zlo, zhi]``."""
    for c in range(xy.shape[0]):
        hit = False
        for k in range(p.shape[0]):
            dx = xy[c, 0] - p[k, 0]
            dy = xy[c, 1] - p[k, 1]
            h2 = dx**2 + dy**2
            r2 = r[k] ** 2
            half = math.sqrt(max(r2 - h2, 0.0))  # the chord's half height
            if h2 < r2 and p[k, 2] + half >= zlo and p[k, 2] - half <= zhi:
                hit = True
                break
        out[c] = hit


@numba.njit(cache=True)
def near_kernel(xy: FloatArray, kept: FloatArray, reach: float, near: NDArray[np.bool_]) -> None:
    """:meth:`svcctl.core.perception.visibility.FreeSpaceGrid.carry_inside`'s test of the cells
    ``xy`` (C, 2) against the cells kept from the frame before (``kept`` (M, 2)), in its
    operations: ``near[c]`` is set when some kept cell lies within ``reach`` [m]
    (``dx^2 + dy^2 <= reach^2``)."""
    r2 = reach * reach
    for c in range(xy.shape[0]):
        for m in range(kept.shape[0]):
            dx = xy[c, 0] - kept[m, 0]
            dy = xy[c, 1] - kept[m, 1]
            if dx * dx + dy * dy <= r2:
                near[c] = True
                break
