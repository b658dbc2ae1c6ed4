"""Campaign spec (TOML): what to cross, how people are drawn, which faults, how many cases.

```toml
name = "paper-randomized"
pipeline = "paper-experiment"     # base pipeline: bundled name or path (relative to this file)
cases = 1000
seed = 0
robots = ["franka-panda"]
sensors = ["ideal", "kinect-v2", "laser-scanner"]
modes = ["adaptive", "zones", "iso-ssm"]
[overrides]                       # deep-merged into the base pipeline (its own shape)
trajectory = { repeat = 2 }
[people]
duration_s = 14.0
paths = { straight = 1, diagonal = 1, zigzag = 1, circle_then_dive = 1, stop_and_go = 1 }
speed_min_m_s = 0.3               # speeds drawn in [speed_min, v_h] ...
beyond_v_h_share = 0.1            # ... except this share, drawn in (v_h, beyond_v_h_max]
[faults]                          # probability that a case has each fault
dropout = 0.1
```

A case is a pure function of the spec and its index (:mod:`svcctl.core.campaign.generator`).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from ..files.loading import looks_like_path, read_toml, resolve_path, validate

PositiveFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Probability = Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
Range = tuple[FiniteFloat, FiniteFloat]

#: The person generator's path shapes.
PATHS: tuple[str, ...] = ("straight", "diagonal", "zigzag", "circle_then_dive", "stop_and_go")
MODES: tuple[str, ...] = ("adaptive", "zones", "iso-ssm")
Mode = Literal["adaptive", "zones", "iso-ssm"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _ordered(name: str, r: tuple[float, float]) -> None:
    if not r[0] <= r[1]:
        raise ValueError(f"{name}: lower bound {r[0]} above upper bound {r[1]}")


class PathWeights(_Strict):
    """Relative frequency of each path shape (0 disables it)."""

    straight: NonNegFloat = 1.0
    diagonal: NonNegFloat = 1.0
    zigzag: NonNegFloat = 1.0
    circle_then_dive: NonNegFloat = 1.0
    stop_and_go: NonNegFloat = 1.0

    @model_validator(mode="after")
    def _some(self) -> PathWeights:
        if sum(self.weights()) <= 0.0:
            raise ValueError("at least one path shape needs a positive weight")
        return self

    def weights(self) -> list[float]:
        return [float(getattr(self, p)) for p in PATHS]


#: At most this many people per case (each renders into every frame).
MAX_PEOPLE = 6


class PeopleSpec(_Strict):
    """How the people of a case are drawn (positions in the robot base frame). Each person is
    drawn on their own from these ranges; the case's faults come from person 1's draw."""

    count: int = Field(
        1, ge=1, le=MAX_PEOPLE,
        description="people per case (person 1 is the script's [human], the others [[humans]])",
    )  # fmt: skip
    duration_s: PositiveFloat = Field(14.0, le=600.0, description="length of each case [s]")
    paths: PathWeights = Field(default_factory=PathWeights)
    direction_deg: Range = Field((-180.0, 180.0), description="approach bearing from the base")
    start_distance_m: Range = Field((2.5, 3.5), description="start, from the base origin [m]")
    closest_m: Range = Field(
        (0.6, 1.6), description="closest approach of the body centre to the base origin [m]"
    )
    speed_min_m_s: PositiveFloat = Field(0.3, description="slowest walking speed [m/s]")
    beyond_v_h_share: Probability = Field(
        0.1, description="share of cases walking faster than v_h (the verdict must flag them)"
    )
    beyond_v_h_max_m_s: PositiveFloat = Field(2.5, description="fastest of those [m/s]")
    dwell_s: Range = Field((0.0, 3.0), description="time spent at the closest point [s]")
    delay_s: Range = Field((0.0, 2.0), description="time standing at the start [s]")
    urdf_share: Probability = Field(
        0.0,
        description="share of cases with the articulated example-robot-data human (walking "
        "gait; its striding feet close in faster than v_h, which the verdict flags)",
    )
    gesture_probability: Probability = Field(
        0.5, description="chance that an articulated person reaches toward the robot"
    )

    @model_validator(mode="after")
    def _ranges(self) -> PeopleSpec:
        for name in ("direction_deg", "start_distance_m", "closest_m", "dwell_s", "delay_s"):
            _ordered(name, getattr(self, name))
        if self.closest_m[0] < 0.0:
            raise ValueError("closest_m must be >= 0")
        if self.dwell_s[0] < 0.0 or self.delay_s[0] < 0.0:
            raise ValueError("dwell_s and delay_s must be >= 0")
        if self.closest_m[1] >= self.start_distance_m[0]:
            raise ValueError("closest_m must stay below start_distance_m (people walk in)")
        return self


class FaultSpec(_Strict):
    """Probability that a case has each sensor fault (one window each, drawn per case)."""

    dropout: Probability = 0.0
    latency: Probability = Field(0.0, description="extra latency beyond t_acq: breaks it")
    nan_points: Probability = 0.0
    clutter: Probability = 0.0
    dropout_s: Range = Field((0.1, 1.0), description="dropout window length [s]")
    latency_s: Range = Field((0.01, 0.1), description="extra latency [s]")
    nan_fraction: Range = Field((0.1, 0.6), description="share of points lost")
    clutter_points: tuple[int, int] = Field((10, 200), description="spurious points per frame")
    window_s: Range = Field((0.5, 3.0), description="latency / nan / clutter window length [s]")

    @model_validator(mode="after")
    def _ranges(self) -> FaultSpec:
        for name in ("dropout_s", "latency_s", "nan_fraction", "window_s"):
            _ordered(name, getattr(self, name))
        _ordered("clutter_points", (float(self.clutter_points[0]), float(self.clutter_points[1])))
        if not (self.nan_fraction[0] >= 0.0 and self.nan_fraction[1] <= 1.0):
            raise ValueError("nan_fraction must lie in [0, 1]")
        if self.dropout_s[0] <= 0.0 or self.window_s[0] <= 0.0:
            raise ValueError("fault windows must be longer than 0 s")
        return self


class SearchSpec(_Strict):
    """`--search`: the cross-entropy method over the generator's parameters, for one robot,
    sensor and mode, within the assumptions (no speed beyond v_h, no latency fault, rigid
    person)."""

    budget: int = Field(300, ge=2, le=100000, description="cases evaluated in all")
    population: int = Field(50, ge=2, le=10000, description="cases per generation")
    elite_fraction: float = Field(0.2, gt=0.0, le=0.5, description="share kept as elites")
    smoothing: float = Field(0.7, gt=0.0, le=1.0, description="weight of the new estimate")
    min_std: float = Field(0.02, gt=0.0, le=0.5, description="floor of each std (unit cube)")
    robot: str | None = Field(None, description="default: the spec's first robot")
    sensor: str | None = Field(None, description="default: the spec's first sensor")
    mode: Literal["adaptive", "zones", "iso-ssm"] | None = Field(
        None, description="default: the spec's first mode"
    )


class CampaignSpec(_Strict):
    name: str = Field(min_length=1)
    description: str = ""
    pipeline: str = Field("paper-experiment", description="base pipeline: bundled name or path")
    overrides: dict[str, Any] = Field(
        default_factory=dict, description="deep-merged into the base pipeline before each case"
    )
    robots: list[str] = Field(default_factory=lambda: ["franka-panda"], min_length=1)
    sensors: list[str] = Field(default_factory=lambda: ["ideal"], min_length=1)
    modes: list[Mode] = Field(default_factory=lambda: list[Mode](["adaptive"]), min_length=1)
    cases: int = Field(100, ge=1, le=10_000_000)
    seed: int = Field(0, ge=0)
    chunk_cases: int | None = Field(
        None, ge=1, le=10000, description="cases per engine task (default: about 1 s of work)"
    )
    people: PeopleSpec = Field(default_factory=PeopleSpec)
    faults: FaultSpec = Field(default_factory=FaultSpec)
    search: SearchSpec = Field(default_factory=SearchSpec)

    @model_validator(mode="after")
    def _no_reserved_overrides(self) -> CampaignSpec:
        for key in ("robot", "sensor", "scenario"):
            if key in self.overrides:
                raise ValueError(f"overrides.{key}: set it with the spec's lists, not overrides")
        if "mode" in self.overrides.get("controller", {}):
            raise ValueError("overrides.controller.mode: set it with the spec's modes list")
        for name in ("robots", "sensors", "modes"):
            values = getattr(self, name)
            if len(set(values)) != len(values):
                raise ValueError(f"{name}: duplicate entries")
        return self

    @property
    def combos(self) -> list[tuple[str, str, str]]:
        """Every (robot, sensor, mode), in the order cases cycle through them."""
        return [(r, s, m) for r in self.robots for s in self.sensors for m in self.modes]

    def fingerprint(self) -> str:
        """A hash of everything that decides the cases' results (not ``cases`` itself, so a
        campaign can be extended; not ``chunk_cases`` or ``search``)."""
        doc = self.model_dump(mode="json", exclude={"cases", "chunk_cases", "search"})
        blob = json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


def load_campaign_spec(path_or_name: str | Path) -> tuple[CampaignSpec, Path]:
    """The spec and its file; a relative ``pipeline`` path is made relative to the file."""
    path = resolve_path(path_or_name, "svcctl.profiles.campaigns", "campaign spec")
    raw = read_toml(path)
    spec = validate(CampaignSpec, raw, path)
    p = Path(spec.pipeline)
    if looks_like_path(spec.pipeline) and not p.is_absolute():
        spec = spec.model_copy(update={"pipeline": str(path.resolve().parent / p)})
    return spec, path
