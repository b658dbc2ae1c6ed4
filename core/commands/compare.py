"""`svcctl compare`: one scenario under several controller modes, side by side.

The nominal run (the task with nobody around) is the same for every mode (every mode runs at
full speed when no one is near), so it runs once, with the pipeline's controller in
``adaptive`` mode; its samples give the workspace circle every mode's run then shares. Each
mode's run gets the usual report (:func:`svcctl.core.report.writer.build_report`), whose summary gains
the comparison's quantities:

- ``time_at_rest_s``: time while the task runs (0 to ``task_time_s``, or the whole run when it
  did not finish) with the robot at rest, every ``|qd_i| < REST_SPEED`` [s];
- ``mean_speed``: mean task progress rate, path covered / time taken (``task_time_s``, or the
  run's duration when unfinished) [m/s] (the nominal run's value is the task's own);
- ``task_time_lost_s``: ``task_time_s - nominal_task_time_s`` [s] (None when unfinished);
- ``efficiency``: ``nominal_task_time_s / task_time_s`` (None when unfinished) [-].

Runs are pure functions of their resolved pipelines (picklable), so the modes could be farmed
out to a distributed engine; here they run one after the other.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..config.pipeline import ControllerConfig, ResolvedPipeline
from ..errors import InputError
from ..files.atomic import atomic_write_text
from ..files.serialize import to_jsonable
from ..report.schema import SCHEMA_VERSION
from ..report.writer import build_report, write_report
from ..robot.workspace import Circle
from ..run.simulation import REST_SPEED, RunResult, nominal_reference, simulate
from ..run.verdict import combine_verdicts

#: The controller modes, in the order they are compared by default.
MODES: tuple[str, ...] = ("adaptive", "adaptive-links", "zones", "iso-ssm")
COMPARE_PLOT = "compare.png"
COMPARE_FILE = "compare.json"


@dataclass(frozen=True)
class ModeRun:
    """One mode's run on the shared scenario and its report document."""

    mode: str
    resolved: ResolvedPipeline
    run: RunResult
    report: dict[str, Any]


@dataclass(frozen=True)
class Comparison:
    """Every mode's run, the shared nominal run and workspace circle."""

    runs: dict[str, ModeRun]
    nominal: RunResult
    circle: Circle

    @property
    def verdict(self) -> str:
        """Every mode's verdict as one (the most severe; ``compliant`` only if all are)."""
        return combine_verdicts(r.report["summary"]["verdict"] for r in self.runs.values())

    @property
    def compliant(self) -> bool:
        return self.verdict == "compliant"

    def document(self) -> dict[str, Any]:
        """``{"modes": {MODE: summary}, ...}``: the JSON of ``svcctl compare``."""
        doc: dict[str, Any] = to_jsonable(
            {
                "schema_version": SCHEMA_VERSION,
                "verdict": self.verdict,
                "verdicts": {m: r.report["summary"]["verdict"] for m, r in self.runs.items()},
                "modes": {m: r.report["summary"] for m, r in self.runs.items()},
                "compliant": self.compliant,
                "nominal_task_time_s": self.nominal.task_time_s,
                "workspace": {
                    "center_xy": [float(self.circle.center_xy[0]), float(self.circle.center_xy[1])],
                    "radius_m": float(self.circle.radius_m),
                },
            }
        )
        return doc


def parse_modes(text: str | Sequence[str]) -> list[str]:
    """Modes from ``"adaptive,zones"`` (or a list): known names, no duplicates, at least one."""
    items = [m.strip() for m in (text.split(",") if isinstance(text, str) else text)]
    items = [m for m in items if m]
    if not items:
        raise InputError("no controller mode given", field="--modes")
    bad = [m for m in items if m not in MODES]
    if bad:
        raise InputError(
            f"unknown controller mode {', '.join(map(repr, bad))}; known: {', '.join(MODES)}",
            field="--modes",
        )
    if len(set(items)) != len(items):
        raise InputError("a controller mode is listed twice", field="--modes")
    return items


def with_mode(resolved: ResolvedPipeline, mode: str) -> ResolvedPipeline:
    """The same pipeline with the controller in ``mode`` (validated again)."""
    ctrl = ControllerConfig.model_validate(
        {**resolved.config.controller.model_dump(), "mode": mode}
    )
    config = resolved.config.model_copy(update={"controller": ctrl})
    return dataclasses.replace(resolved, config=config)


def time_at_rest_s(run: RunResult, dt_s: float) -> float:
    """Time at rest (every ``|qd_i| < REST_SPEED``) while the task runs [s]."""
    names = [k for k in run.columns if _is_qd(k)]
    if not run.cycles or not names:
        return 0.0
    qd = np.column_stack([run.columns[k] for k in names])
    t = run.columns["t_s"]
    end = run.task_time_s if run.task_time_s is not None else np.inf
    rest = np.all(np.abs(qd) < REST_SPEED, axis=1) & (t < end - 1e-12)
    return float(np.count_nonzero(rest) * dt_s)


def _is_qd(name: str) -> bool:
    return name.startswith("qd_") and name[3:].isdigit()


def mean_speed_m_s(run: RunResult, dt_s: float) -> float:
    """Mean task progress rate: path covered / time taken [m/s]."""
    covered = run.task_completion * run.trajectory.path_length_m
    taken = run.task_time_s if run.task_time_s is not None else run.cycles * dt_s
    return covered / taken if taken > 0 else 0.0


def comparison_quantities(
    run: RunResult, nominal_task_time_s: float | None, dt_s: float
) -> dict[str, Any]:
    """The comparison's quantities (module doc), added to each mode's report summary."""
    task, nominal = run.task_time_s, nominal_task_time_s
    lost = efficiency = None
    if task is not None and nominal is not None:
        lost = task - nominal
        efficiency = nominal / task if task > 0 else None
    return {
        "time_at_rest_s": time_at_rest_s(run, dt_s),
        "mean_speed": mean_speed_m_s(run, dt_s),
        "task_time_lost_s": lost,
        "efficiency": efficiency,
    }


def compare_modes(
    resolved: ResolvedPipeline,
    modes: Sequence[str] = MODES,
    *,
    progress: Callable[[str, int, int], None] | None = None,
) -> Comparison:
    """Run ``modes`` on the pipeline's scenario, sharing one nominal run and workspace circle.

    ``progress(mode, done, total)`` is called with the cycles simulated so far.
    """
    modes = parse_modes(modes)
    base = with_mode(resolved, "adaptive")
    nominal, circle = nominal_reference(base)
    runs: dict[str, ModeRun] = {}
    for mode in modes:
        r = with_mode(resolved, mode)
        cb = None
        if progress is not None:
            cb = _bind(progress, mode)
        run = simulate(r, circle=circle, progress=cb)
        extra = comparison_quantities(run, nominal.task_time_s, r.config.controller.dt_s)
        report = build_report(r, run, nominal.task_time_s, summary_extra=extra)
        runs[mode] = ModeRun(mode, r, run, report)
    return Comparison(runs, nominal, circle)


def _bind(progress: Callable[[str, int, int], None], mode: str) -> Callable[[int, int], None]:
    def cb(done: int, total: int) -> None:
        progress(mode, done, total)

    return cb


def write_comparison(out_dir: Path, comparison: Comparison, title: str = "") -> list[Path]:
    """``compare.png`` (every mode overlaid), ``compare.json``, and each mode's own report
    (Fig. 5, Fig. 6, timeseries, summary) in ``out_dir/MODE/``; every file atomically."""
    import json

    from ..report.plots import plot_compare

    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    runs = comparison.runs
    first = next(iter(runs.values()))
    if first.resolved.config.report.plots and first.run.cycles > 1:
        p = out_dir / COMPARE_PLOT
        plot_compare({m: r.run.columns for m, r in runs.items()}, p, title=title)
        written.append(p)
    for mode, r in runs.items():
        written += write_report(out_dir / mode, r.resolved, r.run, r.report)
    p = out_dir / COMPARE_FILE
    atomic_write_text(p, json.dumps(comparison.document(), indent=2, allow_nan=False) + "\n")
    written.append(p)
    return written
