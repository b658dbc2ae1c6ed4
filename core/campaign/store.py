"""The results table: Parquet (pyarrow), one row per case, streamed as cases finish.

``OUT/results/part-<first case>-<n>.parquet`` is written atomically (temp file + rename) for
each finished chunk, so an interrupted campaign leaves only whole parts, and the folder is a
Parquet dataset analysts open directly (``pandas.read_parquet("OUT/results")``, DuckDB,
pyarrow). When the campaign ends the parts are also merged, sorted by case, into
``OUT/results.parquet``. ``--resume`` reads the case numbers already in the parts and runs the
others. Only Parquet (no pickle) is ever read back.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from ..files.atomic import atomic_writer

PARTS_DIR = "results"
#: How an engine failure (not the case's own) starts its ``error``: such cases run again.
ENGINE_ERROR = "engine:"
TABLE_FILE = "results.parquet"

#: Every column, typed, so error rows (mostly null) keep the table's schema.
SCHEMA = pa.schema(
    [
        ("case", pa.int64()),
        ("person", pa.int64()),
        ("generation", pa.int64()),
        ("robot", pa.string()),
        ("sensor", pa.string()),
        ("mode", pa.string()),
        ("path", pa.string()),
        ("direction_deg", pa.float64()),
        ("start_distance_m", pa.float64()),
        ("closest_m", pa.float64()),
        ("speed_m_s", pa.float64()),
        ("beyond_v_h", pa.bool_()),  # anyone of the case faster than v_h
        ("people", pa.int64()),
        ("fastest_m_s", pa.float64()),  # the fastest person's walking speed
        ("dwell_s", pa.float64()),
        ("delay_s", pa.float64()),
        ("shape_a", pa.float64()),
        ("shape_b", pa.float64()),
        ("shape_sign", pa.int64()),
        ("model", pa.string()),
        ("gesture", pa.bool_()),
        ("dropout", pa.bool_()),
        ("latency", pa.bool_()),
        ("nan_points", pa.bool_()),
        ("clutter", pa.bool_()),
        ("verdict", pa.string()),
        ("compliant", pa.bool_()),
        ("complete", pa.bool_()),
        ("violations", pa.int64()),
        ("assumptions_held", pa.bool_()),
        ("assumption_violations", pa.string()),
        ("min_margin_s", pa.float64()),
        ("min_margin_moving_s", pa.float64()),
        ("min_margin_at_s", pa.float64()),
        ("min_separation_m", pa.float64()),
        ("min_time_to_collision_s", pa.float64()),
        ("max_stop_time_s", pa.float64()),
        ("task_completion", pa.float64()),
        ("task_time_s", pa.float64()),
        ("nominal_task_time_s", pa.float64()),
        ("efficiency", pa.float64()),
        ("max_tracking_error_m", pa.float64()),
        ("rate_limiter_clipped_cycles", pa.int64()),
        ("braking_fallbacks", pa.int64()),
        ("first_violation_s", pa.float64()),
        ("workspace_radius_m", pa.float64()),
        ("error", pa.string()),
        ("script_json", pa.string()),
    ]
)
COLUMNS: list[str] = SCHEMA.names


def rows_to_table(rows: list[dict[str, Any]]) -> pa.Table:
    """Rows (missing keys are null) as a table of :data:`SCHEMA`."""
    return pa.Table.from_pylist([{c: r.get(c) for c in COLUMNS} for r in rows], schema=SCHEMA)


def _lost(error: str | None) -> bool:
    return error is not None and error.startswith(ENGINE_ERROR)


def _write(path: Path, table: pa.Table) -> None:
    with atomic_writer(path) as fh:
        pq.write_table(table, fh)


class ResultStore:
    """The campaign's results folder: parts written as chunks finish, merged at the end."""

    def __init__(self, out_dir: Path, subdir: str = PARTS_DIR, table_file: str = TABLE_FILE):
        self.out_dir = out_dir
        self.parts = out_dir / subdir
        self.table_path = out_dir / table_file

    def has_results(self) -> bool:
        return self.parts.is_dir() and any(self.parts.glob("part-*.parquet"))

    def append(self, rows: list[dict[str, Any]]) -> Path | None:
        """Write one finished chunk's rows as a new part (atomically)."""
        if not rows:
            return None
        self.parts.mkdir(parents=True, exist_ok=True)
        first = min(int(r["case"]) for r in rows)
        path = self.parts / f"part-{first:09d}-{len(rows):05d}.parquet"
        k = 1
        while path.exists():  # never overwrite a part (a re-run of a chunk after resume)
            path = self.parts / f"part-{first:09d}-{len(rows):05d}-{k}.parquet"
            k += 1
        _write(path, rows_to_table(rows))
        return path

    def read(self) -> pa.Table:
        """One row per case, sorted by case: a case's result, or its error. A chunk the engine
        lost (``error`` starting with ``engine:``: a worker died, a connection broke) does not
        count as done; a later run's row for that case replaces it."""
        files = sorted(self.parts.glob("part-*.parquet")) if self.parts.is_dir() else []
        if not files:
            return SCHEMA.empty_table()
        table = pa.concat_tables([pq.read_table(f, schema=SCHEMA) for f in files])
        cases = table.column("case").to_pylist()
        errors = table.column("error").to_pylist()
        chosen: dict[int, int] = {}
        for i, (c, e) in enumerate(zip(cases, errors, strict=True)):
            if c not in chosen or (not _lost(e) and _lost(errors[chosen[c]])):
                chosen[c] = i
        keep = [chosen[c] for c in sorted(chosen)]
        return table.take(pa.array(keep, type=pa.int64()))

    def done_cases(self) -> set[int]:
        """Cases with a result or a case's own error (engine losses are run again)."""
        t = self.read()
        return {
            c
            for c, e in zip(
                t.column("case").to_pylist(), t.column("error").to_pylist(), strict=True
            )
            if not _lost(e)
        }

    def finish(self) -> pa.Table:
        """Merge the parts into :data:`TABLE_FILE` (sorted by case), atomically."""
        table = self.read()
        self.out_dir.mkdir(parents=True, exist_ok=True)
        _write(self.table_path, table)
        return table


def read_results(path: Path) -> pa.Table:
    """A results table: a ``results.parquet`` file, a parts folder, or a campaign folder."""
    if path.is_dir():
        if (path / TABLE_FILE).is_file():
            return pq.read_table(path / TABLE_FILE, schema=SCHEMA)
        return ResultStore(path if (path / PARTS_DIR).is_dir() else path.parent).read()
    return pq.read_table(path, schema=SCHEMA)
