"""Running campaigns: the same table on a local pool and on a real Dask LocalCluster (loopback),
resume gives the table of one uninterrupted run, a crashing case is a row, and a worst case
written back reproduces its summary through the `simulate` code path."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from functools import partial
from pathlib import Path

import dask
import distributed  # noqa: F401  (loads its configuration into dask.config)
import pyarrow.parquet as pq
import pytest

from svcctl.core.campaign.aggregate import write_case, write_report
from svcctl.core.campaign.cases import (
    campaign_job,
    case_pipeline,
    case_script,
    run_case,
    with_scenario,
)
from svcctl.core.campaign.engines import WORKER_ENVIRON, WORKER_UNSET, EngineConfig, Session
from svcctl.core.campaign.runner import run_campaign
from svcctl.core.campaign.spec import CampaignSpec
from svcctl.core.campaign.store import COLUMNS, ResultStore
from svcctl.core.config.pipeline import resolve_pipeline
from svcctl.core.config.scenario import ApproachScript
from svcctl.core.config.sensor_profile import load_sensor_profile
from svcctl.core.errors import InputError
from svcctl.core.report.writer import build_report
from svcctl.core.run.simulation import run_pipeline


def small_spec(**kw: object) -> CampaignSpec:
    """A few short cases with the ideal sensor: a person from 1.6-2.0 m, a 1-pass task."""
    doc: dict[str, object] = {
        "name": "small",
        "cases": 4,
        "seed": 5,
        "sensors": ["ideal"],
        "modes": ["adaptive", "zones"],
        "overrides": {"trajectory": {"repeat": 1}},
        "people": {
            "duration_s": 3.0,
            "start_distance_m": [1.6, 2.0],
            "closest_m": [0.6, 1.0],
            "delay_s": [0.0, 0.1],
            "dwell_s": [0.0, 0.3],
            "beyond_v_h_share": 0.25,
        },
        "faults": {"dropout": 0.3},
        "chunk_cases": 1,
    }
    doc.update(kw)
    return CampaignSpec.model_validate(doc)


def test_local_pool_and_dask_localcluster_give_the_same_table(tmp_path: Path) -> None:
    spec = small_spec()
    local, stats = run_campaign(spec, tmp_path / "local", EngineConfig("local", 2))
    dask, _ = run_campaign(spec, tmp_path / "dask", EngineConfig("dask", 2))
    assert local.num_rows == 4
    assert stats.cases_run == 4
    assert local.column_names == COLUMNS
    assert local.column("error").null_count == 4  # no case crashed
    assert local.column("case").to_pylist() == [0, 1, 2, 3]
    assert local.equals(dask)
    # the merged table is what the folder holds, and the parts are a dataset of the same rows
    assert pq.read_table(tmp_path / "dask" / "results.parquet").equals(dask)
    assert len(list((tmp_path / "local" / "results").glob("part-*.parquet"))) == 4


def test_resume_gives_the_table_of_one_run(tmp_path: Path) -> None:
    spec = small_spec(cases=3, sensors=["ideal"], modes=["adaptive"])
    full, _ = run_campaign(spec, tmp_path / "full", EngineConfig("local", 1))
    # an interrupted run: only the first part was written
    out = tmp_path / "cut"
    store = ResultStore(out)
    run_campaign(spec.model_copy(update={"cases": 1}), out, EngineConfig("local", 1))
    assert store.done_cases() == {0}
    with pytest.raises(InputError, match="already holds campaign results: pass --resume"):
        run_campaign(spec, out, EngineConfig("local", 1))
    resumed, stats = run_campaign(spec, out, EngineConfig("local", 1), resume=True)
    assert stats.cases_skipped == 1
    assert stats.cases_run == 2
    assert resumed.equals(full)
    other = spec.model_copy(update={"seed": 6})
    with pytest.raises(InputError, match="made by another spec"):
        run_campaign(other, out, EngineConfig("local", 1), resume=True)


def test_a_crashing_case_is_a_row_with_its_error(monkeypatch: pytest.MonkeyPatch) -> None:
    spec = small_spec()

    def broken(*args: object, **kw: object) -> None:
        raise RuntimeError("solver exploded")

    monkeypatch.setattr("svcctl.core.campaign.cases.simulate", broken)
    row = run_case(spec, campaign_job(spec, 0))
    assert row["case"] == 0
    assert row["path"] is not None
    assert row["error"].startswith("RuntimeError: solver exploded at test_campaign_run.py:")
    assert "verdict" not in row


def test_a_bad_override_is_an_input_error_before_any_case(tmp_path: Path) -> None:
    spec = small_spec(overrides={"trajectory": {"repeat": 1, "velocity_m_s": -1.0}})
    with pytest.raises(InputError) as exc:
        run_campaign(spec, tmp_path, EngineConfig("local", 1))
    assert "trajectory.velocity_m_s: Input should be greater than 0" in "\n".join(exc.value.lines())
    assert not (tmp_path / "results").exists()


def test_a_worst_case_reproduces_through_simulate(tmp_path: Path) -> None:
    spec = small_spec()
    row = run_case(spec, campaign_job(spec, 1))
    info = write_case(spec, row, tmp_path / "case")
    assert "svcctl simulate" in info["command"]
    assert "scenario.toml" in info["command"]
    resolved = resolve_pipeline(
        tmp_path / "case" / "pipeline.toml", {"report": {"plots": False, "timeseries": False}}
    )
    outcome = run_pipeline(resolved)
    s = build_report(resolved, outcome.run, outcome.nominal.task_time_s)["summary"]
    assert s["violations"] == row["violations"]
    assert s["task_time_s"] == row["task_time_s"]
    assert s["min_separation_m"] == row["min_separation_m"]
    assert s["max_stop_time_s"] == row["max_stop_time_s"]
    assert "; ".join(s["assumption_violations"]) == row["assumption_violations"]


def test_the_report_counts_verdicts_and_writes_plots(tmp_path: Path) -> None:
    spec = small_spec(cases=2, modes=["adaptive"])
    table, _ = run_campaign(spec, tmp_path, EngineConfig("local", 1))
    doc = write_report(table, spec, tmp_path)
    assert sum(doc["verdicts"].values()) + doc["errors"] == 2
    assert sum(doc["by_mode"]["adaptive"].values()) == 2
    for name in doc["plots"]:
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"
    assert len(doc["plots"]) == 3
    assert all((Path(w["folder"]) / "scenario.toml").is_file() for w in doc["worst_cases"])


def test_a_chunk_the_engine_lost_runs_again_on_resume(tmp_path: Path) -> None:
    store = ResultStore(tmp_path)
    store.append([{"case": 0, "error": "engine: BrokenProcessPool: a worker died"}])
    store.append([{"case": 1, "error": "RuntimeError: the case's own"}])
    assert store.done_cases() == {1}
    store.append([{"case": 0, "verdict": "compliant", "error": None}])
    t = store.read()
    assert t.column("case").to_pylist() == [0, 1]
    assert t.column("verdict").to_pylist() == ["compliant", None]


def test_chunks_hold_about_a_second_of_work_or_more() -> None:
    from svcctl.core.campaign.engines import chunk_size

    short = small_spec(chunk_cases=None)  # 3 s cases: ~0.2 s of work each
    assert chunk_size(short, 1000, 2) == 5
    assert chunk_size(short, 8, 2) == 5  # never below ~1 s per task
    long = small_spec(chunk_cases=None, people={"duration_s": 30.0})  # ~2 s per case
    assert chunk_size(long, 1000, 2) == 5
    assert chunk_size(long, 8, 2) == 1  # few cases: one per task keeps both workers busy
    assert chunk_size(small_spec(chunk_cases=7), 1000, 2) == 7


def test_a_campaign_of_two_people_per_case_runs_them_both() -> None:
    spec = small_spec(people={"count": 2, "duration_s": 2.0, "start_distance_m": [1.6, 2.0],
                              "closest_m": [0.6, 1.0], "beyond_v_h_share": 0.0})  # fmt: skip
    job = campaign_job(spec, 0)
    row = run_case(spec, job)
    assert row["error"] is None
    assert row["people"] == 2
    people = ApproachScript.model_validate_json(row["script_json"]).people
    assert len(people) == 2
    assert row["fastest_m_s"] >= row["speed_m_s"]
    assert row["verdict"] in ("compliant", "not_compliant", "assumptions_broken", "inconclusive")


def test_a_sensor_mount_stays_with_the_scenario_that_declares_it(tmp_path: Path) -> None:
    """A base pipeline whose scenario mounts the sensor elsewhere (``[sensor_mounts]``): its
    generated cases replace that scenario, so they run the profile's own pose, as the case's
    written pipeline.toml + scenario.toml reproduce them; a script that mounts it gets its
    mount."""
    pipeline = tmp_path / "tripod.toml"
    pipeline.write_text('name = "tripod"\nscenario = "fault-tripod-body-depth"\n')
    spec = small_spec(sensors=["kinect-v2"], modes=["adaptive"], pipeline=str(pipeline))
    job = campaign_job(spec, 0)
    base = case_pipeline(spec, job)
    profile = load_sensor_profile("kinect-v2")
    assert base.sensor_mount is not None
    assert base.sensor.extrinsic != profile.extrinsic
    resolved, script, _ = case_script(spec, job)
    assert not script.sensor_mounts
    assert resolved.sensor_mount is None
    assert resolved.sensor == profile
    mounting = script.model_copy(update={"sensor_mounts": base.scenario.sensor_mounts})
    again = with_scenario(resolved, mounting)
    assert again.sensor == base.sensor
    assert again.sensor_mount is not None
    assert script.name in again.sensor_mount


@pytest.mark.parametrize("engine", ["local", "dask"])
def test_workers_start_single_threaded_with_one_malloc_arena(engine: str) -> None:
    """Every worker process starts with WORKER_ENVIRON (one BLAS thread, one malloc arena) and
    without the Dask nanny's malloc trim threshold (as this process has it, normally unset), and
    the campaign's own process gets its environment back when the engine closes."""
    assert "MALLOC_TRIM_THRESHOLD_" in dask.config.get("distributed.nanny.pre-spawn-environ")
    keys = [*WORKER_ENVIRON, *WORKER_UNSET]
    before = {k: os.environ.get(k) for k in keys}
    with Session(EngineConfig(engine, 2)) as session:  # type: ignore[arg-type]
        if engine == "local":
            pool = session._local()
            seen = [{k: pool.submit(os.getenv, k).result() for k in keys}]
        else:
            client = session._dask()
            per_key = {k: client.run(partial(os.getenv, k)) for k in keys}
            workers = list(per_key["MALLOC_ARENA_MAX"])
            assert len(workers) == 2
            seen = [{k: per_key[k][w] for k in keys} for w in workers]
    expected = {**WORKER_ENVIRON, **{k: before[k] for k in WORKER_UNSET}}
    assert all(s == expected for s in seen)
    assert {k: os.environ.get(k) for k in keys} == before


def test_local_workers_exit_when_the_campaign_process_is_killed(tmp_path: Path) -> None:
    """SIGKILL of the campaign process: its busy pool workers exit within seconds instead of
    finishing their chunk for nobody (before: they ran on at 100 % CPU)."""
    script = tmp_path / "parent.py"
    script.write_text(
        "import os, sys, time\n"
        "from svcctl.core.campaign.engines import EngineConfig, Session\n"
        "if __name__ == '__main__':\n"
        "    pool = Session(EngineConfig('local', 1))._local()\n"
        "    print(pool.submit(os.getpid).result(), flush=True)\n"
        "    pool.submit(time.sleep, 120)\n"
        "    time.sleep(120)\n"
    )
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    assert parent.stdout is not None
    worker = int(parent.stdout.readline())
    time.sleep(1.0)  # the worker is inside time.sleep(120)
    parent.kill()
    parent.wait()
    deadline = time.monotonic() + 30.0
    while _alive(worker) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _alive(worker)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
