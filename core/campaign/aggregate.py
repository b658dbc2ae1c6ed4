"""The campaign report: verdict counts, worst margins, task time and efficiency, plots, and the
worst cases written back as approach scripts that ``svcctl simulate`` reproduces exactly.

Efficiency is ``nominal_task_time_s / task_time_s`` (1: the person cost nothing); a case whose
task did not finish within the run has none and is counted as unfinished. The parameter that
matters most is the generator parameter with the largest absolute Spearman rank correlation
with ``min_margin_moving_s`` among the cases whose assumptions held.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from ..config.pipeline import resolve_pipeline
from ..config.scenario import ApproachScript
from ..files.atomic import atomic_write_text
from ..files.serialize import to_jsonable
from ..run.monitor import TIME_TOLERANCE_S
from . import toml_out
from .cases import VERDICTS, case_overrides
from .spec import CampaignSpec

REPORT_FILE = "campaign-report.json"
SUMMARY_FILE = "campaign-summary.md"
WORST_DIR = "worst"
PLOTS = ("margin-histogram.png", "efficiency-per-mode.png", "margin-vs-parameter.png")
#: The generator's numeric parameters, candidates for "the parameter that matters most".
PARAMETERS: tuple[str, ...] = (
    "speed_m_s", "closest_m", "direction_deg", "start_distance_m", "dwell_s", "delay_s",
    "shape_a", "shape_b",
)  # fmt: skip


def _rows(table: pa.Table) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = table.to_pylist()
    return rows


def _counts(rows: list[dict[str, Any]], key: str) -> dict[str, dict[str, int]]:
    out: dict[str, dict[str, int]] = {}
    for r in rows:
        bucket = out.setdefault(str(r[key]), dict.fromkeys((*VERDICTS, "error"), 0))
        bucket[r["verdict"] if r.get("error") is None else "error"] += 1
    return out


def _dist(values: list[float]) -> dict[str, Any]:
    if not values:
        return {"n": 0}
    a = np.asarray(values, dtype=np.float64)
    q = np.quantile(a, [0.0, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0])
    keys = ("min", "p5", "p25", "median", "p75", "p95", "max")
    return {
        "n": int(a.size),
        "mean": float(a.mean()),
        **{k: float(v) for k, v in zip(keys, q, strict=True)},
    }


def margin_key(r: dict[str, Any]) -> tuple[float, float]:
    """Worst first: (the margin when it is a violation, below the monitor's round-off, else 0;
    the margin while the robot moves) [s]."""
    m = r.get("min_margin_s")
    mm = r.get("min_margin_moving_s")
    first = math.inf if m is None else (m if m < -TIME_TOLERANCE_S else 0.0)
    return (first, math.inf if mm is None else mm)


def most_important_parameter(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The generator parameter whose rank correlation with the moving margin is largest."""
    from scipy.stats import spearmanr

    ok = [
        r
        for r in rows
        if r.get("error") is None
        and r["assumptions_held"]
        and r.get("min_margin_moving_s") is not None
    ]
    rho: dict[str, float] = {}
    if len(ok) >= 3:
        m = np.array([r["min_margin_moving_s"] for r in ok])
        for p in PARAMETERS:
            x = np.array([r[p] for r in ok], dtype=np.float64)
            if np.ptp(x) > 0 and np.ptp(m) > 0:
                rho[p] = float(spearmanr(x, m).statistic)
    best = max(rho, key=lambda p: abs(rho[p])) if rho else None
    return {"parameter": best, "spearman": rho, "cases": len(ok)}


def summarize(table: pa.Table, spec: CampaignSpec, worst_n: int = 10) -> dict[str, Any]:
    """The aggregate document (``campaign-report.json``)."""
    rows = _rows(table)
    good = [r for r in rows if r.get("error") is None]
    errors = [r for r in rows if r.get("error") is not None]
    verdicts = {v: sum(1 for r in good if r["verdict"] == v) for v in VERDICTS}
    held = [r for r in good if r["assumptions_held"]]
    adaptive_held_violating = [
        r["case"] for r in held if r["mode"] == "adaptive" and r["violations"] > 0
    ]
    worst = sorted(good, key=margin_key)[:worst_n]
    worst_held = sorted(held, key=margin_key)[:worst_n]
    by_mode: dict[str, Any] = {}
    for mode in spec.modes:
        rs = [r for r in good if r["mode"] == mode]
        by_mode[mode] = {
            "cases": len(rs),
            "unfinished": sum(1 for r in rs if r["task_time_s"] is None),
            "task_time_s": _dist([r["task_time_s"] for r in rs if r["task_time_s"] is not None]),
            "efficiency": _dist([r["efficiency"] for r in rs if r["efficiency"] is not None]),
        }

    def brief(r: dict[str, Any]) -> dict[str, Any]:
        keys = ("case", "robot", "sensor", "mode", "path", "speed_m_s", "closest_m", "verdict",
                "violations", "min_margin_s", "min_margin_moving_s", "min_margin_at_s",
                "assumption_violations")  # fmt: skip
        return {k: r.get(k) for k in keys}

    doc: dict[str, Any] = {
        "campaign": spec.name,
        "fingerprint": spec.fingerprint(),
        "cases": len(rows),
        "errors": len(errors),
        "error_cases": [{"case": r["case"], "error": r["error"]} for r in errors[:20]],
        "verdicts": verdicts,
        "by_robot": _counts(rows, "robot"),
        "by_sensor": _counts(rows, "sensor"),
        "by_mode": _counts(rows, "mode"),
        "assumptions_held": len(held),
        "adaptive_violations_with_assumptions_held": {
            "cases": len(adaptive_held_violating),
            "case_ids": adaptive_held_violating[:50],
        },
        "worst_margin_s": worst[0]["min_margin_s"] if worst else None,
        "worst_margin_assumptions_held_s": worst_held[0]["min_margin_s"] if worst_held else None,
        "worst_moving_margin_assumptions_held_s": (
            min(
                (r["min_margin_moving_s"] for r in held if r["min_margin_moving_s"] is not None),
                default=None,
            )
        ),
        "worst": [brief(r) for r in worst],
        "worst_assumptions_held": [brief(r) for r in worst_held],
        "task": by_mode,
        "most_important_parameter": most_important_parameter(rows),
    }
    out: dict[str, Any] = to_jsonable(doc)
    return out


def write_plots(
    table: pa.Table, spec: CampaignSpec, out_dir: Path, parameter: str | None
) -> list[Path]:
    """Margin histogram, efficiency per mode, margin against the most important parameter."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..files.atomic import atomic_writer

    rows = [r for r in _rows(table) if r.get("error") is None]
    written: list[Path] = []

    def save(fig: Any, name: str) -> None:
        path = out_dir / name
        with atomic_writer(path) as fh:
            fig.savefig(fh, format="png", dpi=110)
        plt.close(fig)
        written.append(path)

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, key, label in (
        (axes[0], "min_margin_s", "min margin min(t_col - D) [s]"),
        (axes[1], "min_margin_moving_s", "min margin while the robot moves [s]"),
    ):
        for held, colour in ((True, "tab:blue"), (False, "tab:red")):
            v = [r[key] for r in rows if r[key] is not None and r["assumptions_held"] == held]
            if v:
                ax.hist(v, bins=40, alpha=0.6, color=colour,
                        label="assumptions held" if held else "assumptions broken")  # fmt: skip
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_xlabel(label)
        ax.set_ylabel("cases")
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(f"{spec.name}: safety margin over {len(rows)} cases")
    fig.tight_layout()
    save(fig, PLOTS[0])

    fig, ax = plt.subplots(figsize=(6, 4))
    data = [
        [r["efficiency"] for r in rows if r["mode"] == m and r["efficiency"] is not None]
        for m in spec.modes
    ]
    ax.boxplot([d if d else [math.nan] for d in data], tick_labels=list(spec.modes))
    ax.set_ylabel("efficiency (nominal task time / task time)")
    ax.set_title(f"{spec.name}: efficiency per mode (finished tasks)")
    fig.tight_layout()
    save(fig, PLOTS[1])

    fig, ax = plt.subplots(figsize=(6, 4))
    p = parameter or "speed_m_s"
    for mode in spec.modes:
        pts = [(r[p], r["min_margin_moving_s"]) for r in rows
               if r["mode"] == mode and r["min_margin_moving_s"] is not None]  # fmt: skip
        if pts:
            x, y = zip(*pts, strict=True)
            ax.scatter(x, y, s=8, alpha=0.6, label=mode)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel(p)
    ax.set_ylabel("min margin while the robot moves [s]")
    ax.set_title(f"{spec.name}: margin against {p}")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    save(fig, PLOTS[2])
    return written


def case_pipeline_document(
    spec: CampaignSpec, job_like: dict[str, Any], name: str
) -> dict[str, Any]:
    """The full pipeline of a case (base + overrides + robot, sensor, mode), scenario
    ``scenario.toml`` beside it, as a TOML-ready dict."""
    over = case_overrides(spec, job_like["robot"], job_like["sensor"], job_like["mode"])
    resolved = resolve_pipeline(spec.pipeline, over)
    doc = resolved.config.model_dump(mode="json", exclude={"report"})
    doc["name"] = name
    doc["scenario"] = "scenario.toml"
    return doc


def write_case(spec: CampaignSpec, row: dict[str, Any], folder: Path) -> dict[str, str]:
    """``folder/scenario.toml`` and ``folder/pipeline.toml`` of a finished case; the command
    that reproduces it."""
    script = ApproachScript.model_validate_json(row["script_json"])
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_text(folder / "scenario.toml", toml_out.dumps(script.model_dump(mode="json")))
    doc = case_pipeline_document(spec, row, f"{spec.name}-case-{row['case']}")
    atomic_write_text(folder / "pipeline.toml", toml_out.dumps(doc))
    cmd = f"svcctl simulate {folder / 'pipeline.toml'} --scenario {folder / 'scenario.toml'}"
    return {"folder": str(folder), "command": cmd}


def write_worst(
    table: pa.Table, spec: CampaignSpec, out_dir: Path, n: int = 5
) -> list[dict[str, Any]]:
    """The ``n`` worst cases with their assumptions held, and the ``n`` worst of all, written
    to ``out_dir/worst/case-<i>/``."""
    rows = [r for r in _rows(table) if r.get("error") is None]
    held = sorted((r for r in rows if r["assumptions_held"]), key=margin_key)[:n]
    anyway = sorted(rows, key=margin_key)[:n]
    out: list[dict[str, Any]] = []
    seen: set[int] = set()
    for group, chosen in (("assumptions_held", held), ("any", anyway)):
        for r in chosen:
            if r["case"] in seen:
                continue
            seen.add(r["case"])
            info = write_case(spec, r, out_dir / WORST_DIR / f"case-{r['case']}")
            out.append({"case": r["case"], "group": group, "min_margin_s": r["min_margin_s"],
                        "min_margin_moving_s": r["min_margin_moving_s"], "verdict": r["verdict"],
                        **info})  # fmt: skip
    return out


def summary_markdown(doc: dict[str, Any]) -> str:
    def f(x: Any) -> str:
        return "n/a" if x is None else (f"{x:.4g}" if isinstance(x, float) else str(x))

    lines = [f"# Campaign {doc['campaign']}", ""]
    lines.append(
        f"{doc['cases']} cases, {doc['errors']} errors, {doc['assumptions_held']} with every assumption held."
    )
    lines.append("")
    lines.append("| | " + " | ".join((*VERDICTS, "error")) + " |")
    lines.append("|---" * (len(VERDICTS) + 2) + "|")
    for group in ("by_robot", "by_sensor", "by_mode"):
        for k, c in doc[group].items():
            lines.append(
                f"| {group[3:]} {k} | " + " | ".join(str(c[v]) for v in (*VERDICTS, "error")) + " |"
            )
    lines += ["", f"Adaptive mode, assumptions held, cases with violations: "
              f"{doc['adaptive_violations_with_assumptions_held']['cases']}", ""]  # fmt: skip
    lines.append(f"Worst margin: {f(doc['worst_margin_s'])} s (assumptions held: "
                 f"{f(doc['worst_margin_assumptions_held_s'])} s; while moving: "
                 f"{f(doc['worst_moving_margin_assumptions_held_s'])} s)")  # fmt: skip
    lines += [
        "",
        "| mode | finished | unfinished | task time median [s] | efficiency p5 / median |",
        "|---|---|---|---|---|",
    ]
    for m, t in doc["task"].items():
        e = t["efficiency"]
        lines.append(f"| {m} | {t['task_time_s'].get('n', 0)} | {t['unfinished']} | "
                     f"{f(t['task_time_s'].get('median'))} | {f(e.get('p5'))} / {f(e.get('median'))} |")  # fmt: skip
    mip = doc["most_important_parameter"]
    lines += ["", f"Parameter that matters most for the margin: {mip['parameter']} "
              f"(Spearman {f(mip['spearman'].get(mip['parameter'] or '', None))})", ""]  # fmt: skip
    if doc.get("worst_cases"):
        lines += ["Worst cases, reproduced by:", ""]
        lines += [
            f"- case {w['case']} ({w['group']}, margin {f(w['min_margin_s'])} s): `{w['command']}`"
            for w in doc["worst_cases"]
        ]
    return "\n".join(lines) + "\n"


def write_report(
    table: pa.Table, spec: CampaignSpec, out_dir: Path, *, plots: bool = True
) -> dict[str, Any]:
    """Everything of the report into ``out_dir``; returns the document."""
    doc = summarize(table, spec)
    doc["worst_cases"] = write_worst(table, spec, out_dir)
    doc["plots"] = (
        [
            p.name
            for p in write_plots(table, spec, out_dir, doc["most_important_parameter"]["parameter"])
        ]
        if plots and table.num_rows
        else []
    )
    doc["table"] = "results.parquet"
    atomic_write_text(
        out_dir / REPORT_FILE, json.dumps(to_jsonable(doc), indent=2, allow_nan=False) + "\n"
    )
    atomic_write_text(out_dir / SUMMARY_FILE, summary_markdown(doc))
    return doc
