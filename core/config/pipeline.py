"""Pipeline files: one validated, serialisable description of a run (robot, sensor, scenario,
controller, trajectory, workspace, perception, report).

Every run is a pure function of its :class:`ResolvedPipeline` (picklable, no global state), so
sweeps can later be farmed out to Dask or Ray. CLI options override parts of the file through
:func:`resolve_pipeline`, the one place where file and overrides are merged and validated.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

from pydantic import Field, field_validator, model_validator
from pydantic.json_schema import SkipJsonSchema

from ..errors import InputError, Problem, ProfileInvalid
from ..files.loading import looks_like_path, read_toml, resolve_path, validate
from ..robot.profile import RobotProfile, load_robot_profile
from .catalog import bundled_profiles
from .cell import CellProfile, load_cell
from .scenario import ApproachScript, load_approach_script
from .sensor_profile import SensorProfile, load_sensor_profile
from .task import FiniteFloat, PositiveFloat, TrajectoryConfig, Vec3
from .task import Strict as _Strict

NonNegFloat = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]

DEFAULT_PIPELINE = "paper-experiment"


ControllerMode = Literal["adaptive", "adaptive-links", "zones", "iso-ssm"]
#: The controller modes, in the order ``--help`` lists them.
CONTROLLER_MODES: tuple[str, ...] = get_args(ControllerMode)


class ControllerConfig(_Strict):
    mode: ControllerMode = Field(
        "adaptive",
        description="adaptive: the paper's controller; adaptive-links: bounds from the "
        "robot's own links (svcctl.core.control.links); zones / iso-ssm: baselines",
    )
    dt_s: PositiveFloat = Field(0.001, description="control period Delta t [s]")
    v_h_m_s: PositiveFloat = Field(
        1.6, description="assumed maximum speed of a person's body (trunk) v_h [m/s]"
    )
    limb_reach_m: NonNegFloat | None = Field(
        None,
        le=3.0,
        description="intrusion distance C: a limb may reach this far beyond the body (trunk) "
        "at any speed; the separation is reduced by it and a reach beyond it is a broken "
        "assumption [m]. Unset (the default): from the run's person model "
        "(svcctl.core.sensing.synthetic.limb_reach_m): 0 when every scripted person is a rigid "
        "cylinder (no limbs), else ISO 13855:2010's C = 0.85 m, the arm's reach that comes "
        "with the whole-body approach speed K = 1.6 m/s (detection capability above 40 mm; "
        "the C of ISO/TS 15066's S_p)",
    )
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
    #: Not a setting: a pipeline file (or ``--set``) that gives it is refused with the reason.
    #: Broken controllers (mutation tests) are built in code: svcctl.core.run.parts.
    sabotage: SkipJsonSchema[None] = Field(None, exclude=True, repr=False)

    @field_validator("sabotage", mode="before")
    @classmethod
    def _no_sabotage(cls, value: Any) -> None:
        raise ValueError(
            "not a setting: a pipeline cannot switch a safety rule off (the mutation tests "
            "build their broken parts in code, svcctl.core.run.parts)"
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
    min_cluster_points: int = Field(
        20, ge=1, description="smaller clusters are noise, unless within the braking distance"
    )
    min_valid_fraction: float = Field(
        0.25,
        ge=0.0,
        le=1.0,
        description="a frame with a smaller share of rays carrying information (a return or "
        "'nothing within range') is no measurement: sensor_invalid, the separation keeps ageing",
    )
    body_depth_m: NonNegFloat = Field(
        0.35,
        le=2.0,
        description="a body extends this far beyond its visible surface along the viewing ray "
        "(ISO 7250-1 chest depth 95th percentile ~0.30 m, plus clothing) [m]",
    )
    unobserved_region: bool = Field(
        True,
        description="floor the sensor did not observe may hold a person (issue 13); false only "
        "for clouds that are already the people alone (pre-segmented recordings): then what the "
        "cloud does not show is taken as empty",
    )
    unobserved_cell_m: PositiveFloat = Field(
        0.05, le=0.5, description="floor grid of the unobserved-region rule [m]"
    )
    person_band_z_m: tuple[FiniteFloat, FiniteFloat] = Field(
        (0.1, 1.6), description="heights a standing person fills: a ray crossing them sees them"
    )
    free_margin_m: NonNegFloat = Field(
        0.05, description="the last stretch of a ray before its return is not counted free [m]"
    )
    ray_stride: int = Field(
        2, ge=1, le=16, description="free space from every k-th kept row and column of a camera"
    )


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
    cell: str | CellProfile = Field(
        "open-floor",
        description="the work cell (its fences: where people cannot come from): bundled name, "
        "path, or an inline [cell] table",
    )
    seed: int = Field(0, description="seed of every random draw (noise, faults)")
    controller: ControllerConfig = Field(default_factory=ControllerConfig)
    trajectory: TrajectoryConfig = Field(default_factory=TrajectoryConfig)
    workspace: WorkspaceConfig = Field(default_factory=WorkspaceConfig)
    perception: PerceptionSettings = Field(default_factory=PerceptionSettings)
    report: ReportConfig = Field(default_factory=ReportConfig)


@dataclass(frozen=True)
class ResolvedPipeline:
    """Everything a run needs, loaded and validated; picklable.

    ``config.trajectory`` is absolute (``relative_to = 'base'``, orientation and IK seed set):
    :func:`resolve_pipeline` has placed a home-relative task (:func:`place_task`), and
    ``placement`` says from what.
    """

    config: PipelineFile
    robot: RobotProfile
    sensor: SensorProfile
    scenario: ApproachScript
    source: str
    placement: dict[str, Any] | None = None
    cell: CellProfile = field(default_factory=lambda: CellProfile(name="open-floor"))
    #: where the sensor's pose comes from when the scenario mounts it
    #: (``"scenario fault-x [sensor_mounts.kinect-v2]"``); None: the sensor profile's own
    sensor_mount: str | None = None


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
    if base is not None and looks_like_path(ref) and not p.is_absolute():
        return str(base / p)
    return ref


#: Where each named override goes in the pipeline file.
OVERRIDE_FIELDS: dict[str, str] = {
    "robot": "robot",
    "sensor": "sensor",
    "scenario": "scenario",
    "solver": "controller.solver",
    "mode": "controller.mode",
}


@dataclass(frozen=True)
class PipelineOverrides:
    """Changes to a pipeline file, in the file's (nested) shape, and where each came from.

    ``sources`` maps a dotted field (``controller.mode``) to the option that set it
    (``--mode adaptiv``, ``--set controller.mode=adaptiv``, ``mode='adaptiv'``), so a value
    the pipeline rejects is reported against what the user typed.
    """

    values: dict[str, Any] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)


def _put(values: dict[str, Any], dotted: str, value: Any) -> None:
    *parents, leaf = dotted.split(".")
    node = values
    for key in parents:
        child = node.get(key)
        if not isinstance(child, dict):
            child = node[key] = {}
        node = child
    node[leaf] = value


def parse_set_value(text: str) -> Any:
    """A ``--set`` value: a TOML value (``2.0``, ``true``, ``[1, 2]``, ``"x"``); anything
    that is not one (``piqp``, ``kinect-v2``) is the string as typed."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def build_overrides(
    named: Mapping[str, Any] | None = None,
    sets: Sequence[str] | Mapping[str, Any] = (),
    *,
    plots: bool | None = None,
    label: str = "--{name} {value}",
    set_label: str = "--set {key}={value}",
) -> PipelineOverrides:
    """Overrides from named options (``robot``, ``sensor``, ``scenario``, ``solver``,
    ``mode``, or ``--robot`` etc.) and ``KEY=VALUE`` settings with dotted keys.

    ``sets`` is a list of ``"controller.v_h_m_s=2.0"`` strings (the CLI's ``--set``) or a
    mapping ``{"controller.v_h_m_s": 2.0}`` (the Python API). ``label`` and ``set_label``
    say how the source of each value is named in errors.

    Raises:
        InputError: a setting without ``=`` or with an empty key, or an unknown option name.
    """
    out = PipelineOverrides()
    for name, value in (named or {}).items():
        key = name.removeprefix("--")
        if key not in OVERRIDE_FIELDS:
            raise InputError(
                f"unknown pipeline option {name!r}; known: {', '.join(OVERRIDE_FIELDS)}"
            )
        dotted = OVERRIDE_FIELDS[key]
        _put(out.values, dotted, value)
        out.sources[dotted] = label.format(name=key, value=value)
    items: list[tuple[str, Any, str]] = []
    if isinstance(sets, Mapping):
        items = [(str(k), v, set_label.format(key=k, value=v)) for k, v in sets.items()]
    else:
        for text in sets:
            key, eq, raw = text.partition("=")
            if not eq or not key.strip():
                raise InputError(
                    f"expected KEY=VALUE with a dotted KEY, e.g. controller.v_h_m_s=2.0; "
                    f"found {text!r}",
                    field="--set",
                )
            items.append((key.strip(), parse_set_value(raw.strip()), f"--set {text}"))
    for key, value, source in items:
        if any(not part for part in key.split(".")):
            raise InputError(f"empty field name in {key!r}", field=source)
        _put(out.values, key, value)
        out.sources[key] = source
    if plots is not None:
        _put(out.values, "report.plots", plots)
    return out


def _source_of(field_path: str | None, sources: Mapping[str, str]) -> str | None:
    """The override that set ``field_path`` or one of its parents (longest match)."""
    if not field_path:
        return None
    best = None
    for key, source in sources.items():
        if (field_path == key or field_path.startswith(key + ".")) and (
            best is None or len(key) > len(best[0])
        ):
            best = (key, source)
    return None if best is None else best[1]


def _blame_overrides(exc: InputError, sources: Mapping[str, str]) -> InputError:
    """``exc`` with every problem in an overridden field reported against its option."""
    changed = False
    problems: list[Problem] = []
    for p in exc.problems:
        source = _source_of(p.field, sources)
        if source is not None:
            problems.append(Problem(p.message, source, p.field, p.joint))
            changed = True
        else:
            problems.append(p)
    if not changed:
        return exc
    return InputError("; ".join(p.line() for p in problems), problems=problems)


def mount_sensor(
    sensor: SensorProfile, scenario: ApproachScript, file: str | Path | None = None
) -> tuple[SensorProfile, str | None]:
    """The sensor as the scenario mounts it, and where its pose comes from (None: the
    profile's own). The scenario's cell has this sensor elsewhere: its pose, the profile's
    everything else. ``sensor`` is the profile as loaded (not already mounted).

    Every mount must name a sensor: the run's own or a bundled profile. A mount under a name
    no sensor has (a misspelt ``[sensor_mounts.kinectv2]``) would otherwise leave the sensor
    where its profile puts it, silently, while the scenario's author believes it moved: an
    input error (``file``: where the scenario came from; default its name)."""
    others = set(scenario.sensor_mounts) - {sensor.name}
    known = {sensor.name} | ({p.name for p in bundled_profiles()["sensors"]} if others else set())
    unknown = sorted(others - known)
    if unknown:
        where = str(file) if file is not None else f"scenario {scenario.name}"
        problems = [
            Problem(
                f"no sensor profile is named {key!r}: a mount names the sensor it moves "
                f"(this run's sensor: {sensor.name!r}; bundled: "
                f"{', '.join(sorted(known - {sensor.name}))})",
                where,
                f"sensor_mounts.{key}",
            )
            for key in unknown
        ]
        raise InputError("; ".join(p.line() for p in problems), problems=problems)
    mount = scenario.sensor_mounts.get(sensor.name)
    if mount is None:
        return sensor, None
    mounted = sensor.model_copy(update={"extrinsic": mount.extrinsic(sensor)})
    return mounted, f"scenario {scenario.name} [sensor_mounts.{sensor.name}]"


def _load_part(loader: Any, ref: str, field_name: str, sources: Mapping[str, str]) -> Any:
    """Load a robot / sensor / scenario; a missing name given by an option names the option."""
    try:
        return loader(ref)
    except InputError as exc:
        source = sources.get(field_name)
        if source is None or not any(p.file == ref for p in exc.problems):
            raise
        problems = [
            Problem(p.message, source if p.file == ref else p.file, p.field, p.joint)
            for p in exc.problems
        ]
        raise InputError("; ".join(p.line() for p in problems), problems=problems) from exc


def resolve_pipeline(
    path_or_name: str | Path | None = None,
    overrides: dict[str, Any] | PipelineOverrides | None = None,
) -> ResolvedPipeline:
    """Load a pipeline (bundled default when None), apply CLI overrides, load its parts.

    ``overrides`` is a nested dict in the file's shape, e.g. ``{"sensor": "ideal"}``, or a
    :class:`PipelineOverrides` (then problems in overridden fields name the option). Paths in
    the file are relative to it; paths in overrides are relative to the working directory.
    """
    if not isinstance(overrides, PipelineOverrides):
        overrides = PipelineOverrides(dict(overrides or {}), {})
    path = resolve_path(path_or_name or DEFAULT_PIPELINE, "svcctl.profiles.pipelines", "pipeline")
    raw = read_toml(path)
    base = path.resolve().parent
    for key in ("robot", "sensor", "scenario", "cell"):
        if isinstance(raw.get(key), str):
            raw[key] = _relative(raw[key], base)
    data = _deep_merge(raw, overrides.values)
    try:
        cfg = validate(PipelineFile, data, path)
    except ProfileInvalid as exc:
        raise _blame_overrides(exc, overrides.sources) from None
    src = overrides.sources
    robot = _load_part(load_robot_profile, cfg.robot, "robot", src)
    sensor = _load_part(load_sensor_profile, cfg.sensor, "sensor", src)
    scenario = _load_part(load_approach_script, cfg.scenario, "scenario", src)
    sensor, mounted = mount_sensor(sensor, scenario, src.get("scenario", cfg.scenario))
    cell = _load_part(load_cell, cfg.cell, "cell", src) if isinstance(cfg.cell, str) else cfg.cell
    if len(cfg.trajectory.q_init_rad or []) not in (0, robot.n):
        raise InputError(
            f"q_init_rad has {len(cfg.trajectory.q_init_rad or [])} values, the robot has "
            f"{robot.n} joints",
            file=src.get("trajectory.q_init_rad", path),
            field="trajectory.q_init_rad",
        )
    from .task_placement import place_task  # pinocchio, only once the parts load

    trajectory, placement = place_task(
        cfg.trajectory, robot, file=str(path), margin_rad=cfg.controller.position_margin_rad
    )
    cfg = cfg.model_copy(update={"trajectory": trajectory})
    return ResolvedPipeline(cfg, robot, sensor, scenario, str(path), placement, cell, mounted)
