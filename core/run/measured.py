"""A run judged on what a recording measured (replay, audit): there is no ground truth.

:class:`ReplayedCapture` is one recorded cloud as it was used; :func:`judge_measured` turns
their sequence into the summary's closest approach, coverage and the assumptions a recording
can show broken (a person first seen inside the braking start distance, measurements closing
in faster than v_h allows). :func:`svcctl.core.report.writer.build_report` applies it to a
replay's report, :func:`svcctl.core.commands.audit.audit_report` to an audit's.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from ..config.pipeline import ResolvedPipeline
from .coverage import braking_start_distance_m
from .verdict import Assumption, add_assumption, apply_verdict


@dataclass(frozen=True)
class ReplayedCapture:
    """One cloud as the replay used it: run-time capture [s], separation [m], points."""

    captured_s: float
    separation_m: float
    frame_id: str
    n_points: int
    people: int
    #: the separation is a detected person's, not the unobserved floor's (see
    #: :attr:`svcctl.core.perception.pipeline.PerceptionResult.from_person`)
    from_person: bool = True


def judge_measured(
    summary: dict[str, Any], captures: Sequence[ReplayedCapture], resolved: ResolvedPipeline
) -> None:
    """Replay/audit summary: what the recording tested and which assumptions it broke.

    Without ground truth the run is judged against the measured separation: the closest
    approach is the smallest measured separation (None when no person was ever detected:
    ``inconclusive``); a person first detected inside the braking start distance, or two
    measurements closing in faster than v_h allows (beyond Z_d), break an assumption.
    The verdict is recomputed (:func:`svcctl.core.run.verdict.apply_verdict`).
    """
    v_h = resolved.config.controller.v_h_m_s
    z_d = resolved.sensor.position_uncertainty_m
    start_m = braking_start_distance_m(resolved)
    seen = [c for c in captures if c.people > 0 and math.isfinite(c.separation_m)]
    summary["replay_detections"] = len(seen)
    summary["closest_approach_m"] = min(c.separation_m for c in seen) if seen else None
    summary["braking_start_distance_m"] = start_m
    summary["coverage"] = {
        "frames": len(captures),
        "frames_with_a_person": len(seen),
        "first_detection_s": round(seen[0].captured_s, 6) if seen else None,
        "first_detection_measured_separation_m": seen[0].separation_m if seen else None,
    }
    summary["assumptions"] = list(summary.get("assumptions") or [])
    apply_verdict(summary)
    if seen and seen[0] is not captures[0] and seen[0].separation_m < start_m - 1e-9:
        f = seen[0]
        add_assumption(
            summary,
            Assumption(
                "coverage",
                f"coverage: the first person detected (t = {f.captured_s:.3f} s) was measured "
                f"{f.separation_m:.3f} m from the workspace circle, inside the braking start "
                f"distance ({start_m:.3f} m)",
                f.captured_s, f.captured_s, f.separation_m, start_m, "m",
            ),
        )  # fmt: skip
    worst: tuple[float, float, float] | None = None  # (excess [m], t0, t1)
    for a, b in itertools.pairwise(captures):
        if not (math.isfinite(a.separation_m) and math.isfinite(b.separation_m)):
            continue
        if not b.from_person:  # the unobserved floor grew (a shadow): no one was seen closing in
            continue
        dt = b.captured_s - a.captured_s
        excess = (a.separation_m - b.separation_m) - (v_h * dt + z_d)
        if dt > 0 and excess > 1e-9 and (worst is None or excess > worst[0]):
            worst = (excess, a.captured_s, b.captured_s)
    if worst is not None:
        excess, t0, t1 = worst
        add_assumption(
            summary,
            Assumption(
                "measured_closing_speed",
                f"measurements close in faster than v_h = {v_h:.2f} m/s allows (beyond Z_d = "
                f"{z_d:.2f} m) by up to {excess:.3f} m, between t = {t0:.3f} and {t1:.3f} s",
                t0, t1, excess, 0.0, "m",
            ),
        )  # fmt: skip
