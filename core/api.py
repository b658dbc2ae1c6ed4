"""The documented Python API: ``svcctl.simulate``, ``svcctl.replay``, ``svcctl.compare`` and
``svcctl.verify_limits``, with the command line's names and overrides, returning typed results.

Each call is the CLI command without its printing: the same pipeline resolution (bundled
names first, ``set={"controller.v_h_m_s": 2.0}`` or ``set=["controller.v_h_m_s=2.0"]`` like
``--set``), the same run and the same report document, so ``svcctl.simulate().summary`` equals
the ``summary`` of ``svcctl simulate --json``. Nothing is written unless ``out`` is given.
Errors are :class:`svcctl.SvcctlError` subclasses (``InputError`` for bad input) carrying the
file, field and joint, as the CLI prints them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from .config.pipeline import PipelineOverrides, ResolvedPipeline, build_overrides

if TYPE_CHECKING:
    import pandas

    from .commands.verify_limits import LimitReport
    from .run.simulation import RunResult

#: ``set=``: a mapping of dotted pipeline fields to values, or ``"KEY=VALUE"`` strings.
Settings = Mapping[str, Any] | Sequence[str] | None


def _overrides(
    settings: Settings,
    plots: bool,
    **named: str | None,
) -> PipelineOverrides:
    given = {k: v for k, v in named.items() if v is not None}
    return build_overrides(
        given,
        settings or (),
        plots=plots,
        label="{name}={value!r}",
        set_label="set[{key!r}]={value!r}",
    )


@dataclass(frozen=True)
class RunReport:
    """One run: its ``report.json`` document and its per-period timeseries.

    ``timeseries`` maps each column of ``timeseries.csv`` (``t_s``, ``separation_m``,
    ``qd_1`` ... ; DESIGN.md's units in the names) to a numpy array, one value per control
    period (NaN where the CSV cell is empty).
    """

    report: dict[str, Any]
    timeseries: dict[str, npt.NDArray[np.float64]]
    resolved: ResolvedPipeline
    out: Path | None = None

    @property
    def summary(self) -> dict[str, Any]:
        """``report["summary"]``: compliant, violations, min separation, task time, ..."""
        summary: dict[str, Any] = self.report["summary"]
        return summary

    @property
    def events(self) -> list[dict[str, Any]]:
        """``report["events"]``: ``{t_s, kind, ...}`` (braking began, stopped, resumed, ...)."""
        events: list[dict[str, Any]] = self.report["events"]
        return events

    @property
    def compliant(self) -> bool:
        return bool(self.summary["compliant"])

    def to_pandas(self) -> pandas.DataFrame:
        """The timeseries as a ``pandas.DataFrame`` indexed by ``t_s`` (needs pandas).

        Raises:
            ImportError: pandas is not installed (it is not a dependency of svcctl).
        """
        try:
            import pandas
        except ImportError as exc:
            raise ImportError(
                "to_pandas() needs pandas, which svcctl does not install: pip install pandas"
            ) from exc
        return pandas.DataFrame(self.timeseries).set_index("t_s")


@dataclass(frozen=True)
class CompareReport:
    """Every mode's :class:`RunReport` on the shared scenario, and the ``compare --json``
    document (``modes``: each mode's summary, ``compliant``, ``nominal_task_time_s``)."""

    document: dict[str, Any]
    runs: dict[str, RunReport] = field(default_factory=dict)
    out: Path | None = None

    @property
    def compliant(self) -> bool:
        return bool(self.document["compliant"])


def _check_mcap(mcap: str | Path | None, rate_hz: float, resolved: ResolvedPipeline) -> None:
    """Fail before a run when ``mcap`` or ``mcap_rate_hz`` cannot be written."""
    if mcap is not None:
        from .report.mcap import check_mcap_target, mcap_period_s

        check_mcap_target(Path(mcap))
        mcap_period_s(rate_hz, resolved.config.controller.dt_s, field="mcap_rate_hz")


def _write_mcap(
    mcap: str | Path | None,
    rate_hz: float,
    resolved: ResolvedPipeline,
    run: RunResult,
    report: dict[str, Any],
    frames: Any = None,
) -> None:
    if mcap is not None:
        from .report.mcap import mcap_period_s, write_run_mcap

        period_s = mcap_period_s(rate_hz, resolved.config.controller.dt_s, field="mcap_rate_hz")
        write_run_mcap(Path(mcap), resolved, run, report, period_s=period_s, frames=frames)


def _timeseries(run: RunResult) -> dict[str, npt.NDArray[np.float64]]:
    return {k: np.asarray(v, dtype=np.float64) for k, v in run.columns.items()}


def simulate(
    pipeline: str | Path | None = None,
    *,
    robot: str | None = None,
    sensor: str | None = None,
    scenario: str | None = None,
    solver: str | None = None,
    mode: str | None = None,
    set: Settings = None,
    out: str | Path | None = None,
    plots: bool = False,
    mcap: str | Path | None = None,
    mcap_rate_hz: float = 100.0,
    progress: Callable[[int, int], None] | None = None,
) -> RunReport:
    """``svcctl simulate``: the pipeline (the paper's experiment by default) end to end.

    Args:
        pipeline: a bundled pipeline name or a TOML path (None: ``paper-experiment``).
        robot, sensor, scenario: bundled names or TOML paths, as ``--robot`` etc.
        solver, mode: as ``--solver`` / ``--mode``.
        set: pipeline fields to override, as ``--set`` (``{"trajectory.repeat": 1}``).
        out: write the report folder there (``report.json``, ``timeseries.csv``, plots).
        plots: write the Fig. 5 / Fig. 6 PNGs into ``out``.
        mcap: write the run as an MCAP file Foxglove opens (see ``--mcap``).
        mcap_rate_hz: its rate of /tf, /joint_states, markers and signals (``--mcap-rate``).
        progress: called with (periods done, periods in total).

    Raises:
        InputError: a bad pipeline, profile, option or override (exit 2 on the CLI).
    """
    from .config.pipeline import resolve_pipeline
    from .report.writer import build_report, write_report
    from .run.simulation import run_pipeline

    overrides = _overrides(
        set, plots, robot=robot, sensor=sensor, scenario=scenario, solver=solver, mode=mode
    )
    resolved = resolve_pipeline(pipeline, overrides)
    _check_mcap(mcap, mcap_rate_hz, resolved)
    outcome = run_pipeline(resolved, progress=progress)
    report = build_report(resolved, outcome.run, outcome.nominal.task_time_s)
    out_dir = Path(out) if out is not None else None
    if out_dir is not None:
        write_report(out_dir, resolved, outcome.run, report)
    _write_mcap(mcap, mcap_rate_hz, resolved, outcome.run, report)
    return RunReport(report, _timeseries(outcome.run), resolved, out_dir)


def replay(
    bags: Sequence[str | Path] | str | Path,
    *,
    topic: str | None = None,
    pipeline: str | Path | None = None,
    robot: str | None = None,
    sensor: str | None = None,
    solver: str | None = None,
    mode: str | None = None,
    set: Settings = None,
    out: str | Path | None = None,
    plots: bool = False,
    mcap: str | Path | None = None,
    mcap_rate_hz: float = 100.0,
    reference: str | Path | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> RunReport:
    """``svcctl replay``: recorded clouds (``topic``: the bag's only cloud topic by default)
    through the pipeline's robot and controller. Arguments as for :func:`simulate`;
    ``reference``: a background reference file (``--reference``, from ``learn-reference``).
    The MCAP file carries the clouds as perception clustered them and the fitted ellipses.

    Raises:
        InputError: a bag that cannot be read, a bad pipeline, profile or override.
    """
    from .commands.replay import replay_bags
    from .report.writer import write_report

    paths = [Path(bags)] if isinstance(bags, str | Path) else [Path(b) for b in bags]
    overrides = _overrides(set, plots, robot=robot, sensor=sensor, solver=solver, mode=mode)
    frames = None
    if mcap is not None:
        from .config.pipeline import resolve_pipeline
        from .report.mcap import FrameCollector

        _check_mcap(mcap, mcap_rate_hz, resolve_pipeline(pipeline, overrides))
        frames = FrameCollector()
    result = replay_bags(
        paths, topic, pipeline, progress=progress, overrides=overrides,
        reference=None if reference is None else Path(reference), frame_sink=frames,
    )  # fmt: skip
    out_dir = Path(out) if out is not None else None
    if out_dir is not None:
        write_report(out_dir, result.resolved, result.run, result.report)
    _write_mcap(
        mcap, mcap_rate_hz, result.resolved, result.run, result.report,
        None if frames is None else frames.frames,
    )  # fmt: skip
    return RunReport(result.report, _timeseries(result.run), result.resolved, out_dir)


def compare(
    pipeline: str | Path | None = None,
    *,
    modes: str | Sequence[str] = ("adaptive", "zones", "iso-ssm"),
    robot: str | None = None,
    sensor: str | None = None,
    scenario: str | None = None,
    solver: str | None = None,
    set: Settings = None,
    out: str | Path | None = None,
    plots: bool = False,
    mcap: str | Path | None = None,
    mcap_rate_hz: float = 100.0,
) -> CompareReport:
    """``svcctl compare``: the same scenario under several controller modes, one shared
    nominal run and workspace circle. Arguments as for :func:`simulate`; ``mcap`` gets the
    first mode's run.

    Raises:
        InputError: an unknown mode, a bad pipeline, profile or override.
    """
    from .commands.compare import compare_modes, parse_modes, write_comparison
    from .config.pipeline import resolve_pipeline

    mode_list = parse_modes(modes)
    overrides = _overrides(set, plots, robot=robot, sensor=sensor, scenario=scenario, solver=solver)
    resolved = resolve_pipeline(pipeline, overrides)
    _check_mcap(mcap, mcap_rate_hz, resolved)
    comparison = compare_modes(resolved, mode_list)
    out_dir = Path(out) if out is not None else None
    if out_dir is not None:
        write_comparison(
            out_dir, comparison, title=f"{resolved.config.name}: {resolved.scenario.name}"
        )
    first = comparison.runs[mode_list[0]]
    _write_mcap(mcap, mcap_rate_hz, first.resolved, first.run, first.report)
    runs = {
        m: RunReport(r.report, _timeseries(r.run), r.resolved, None)
        for m, r in comparison.runs.items()
    }
    return CompareReport(comparison.document(), runs, out_dir)


def verify_limits(
    profile: str | Path,
    *,
    sensors: Sequence[str | Path] = ("kinect-v2", "laser-scanner", "ideal"),
    v_h: float = 1.6,
    dt: float = 0.001,
) -> LimitReport:
    """``svcctl verify-limits``: check a robot limit sheet against its URDF; the worst-case
    stop time (Eq. 3) and, per sensor, where braking from full speed must begin.

    The result's ``valid`` is False when the sheet has problems (``problems``, one per field
    and joint); a sheet that cannot be read at all raises :class:`InputError`.
    """
    from .commands.verify_limits import check_robot_sheet

    return check_robot_sheet(profile, list(sensors), v_h=v_h, dt=dt)
