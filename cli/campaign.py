"""`svcctl campaign SPEC`: thousands of randomized (or searched) approaches, one table row each."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from .app import app
from .options import NoPlots
from .output import console, print_json, progress_bar


def verdict_table(doc: dict[str, Any]) -> Table:
    from ..core.campaign.cases import VERDICTS

    t = Table(title=f"campaign {doc['campaign']}: {doc['cases']} cases")
    t.add_column("")
    for v in (*VERDICTS, "error"):
        t.add_column(v, justify="right")
    for group in ("by_robot", "by_sensor", "by_mode"):
        for k, c in doc[group].items():
            t.add_row(f"{group[3:]} {k}", *(str(c[v]) for v in (*VERDICTS, "error")))
    return t


@app.command()
def campaign(
    spec: Annotated[str, typer.Argument(help="campaign spec TOML, or a bundled name")],
    engine: Annotated[str, typer.Option(help="local (process pool) or dask")] = "local",
    scheduler: Annotated[
        str | None, typer.Option(help="dask: address of an existing scheduler")
    ] = None,
    workers: Annotated[
        int | None, typer.Option(help="worker processes (default: every core)")
    ] = None,
    out: Annotated[Path, typer.Option(help="output folder")] = Path("svcctl-campaign"),
    resume: Annotated[bool, typer.Option("--resume", help="skip the cases already done")] = False,
    search: Annotated[
        bool, typer.Option("--search", help="falsification: cross-entropy search for the worst")
    ] = False,
    cases: Annotated[int | None, typer.Option(help="override the spec's number of cases")] = None,
    budget: Annotated[int | None, typer.Option(help="--search: override the case budget")] = None,
    json_out: Annotated[bool, typer.Option("--json", help="print the report on stdout")] = False,
    no_plots: NoPlots = False,
) -> None:
    """Run a campaign of generated approaches on a process pool or a Dask cluster."""
    from ..core.campaign.aggregate import write_report
    from ..core.campaign.engines import EngineConfig, check_engine
    from ..core.campaign.runner import run_campaign
    from ..core.campaign.search import run_search
    from ..core.campaign.spec import load_campaign_spec
    from ..core.errors import InputError

    loaded, _ = load_campaign_spec(spec)
    if cases is not None:
        if cases < 1:
            raise InputError(f"--cases must be >= 1, found {cases}", field="--cases")
        loaded = loaded.model_copy(update={"cases": cases})
    if budget is not None:
        if budget < 2:
            raise InputError(f"--budget must be >= 2, found {budget}", field="--budget")
        loaded = loaded.model_copy(
            update={"search": loaded.search.model_copy(update={"budget": budget})}
        )
    if engine not in ("local", "dask"):
        raise InputError(f"unknown engine {engine!r} (known: local, dask)", field="--engine")
    cfg = EngineConfig(engine, workers, scheduler)  # type: ignore[arg-type]
    check_engine(cfg)

    with progress_bar("campaign") as bar:
        task = bar.add_task(loaded.name, total=1.0)

        def progress(done: int, total: int) -> None:
            bar.update(task, completed=done / max(total, 1), description=f"{done}/{total} cases")

        if search:
            doc = run_search(loaded, out, cfg, resume=resume, progress=progress)
        else:
            table, stats = run_campaign(loaded, out, cfg, resume=resume, progress=progress)
            doc = write_report(table, loaded, out, plots=not no_plots)
            doc["run"] = stats.as_dict()
    if search:
        console.print(
            f"search: worst margin {doc['worst_margin_s']} s (moving: "
            f"{doc['worst_moving_margin_s']} s) at case {doc['worst_case']['case']}; "
            f"saved: {doc['worst_case']['folder']}"
        )
    else:
        console.print(verdict_table(doc))
        run = doc["run"]
        console.print(
            f"{run['cases_run']} cases run ({run['cases_skipped']} already done) in "
            f"{run['wall_s']:.1f} s, {run['cases_per_s']:.2f} cases/s, {run['engine']} x "
            f"{run['workers']}; table: {out / 'results.parquet'}"
        )
    if json_out:
        print_json(doc)
    held_bad = doc.get("adaptive_violations_with_assumptions_held", {}).get("cases", 0)
    not_ok = doc.get("verdicts", {}).get("not_compliant", 0)
    if doc.get("errors", 0) or held_bad or not_ok:
        raise typer.Exit(1)
