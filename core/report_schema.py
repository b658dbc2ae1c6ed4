"""The JSON Schema of ``report.json`` (``svcctl schema``), and the version every report carries.

The models below document the fields DESIGN.md promises, with their units; a report may carry
more (a replay's ``replay`` table, fields later versions add), so objects allow additional
properties. ``SCHEMA_VERSION`` changes when a documented field changes meaning or goes away.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

#: The version of the report format, written as ``schema_version`` into every report.
SCHEMA_VERSION = "1.0"


class _Open(BaseModel):
    model_config = ConfigDict(extra="allow")


class Summary(_Open):
    compliant: bool = Field(description="the monitor found no violation and the run completed")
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
    scenario: str
    mode: str
    dt_s: float = Field(description="control period [s]")
    v_h_m_s: float = Field(description="assumed human speed [m/s]")
    t_acq_s: float = Field(description="sensor acquisition latency [s]")
    config: dict[str, Any] = Field(description="the resolved pipeline, as a pipeline file")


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
