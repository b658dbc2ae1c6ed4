"""The JSON Schema of ``report.json`` (``svcctl schema``), and the version every report carries.

The models below document the fields DESIGN.md promises, with their units; a report may carry
more (a replay's ``replay`` table, fields later versions add), so objects allow additional
properties. ``SCHEMA_VERSION`` changes when a documented field changes meaning or goes away.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

#: The version of the report format, written as ``schema_version`` into every report.
SCHEMA_VERSION = "1.0"


class _Open(BaseModel):
    model_config = ConfigDict(extra="allow")


class Summary(_Open):
    verdict: Literal["compliant", "not_compliant", "assumptions_broken", "inconclusive"] = Field(
        description="svcctl.core.run.verdict.verdict_of(summary): exit 0 only for compliant"
    )
    verdict_reasons: list[str] = Field(default_factory=list, description="why, one per line")
    compliant: bool = Field(description="verdict == 'compliant' (kept for older consumers)")
    complete: bool = Field(description="false when the run was interrupted (Ctrl-C)")
    violations: int = Field(description="control periods the monitor flagged")
    cycles: int = Field(description="control periods simulated")
    duration_s: float = Field(description="simulated time [s]")
    min_separation_m: float | None = Field(description="least true separation [m]")
    min_time_to_collision_s: float | None = Field(description="least t_col [s]")
    max_stop_time_s: float | None = Field(description="largest Eq. 3 stop time [s]")
    task_completion: float = Field(description="fraction of the task done, 0-1")
    task_time_s: float | None = Field(description="time to finish the task [s]")
    nominal_task_time_s: float | None = Field(description="the same with nobody around [s]")
    max_tracking_error_m: float | None = Field(description="[m]")
    rms_tracking_error_m: float | None = Field(description="[m]")
    assumption_violations: list[str] = Field(
        description="short statements of the run's assumptions that did not hold"
    )
    assumptions: list[dict[str, Any]] = Field(
        default_factory=list,
        description="each broken assumption: kind, message, start_s, end_s [s], value, limit, "
        "excess, unit",
    )
    braking_start_distance_m: float | None = Field(
        None, description="v_h (max t_stop(qd_max) + dt + t_acq) [m]"
    )
    closest_approach_m: float | None = Field(
        None, description="least true (synthetic) or measured (replay) separation [m]"
    )
    coverage: dict[str, Any] | None = Field(
        None, description="time unseen while in view [s], first detection and its separation"
    )
    task_usefulness: dict[str, Any] | None = Field(
        None, description="moved, task_completion, time_lost_s [s], flag ('robot idle: ...')"
    )
    rate_limiter_clipped_cycles: int = Field(description="periods the rate limiter clipped")
    braking_fallbacks: int = Field(description="periods on the fastest admissible deceleration")


class StopTime(_Open):
    per_joint_worst_case_s: list[float] = Field(description="Eq. 3 at full speed, per joint [s]")
    limiting_joint: str
    worst_case_s: float = Field(description="[s]")


class Event(_Open):
    t_s: float | None = Field(description="time of the event [s]")
    kind: str = Field(description="braking_began, braking_released, sensor_stale, ...")


class Workspace(_Open):
    center_xy: list[float] = Field(description="circle centre in the base frame [m]")
    radius_m: float = Field(description="[m]")


class PipelineInfo(_Open):
    name: str
    source: str = Field(description="the pipeline file")
    robot: str
    sensor: str
    sensor_extrinsic: dict[str, Any] | None = Field(
        None, description="the sensor's pose the run used (parent_frame, xyz_m, quat_xyzw)"
    )
    sensor_mount: str | None = Field(
        None, description="the scenario that mounted the sensor there; null: its profile's pose"
    )
    scenario: str
    mode: str
    dt_s: float = Field(description="control period [s]")
    v_h_m_s: float = Field(description="assumed human speed [m/s]")
    t_acq_s: float = Field(description="sensor acquisition latency [s]")
    limb_reach_m: float | None = Field(
        None, description="intrusion distance C the run used (issue 13's person model) [m]"
    )
    limb_reach_source: str | None = Field(None, description="where C comes from")
    config: dict[str, Any] = Field(description="the resolved pipeline, as a pipeline file")
    parts: dict[str, str] | None = Field(
        None,
        description="only when the run was built from parts other than svcctl's shipped ones "
        "(run_pipeline(parts=...)): the role of each and its constructor's qualified name",
    )


class Report(_Open):
    """``report.json`` of ``svcctl simulate`` and ``svcctl replay`` (also their ``--json``)."""

    schema_version: str = Field(description=f"report format version ({SCHEMA_VERSION})")
    summary: Summary
    stop_time: StopTime
    events: list[Event]
    workspace: Workspace
    timeseries: str | None = Field(description="the CSV beside it, one row per period")
    pipeline: PipelineInfo


def report_json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of ``report.json``."""
    schema = Report.model_json_schema()
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": f"svcctl-report-{SCHEMA_VERSION}",
        **schema,
    }
