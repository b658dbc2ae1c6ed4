"""The one-word verdict of a run, and the assumptions it rests on.

A verdict is a plain function of a report's ``summary`` (:func:`verdict_of`), so a campaign,
``compare`` and ``replay --audit`` judge every run by the same rules (DESIGN.md: safety
semantics). In order of precedence:

- ``assumptions_broken``: an assumption of the safety argument did not hold (a person faster
  than v_h, latency above t_acq, a person unseen inside the sensor's reach and field of view,
  first seen inside the braking start distance, measurements closing in faster than v_h
  allows, ...). The run proves nothing, whatever its violations; each broken assumption is
  listed in ``summary.assumptions`` with when and by how much;
- ``not_compliant``: at least one monitor violation while every assumption held;
- ``inconclusive``: nothing was tested: the run was interrupted, nobody came within the
  braking start distance (or, in a replay, no person was ever detected), or the robot never
  moved;
- ``compliant``: none of the above: no violation, every assumption held, the person was
  observed whenever they were inside the sensor's reach, the run is complete and braking was
  tested.

Exit codes (:func:`exit_code`): 0 only for ``compliant``, 1 for the three others.

Hook for other checks (e.g. a recording slower than its sensor profile's rate): build an
:class:`Assumption` and :func:`add_assumption` it to the summary; the verdict is recomputed.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping, MutableMapping
from dataclasses import dataclass
from typing import Any, Literal

Verdict = Literal["compliant", "not_compliant", "assumptions_broken", "inconclusive"]

#: Every verdict, most severe first (the order :func:`combine_verdicts` uses).
VERDICTS: tuple[Verdict, ...] = (
    "assumptions_broken",
    "not_compliant",
    "inconclusive",
    "compliant",
)

#: How each verdict reads in a terminal or summary.md headline.
HEADLINES: dict[str, str] = {
    "compliant": "COMPLIANT",
    "not_compliant": "NOT COMPLIANT",
    "assumptions_broken": "ASSUMPTIONS BROKEN",
    "inconclusive": "INCONCLUSIVE",
}


@dataclass(frozen=True)
class Assumption:
    """One broken assumption: which (``kind``), when, and by how much.

    ``value`` is what was observed and ``limit`` what the safety argument assumes, both in
    ``unit``; ``start_s`` / ``end_s`` bound when it did not hold (run time [s]).
    """

    kind: str
    message: str
    start_s: float | None = None
    end_s: float | None = None
    value: float | None = None
    limit: float | None = None
    unit: str = ""

    def as_dict(self) -> dict[str, Any]:
        def r(x: float | None, nd: int = 6) -> float | None:
            return None if x is None or not math.isfinite(x) else round(float(x), nd)

        excess = (
            self.value - self.limit if self.value is not None and self.limit is not None else None
        )
        return {
            "kind": self.kind,
            "message": self.message,
            "start_s": r(self.start_s),
            "end_s": r(self.end_s),
            "value": r(self.value),
            "limit": r(self.limit),
            "excess": r(excess),
            "unit": self.unit,
        }


def _num(x: Any) -> float | None:
    if isinstance(x, bool) or not isinstance(x, int | float):
        return None
    return float(x)


def verdict_reasons(summary: Mapping[str, Any]) -> tuple[Verdict, list[str]]:
    """The verdict of a report summary and the reasons for it (short sentences)."""
    assumptions = list(summary.get("assumptions") or [])
    if not assumptions:  # a summary from before structured assumptions: the strings
        assumptions = [{"message": m} for m in summary.get("assumption_violations") or []]
    if assumptions:
        return "assumptions_broken", [str(a.get("message", a)) for a in assumptions]
    violations = _num(summary.get("violations")) or 0.0
    if violations > 0:
        first = _num(summary.get("first_violation_s"))
        when = f", the first at t = {first:.3f} s" if first is not None else ""
        return "not_compliant", [f"{int(violations)} violation period(s){when}"]
    reasons: list[str] = []
    if summary.get("complete") is False:
        reasons.append("the run was interrupted")
    task = summary.get("task_usefulness") or {}
    if task.get("moved") is False:
        reasons.append("the robot never moved: braking was not tested")
    closest = _num(summary.get("closest_approach_m"))
    start = _num(summary.get("braking_start_distance_m"))
    if closest is None:
        if summary.get("replay_detections") == 0:
            reasons.append("no person was ever detected in the recording")
        else:
            reasons.append("nobody came near the robot")
    elif start is not None and closest > start:
        reasons.append(
            f"nobody came within the braking start distance ({start:.3f} m; the closest "
            f"approach was {closest:.3f} m): braking was not tested"
        )
    elif start is None:
        reasons.append("no braking start distance to judge the run against")
    if reasons:
        return "inconclusive", reasons
    return "compliant", []


def verdict_of(summary: Mapping[str, Any]) -> Verdict:
    """The verdict of a report summary (module docstring: the rules)."""
    return verdict_reasons(summary)[0]


def combine_verdicts(verdicts: Iterable[str]) -> Verdict:
    """Several runs' verdicts as one: the most severe (``compliant`` only if all are)."""
    seen = set(verdicts)
    for v in VERDICTS:
        if v in seen:
            return v
    return "inconclusive"


def exit_code(verdict: str) -> int:
    """0 for ``compliant``, 1 for every other verdict."""
    return 0 if verdict == "compliant" else 1


def apply_verdict(summary: MutableMapping[str, Any]) -> Verdict:
    """Set ``verdict``, ``verdict_reasons`` and ``compliant`` (= verdict is compliant)."""
    v, reasons = verdict_reasons(summary)
    summary["verdict"] = v
    summary["verdict_reasons"] = reasons
    summary["compliant"] = v == "compliant"
    return v


def add_assumption(summary: MutableMapping[str, Any], a: Assumption) -> Verdict:
    """Add one broken assumption to a report summary and recompute its verdict."""
    summary.setdefault("assumptions", []).append(a.as_dict())
    summary.setdefault("assumption_violations", []).append(a.message)
    return apply_verdict(summary)


#: ``verdict: compliant with kinect-v2 and ideal, not_compliant with laser-scanner; ...``
_EXPECT = re.compile(r"^verdict:\s*([^;]*)")
_CLAUSE = re.compile(r"^\s*(\w+)\s+with\s+(.+?)\s*$")


def expected_verdicts(expect: str) -> dict[str, str]:
    """``{sensor: verdict}`` an approach script's ``expect`` states in its first clause,
    ``verdict: VERDICT with SENSOR[ and SENSOR...][, VERDICT with ...]; free text``.

    Raises:
        ValueError: ``expect`` does not start with such a clause, or names an unknown verdict.
    """
    m = _EXPECT.match(expect.strip())
    if m is None:
        raise ValueError("expect does not start with 'verdict: VERDICT with SENSOR'")
    out: dict[str, str] = {}
    for clause in m.group(1).split(","):
        c = _CLAUSE.match(clause)
        if c is None or c.group(1) not in VERDICTS:
            raise ValueError(f"cannot read the verdict clause {clause.strip()!r}")
        for sensor in c.group(2).split(" and "):
            out[sensor.strip()] = c.group(1)
    return out


def headline(summary: Mapping[str, Any]) -> str:
    """``Verdict: COMPLIANT`` (or ``... — reason; reason``): the first line of every output."""
    v = str(summary.get("verdict") or verdict_of(summary))
    reasons = summary.get("verdict_reasons")
    if reasons is None:
        reasons = verdict_reasons(summary)[1]
    text = f"Verdict: {HEADLINES.get(v, v.upper())}"
    return text + (f" — {'; '.join(reasons)}" if reasons else "")
