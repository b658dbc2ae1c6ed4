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
7. XY clustering into people (:mod:`svcctl.core.perception.clustering`);
8. per person: minimum-area enclosing ellipse of the XY projection, and its exact distance to
   the workspace circle (:func:`ellipse_circle_distance`).

The separation is ``d_s = max(0, min_people dist(E_person, workspace) - Z_d)``, with ``Z_d`` the
sensor's position uncertainty [m] (ISO/TS 15066); ``+inf`` when nobody is left (an empty but
valid cloud means no one is there; a *missing* cloud is the caller's business, who must then
fail closed). Malformed input (shape, dtype) raises ``ValueError``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

from svcctl.core.fast import crop_kernel
from svcctl.core.perception.clustering import cluster_xy
from svcctl.core.perception.ellipse import (
    DEFAULT_MIN_SEMI_AXIS_M,
    DEFAULT_TOLERANCE,
    Ellipse,
    ellipse_circle_distance,
    min_area_enclosing_ellipse,
)
from svcctl.core.perception.workspace import Circle
from svcctl.core.robot_body import Capsules, points_inside

FloatArray = NDArray[np.float64]
Vec3 = tuple[float, float, float]
NonNeg = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]


class PerceptionConfig(BaseModel):
    """Filters and clustering of the perception pipeline (all lengths in the base frame [m])."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    roi_min_xyz_m: Vec3 = Field(
        (-4.0, -4.0, -1.0), description="crop box lower corner in the robot base frame [m]"
    )
    roi_max_xyz_m: Vec3 = Field(
        (4.0, 4.0, 2.5), description="crop box upper corner in the robot base frame [m]"
    )
    floor_height_m: float = Field(
        0.0, allow_inf_nan=False, description="height of the floor in the robot base frame [m]"
    )
    floor_margin_m: NonNeg = Field(
        0.05, description="points at or below floor_height_m + floor_margin_m are floor [m]"
    )
    range_min_m: NonNeg = Field(
        0.05, description="sensor-frame distance at or below which a point is no return [m]"
    )
    range_max_m: Positive = Field(
        10.0, description="sensor-frame distance at or beyond which a point is dropped [m]"
    )
    self_filter_margin_m: NonNeg = Field(
        0.05, description="points within capsule radius + this of the robot are its own [m]"
    )
    voxel_size_m: Positive | None = Field(
        None, description="optional voxel thinning cell (one point kept per voxel) [m]"
    )
    cluster_tolerance_m: Positive = Field(
        0.15, description="XY grid cell of the clustering; closer points are one person [m]"
    )
    min_cluster_points: int = Field(
        10, ge=1, description="clusters with fewer points (after decimation) are noise [-]"
    )
    decimation: int = Field(
        1, ge=1, description="organized clouds: keep every k-th row and column, first [-]"
    )
    ellipse_tolerance: float = Field(
        DEFAULT_TOLERANCE, gt=0.0, lt=1e-2, description="relative area optimality of ellipses [-]"
    )
    min_semi_axis_m: Positive = Field(
        DEFAULT_MIN_SEMI_AXIS_M, description="smallest ellipse semi-axis (degenerate clusters) [m]"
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
    its points in the base frame [m].
    """

    ellipse: Ellipse
    distance_m: float
    closest_point_xy: FloatArray
    n_points: int
    centroid_xyz_m: FloatArray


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
    the sensor's ``Z_d`` [m]. Holds no per-frame state: ``process`` is a pure function of its
    arguments and the constructor's.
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
        self.workspace = workspace
        self.position_uncertainty_m = float(position_uncertainty_m)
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
        (:func:`svcctl.core.fast.crop_kernel`) -> (points (M, 3) in the base frame [m], n_valid).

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
        """Steps 1-6: (points (M, 3) in the base frame [m], n_input, n_examined, n_valid)."""
        c, n_input = self._grid(cloud)
        pb, n_valid = self._crop(c)
        if robot_capsules is not None and pb.shape[0] > 0:
            pb = pb[~points_inside(pb, robot_capsules, self.config.self_filter_margin_m)]
        if self.config.voxel_size_m is not None and pb.shape[0] > 0:
            keys = np.floor(pb / self.config.voxel_size_m).astype(np.int64)
            _, first = np.unique(keys, axis=0, return_index=True)
            pb = pb[np.sort(first)]
        return pb, n_input, c.size // 3, n_valid

    def process(
        self, cloud: NDArray[np.floating], robot_capsules: Capsules | None
    ) -> PerceptionResult:
        """One frame: cloud (N, 3) or (H, W, 3) in the sensor frame [m] -> separation [m].

        ``robot_capsules`` (base frame) drive the self-filter; None skips it.
        """
        pts, n_input, n_examined, n_valid = self.filter_points(cloud, robot_capsules)
        cfg = self.config
        clusters = cluster_xy(pts, cfg.cluster_tolerance_m, cfg.min_cluster_points)
        people: list[Person] = []
        if clusters.n_clusters:
            order = np.argsort(clusters.labels, kind="stable")
            bounds = np.searchsorted(clusters.labels[order], np.arange(clusters.n_clusters + 1))
            for k in range(clusters.n_clusters):
                member = pts[order[bounds[k] : bounds[k + 1]]]
                ell = min_area_enclosing_ellipse(
                    member[:, :2], tol=cfg.ellipse_tolerance, min_semi_axis_m=cfg.min_semi_axis_m
                )
                dist = ellipse_circle_distance(ell, self.workspace)
                people.append(
                    Person(
                        ellipse=ell,
                        distance_m=dist.distance_m,
                        closest_point_xy=dist.closest_point_xy,
                        n_points=int(member.shape[0]),
                        centroid_xyz_m=member.mean(axis=0),
                    )
                )
        if people:
            nearest = int(np.argmin([p.distance_m for p in people]))
            raw = people[nearest].distance_m
            sep = max(0.0, raw - self.position_uncertainty_m)
        else:
            nearest, raw, sep = None, math.inf, math.inf
        return PerceptionResult(
            separation_m=sep,
            raw_separation_m=raw,
            people=tuple(people),
            nearest=nearest,
            n_input=n_input,
            n_examined=n_examined,
            n_valid=n_valid,
            n_after_filters=int(pts.shape[0]),
        )
