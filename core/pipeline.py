"""Pipeline files: one validated, serialisable description of a run (robot, sensor, scenario,
controller, trajectory, workspace, perception, report).

Every run is a pure function of its :class:`ResolvedPipeline` (picklable, no global state), so
sweeps can later be farmed out to Dask or Ray. CLI options override parts of the file through
:func:`resolve_pipeline`, the one place where file and overrides are merged and validated.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from svcctl.core.config_loading import read_toml, resolve_path, validate
from svcctl.core.errors import InputError
from svcctl.core.robot_profile import RobotProfile, load_robot_profile
from svcctl.core.scenario import ApproachScript, load_approach_script
from svcctl.core.sensor_profile import SensorProfile, load_sensor_profile

PositiveFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = tuple[FiniteFloat, FiniteFloat, FiniteFloat]

DEFAULT_PIPELINE = "paper-experiment"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ControllerConfig(_Strict):
    mode: Literal["adaptive", "zones", "iso-ssm"] = Field(
        "adaptive", description="adaptive: the paper's controller; zones / iso-ssm: baselines"
    )
    dt_s: PositiveFloat = Field(0.001, description="control period Delta t [s]")
    v_h_m_s: PositiveFloat = Field(1.6, description="assumed maximum human speed v_h [m/s]")
    k_p: tuple[float, float, float, float, float, float] = Field(
        (20.0, 20.0, 20.0, 40.0, 40.0, 40.0), description="Eq. 7 gains (linear, angular) [1/s]"
    )
    k_p_reg: PositiveFloat = Field(5.0, description="Eq. 9 gain, every joint [1/s]")
    w_reg: NonNegFloat = Field(1e-7, description="Eq. 10 regularisation weight omega_reg")
    solver: str = Field("piqp", description="qpsolvers backend name; piqp uses a reused workspace")
    safe_bounds: bool = Field(
        True, description="false: no person-dependent bounds (the unconstrained reference)"
    )
    clear_distance_m: PositiveFloat = Field(
        4.0,
        description="separation assumed when a fresh measurement sees nobody: how far a person "
        "could be and go unseen [m]; it ages at v_h like any measurement",
    )
    position_margin_rad: NonNegFloat = Field(0.01, description="kept from each position limit")
    zone_stop_m: NonNegFloat | None = Field(
        None, description="zones: protective-stop radius beyond the circle [m] (auto if unset)"
    )
    zone_reduced_m: NonNegFloat | None = Field(
        None, description="zones: reduced-speed radius beyond the circle [m] (auto if unset)"
    )
    zone_speed_factor: float = Field(0.3, gt=0.0, le=1.0, description="zones: reduced speed")
    iso_c_m: NonNegFloat = Field(0.0, description="iso-ssm: intrusion distance C [m]")
    iso_z_r_m: NonNegFloat = Field(0.0, description="iso-ssm: robot position uncertainty Z_r [m]")
    iso_v_r_m_s: NonNegFloat | None = Field(
        None,
        description="iso-ssm: robot speed toward the person at full task speed v_r [m/s], "
        "scaled with the speed override (default: the trajectory's cruise speed)",
    )
    sabotage: Literal["none", "ignore-bounds", "misprinted-eq5", "no-t-acq"] = Field(
        "none", description="deliberately broken controllers, for mutation tests only"
    )


class SegmentConfig(_Strict):
    to_xyz_m: Vec3 = Field(description="end of this straight segment, base frame [m]")


class TrajectoryConfig(_Strict):
    start_xyz_m: Vec3 = Field((0.45, -0.3, 0.4), description="start of the task [m]")
    segments: list[SegmentConfig] = Field(
        default_factory=lambda: [SegmentConfig(to_xyz_m=(0.45, 0.3, 0.4))],
        description="segments after the start; played forward then back when repeat > 0",
    )
    back_and_forth: bool = Field(True, description="play each pass forward then backward")
    repeat: int = Field(4, ge=1, le=10000, description="number of passes")
    acceleration_m_s2: PositiveFloat = Field(0.8, description="trapezoid acceleration [m/s^2]")
    velocity_m_s: PositiveFloat = Field(0.6, description="trapezoid cruise speed [m/s]")
    orientation_rpy_rad: Vec3 = Field(
        (3.141592653589793, 0.0, 0.0), description="fixed end-effector orientation, roll-pitch-yaw"
    )
    q_init_rad: list[float] | None = Field(
        None, description="IK seed for the start pose (default: mid-range of each joint)"
    )


class WorkspaceConfig(_Strict):
    mode: Literal["auto", "fixed"] = Field(
        "auto", description="auto: smallest circle around the robot's capsules over the task"
    )
    center_xy_m: tuple[float, float] | None = None
    radius_m: PositiveFloat | None = None
    samples: int = Field(200, ge=2, le=100000, description="auto: trajectory samples")

    @model_validator(mode="after")
    def _fixed_complete(self) -> WorkspaceConfig:
        if self.mode == "fixed" and (self.center_xy_m is None or self.radius_m is None):
            raise ValueError("mode = 'fixed' needs center_xy_m and radius_m")
        return self


class PerceptionSettings(_Strict):
    decimation: int = Field(2, ge=1, le=16, description="keep every k-th row and column")
    render_decimated: bool = Field(
        True,
        description="simulate: render only the pixels perception keeps (a camera of 1/k the "
        "resolution over the same field of view) instead of full frames decimated afterwards",
    )
    floor_height_m: float = Field(0.0, description="floor plane height in the base frame [m]")
    floor_margin_m: NonNegFloat = Field(0.05, description="points this close to the floor dropped")
    roi_min_xyz_m: Vec3 = Field((-3.0, -3.0, -0.1), description="crop box, base frame [m]")
    roi_max_xyz_m: Vec3 = Field((5.0, 5.0, 2.5), description="crop box, base frame [m]")
    self_filter_margin_m: NonNegFloat = Field(0.05, description="robot capsules grown by this")
    voxel_size_m: PositiveFloat | None = Field(None, description="optional voxel downsampling")
    cluster_tolerance_m: PositiveFloat = Field(0.15, description="gap that separates people [m]")
    min_cluster_points: int = Field(20, ge=1, description="smaller clusters are noise")


class ReportConfig(_Strict):
    plots: bool = Field(True, description="write the Fig. 5 / Fig. 6 PNG plots")
    timeseries: bool = Field(True, description="write timeseries.csv (one row per period)")


class PipelineFile(_Strict):
    """The TOML document of a pipeline; names resolve to bundled profiles and scripts."""

    name: str = Field(min_length=1)
    description: str = ""
    robot: str = Field("franka-panda", description="robot profile: bundled name or path")
    sensor: str = Field("kinect-v2", description="sensor profile: bundled name or path")
    scenario: str = Field("paper-walk-in", description="approach script: bundled name or path")
    seed: int = Field(0, description="seed of every random draw (noise, faults)")
    controller: ControllerConfig = Field(default_factory=ControllerConfig)
    trajectory: TrajectoryConfig = Field(default_factory=TrajectoryConfig)
    workspace: WorkspaceConfig = Field(default_factory=WorkspaceConfig)
    perception: PerceptionSettings = Field(default_factory=PerceptionSettings)
    report: ReportConfig = Field(default_factory=ReportConfig)


@dataclass(frozen=True)
class ResolvedPipeline:
    """Everything a run needs, loaded and validated; picklable."""

    config: PipelineFile
    robot: RobotProfile
    sensor: SensorProfile
    scenario: ApproachScript
    source: str


def _deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def _relative(ref: str, base: Path | None) -> str:
    """A profile reference, made relative to the pipeline file when it is a path."""
    p = Path(ref)
    if base is not None and (p.suffix == ".toml" or len(p.parts) > 1) and not p.is_absolute():
        return str(base / p)
    return ref


def resolve_pipeline(
    path_or_name: str | Path | None = None, overrides: dict[str, Any] | None = None
) -> ResolvedPipeline:
    """Load a pipeline (bundled default when None), apply CLI overrides, load its parts.

    ``overrides`` is a nested dict in the file's shape, e.g. ``{"sensor": "ideal"}``. Paths in
    the file are relative to it; paths in overrides are relative to the working directory.
    """
    path = resolve_path(path_or_name or DEFAULT_PIPELINE, "svcctl.profiles.pipelines", "pipeline")
    raw = read_toml(path)
    base = path.resolve().parent
    for key in ("robot", "sensor", "scenario"):
        if isinstance(raw.get(key), str):
            raw[key] = _relative(raw[key], base)
    data = _deep_merge(raw, overrides or {})
    cfg = validate(PipelineFile, data, path)
    robot = load_robot_profile(cfg.robot)
    sensor = load_sensor_profile(cfg.sensor)
    scenario = load_approach_script(cfg.scenario)
    if len(cfg.trajectory.q_init_rad or []) not in (0, robot.n):
        raise InputError(
            f"q_init_rad has {len(cfg.trajectory.q_init_rad or [])} values, the robot has "
            f"{robot.n} joints",
            file=path,
            field="trajectory.q_init_rad",
        )
    return ResolvedPipeline(cfg, robot, sensor, scenario, str(path))
