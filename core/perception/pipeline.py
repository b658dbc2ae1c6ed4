"""From a point cloud to the separation ``d_s`` (paper Sec. IV, Fig. 4).

Steps, in this order (cheapest rejection first, so later steps see few points):

1. decimation (organized clouds (H, W, 3) only): keep every k-th row and column;
2. validity, in the sensor frame: ``range_min^2 < |p|^2 < range_max^2``, which in one pass
   drops NaN and +-Inf coordinates (the comparison is false), the (0, 0, 0) "no return"
   points and points beyond the range, whatever the cloud's ``is_dense`` says;
3. to the base frame: ``p_base = R p_sensor + t`` with ``base_T_sensor = [[R, t], [0, 1]]``;
4. crop box ``roi_min_xyz_m <= p_base <= roi_max_xyz_m`` and floor removal
   ``z > floor_height_m + floor_margin_m``;
5. self-filter: drop points within ``radius + self_filter_margin_m`` of a robot capsule;
6. optional voxel thinning (one measured point kept per voxel);
7. XY clustering (:mod:`svcctl.core.perception.clustering`); with ``legs`` (a scanner at leg
   height), leg clusters within a step length are one person whose footprint holds both legs
   and the body between them (:mod:`svcctl.core.perception.legs`), else one cluster is one
   person;
8. per person: minimum-area enclosing ellipse of the XY projection, and its exact distance to
   the workspace circle (:func:`ellipse_circle_distance`).

The separation is ``d_s = max(0, min(min_people dist(E_person, workspace), d_u) - Z_d - C)``,
with ``Z_d`` the sensor's position uncertainty [m] (ISO/TS 15066, measurement error only), ``C``
the limb reach (``limb_reach_m``, ISO 13855's intrusion distance) and ``d_u``
the distance to the nearest floor region the frame did not observe (:mod:`.visibility`, when
``visibility`` is set; +inf otherwise); ``+inf`` when nobody is left and everything was seen.
Malformed input (shape, dtype) raises ``ValueError``.

Fail-closed rules of issue 13 (each in its own function below):

- *No data is not "nobody"* (:meth:`Perception._validity`): a frame whose share of rays with
  information (a return, or "nothing within range") is below ``min_valid_fraction`` is no
  measurement (``valid = False``): the caller keeps ageing the last separation and reports
  ``sensor_invalid``. An empty cloud is invalid.
- *Noise near the robot is kept* (:meth:`Perception._keep_cluster`): a cluster with fewer than
  ``min_cluster_points`` points is dropped as noise only if every one of its points is farther
  than ``keep_small_clusters_within_m`` (the braking start distance, set by the pipeline) from
  the workspace circle; closer, it is a person.
- *Body depth* (:func:`.visibility.extend_by_body_depth`): a sensor sees the side of a person
  facing it; each footprint also contains its points moved ``body_depth_m`` farther along their
  viewing ray, before the ellipse is fitted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Any

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

from ..compiled import jit
from ..config.pipeline import PerceptionSettings
from ..robot.body import Capsules, points_inside
from ..robot.workspace import Circle
from .clustering import cluster_xy
from .ellipse import (
    DEFAULT_MIN_SEMI_AXIS_M,
    DEFAULT_TOLERANCE,
    Ellipse,
    ellipse_circle_distance,
    min_area_enclosing_ellipse,
)
from .legs import LegSettings, cluster_members, group_legs
from .visibility import (
    FreeSpaceGrid,
    VisibilityConfig,
    extend_by_body_depth,
)

FloatArray = NDArray[np.float64]
Vec3 = tuple[float, float, float]
NonNeg = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]


def _setting(name: str) -> Any:
    """The default of the pipeline's ``[perception]`` table for the same field: one place."""
    return PerceptionSettings.model_fields[name].default


class PerceptionConfig(BaseModel):
    """Filters and clustering of the perception pipeline (all lengths in the base frame [m]).

    The pipeline's ``[perception]`` table (:class:`svcctl.core.config.pipeline.PerceptionSettings`,
    what a user writes) resolved for one sensor: its range limits, the decimation and cluster
    size for its kind, the margins from the controller (:func:`svcctl.core.sensing.synthetic.
    perception_settings`). The fields both have take that table's defaults, so a library user's
    ``PerceptionConfig()`` sees what a pipeline without a ``[perception]`` table sees.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    roi_min_xyz_m: Vec3 = Field(
        _setting("roi_min_xyz_m"), description="crop box lower corner in the robot base frame [m]"
    )
    roi_max_xyz_m: Vec3 = Field(
        _setting("roi_max_xyz_m"), description="crop box upper corner in the robot base frame [m]"
    )
    floor_height_m: float = Field(
        _setting("floor_height_m"),
        allow_inf_nan=False,
        description="height of the floor in the robot base frame [m]",
    )
    floor_margin_m: NonNeg = Field(
        _setting("floor_margin_m"),
        description="points at or below floor_height_m + floor_margin_m are floor [m]",
    )
    range_min_m: NonNeg = Field(
        0.05, description="sensor-frame distance at or below which a point is no return [m]"
    )
    range_max_m: Positive = Field(
        10.0, description="sensor-frame distance at or beyond which a point is dropped [m]"
    )
    self_filter_margin_m: NonNeg = Field(
        _setting("self_filter_margin_m"),
        description="points within capsule radius + this of the robot are its own [m]",
    )
    voxel_size_m: Positive | None = Field(
        _setting("voxel_size_m"),
        description="optional voxel thinning cell (one point kept per voxel) [m]",
    )
    cluster_tolerance_m: Positive = Field(
        _setting("cluster_tolerance_m"),
        description="XY grid cell of the clustering; closer points are one person [m]",
    )
    min_cluster_points: int = Field(
        _setting("min_cluster_points"),
        ge=1,
        description="clusters with fewer points (after decimation) are noise [-]",
    )
    decimation: int = Field(
        _setting("decimation"),
        ge=1,
        description="organized clouds: keep every k-th row and column, first [-]",
    )
    ellipse_tolerance: float = Field(
        DEFAULT_TOLERANCE, gt=0.0, lt=1e-2, description="relative area optimality of ellipses [-]"
    )
    min_semi_axis_m: Positive = Field(
        DEFAULT_MIN_SEMI_AXIS_M, description="smallest ellipse semi-axis (degenerate clusters) [m]"
    )
    min_valid_fraction: float = Field(
        _setting("min_valid_fraction"),
        ge=0.0,
        le=1.0,
        description="a frame with a smaller share of rays carrying information is no "
        "measurement (NaN, Inf and (0, 0, 0) points carry none) [-]",
    )
    keep_small_clusters_within_m: NonNeg = Field(
        0.0,
        description="clusters below min_cluster_points with a point this close to the "
        "workspace circle are people, not noise (the pipeline sets the braking start distance) [m]",
    )
    limb_reach_m: NonNeg = Field(
        0.0,
        le=3.0,
        description="intrusion distance C (ISO 13855): a limb may reach this far beyond the "
        "body at any speed; taken off the separation like Z_d [m]",
    )
    body_depth_m: NonNeg = Field(
        _setting("body_depth_m"),
        le=2.0,
        description="depth of a body beyond its visible surface along the ray [m]",
    )
    extend_footprints: bool = Field(
        True,
        description="false only for a sabotaged pipeline (no-body-depth): footprints without "
        "body depth, and the floor behind detected people counted seen",
    )
    visibility: VisibilityConfig | None = Field(
        None, description="the unobserved-region rule; None: the cloud is the whole truth"
    )
    legs: LegSettings | None = Field(
        None, description="scans at leg height: pair leg clusters into people (perception.legs)"
    )

    @model_validator(mode="after")
    def _ordered(self) -> PerceptionConfig:
        for axis, lo, hi in zip("xyz", self.roi_min_xyz_m, self.roi_max_xyz_m, strict=True):
            if not lo < hi:
                raise ValueError(f"roi_min_xyz_m.{axis} ({lo}) must be below roi_max_xyz_m ({hi})")
        if not self.range_min_m < self.range_max_m:
            raise ValueError("range_min_m must be below range_max_m")
        return self


@dataclass(frozen=True)
class Person:
    """One cluster: its XY ellipse, distance to the workspace circle, and where it is reached.

    ``distance_m`` = exact ellipse-to-circle distance before ``Z_d`` [m] (0 on overlap);
    ``closest_point_xy`` (2,) on the ellipse [m]; ``n_points``; ``centroid_xyz_m`` (3,) mean of
    its points in the base frame [m]; ``legs`` the leg clusters it was paired from (0 when
    legs are not paired).
    """

    ellipse: Ellipse
    distance_m: float
    closest_point_xy: FloatArray
    n_points: int
    centroid_xyz_m: FloatArray
    legs: int = 0


@dataclass(frozen=True)
class PerceptionResult:
    """One frame's separation.

    ``separation_m`` = max(0, raw_separation_m - Z_d) [m], +inf when nobody is seen;
    ``raw_separation_m`` = min over people of ``distance_m`` [m] (+inf when nobody);
    ``people`` by decreasing size; ``nearest`` index into people (None when empty).
    Counts: ``n_input`` points in the cloud as given, ``n_examined`` after decimation,
    ``n_valid`` finite, non-zero and in range, ``n_after_filters`` after crop, floor,
    self-filter and voxel thinning (what the clustering saw).
    """

    separation_m: float
    raw_separation_m: float
    people: tuple[Person, ...]
    nearest: int | None
    n_input: int
    n_examined: int
    n_valid: int
    n_after_filters: int
    valid: bool = True
    valid_fraction: float = 1.0
    unobserved_separation_m: float = math.inf
    #: cells inside the workspace circle a person may occupy unseen (0: none; then d_u = 0)
    inside_cells: int = 0

    @property
    def from_person(self) -> bool:
        """Whether the separation is a person's seen in this frame: bounded above as well
        (their true distance lies within Z_d of what was measured), not the nearest unobserved
        floor's, which only bounds it below (anyone there could be farther)."""
        if self.nearest is None:
            return False
        p = self.people[self.nearest]  # a held person (0 points) is an aged disc: a lower bound
        return p.n_points > 0 and p.distance_m <= self.unobserved_separation_m


def _check_transform(T: FloatArray) -> FloatArray:
    M = np.asarray(T, dtype=np.float64)
    if M.shape != (4, 4) or not np.all(np.isfinite(M)):
        raise ValueError(f"base_T_sensor must be a finite (4, 4) matrix, got shape {M.shape}")
    R = M[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0.0:
        raise ValueError("base_T_sensor's rotation block must be a proper rotation (R^T R = I)")
    if not np.allclose(M[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError("base_T_sensor's last row must be (0, 0, 0, 1)")
    return M


class Perception:
    """The perception pipeline of one sensor (module docstring: steps and formulas).

    ``base_T_sensor`` (4, 4) maps sensor-frame points into the robot base frame;
    ``workspace`` is the circle the separation is measured to; ``position_uncertainty_m`` is
    the sensor's ``Z_d`` [m]. ``process`` is a pure function of its arguments and the
    constructor's (the free-space grid is a scratch buffer reset at every frame).
    """

    def __init__(
        self,
        config: PerceptionConfig,
        base_T_sensor: FloatArray,
        workspace: Circle,
        position_uncertainty_m: float,
    ) -> None:
        if not (math.isfinite(position_uncertainty_m) and position_uncertainty_m >= 0.0):
            raise ValueError(
                f"position_uncertainty_m must be finite and >= 0, got {position_uncertainty_m}"
            )
        self.config = config
        self.base_T_sensor = _check_transform(base_T_sensor)
        self._free = (
            FreeSpaceGrid(config.visibility, workspace) if config.visibility is not None else None
        )
        self.workspace = workspace
        self.position_uncertainty_m = float(position_uncertainty_m)
        #: The points the last :meth:`process` clustered (base frame [m], (M, 3)); for viewers.
        self.last_points: FloatArray = np.zeros((0, 3))
        R = self.base_T_sensor[:3, :3]
        t = self.base_T_sensor[:3, 3]
        self._R64 = np.ascontiguousarray(R)
        self._t64 = t.copy()
        self._r2min = config.range_min_m**2
        self._r2max = config.range_max_m**2
        lo = np.array(config.roi_min_xyz_m, dtype=np.float64)
        lo[2] = max(lo[2], config.floor_height_m + config.floor_margin_m)
        self._lo = lo
        self._hi = np.array(config.roi_max_xyz_m, dtype=np.float64)
        # crop_kernel's thresholds in each cloud precision (the tests compare in that precision)
        self._limits = {
            f: (
                np.array([*R[2], t[2]], dtype=f),
                np.array([self._r2min, self._r2max], dtype=f),
                np.array([lo[2], self._hi[2]], dtype=f),
            )
            for f in (np.float32, np.float64)
        }

    @property
    def free_space(self) -> FreeSpaceGrid | None:
        """The unobserved-region grid of the last frame processed (None when the rule is off)."""
        return self._free

    def _grid(self, cloud: NDArray[np.floating]) -> tuple[NDArray[np.floating], int]:
        """Validate; decimate an organized cloud (a strided view, no copy). -> (cloud, n_input)."""
        c = cloud
        if not isinstance(c, np.ndarray):
            raise ValueError(f"cloud must be a numpy array, got {type(c).__name__}")
        if c.dtype not in (np.float32, np.float64):
            raise ValueError(f"cloud must be float32 or float64, got dtype {c.dtype}")
        if c.ndim == 3 and c.shape[2] == 3:
            n_input = c.shape[0] * c.shape[1]
            k = self.config.decimation
            return (c[::k, ::k] if k > 1 else c), n_input
        if c.ndim == 2 and c.shape[1] == 3:
            return c, c.shape[0]
        raise ValueError(f"cloud must have shape (N, 3) or organized (H, W, 3), got {c.shape}")

    def _crop(self, c: NDArray[np.floating]) -> tuple[FloatArray, int]:
        """Steps 1-5 on the (possibly strided) grid, compiled
        (:func:`svcctl.core.perception.pipeline.crop_kernel`) -> (points (M, 3) in the base frame [m], n_valid).

        The range test and the base-frame height ``z_b = R[2] . p + t_z`` (floor and crop-box
        height) run in the cloud's precision before any copy, so only the points above the floor
        are transformed. :meth:`_crop_reference` is the same in numpy, up to the last bit of
        ``R p + t`` (a sum here, a matrix product there): a point exactly on a crop-box face
        (metres from the workspace) may fall on either side."""
        grid = c if c.ndim == 3 else c[None]
        zrow, r2_lim, z_lim = self._limits[c.dtype.type]
        out = np.empty((grid.shape[0] * grid.shape[1], 3))
        m, n_valid = crop_kernel(
            grid, zrow, r2_lim, z_lim, self._R64, self._t64,
            self._lo[:2], self._hi[:2], out,
        )  # fmt: skip
        return out[:m], int(n_valid)

    def _crop_reference(self, c: NDArray[np.floating]) -> tuple[FloatArray, int]:
        """:meth:`_crop` written with numpy column arithmetic (the compiled kernel's reference)."""
        x, y, z = c[..., 0], c[..., 1], c[..., 2]
        f = x.dtype.type
        R, t = self.base_T_sensor[:3, :3], self.base_T_sensor[:3, 3]
        lo, hi = self._lo, self._hi
        with np.errstate(invalid="ignore", over="ignore"):  # NaN/Inf are expected input
            r2 = x * x
            r2 += y * y
            r2 += z * z
            # NaN and +-Inf fail every comparison below; (0, 0, 0) fails r2 > r2min (or > 0)
            valid = r2 < f(self._r2max)
            valid &= r2 > f(self._r2min)
            n_valid = int(np.count_nonzero(valid))
            zb = x * f(R[2, 0])
            zb += y * f(R[2, 1])
            zb += z * f(R[2, 2])
            zb += f(t[2])
            valid &= zb > f(lo[2])
            valid &= zb <= f(hi[2])
        pts = c[valid]  # (M, 3), sensor frame, above the floor
        pb = np.asarray(pts, dtype=np.float64) @ self._R64.T
        pb += self._t64
        keep = (pb[:, 0] >= lo[0]) & (pb[:, 0] <= hi[0])
        keep &= (pb[:, 1] >= lo[1]) & (pb[:, 1] <= hi[1])
        return pb[keep], n_valid

    def filter_points(
        self, cloud: NDArray[np.floating], robot_capsules: Capsules | None
    ) -> tuple[FloatArray, int, int, int]:
        """Steps 1-6: (points (M, 3) in the base frame [m], n_input, n_examined, n_valid).

        Compiled: :func:`crop_kernel`.
        """
        c, n_input = self._grid(cloud)
        pb, n_valid = self._crop(c)
        if robot_capsules is not None and pb.shape[0] > 0:
            pb = pb[~points_inside(pb, robot_capsules, self.config.self_filter_margin_m)]
        if self.config.voxel_size_m is not None and pb.shape[0] > 0:
            keys = np.floor(pb / self.config.voxel_size_m).astype(np.int64)
            _, first = np.unique(keys, axis=0, return_index=True)
            pb = pb[np.sort(first)]
        return pb, n_input, c.size // 3, n_valid

    def _validity(self, c: NDArray[np.floating]) -> tuple[int, int]:
        """Rays examined and rays carrying information (a return in ``(range_min, inf)``: a
        return beyond the range limit says "nothing within range"), marking the free space they
        observed when the unobserved-region rule is on. -> (n_rays, n_informative)."""
        cfg = self.config
        if self._free is not None:
            self._free.reset()
            return self._free.observe(c, self.base_T_sensor, cfg.range_min_m, cfg.range_max_m)
        with np.errstate(invalid="ignore", over="ignore"):
            r2 = np.einsum("...i,...i->...", c, c, dtype=np.float64)
            n_info = int(np.count_nonzero(np.isfinite(r2) & (r2 > self._r2min)))
        return c.size // 3, n_info

    def _keep_cluster(self, member: FloatArray) -> bool:
        """Issue 13's noise rule: a cluster of at least ``min_cluster_points`` points is a
        person; a smaller one only where dropping it could hide one: some point within
        ``keep_small_clusters_within_m`` of the workspace circle."""
        cfg = self.config
        if member.shape[0] >= cfg.min_cluster_points:
            return True
        c = np.asarray(self.workspace.center_xy)
        d = float(np.min(np.hypot(member[:, 0] - c[0], member[:, 1] - c[1])))
        return d - self.workspace.radius_m <= cfg.keep_small_clusters_within_m

    def _footprint_xy(self, member: FloatArray) -> FloatArray:
        """The XY points the person's ellipse must contain: the visible points and, with a
        body depth, the same points ``body_depth_m`` farther along their viewing rays."""
        cfg = self.config
        if cfg.body_depth_m <= 0.0 or not cfg.extend_footprints:
            return member[:, :2]
        hidden = extend_by_body_depth(member, self._t64, cfg.body_depth_m)
        return np.concatenate([member[:, :2], hidden[:, :2]])

    def process(
        self,
        cloud: NDArray[np.floating],
        robot_capsules: Capsules | None,
        candidates: NDArray[np.bool_] | None = None,
        captured_s: float | None = None,
    ) -> PerceptionResult:
        """One frame: cloud (N, 3) or (H, W, 3) in the sensor frame [m] -> separation [m].

        ``robot_capsules`` (base frame) drive the self-filter; None skips it. ``candidates``
        (N,) or (H, W): which points may be people (a background reference's check,
        :mod:`svcctl.core.perception.background`); the others still count as observations
        (validity, free space) but are never clustered. None: every point may be.
        ``captured_s`` [s]: when the frame was taken, for the unobserved-region rule's memory
        inside the workspace circle (:meth:`.visibility.FreeSpaceGrid.carry_inside`); None:
        unknown, any time may have passed since the frame before (fail closed). A frame that
        is no measurement leaves that memory as it was.
        """
        c, n_input = self._grid(cloud)
        n_rays, n_info = self._validity(c)
        fraction = n_info / n_rays if n_rays else 0.0
        cfg = self.config
        if fraction < cfg.min_valid_fraction or n_rays == 0:
            self.last_points = np.zeros((0, 3))
            return PerceptionResult(
                separation_m=0.0,
                raw_separation_m=0.0,
                people=(),
                nearest=None,
                n_input=n_input,
                n_examined=c.size // 3,
                n_valid=0,
                n_after_filters=0,
                valid=False,
                valid_fraction=fraction,
                unobserved_separation_m=0.0,
            )
        if candidates is not None:  # static structure: observed, never a person
            if candidates.shape != cloud.shape[:-1]:
                raise ValueError(
                    f"candidates must have the cloud's shape {cloud.shape[:-1]}, "
                    f"got {candidates.shape}"
                )
            cloud = np.where(candidates[..., None], cloud, np.nan).astype(cloud.dtype)
        pts, _, n_examined, n_valid = self.filter_points(cloud, robot_capsules)
        self.last_points = pts
        clusters = cluster_xy(pts, cfg.cluster_tolerance_m, 1)
        people: list[Person] = []
        members = [m for m in cluster_members(pts, clusters) if self._keep_cluster(m)]
        for member, body_xy, n_legs in group_legs(members, cfg.legs):
            footprint = self._footprint_xy(member)
            if body_xy.shape[0]:
                footprint = np.concatenate([footprint, body_xy])
            ell = min_area_enclosing_ellipse(
                footprint, tol=cfg.ellipse_tolerance, min_semi_axis_m=cfg.min_semi_axis_m
            )
            dist = ellipse_circle_distance(ell, self.workspace)
            if self._free is not None:
                if cfg.extend_footprints:
                    self._free.claim(member, self._t64, cfg.body_depth_m)
                else:  # sabotage no-body-depth: a naive pipeline sees through people
                    self._free.see_through(member, self._t64)
            people.append(
                Person(
                    ellipse=ell,
                    distance_m=dist.distance_m,
                    closest_point_xy=dist.closest_point_xy,
                    n_points=int(member.shape[0]),
                    centroid_xyz_m=member.mean(axis=0),
                    legs=n_legs,
                )
            )
        people.sort(key=lambda p: -p.n_points)  # stable: clusters already come by size
        inside = 0
        if self._free is not None:
            inside = self._free.carry_inside(
                captured_s,
                [(p.ellipse.center, p.ellipse.shape) for p in people],
                self.position_uncertainty_m,
                robot_capsules,
            )
        d_u = self._free.nearest_unobserved_m() if self._free is not None else math.inf
        if people:
            k_near = int(np.argmin([p.distance_m for p in people]))
            nearest: int | None = k_near
            raw = min(people[k_near].distance_m, d_u)
        else:
            nearest, raw = None, d_u
        margin = self.position_uncertainty_m + cfg.limb_reach_m  # Z_d and the reach C
        sep = max(0.0, raw - margin) if math.isfinite(raw) else math.inf
        return PerceptionResult(
            separation_m=sep,
            raw_separation_m=raw,
            people=tuple(people),
            nearest=nearest,
            n_input=n_input,
            n_examined=n_examined,
            n_valid=n_valid,
            n_after_filters=int(pts.shape[0]),
            valid=True,
            valid_fraction=fraction,
            unobserved_separation_m=d_u,
            inside_cells=inside,
        )


# Compiled kernels: each transcribes the readable reference its docstring names.


@jit
def crop_kernel(c: Any, zrow: Any, r2_lim: Any, z_lim: Any, R: FloatArray, t: FloatArray,
                xy_lo: FloatArray, xy_hi: FloatArray, out: FloatArray) -> tuple[int, int]:  # fmt: skip
    """:meth:`svcctl.core.perception.pipeline.Perception.filter_points`' steps before the
    self-filter, fused: for each point p of c (H, W, 3) in the sensor frame, in c's precision,
    ``valid = r2_lim[0] < |p|^2 < r2_lim[1]`` (NaN/Inf fail) and the base-frame height
    ``z_b = zrow . p + zrow[3]`` in ``(z_lim[0], z_lim[1]]``; the survivors are mapped in float64
    to ``R p + t`` and kept when x, y lie in ``[xy_lo, xy_hi]``. They fill ``out`` (H*W, 3) in
    row-major order. Returns (number kept, number valid)."""
    m = 0
    n_valid = 0
    r2min, r2max = r2_lim[0], r2_lim[1]
    zlo, zhi = z_lim[0], z_lim[1]
    for i in range(c.shape[0]):
        for j in range(c.shape[1]):
            x, y, z = c[i, j, 0], c[i, j, 1], c[i, j, 2]
            r2 = x * x + y * y + z * z
            if not (r2 < r2max and r2 > r2min):
                continue
            n_valid += 1
            zb = x * zrow[0] + y * zrow[1] + z * zrow[2] + zrow[3]
            if not (zb > zlo and zb <= zhi):
                continue
            xd, yd, zd = float(x), float(y), float(z)
            bx = R[0, 0] * xd + R[0, 1] * yd + R[0, 2] * zd + t[0]
            by = R[1, 0] * xd + R[1, 1] * yd + R[1, 2] * zd + t[1]
            if not (xy_lo[0] <= bx <= xy_hi[0] and xy_lo[1] <= by <= xy_hi[1]):
                continue
            out[m, 0], out[m, 1] = bx, by
            out[m, 2] = R[2, 0] * xd + R[2, 1] * yd + R[2, 2] * zd + t[2]
            m += 1
    return m, n_valid
