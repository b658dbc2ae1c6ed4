r"""Falsification (``--search``): the cross-entropy method over the person generator's unit cube,
within the controller's assumptions, driving the safety margin down.

Rubinstein's cross-entropy method for rare-event search (as in simulation-based falsification,
e.g. Huck et al., arXiv 2011.10294): generation 0 samples the cube uniformly (exactly the random
campaign's distribution, restricted to the assumptions by
:func:`~svcctl.core.campaign.generator.within_assumptions`: no speed beyond v_h, no latency
beyond t_acq, the rigid person); each later generation samples a Gaussian per coordinate,
clipped to the cube, whose mean and standard deviation are refitted to the elite (the
``elite_fraction`` of all cases so far with the smallest margins) and smoothed:

.. math:: \mu_{g+1} = \alpha \bar u_{elite} + (1 - \alpha) \mu_g, \quad
          \sigma_{g+1} = \max(\alpha s_{elite} + (1 - \alpha) \sigma_g, \sigma_{min}).

The objective orders cases by ``(min_margin_s, min_margin_moving_s)``: the monitor's slack,
then (since a robot at rest beside a person at the circle has exactly 0) the slack while the
robot still moves. A case whose assumptions were broken anyway, or that crashed, ranks last.
Every draw is seeded by (seed, generation): the search is deterministic, runs its generations on
any engine, and resumes.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..files.atomic import atomic_write_text
from ..files.serialize import to_jsonable
from .aggregate import margin_key, write_case
from .cases import CaseJob, check_pipelines
from .engines import EngineConfig, Session, check_engine
from .generator import SEARCH_STREAM, cube_dim, within_assumptions
from .runner import execute, prepare_out, write_state
from .spec import CampaignSpec
from .store import ResultStore

SEARCH_PARTS = "search-results"
SEARCH_TABLE = "search.parquet"
SEARCH_REPORT = "search-report.json"
SEARCH_WORST = "worst-search"


def objective(row: dict[str, Any]) -> tuple[float, float]:
    """Smaller is worse for the robot: (the margin when it is a violation, else 0; the margin
    while the robot moves) [s]. Margins within the monitor's round-off of 0 tie at 0, so they
    are ordered by the moving margin, not by floating-point noise."""
    if row.get("error") is not None or not row.get("assumptions_held"):
        return (math.inf, math.inf)
    return margin_key(row)


def _combo(spec: CampaignSpec) -> tuple[str, str, str]:
    s = spec.search
    robot = s.robot or spec.robots[0]
    sensor = s.sensor or spec.sensors[0]
    mode = s.mode or spec.modes[0]
    return robot, sensor, mode


def generation_samples(seed: int, g: int, n: int, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
    """``n`` points of the unit cube (``mean.size`` coordinates) for generation ``g`` (uniform
    for g = 0)."""
    rng = np.random.default_rng([seed, SEARCH_STREAM, g])
    dim = mean.size
    if g == 0:
        return rng.random((n, dim))
    u = mean + std * rng.standard_normal((n, dim))
    out: np.ndarray = np.clip(u, 0.0, np.nextafter(1.0, 0.0))  # typed: stubs vary
    return out


def run_search(
    spec: CampaignSpec,
    out_dir: Path,
    cfg: EngineConfig,
    *,
    resume: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Search for the smallest margin within the assumptions; report and save the worst."""
    check_engine(cfg)
    s = spec.search
    held_spec = within_assumptions(spec)
    robot, sensor, mode = _combo(spec)
    for name, value, known in (
        ("robot", robot, spec.robots),
        ("sensor", sensor, spec.sensors),
        ("mode", mode, spec.modes),
    ):
        if value not in known and name != "mode":
            raise InputError(f"search.{name} {value!r} is not in the spec's {name}s list")
    check_pipelines(held_spec)
    store = ResultStore(out_dir, SEARCH_PARTS, SEARCH_TABLE)
    prepare_out(out_dir, spec, resume, store, "search")
    mean = np.full(cube_dim(spec), 0.5)
    std = np.full(cube_dim(spec), 0.5)
    n_elite = max(1, math.ceil(s.elite_fraction * s.population))
    all_rows: dict[int, dict[str, Any]] = {}
    all_u: dict[int, np.ndarray] = {}
    history: list[dict[str, Any]] = []
    n_gen = math.ceil(s.budget / s.population)
    total_wall = 0.0
    with Session(cfg) as session:
        for g in range(n_gen):
            n = min(s.population, s.budget - g * s.population)
            U = generation_samples(spec.seed, g, n, mean, std)
            jobs = []
            for k in range(n):
                i = g * s.population + k
                all_u[i] = U[k]
                jobs.append(CaseJob(i, i, robot, sensor, mode, tuple(float(x) for x in U[k]), g))

            def gen_progress(done: int, total: int, g: int = g) -> None:
                if progress is not None:
                    progress(g * s.population + done, s.budget)

            table, stats = execute(held_spec, jobs, session, store, progress=gen_progress)
            total_wall += stats.wall_s
            for r in table.to_pylist():
                all_rows[r["case"]] = r
            ranked = sorted(all_rows.values(), key=objective)
            elite = ranked[:n_elite]
            E = np.array([all_u[r["case"]] for r in elite])
            a = s.smoothing
            mean = a * E.mean(axis=0) + (1.0 - a) * mean
            std = np.maximum(a * E.std(axis=0) + (1.0 - a) * std, s.min_std)
            gen_rows = [all_rows[j.index] for j in jobs]
            best = min(gen_rows, key=objective)
            history.append(
                {
                    "generation": g,
                    "cases": n,
                    "best_margin_s": best.get("min_margin_s"),
                    "best_moving_margin_s": best.get("min_margin_moving_s"),
                    "best_case": best["case"],
                    "violations": sum(1 for r in gen_rows if (r.get("violations") or 0) > 0),
                }
            )
    worst = min(all_rows.values(), key=objective)
    saved = write_case(held_spec, worst, out_dir / SEARCH_WORST / f"case-{worst['case']}")
    doc: dict[str, Any] = to_jsonable(
        {
            "campaign": spec.name,
            "search": s.model_dump(mode="json"),
            "robot": robot,
            "sensor": sensor,
            "mode": mode,
            "cases": len(all_rows),
            "errors": sum(1 for r in all_rows.values() if r.get("error") is not None),
            "assumptions_broken": sum(
                1
                for r in all_rows.values()
                if r.get("error") is None and not r.get("assumptions_held")
            ),
            "cases_with_violations": sum(
                1 for r in all_rows.values() if (r.get("violations") or 0) > 0
            ),
            "worst_margin_s": worst.get("min_margin_s"),
            "worst_moving_margin_s": worst.get("min_margin_moving_s"),
            "random_generation_worst_margin_s": history[0]["best_margin_s"] if history else None,
            "random_generation_worst_moving_margin_s": history[0]["best_moving_margin_s"]
            if history
            else None,
            "worst_case": {
                "case": worst["case"],
                "path": worst.get("path"),
                "speed_m_s": worst.get("speed_m_s"),
                "direction_deg": worst.get("direction_deg"),
                "closest_m": worst.get("closest_m"),
                "verdict": worst.get("verdict"),
                "violations": worst.get("violations"),
                **saved,
            },
            "generations": history,
            "wall_s": total_wall,
            "table": SEARCH_TABLE,
        }
    )
    atomic_write_text(out_dir / SEARCH_REPORT, json.dumps(doc, indent=2, allow_nan=False) + "\n")
    write_state(out_dir, spec, "search", None)
    return doc
