"""The synthetic world of `simulate`: the scripted person, the truth, and the sensors.

- :class:`GroundTruth`: the exact floor distance of the person's posed body
  (:mod:`svcctl.core.sensing.human`) to the workspace circle, at every control period.
- Measurement sources, one per sensor kind: ``ideal`` reads the truth itself (less Z_d);
  ``depth_camera`` renders the person *and the robot* (z-buffer, floor, noise) and runs the
  perception pipeline; ``laser_scanner`` does the same with a 2D scan. Point faults
  (``nan_points``, ``clutter``) are applied to the rendered data.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..braking.capability import stopping_time
from ..config.pipeline import ResolvedPipeline
from ..config.scenario import ApproachScript, HumanSpec
from ..config.sensor_profile import SensorProfile
from ..control.links import PersonRegions, unobserved_floor
from ..perception.pipeline import Perception, PerceptionConfig, PerceptionResult
from ..perception.visibility import VisibilityConfig
from ..robot.body import RobotBody
from ..robot.workspace import Circle
from .depth_camera import DepthCamera
from .faults import add_clutter, drop_points
from .human import CylinderHuman, UrdfHuman
from .laser_scanner import LaserScanner

FloatArray = NDArray[np.float64]

#: The body's speed is judged over this window [s]. The body is the disc about the person's
#: scripted position that holds trunk and head (``body_disc_clearance``): the URDF human turns
#: to its next heading within one period when a walk ends, which swings its trunk (1.75-1.92
#: m/s closing after walks at 1.41-1.55 m/s, measured on the trunk's capsules) but not that disc.
BODY_SPEED_WINDOW_S = 0.05


Human = UrdfHuman | CylinderHuman
#: One person, several (issue 13: ``[[humans]]``), or nobody.
People = Human | Sequence[Human] | None


def make_human(spec: HumanSpec) -> Human:
    return UrdfHuman(spec) if spec.model == "urdf" else CylinderHuman(spec)


def make_people(specs: Sequence[HumanSpec]) -> list[Human]:
    """Everyone of a script (:attr:`ApproachScript.people`), each posed on their own."""
    return [make_human(s) for s in specs]


def as_people(people: People) -> list[Human]:
    if people is None:
        return []
    if isinstance(people, UrdfHuman | CylinderHuman):
        return [people]
    return list(people)


class GroundTruth:
    """True separation [m] of the scripted people's bodies from the workspace circle.

    The exact floor distance from each posed body (its capsules' projections) to the disc,
    evaluated at every control period by vectorised forward kinematics (``body_clearance``),
    and the nearest person's at each time; other times (sensor captures) are evaluated on
    demand. ``per_person`` (P, T) keeps each person's, for their closing speeds.
    """

    def __init__(
        self,
        human: People,
        circle: Circle,
        t_s: FloatArray,
    ) -> None:
        self.people = as_people(human)
        self.human = self.people[0] if self.people else None
        self.center = np.array(circle.center_xy, dtype=np.float64)
        self.radius = circle.radius_m
        self.t_s = np.asarray(t_s, dtype=np.float64)
        self.per_person = self._eval_each(self.t_s) if self.people else np.zeros((0, t_s.size))
        #: (P, T) each person's trunk and head alone (the model's body, moving at <= v_h)
        tt = np.maximum(self.t_s, 0.0)
        self.torso_per_person = np.array(
            [h.torso_clearance(tt, self.center, self.radius) for h in self.people]
        ).reshape(len(self.people), self.t_s.size)
        #: (P, T) each person's body disc (the approach-speed assumption's body: it moves with
        #: the script, :meth:`~svcctl.core.sensing.human.UrdfHuman.body_disc_clearance`)
        self.body_per_person = np.array(
            [h.body_disc_clearance(tt, self.center, self.radius) for h in self.people]
        ).reshape(len(self.people), self.t_s.size)
        self.samples = (
            self.per_person.min(axis=0) if self.people else np.full(self.t_s.shape, math.inf)
        )
        # at()'s per-capture lookup on Python floats (a numpy scalar costs ~10x more to index)
        self._t_list: list[float] = self.t_s.tolist()
        self._sample_list: list[float] = self.samples.tolist()
        self._dt = float(self.t_s[1] - self.t_s[0]) if self.t_s.size > 1 else math.nan

    def _eval_each(self, t: FloatArray) -> FloatArray:
        """(P, T) each person's clearance [m]."""
        tt = np.maximum(t, 0.0)
        rows = [h.body_clearance(tt, self.center, self.radius) for h in self.people]
        return np.array(rows).reshape(len(rows), t.shape[0])

    def _eval(self, t: FloatArray) -> FloatArray:
        if not self.people:
            return np.full(t.shape, math.inf)
        out: FloatArray = self._eval_each(t).min(axis=0)
        return out

    def at(self, t_s: float) -> float:
        """True separation at time ``t_s`` [m] (a control period's sample when it is one)."""
        times = self._t_list
        if len(times) > 1:
            k = round((t_s - times[0]) / self._dt)
            if 0 <= k < len(times) and abs(times[k] - t_s) < 1e-9:
                return self._sample_list[k]
        return float(self._eval(np.array([t_s]))[0])

    def at_times(self, t_s: FloatArray) -> FloatArray:
        """:meth:`at` at every time of ``t_s`` [s] (the same values: a control period's sample
        where the time is one, the others evaluated one by one)."""
        t = np.asarray(t_s, dtype=np.float64)
        out = np.empty(t.shape)
        hit = np.zeros(t.shape, dtype=np.bool_)
        if self.t_s.size > 1:
            k = np.rint((t - self.t_s[0]) / self._dt)  # Python's round: half to even
            hit = (k >= 0) & (k < self.t_s.size)
            idx = np.where(hit, k, 0).astype(np.int64)
            hit &= np.abs(self.t_s[idx] - t) < 1e-9
            out[hit] = self.samples[idx[hit]]
        for i in np.flatnonzero(~hit):
            out[i] = self.at(float(t[i]))
        return out

    def torso_each_at(self, t_s: FloatArray) -> FloatArray:
        """(P, T) each person's trunk-and-head clearance [m] at times ``t_s`` (the person
        model's body; the limbs are within C of it)."""
        tt = np.maximum(np.asarray(t_s, dtype=np.float64).reshape(-1), 0.0)
        rows = [h.torso_clearance(tt, self.center, self.radius) for h in self.people]
        return np.array(rows, dtype=np.float64).reshape(len(rows), tt.shape[0])

    def reach_max_m(self) -> float:
        """The farthest any limb ever reaches beyond its body toward the circle [m]: the
        largest ``torso clearance - body clearance`` (the person model's C assumption)."""
        if not self.people:
            return 0.0
        gap = self.torso_per_person - self.per_person
        gap = gap[np.isfinite(gap)]
        return float(gap.max()) if gap.size else 0.0

    def closing_speed_max(self, window_s: float = BODY_SPEED_WINDOW_S) -> float:
        """The fastest any body (the disc about the person's position holding trunk and head:
        the limbs are the reach C) ever closes in on the circle [m/s] (the v_h assumption), as
        the distance closed over ``window_s``."""
        best = 0.0
        if self.t_s.size < 2:
            return best
        dt = float(self.t_s[1] - self.t_s[0])
        k = max(1, round(window_s / dt))
        for d in self.body_per_person:
            if d.size <= k or not np.isfinite(d).any():
                continue
            v = (d[:-k] - d[k:]) / (k * dt)
            v = v[np.isfinite(v)]
            if v.size:
                best = max(best, float(v.max()))
        return best


@dataclass(frozen=True)
class Reading:
    """What a sensor delivered at capture: separation [m] (inf: nobody) and details."""

    separation_m: float
    extra: dict[str, Any]
    valid: bool = True  # False: too few returns to have seen anything (no measurement)
    cloud: NDArray[np.floating] | None = None  # the rendered cloud measured (None: not rendered)


class IdealSource:
    """The scripted footprint's exact (conservative) distance, less Z_d; with ``regions``
    (``adaptive-links``) also the true body's floor pieces (its capsules' projections)."""

    def __init__(
        self, truth: GroundTruth, z_d_m: float, limb_reach_m: float = 0.0,
        regions: bool = False, clear_m: float = math.inf,
    ) -> None:  # fmt: skip
        self.truth, self.z_d, self.c = truth, z_d_m, limb_reach_m
        self.regions, self.clear_m = regions, clear_m

    def read(self, t_capture_s: float, q: FloatArray) -> Reading:
        d = self.truth.at(t_capture_s)
        sep = self._separation(d)
        extra: dict[str, Any] = {"raw_separation_m": d, "people": int(math.isfinite(d))}
        if self.regions:
            people = self.truth.people
            if not people:
                regions = PersonRegions.empty(t_capture_s, self.z_d + self.c, self.clear_m)
            else:
                caps = [p.capsules(max(t_capture_s, 0.0)) for p in people]
                regions = PersonRegions.from_capsules(
                    np.concatenate([c.a for c in caps]), np.concatenate([c.b for c in caps]),
                    np.concatenate([c.radius for c in caps]), t_capture_s, self.z_d + self.c,
                    self.clear_m,
                )  # fmt: skip
            extra["regions"] = dataclasses.replace(regions, error_m=self.z_d)
        return Reading(sep, extra)

    def _separation(self, d: float) -> float:
        """The reading of a true separation ``d`` [m]: less Z_d and C, at least 0 (inf: nobody)."""
        return max(0.0, d - self.z_d - self.c) if math.isfinite(d) else math.inf

    @property
    def depends_on_time_only(self) -> bool:
        """True when :meth:`read` ignores the robot (no ``regions``): then :meth:`readings`
        gives every capture's reading ahead of the run."""
        return not self.regions

    def readings(self, t_capture_s: FloatArray) -> IdealReadings:
        """:meth:`read` at every capture time (no ``regions``), as arrays: the same values
        (:meth:`GroundTruth.at_times`, then :meth:`_separation`'s arithmetic), for the
        simulation's precomputed schedule."""
        if self.regions:
            raise ValueError("readings: the regions depend on the robot; use read")
        raw = self.truth.at_times(t_capture_s)
        finite = np.isfinite(raw)
        x = raw - self.z_d - self.c
        sep = np.where(finite, np.where(x > 0.0, x, 0.0), math.inf)  # Python's max(0.0, x)
        return IdealReadings(sep, raw, finite.astype(np.float64))


@dataclass(frozen=True)
class IdealReadings:
    """:meth:`IdealSource.readings`: per capture, the separation [m] (after Z_d and C), the
    raw one (the truth, ``extra["raw_separation_m"]``) and ``extra["people"]`` (M,)."""

    separation_m: FloatArray
    raw_separation_m: FloatArray
    people: FloatArray


#: ISO 13855:2010's intrusion distance C for a person detected as a whole body (detection
#: capability above 40 mm): the reach of an arm, 850 mm. It comes with that standard's approach
#: speed K = 1.6 m/s, the v_h of the paper [m].
ISO_13855_BODY_C_M = 0.85


def limb_reach_m(resolved: ResolvedPipeline) -> float:
    """The intrusion distance C of a run [m] (the person model of issue 13).

    ``controller.limb_reach_m`` when the pipeline sets it; unset, from the class of person
    the run has: 0 when there are scripted people and every one is a rigid cylinder (a body
    without limbs: its footprint *is* the person); otherwise (the example-robot-data human,
    whose gait and reach gestures move hands and feet faster than v_h, and a run without
    scripted people, such as a replay of a recording: real people have arms) ISO 13855:2010's
    C = 0.85 m (:data:`ISO_13855_BODY_C_M`), which bounds that model's reach (its straight arm
    held horizontally, the farthest any of its limbs gets beyond the trunk, reaches 0.78 m;
    a test holds the model under C).
    """
    c = resolved.config.controller.limb_reach_m
    if c is not None:
        return float(c)
    if rigid_people_only(resolved):
        return 0.0
    return ISO_13855_BODY_C_M


def rigid_people_only(resolved: ResolvedPipeline) -> bool:
    """True when the run's people are scripted and all rigid cylinders (no limbs at all)."""
    people = resolved.scenario.people
    return bool(people) and all(p.model == "cylinder" for p in people)


def as_recording(resolved: ResolvedPipeline) -> ResolvedPipeline:
    """The pipeline for a recording's clouds: its scenario's scripted people removed (the
    recording's people are real, with limbs: :func:`limb_reach_m` then defaults to ISO 13855's
    C unless the pipeline sets ``controller.limb_reach_m``)."""
    script = resolved.scenario.model_copy(update={"human": None, "humans": []})
    return dataclasses.replace(resolved, scenario=script)


def limb_reach_source(resolved: ResolvedPipeline) -> str:
    """Where :func:`limb_reach_m` took C from (one phrase, for the report)."""
    if resolved.config.controller.limb_reach_m is not None:
        return "controller.limb_reach_m"
    if rigid_people_only(resolved):
        return "rigid cylinder people: no limbs"
    if not resolved.scenario.people:
        return (
            "ISO 13855:2010 (whole-body detection, K = 1.6 m/s): the reach of an arm; no "
            "scripted people (a recording's people have limbs)"
        )
    return "ISO 13855:2010 (whole-body detection, K = 1.6 m/s): the reach of an arm"


def braking_start_distance_m(resolved: ResolvedPipeline, sensor: SensorProfile) -> float:
    """How far from the workspace circle a person at v_h makes a robot at full speed start
    braking: ``v_h (t_stop(qd_max) + dt + t_acq) + Z_d + C`` [m] (Eq. 3, 4; DESIGN.md's check
    figure is 0.5216 m before Z_d and the limb reach C for the Panda and the Kinect v2)."""
    lim = resolved.robot.arrays()
    c = resolved.config.controller
    t_stop = stopping_time(lim.qd_max, lim)
    start = c.v_h_m_s * (t_stop + c.dt_s + sensor.t_acq_s)
    return start + sensor.position_uncertainty_m + limb_reach_m(resolved)


def unobserved_near_m(resolved: ResolvedPipeline, sensor: SensorProfile) -> float:
    """``adaptive-links``: unobserved floor within this of the workspace circle is listed
    piece by piece, the rest is one ring (:func:`svcctl.core.control.links.unobserved_floor`): the
    braking start distance, plus what a person covers in two sensor periods (a frame that goes
    stale) and 0.3 m to spare [m]. Farther unobserved floor limits no link before it is
    listed."""
    c = resolved.config.controller
    return braking_start_distance_m(resolved, sensor) + 2.0 * c.v_h_m_s * sensor.period_s + 0.3


def visibility_settings(
    resolved: ResolvedPipeline, sensor: SensorProfile
) -> VisibilityConfig | None:
    """The unobserved-region rule of the pipeline (its cell's fences, its clear distance as the
    grid's reach); None for ``perception.unobserved_region = false`` (pre-segmented clouds)."""
    cfg = resolved.config
    p = cfg.perception
    if not p.unobserved_region:
        return None
    return VisibilityConfig(
        cell_m=p.unobserved_cell_m,
        extent_m=cfg.controller.clear_distance_m,
        band_min_z_m=p.person_band_z_m[0],
        band_max_z_m=p.person_band_z_m[1],
        free_margin_m=p.free_margin_m,
        ray_stride=p.ray_stride if sensor.camera is not None else 1,
        fences=resolved.cell.fences,
        v_h_m_s=cfg.controller.v_h_m_s,
    )


def perception_settings(
    resolved: ResolvedPipeline, sensor: SensorProfile, decimation: int
) -> PerceptionConfig:
    """The pipeline's ``[perception]`` table for ``sensor`` (a depth camera or a scanner): its
    range limits, and ``decimation`` k of organized clouds. A scan's few points per person keep
    clusters of 3 points; a camera's use the pipeline's ``min_cluster_points``; either keeps
    every cluster within the braking start distance (issue 13's noise rule)."""
    spec = sensor.camera or sensor.scanner
    if spec is None:
        raise ValueError(f"sensor {sensor.name!r} is {sensor.kind}: it produces no points")
    p = resolved.config.perception
    return PerceptionConfig(
        min_valid_fraction=p.min_valid_fraction,
        limb_reach_m=limb_reach_m(resolved),
        keep_small_clusters_within_m=braking_start_distance_m(resolved, sensor),
        body_depth_m=p.body_depth_m,
        visibility=visibility_settings(resolved, sensor),
        roi_min_xyz_m=p.roi_min_xyz_m,
        roi_max_xyz_m=p.roi_max_xyz_m,
        floor_height_m=p.floor_height_m,
        floor_margin_m=p.floor_margin_m,
        range_min_m=spec.range_min_m,
        range_max_m=spec.range_max_m,
        self_filter_margin_m=p.self_filter_margin_m,
        voxel_size_m=p.voxel_size_m,
        cluster_tolerance_m=p.cluster_tolerance_m,
        min_cluster_points=p.min_cluster_points if sensor.camera is not None else 3,
        decimation=decimation,
        legs=sensor.legs,
    )


class RenderedSource:
    """Render the person and the robot, then run the perception pipeline on the result."""

    def __init__(
        self,
        resolved: ResolvedPipeline,
        human: People,
        circle: Circle,
        seed: int,
    ) -> None:
        sensor = resolved.sensor
        extrinsic = sensor.extrinsic
        if extrinsic is None:
            raise ValueError(f"sensor {sensor.name!r} has no extrinsic: cannot render it")
        p = resolved.config.perception
        self.kind = sensor.kind
        decimation = p.decimation if sensor.kind == "depth_camera" else 1
        if sensor.camera is not None and decimation > 1 and p.render_decimated:
            # Render only what perception keeps: the same field of view at 1/k resolution.
            cam = sensor.camera.model_copy(
                update={
                    "width_px": sensor.camera.width_px // decimation,
                    "height_px": sensor.camera.height_px // decimation,
                }
            )
            sensor = sensor.model_copy(update={"camera": cam})
            decimation = 1
        self.camera = DepthCamera(sensor, seed=seed) if sensor.kind == "depth_camera" else None
        self.scanner = LaserScanner(sensor, seed=seed) if sensor.kind == "laser_scanner" else None
        config = perception_settings(resolved, sensor, decimation)
        self.perception = Perception(
            config, extrinsic.matrix(), circle, sensor.position_uncertainty_m
        )
        self.body = RobotBody(resolved.robot)
        self.human = human
        self.script: ApproachScript = resolved.scenario
        self.rng = np.random.default_rng(seed + 1)
        #: adaptive-links: also deliver the people's ellipses (svcctl.core.control.links)
        self.regions = resolved.config.controller.mode == "adaptive-links"
        self.clear_m = resolved.config.controller.clear_distance_m
        self.near_m = unobserved_near_m(resolved, resolved.sensor)

    def _absorbed(
        self, cloud: NDArray[np.floating], robot: Any, a: FloatArray, b: FloatArray, r: FloatArray
    ) -> NDArray[np.floating]:
        """The ``absorbing`` fault: every return the people made reads NaN (what they hide
        stays hidden): the rays whose noise-free return differs from the robot's alone."""
        if self.camera is not None:
            seen = self.camera.render(a, b, r, noise=False)
            alone = self.camera.render(robot.a, robot.b, robot.radius, noise=False)
        else:
            assert self.scanner is not None
            seen = self.scanner.scan_rays(a, b, r, floor=False, noise=False)
            alone = self.scanner.scan_rays(robot.a, robot.b, robot.radius, floor=False, noise=False)
        with np.errstate(invalid="ignore"):
            same = (seen == alone) | (np.isnan(seen) & np.isnan(alone))
        out = cloud.copy()
        out[~np.all(same, axis=-1)] = np.nan
        return out

    def read(self, t_capture_s: float, q: FloatArray) -> Reading:
        robot = self.body.capsules(q)
        # every person (they hide each other and the robot), then the robot
        bodies: list[Any] = [h.capsules(max(t_capture_s, 0.0)) for h in as_people(self.human)]
        bodies.append(robot)
        a = np.concatenate([b.a for b in bodies])
        b_ = np.concatenate([b.b for b in bodies])
        r = np.concatenate([b.radius for b in bodies])
        if self.camera is not None:
            cloud: NDArray[np.floating] = self.camera.render(a, b_, r)
        else:
            assert self.scanner is not None
            cloud = self.scanner.scan_rays(a, b_, r, floor=False)
        t = max(t_capture_s, 0.0)
        if len(bodies) > 1 and self.script.faults_at(t, "absorbing"):
            cloud = self._absorbed(cloud, robot, a, b_, r)
        for f in self.script.faults_at(t, "nan_points"):
            cloud = drop_points(cloud, f.fraction, self.rng)
        for f in self.script.faults_at(t, "clutter"):
            cloud = add_clutter(cloud, f.points, self.rng, (-0.5, -0.5, 0.5), (0.5, 0.5, 3.0))
        result = self.perception.process(cloud, robot, captured_s=t_capture_s)
        extra: dict[str, Any] = {
            "people": len(result.people),
            "raw_separation_m": result.raw_separation_m,
            "unobserved_separation_m": result.unobserved_separation_m,
            "inside_cells": result.inside_cells,
            "valid_fraction": result.valid_fraction,
            # the nearest person actually detected, before Z_d (inf: none): coverage statistics
            "person_separation_m": min((p.distance_m for p in result.people), default=math.inf),
            "from_person": result.from_person,
        }
        if not result.valid:
            return Reading(math.nan, extra, valid=False, cloud=cloud)
        if result.nearest is not None:
            cp = result.people[result.nearest].closest_point_xy
            extra["closest_x_m"], extra["closest_y_m"] = float(cp[0]), float(cp[1])
        if self.regions:
            extra["regions"] = person_regions(
                result, t_capture_s, self.perception, self.clear_m, self.near_m
            )
        return Reading(result.separation_m, extra, cloud=cloud)


def person_regions(
    result: PerceptionResult, captured_s: float, perception: Perception, clear_m: float,
    near_m: float,
) -> PersonRegions:  # fmt: skip
    """What one frame says about where people may be, for ``adaptive-links``: the detected
    people's ellipses (body depth included) and, with the unobserved-region rule on, the
    floor the frame did not observe (:func:`svcctl.core.control.links.unobserved_floor`: cells within
    ``near_m`` of the workspace circle piece by piece, the rest as a ring); the margin is the
    same as the circle rule's, ``Z_d + C`` (:mod:`svcctl.core.perception.pipeline`)."""
    margin = perception.position_uncertainty_m + perception.config.limb_reach_m
    if result.people:
        centers = np.array([p.ellipse.center for p in result.people])
        shapes = np.array([p.ellipse.shape for p in result.people])
        regions = PersonRegions.from_ellipses(centers, shapes, captured_s, margin, clear_m)
    else:
        regions = PersonRegions.empty(captured_s, margin, clear_m)
    regions = dataclasses.replace(regions, error_m=perception.position_uncertainty_m)
    grid = perception.free_space
    if grid is None:
        return regions
    ws = perception.workspace
    floor = unobserved_floor(
        grid.unobserved_mask(), grid.x0, grid.y0, grid.config.cell_m, ws.center_xy,
        ws.radius_m, near_m, grid.config.extent_m,
    )  # fmt: skip
    return regions.with_unobserved(floor)
