"""Where a campaign's chunks run: a local process pool, or a Dask cluster.

Both take the same chunks (lists of :class:`~svcctl.core.campaign.cases.CaseJob`) and yield each
chunk's rows as soon as it finishes, in completion order; every row depends only on its job,
so the table (sorted by case) is the same whatever the engine and the number of workers.

- ``local``: :class:`concurrent.futures.ProcessPoolExecutor` over ``workers`` processes
  (default: every core), started with ``spawn`` (no fork of a process that holds threads).
- ``dask``: :mod:`dask.distributed`; with ``scheduler`` an existing cluster by address,
  otherwise a :class:`~distributed.LocalCluster` of ``workers`` single-threaded worker
  processes; scheduler, nannies, workers and the scheduler's HTTP endpoint are bound to
  127.0.0.1 (the HTTP port is any free one, no worker dashboards): nothing listens beyond the
  loopback interface.

Worker processes run one single-threaded case at a time, one process per core, so each gets
:data:`WORKER_ENVIRON`: BLAS/OpenMP pools of one thread (a second pool thread per process only
oversubscribes the cores: measured, a 120 x 120 matmul loop took 5x longer with OpenBLAS's
two threads than with one) and, for Dask, one glibc malloc arena. A Dask worker runs its task in
a thread of its own, whose per-thread arena (with the nanny's ``MALLOC_TRIM_THRESHOLD_``)
gives each of the sensor's per-frame arrays back to the kernel and faults it in again: measured
on 20 cases with 2 workers, 57-63 s against 47 s on the local pool, and 48 s with
``MALLOC_ARENA_MAX=1``. These are set before a worker process starts (glibc and the BLAS read
them at start-up).

The nanny's own ``MALLOC_TRIM_THRESHOLD_=65536`` is not given to a LocalCluster's workers
(:data:`WORKER_UNSET`): setting any glibc trim or mmap threshold switches off glibc's dynamic
mmap threshold, so every array above 128 KiB (a depth frame is 1.7 MB) is mmap-ed, faulted in
page by page and unmapped again, each frame. Measured on 30 cases with 2 workers (machine
shared, load 2-4): LocalCluster with it 67 s / 101 s, without it 56 s / 64 s, the local pool
57 s. Both engines' workers then run with the same allocator settings. Workers of an existing
cluster (``--scheduler``) keep the environment their operator gave them (the README says what
to set and what to unset).

A chunk whose task itself fails (a worker process that died, a lost connection) becomes one
error row per case of the chunk; an exception inside a case is already a row of its own
(:func:`~svcctl.core.campaign.cases.run_case`).
"""

from __future__ import annotations

import logging
import math
import multiprocessing
import os
import threading
import time
from collections.abc import Iterator
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any, Literal

from ..errors import InputError
from .cases import CaseJob, run_chunk
from .spec import CampaignSpec
from .store import ENGINE_ERROR

Engine = Literal["local", "dask"]
ENGINES: tuple[str, ...] = ("local", "dask")
Rows = list[dict[str, Any]]


@dataclass(frozen=True)
class EngineConfig:
    engine: Engine = "local"
    workers: int | None = None  # default: os.cpu_count()
    scheduler: str | None = None  # dask only: an existing scheduler's address

    def n_workers(self) -> int:
        return max(1, self.workers if self.workers is not None else (os.cpu_count() or 1))


def check_engine(cfg: EngineConfig) -> None:
    """Bad engine options are input errors (exit 2), found before anything runs."""
    if cfg.engine not in ENGINES:
        raise InputError(
            f"unknown engine {cfg.engine!r} (known: {', '.join(ENGINES)})", field="--engine"
        )
    if cfg.workers is not None and cfg.workers < 1:
        raise InputError(f"--workers must be >= 1, found {cfg.workers}", field="--workers")
    if cfg.scheduler is not None and cfg.engine != "dask":
        raise InputError("--scheduler needs --engine dask", field="--scheduler")


def chunked(jobs: list[CaseJob], size: int) -> list[list[CaseJob]]:
    return [jobs[k : k + size] for k in range(0, len(jobs), size)]


def chunk_size(spec: CampaignSpec, n_jobs: int, workers: int) -> int:
    """Cases per task: the spec's ``chunk_cases``, else about a second of work or more per
    task (a case simulates ``duration_s`` at roughly 15x real time), and up to 5 cases while
    there are at least 4 tasks per worker, so the pool stays balanced and results stream."""
    if spec.chunk_cases is not None:
        return spec.chunk_cases
    est_case_s = spec.people.duration_s / 15.0
    at_least = max(1, math.ceil(1.0 / est_case_s))
    balanced = n_jobs // (4 * workers)
    return max(at_least, min(5, balanced))


def _error_rows(chunk: list[CaseJob], exc: BaseException) -> Rows:
    return [
        {
            "case": j.index,
            "person": j.person,
            "generation": j.generation,
            "robot": j.robot,
            "sensor": j.sensor,
            "mode": j.mode,
            "error": f"{ENGINE_ERROR} {type(exc).__name__}: {exc}",
        }
        for j in chunk
    ]


#: Environment of every campaign worker process (see the module docstring for the measurements).
WORKER_ENVIRON: dict[str, str] = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "MALLOC_ARENA_MAX": "1",
}

#: Variables Dask's nanny sets by default (``distributed.nanny.pre-spawn-environ``) that a
#: LocalCluster's workers do not get, so that they run as the local pool's do (module docstring).
WORKER_UNSET: tuple[str, ...] = ("MALLOC_TRIM_THRESHOLD_",)


class _WorkerEnviron:
    """``os.environ`` with :data:`WORKER_ENVIRON` while the local pool is open: the pool
    spawns its processes as work arrives, and they inherit it (this process's own libraries
    read theirs at start-up, so it is unaffected)."""

    def __init__(self) -> None:
        self._saved = {k: os.environ.get(k) for k in WORKER_ENVIRON}
        os.environ.update(WORKER_ENVIRON)

    def restore(self) -> None:
        for k, v in self._saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _exit_with_parent(parent_pid: int) -> None:
    """Pool initializer: a worker whose campaign process is gone (killed, even with SIGKILL)
    exits within a second instead of finishing its chunk for nobody."""

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="svcctl-parent-watch", daemon=True).start()


class Session:
    """An open engine: a process pool or a Dask client, reused for every batch of chunks (the
    search runs one batch per generation); close it with ``with``."""

    def __init__(self, cfg: EngineConfig) -> None:
        check_engine(cfg)
        self.cfg = cfg
        self._pool: ProcessPoolExecutor | None = None
        self._client: Any = None
        self._cluster: Any = None
        self._environ: _WorkerEnviron | None = None

    def __enter__(self) -> Session:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self.close(abort=exc_type is not None)

    def close(self, *, abort: bool = False) -> None:
        """Release the engine; ``abort`` (an exception, e.g. Ctrl-C) stops the local workers at
        once instead of letting their chunks finish (finished chunks are already stored)."""
        if self._pool is not None:
            if abort:
                for proc in list(getattr(self._pool, "_processes", {}).values()):
                    proc.terminate()
            self._pool.shutdown(wait=not abort, cancel_futures=True)
            self._pool = None
        if self._environ is not None:
            self._environ.restore()
            self._environ = None
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def _local(self) -> ProcessPoolExecutor:
        if self._pool is None:
            ctx = multiprocessing.get_context("spawn")
            self._environ = _WorkerEnviron()
            self._pool = ProcessPoolExecutor(
                max_workers=self.cfg.n_workers(),
                mp_context=ctx,
                initializer=_exit_with_parent,
                initargs=(os.getpid(),),
            )
        return self._pool

    def _dask(self) -> Any:
        if self._client is not None:
            return self._client
        import distributed

        d: Any = distributed  # partly typed: calls go through Any
        if self.cfg.scheduler is None:
            import dask

            environ: dict[str, str | None] = {
                **dask.config.get("distributed.nanny.pre-spawn-environ"),
                **WORKER_ENVIRON,
                **dict.fromkeys(WORKER_UNSET),  # None: the nanny does not set it
            }
            saved = dict(os.environ)  # the nannies live here and export their workers' variables
            try:
                with dask.config.set({"distributed.nanny.pre-spawn-environ": environ}):
                    self._cluster = self._local_cluster(d)
            finally:
                os.environ.clear()
                os.environ.update(saved)
            self._client = d.Client(self._cluster)
        else:
            try:
                self._client = d.Client(self.cfg.scheduler, timeout=30)
            except OSError as exc:
                raise InputError(
                    f"cannot reach the Dask scheduler {self.cfg.scheduler}: {exc}",
                    field="--scheduler",
                ) from exc
        return self._client

    def _local_cluster(self, d: Any) -> Any:
        return d.LocalCluster(
            n_workers=self.cfg.n_workers(),
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            # the scheduler's HTTP server always starts (health, metrics): loopback,
            # any free port (a fixed 8787 would clash with a neighbour's cluster)
            dashboard_address="127.0.0.1:0",
            worker_dashboard_address=None,
            silence_logs=logging.ERROR,
        )

    def run(self, spec: CampaignSpec, chunks: list[list[CaseJob]]) -> Iterator[Rows]:
        """Every chunk's rows, as the chunks finish (completion order)."""
        if not chunks:
            return
        if self.cfg.engine == "dask":
            yield from self._run_dask(spec, chunks)
        else:
            yield from self._run_local(spec, chunks)

    def _run_local(self, spec: CampaignSpec, chunks: list[list[CaseJob]]) -> Iterator[Rows]:
        pool = self._local()
        futures: dict[Future[Rows], list[CaseJob]] = {
            pool.submit(run_chunk, spec, chunk): chunk for chunk in chunks
        }
        try:
            for fut in as_completed(futures):
                exc = fut.exception()
                yield _error_rows(futures[fut], exc) if exc is not None else fut.result()
        finally:
            for fut in futures:
                fut.cancel()

    def _run_dask(self, spec: CampaignSpec, chunks: list[list[CaseJob]]) -> Iterator[Rows]:
        import distributed

        d: Any = distributed
        client = self._dask()
        futures = [client.submit(run_chunk, spec, chunk, pure=False) for chunk in chunks]
        by_key = {f.key: c for f, c in zip(futures, chunks, strict=True)}
        try:
            for fut in d.as_completed(futures):
                if fut.status == "error":
                    yield _error_rows(by_key[fut.key], fut.exception())
                else:
                    yield fut.result()
        finally:
            for fut in futures:
                fut.cancel()
