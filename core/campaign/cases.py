r"""One case of a campaign: an approach script run through ``svcctl simulate``'s code path, in
process, turned into one table row.

A case is fixed by the spec and its index ``i``: its (robot, sensor, mode) is
``spec.combos[i % C]`` and its person the unit-cube draw of person ``i // C``
(:func:`svcctl.core.campaign.generator.unit_draw`), so the same person meets every robot, sensor
and mode (paired comparisons). The run is exactly :func:`svcctl.core.run.simulation.run_pipeline`
on the base pipeline with the spec's overrides, the case's robot, sensor and mode, and the
generated script: the nominal reference (nobody around) first, then the run, judged by the
independent monitor. A worst case written back as TOML reproduces the same summary under
``svcctl simulate``.

The row's safety margin is the monitor's slack, its smallest value over the run:

.. math:: m = \min_k \left( t_{col,k} - D_k \right), \qquad t_{col,k} = d_{true,k} / v_h,

with :math:`D_k` the duration of the time-optimal jerk-limited stop from the actual state
(:func:`svcctl.core.braking.capability.braking_rollout`); :math:`m < 0` is a violation. Once the person
stands at (or in) the workspace circle the slack of a robot at rest is exactly 0, so the row
also has ``min_margin_moving_s``, the same minimum over the periods in which the robot still
needed time to stop (:math:`D_k > 0`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import traceback
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..config.pipeline import ResolvedPipeline, _deep_merge, mount_sensor, resolve_pipeline
from ..config.scenario import ApproachScript
from ..config.sensor_profile import load_sensor_profile
from ..errors import SvcctlError
from ..report.writer import build_report
from ..run.simulation import RunResult, nominal_reference, simulate
from .generator import (
    PersonParams,
    approach_script,
    people_params,
    unit_draw,
)
from .spec import CampaignSpec

FloatArray = NDArray[np.float64]

#: The four verdicts (issue 15's contract).
VERDICTS: tuple[str, ...] = ("compliant", "not_compliant", "assumptions_broken", "inconclusive")


def verdict_of(summary: dict[str, Any]) -> str:
    """The run's verdict: ``summary.verdict`` where the report has one; otherwise derived from
    ``complete``, ``assumption_violations`` and ``compliant`` (an interrupted run proves
    nothing; a broken assumption proves nothing whatever the violations)."""
    v = summary.get("verdict")
    if isinstance(v, str) and v in VERDICTS:
        return v
    if not summary.get("complete", True):
        return "inconclusive"
    if summary.get("assumption_violations"):
        return "assumptions_broken"
    return "compliant" if summary.get("compliant") else "not_compliant"


@dataclass(frozen=True)
class CaseJob:
    """What a worker needs to run one case: its index, combination and unit-cube point."""

    index: int
    person: int
    robot: str
    sensor: str
    mode: str
    u: tuple[float, ...]
    generation: int | None = None


def campaign_job(spec: CampaignSpec, index: int) -> CaseJob:
    """Case ``index`` of the random campaign (a pure function of spec and index)."""
    combos = spec.combos
    robot, sensor, mode = combos[index % len(combos)]
    person = index // len(combos)
    u = unit_draw(spec.seed, person, count=spec.people.count)
    return CaseJob(index, person, robot, sensor, mode, tuple(float(x) for x in u))


def case_overrides(spec: CampaignSpec, robot: str, sensor: str, mode: str) -> dict[str, Any]:
    """The pipeline overrides of a case: the spec's, then its robot, sensor and mode."""
    return _deep_merge(
        spec.overrides, {"robot": robot, "sensor": sensor, "controller": {"mode": mode}}
    )


#: Per-process caches (pure functions of their keys, so results never depend on them).
_RESOLVED: OrderedDict[str, ResolvedPipeline] = OrderedDict()
_NOMINAL: OrderedDict[str, tuple[RunResult, Any]] = OrderedDict()
_CACHE_SIZE = 32


def _cached(cache: OrderedDict[str, Any], key: str, make: Any) -> Any:
    if key in cache:
        cache.move_to_end(key)
        return cache[key]
    value = make()
    cache[key] = value
    if len(cache) > _CACHE_SIZE:
        cache.popitem(last=False)
    return value


def case_pipeline(spec: CampaignSpec, job: CaseJob) -> ResolvedPipeline:
    """The case's base pipeline (its scenario still the base one's), resolved once per process."""
    over = _deep_merge(
        case_overrides(spec, job.robot, job.sensor, job.mode),
        {"report": {"plots": False, "timeseries": False}},
    )
    key = json.dumps([spec.pipeline, over], sort_keys=True)
    resolved: ResolvedPipeline = _cached(
        _RESOLVED, key, lambda: resolve_pipeline(spec.pipeline, over)
    )
    return resolved


def with_scenario(resolved: ResolvedPipeline, script: ApproachScript) -> ResolvedPipeline:
    """``resolved`` running ``script`` instead of its own scenario. A sensor pose the base
    scenario mounted (``[sensor_mounts]``) goes with that scenario: the case runs the sensor
    as ``script`` mounts it (a generated script mounts nothing: the profile's own pose), which
    is also what the case's written pipeline.toml + scenario.toml reproduce."""
    cfg = resolved.config.model_copy(update={"scenario": script.name})
    sensor = resolved.sensor
    if resolved.sensor_mount is not None:
        sensor = load_sensor_profile(resolved.config.sensor)
    sensor, mounted = mount_sensor(sensor, script)
    return dataclasses.replace(
        resolved, config=cfg, scenario=script, sensor=sensor, sensor_mount=mounted
    )


def case_script(
    spec: CampaignSpec, job: CaseJob
) -> tuple[ResolvedPipeline, ApproachScript, PersonParams]:
    base = case_pipeline(spec, job)
    v_h = base.config.controller.v_h_m_s
    name = f"{spec.name}-case-{job.index}"
    fences = tuple(np.asarray(f.polygon_xy_m, dtype=np.float64) for f in base.cell.fences)
    script, params = approach_script(np.array(job.u), spec, v_h, name, fences)
    return with_scenario(base, script), script, params


def _nominal(resolved: ResolvedPipeline) -> tuple[RunResult, Any]:
    """:func:`nominal_reference`, cached by everything it depends on (the pipeline, the
    profiles, and the script's duration and faults: a dropout brakes even an empty cell)."""
    sc = resolved.scenario
    key = json.dumps(
        [
            resolved.config.model_dump(mode="json", exclude={"scenario"}),
            resolved.robot.model_dump(mode="json"),
            resolved.sensor.model_dump(mode="json"),
            sc.duration_s,
            [f.model_dump(mode="json") for f in sc.faults],
        ],
        sort_keys=True,
    )
    out: tuple[RunResult, Any] = _cached(_NOMINAL, key, lambda: nominal_reference(resolved))
    return out


def margins(run: RunResult) -> tuple[float, float, float | None]:
    """(min margin [s], min margin while the robot needs time to stop [s], when [s])."""
    mon = run.monitor
    if run.cycles == 0:
        return math.nan, math.nan, None
    m = mon.time_to_collision_s - mon.stop_duration_s
    k = int(np.argmin(m))
    moving = mon.stop_duration_s > 1e-9
    m_moving = float(m[moving].min()) if moving.any() else math.inf
    return float(m[k]), m_moving, float(run.columns["t_s"][k])


def _finite(x: Any) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def run_case(spec: CampaignSpec, job: CaseJob) -> dict[str, Any]:
    """One table row: the case's parameters, verdict, summary and margins, or its error."""
    row: dict[str, Any] = {
        "case": job.index,
        "person": job.person,
        "generation": job.generation,
        "robot": job.robot,
        "sensor": job.sensor,
        "mode": job.mode,
    }
    try:
        resolved, script, params = case_script(spec, job)
        row.update(params.as_row())
        row["people"] = len(script.people)
        row["fastest_m_s"] = max(
            p.speed_m_s
            for p in people_params(np.array(job.u), spec, resolved.config.controller.v_h_m_s)
        )
        row["script_json"] = script.model_dump_json()
        nominal, circle = _nominal(resolved)
        run = simulate(resolved, circle=circle)
        report = build_report(resolved, run, nominal.task_time_s)
    except Exception as exc:  # one broken case is a row, not the end of the campaign
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno}" if tb else ""
        text = "; ".join(exc.lines()) if isinstance(exc, SvcctlError) else str(exc)
        row["error"] = f"{type(exc).__name__}: {text}{where}"
        return row
    s = report["summary"]
    m, m_moving, m_at = margins(run)
    task, nominal_t = s.get("task_time_s"), s.get("nominal_task_time_s")
    row.update(
        {
            "verdict": verdict_of(s),
            "compliant": bool(s["compliant"]),
            "complete": bool(s["complete"]),
            "violations": int(s["violations"]),
            "assumptions_held": not s["assumption_violations"],
            "assumption_violations": "; ".join(s["assumption_violations"]),
            "min_margin_s": _finite(m),
            "min_margin_moving_s": _finite(m_moving),
            "min_margin_at_s": m_at,
            "min_separation_m": _finite(s.get("min_separation_m")),
            "min_time_to_collision_s": _finite(s.get("min_time_to_collision_s")),
            "max_stop_time_s": _finite(s.get("max_stop_time_s")),
            "task_completion": _finite(s.get("task_completion")),
            "task_time_s": _finite(task),
            "nominal_task_time_s": _finite(nominal_t),
            "efficiency": (
                _finite(nominal_t / task) if task is not None and nominal_t is not None else None
            ),
            "max_tracking_error_m": _finite(s.get("max_tracking_error_m")),
            "rate_limiter_clipped_cycles": int(s["rate_limiter_clipped_cycles"]),
            "braking_fallbacks": int(s["braking_fallbacks"]),
            "first_violation_s": _finite(s.get("first_violation_s")),
            "workspace_radius_m": float(run.circle.radius_m),
            "error": None,
        }
    )
    return row


def check_pipelines(spec: CampaignSpec) -> None:
    """Resolve every (robot, sensor, mode) pipeline once: a bad base pipeline, override or
    profile name is an input error before any case runs, not a table full of error rows."""
    for robot, sensor, mode in spec.combos:
        case_pipeline(spec, CaseJob(0, 0, robot, sensor, mode, ()))


def run_chunk(spec: CampaignSpec, jobs: list[CaseJob]) -> list[dict[str, Any]]:
    """The rows of several cases (one engine task: about a second of work or more)."""
    return [run_case(spec, job) for job in jobs]
