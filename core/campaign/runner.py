"""Running a campaign into its output folder: jobs -> chunks -> engine -> Parquet parts.

``OUT/campaign.json`` records the spec (and its fingerprint) the results belong to; a second run
into the same folder needs ``resume`` and the same fingerprint (the number of cases may grow),
and runs only the cases not yet in the table. Every file is written atomically.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa

from ..errors import InputError
from ..files.atomic import atomic_write_text
from ..files.serialize import to_jsonable
from .cases import CaseJob, campaign_job, check_pipelines
from .engines import EngineConfig, Session, check_engine, chunk_size, chunked
from .spec import CampaignSpec
from .store import ResultStore

STATE_FILE = "campaign.json"


@dataclass(frozen=True)
class RunStats:
    """What one invocation did (timing is not part of the results table)."""

    cases_total: int
    cases_run: int
    cases_skipped: int
    chunk_cases: int
    wall_s: float
    engine: str
    workers: int

    @property
    def cases_per_s(self) -> float:
        return self.cases_run / self.wall_s if self.wall_s > 0 else 0.0

    def as_dict(self) -> dict[str, Any]:
        return {
            "cases_total": self.cases_total,
            "cases_run": self.cases_run,
            "cases_skipped": self.cases_skipped,
            "chunk_cases": self.chunk_cases,
            "wall_s": self.wall_s,
            "cases_per_s": self.cases_per_s,
            "engine": self.engine,
            "workers": self.workers,
        }


def prepare_out(
    out_dir: Path, spec: CampaignSpec, resume: bool, store: ResultStore, kind: str
) -> None:
    """Refuse to mix results: an existing folder needs ``resume`` and the same spec."""
    state = out_dir / STATE_FILE
    if store.has_results() or state.is_file():
        if not resume:
            raise InputError(
                f"{out_dir} already holds campaign results: pass --resume to continue them, "
                "or choose another --out",
                field="--out",
            )
        if state.is_file():
            try:
                old = json.loads(state.read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise InputError(f"unreadable: {exc}", file=state) from exc
            found = old.get("fingerprint") if isinstance(old, dict) else None
            if found != spec.fingerprint() or old.get("kind", "campaign") != kind:
                raise InputError(
                    f"the results were made by another spec (fingerprint {found}, this spec "
                    f"{spec.fingerprint()}): resume needs the same spec",
                    file=state,
                )
    out_dir.mkdir(parents=True, exist_ok=True)
    write_state(out_dir, spec, kind, None)


def write_state(out_dir: Path, spec: CampaignSpec, kind: str, stats: RunStats | None) -> None:
    doc = {
        "kind": kind,
        "fingerprint": spec.fingerprint(),
        "spec": spec.model_dump(mode="json"),
        "last_run": stats.as_dict() if stats is not None else None,
    }
    atomic_write_text(out_dir / STATE_FILE, json.dumps(to_jsonable(doc), indent=2) + "\n")


def execute(
    spec: CampaignSpec,
    jobs: list[CaseJob],
    session: Session,
    store: ResultStore,
    *,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[pa.Table, RunStats]:
    """Run the jobs not yet in ``store`` on the engine, streaming each chunk into the store."""
    done = store.done_cases()
    todo = [j for j in jobs if j.index not in done]
    cfg = session.cfg
    size = chunk_size(spec, len(todo), cfg.n_workers())
    t0 = time.perf_counter()
    finished = 0
    if progress is not None:
        progress(0, len(todo))
    for rows in session.run(spec, chunked(todo, size)):
        store.append(rows)
        finished += len(rows)
        if progress is not None:
            progress(finished, len(todo))
    wall = time.perf_counter() - t0
    table = store.finish()
    stats = RunStats(
        len(jobs), len(todo), len(jobs) - len(todo), size, wall, cfg.engine, cfg.n_workers()
    )
    return table, stats


def run_campaign(
    spec: CampaignSpec,
    out_dir: Path,
    cfg: EngineConfig,
    *,
    resume: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[pa.Table, RunStats]:
    """The random campaign: cases ``0 .. spec.cases - 1`` into ``out_dir``."""
    check_engine(cfg)
    check_pipelines(spec)
    store = ResultStore(out_dir)
    prepare_out(out_dir, spec, resume, store, "campaign")
    jobs = [campaign_job(spec, i) for i in range(spec.cases)]
    with Session(cfg) as session:
        table, stats = execute(spec, jobs, session, store, progress=progress)
    write_state(out_dir, spec, "campaign", stats)
    return table, stats
