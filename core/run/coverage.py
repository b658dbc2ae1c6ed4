r"""Coverage of a synthetic run: was each person observed whenever the sensor could see them?

What the report shows, for every scripted person (``[human]`` and each ``[[humans]]``; the
controller's own rules for unobserved space are perception's):

- **in view**: at a capture, the scripted person is inside the sensor's reach and field of
  view when at least a third of their body axis (the vertical line through their position,
  from 10% to 90% of their height; for a scanner, where it crosses the scan plane) is inside
  the field of view *over their full width* (a margin of half the shoulder width on every
  side), inside the range limits and inside perception's crop box. A person who only grazes
  the edge of the image is not counted as in view;
- **seen**: the capture detected a person (a cluster, not an unobserved region) no farther
  than this person's true body separation plus Z_d (the sensor's stated tolerance), before Z_d
  (a closer phantom, or another person nearer the robot, counts: the controller was at least
  as cautious as if it had seen this one). The body is the person model's (issue 13): the
  trunk and head of the URDF human, whose limbs are covered by the intrusion distance C, not by
  detection; the whole cylinder;
- **unseen in view** [s]: the captures in view and not seen, times the sensor period; each
  such episode is a broken assumption (an occluded or missed person the controller did not
  know about);
- **first detection**: the first capture that saw the person, and the true separation then;
  first seen inside the braking start distance is a broken assumption: no controller that
  trusts its sensor can have braked in time for them (unless they were seen from the run's
  first capture, when the robot starts at rest).

The ideal sensor sees the person everywhere, always.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..braking.capability import stopping_times
from ..config.cell import points_in_polygon
from ..config.pipeline import ResolvedPipeline
from ..config.scenario import HumanSpec
from .verdict import Assumption

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Heights sampled on the body axis, as fractions of the person's height.
AXIS_FRACTIONS = np.linspace(0.1, 0.9, 9)
#: Share of the axis samples that must be fully in view for the person to count as in view.
IN_VIEW_SHARE = 1.0 / 3.0
#: Slack of the "seen" test [m] (floating-point round-off only).
SEEN_TOLERANCE_M = 1e-6


def braking_start_distance_m(resolved: ResolvedPipeline) -> float:
    """How far from the workspace circle braking from full speed must begin [m]:
    ``v_h (max_i t_stop,i(qd_max) + dt + t_acq)`` (Eq. 3-4; 0.5216 m for the paper's cell)."""
    lim = resolved.robot.arrays()
    ccfg = resolved.config.controller
    t_stop = float(stopping_times(lim.qd_max, lim).max())
    return ccfg.v_h_m_s * (t_stop + ccfg.dt_s + resolved.sensor.t_acq_s)


def _axis_points(spec: HumanSpec, t_s: FloatArray) -> FloatArray:
    """(T, K, 3) base-frame points on each person's body axis at the times ``t_s``."""
    ts = [w.t for w in spec.waypoints]
    x = np.interp(t_s, ts, [w.xy[0] for w in spec.waypoints])
    y = np.interp(t_s, ts, [w.xy[1] for w in spec.waypoints])
    z = AXIS_FRACTIONS * spec.height_m
    out = np.empty((t_s.size, z.size, 3))
    out[:, :, 0] = x[:, None]
    out[:, :, 1] = y[:, None]
    out[:, :, 2] = z[None, :]
    return out


def in_view(resolved: ResolvedPipeline, spec: HumanSpec, t_s: FloatArray) -> BoolArray:
    """(T,) whether the person is inside the sensor's reach and field of view at ``t_s``."""
    t_s = np.asarray(t_s, dtype=np.float64).reshape(-1)
    sensor = resolved.sensor
    if sensor.kind == "ideal" or sensor.extrinsic is None:
        return np.ones(t_s.size, dtype=bool)
    r = 0.5 * spec.shoulder_width_m
    p_base = _axis_points(spec, t_s)
    roi_lo = np.asarray(resolved.config.perception.roi_min_xyz_m)
    roi_hi = np.asarray(resolved.config.perception.roi_max_xyz_m)
    in_roi = np.all((p_base[..., :2] - r >= roi_lo[:2]) & (p_base[..., :2] + r <= roi_hi[:2]), -1)
    in_roi &= (p_base[..., 2] >= roi_lo[2]) & (p_base[..., 2] <= roi_hi[2])
    T = sensor.extrinsic.matrix()
    p = (p_base - T[:3, 3]) @ T[:3, :3]  # sensor frame
    dist = np.linalg.norm(p, axis=-1)
    if sensor.camera is not None:
        cam = sensor.camera
        half_h = math.radians(cam.fov_horizontal_deg) / 2.0
        half_v = math.radians(cam.fov_vertical_deg) / 2.0
        # Signed distances to the frustum's side planes (optical frame: z forward, x right).
        ch, sh = math.cos(half_h), math.sin(half_h)
        cv, sv = math.cos(half_v), math.sin(half_v)
        left = p[..., 0] * ch + p[..., 2] * sh
        right = -p[..., 0] * ch + p[..., 2] * sh
        top = p[..., 1] * cv + p[..., 2] * sv
        bottom = -p[..., 1] * cv + p[..., 2] * sv
        inside = (left >= r) & (right >= r) & (top >= 0.0) & (bottom >= 0.0)
        near = p[..., 2] - r  # the body's near side along the optical axis
        inside &= (near >= cam.range_min_m) & (dist - r >= cam.range_min_m)
        inside &= (p[..., 2] <= cam.range_max_m) & (dist <= cam.range_max_m)
    else:
        sc = sensor.scanner
        assert sc is not None
        ang = np.arctan2(p[..., 1], p[..., 0])
        margin = np.arcsin(np.clip(r / np.maximum(dist, r), 0.0, 1.0))
        inside = (np.abs(p[..., 2]) <= r) & (dist - r >= sc.range_min_m)
        inside &= dist <= sc.range_max_m
        inside &= (ang - margin >= math.radians(sc.angle_min_deg)) & (
            ang + margin <= math.radians(sc.angle_max_deg)
        )
        # A scan plane crosses the axis once: one crossing sample in view suffices.
        crossing = inside & in_roi
        return np.asarray(crossing.any(axis=1), dtype=bool)
    share = np.mean(inside & in_roi, axis=1)
    return np.asarray(share >= IN_VIEW_SHARE - 1e-12, dtype=bool)


@dataclass(frozen=True)
class Coverage:
    """Coverage statistics of one person over a run (module docstring); ``person`` counts
    from 1 (``[human]`` first, then each ``[[humans]]``)."""

    captures: int
    captures_in_view: int
    unseen_in_view_s: float
    episodes: list[tuple[float, float, float]]  # (start_s, end_s, min true separation [m])
    first_detection_s: float | None
    first_detection_separation_m: float | None
    first_in_view_s: float | None
    #: Seen at the run's first capture: there from the start, when the robot is at rest.
    seen_from_start: bool = False
    person: int = 1

    def as_dict(self) -> dict[str, Any]:
        def r(x: float | None) -> float | None:
            return None if x is None or not math.isfinite(x) else round(float(x), 6)

        return {
            "person": self.person,
            "captures": self.captures,
            "captures_in_view": self.captures_in_view,
            "unseen_in_view_s": round(self.unseen_in_view_s, 6),
            "unseen_episodes": [
                {"start_s": r(a), "end_s": r(b), "min_true_separation_m": r(d)}
                for a, b, d in self.episodes
            ],
            "first_in_view_s": r(self.first_in_view_s),
            "first_detection_s": r(self.first_detection_s),
            "first_detection_true_separation_m": r(self.first_detection_separation_m),
            "seen_from_start": self.seen_from_start,
        }


def coverage(
    captured_s: FloatArray,
    raw_separation_m: FloatArray,
    true_separation_m: FloatArray,
    visible: BoolArray,
    *,
    z_d_m: float,
    period_s: float,
    person: int = 1,
) -> Coverage:
    """Coverage of one person from every capture used: time, the nearest detected person's
    distance (before Z_d; inf: nobody detected) and this person's true body separation [m], and
    whether they were in view (:func:`in_view`)."""
    t = np.asarray(captured_s, dtype=np.float64)
    raw = np.asarray(raw_separation_m, dtype=np.float64)
    true = np.asarray(true_separation_m, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        seen = np.isfinite(true) & (raw <= true + z_d_m + SEEN_TOLERANCE_M)
    present = np.isfinite(true)
    missed = visible & present & ~seen
    episodes: list[tuple[float, float, float]] = []
    k = 0
    while k < t.size:
        if not missed[k]:
            k += 1
            continue
        j = k
        while j + 1 < t.size and missed[j + 1]:
            j += 1
        episodes.append((float(t[k]), float(t[j] + period_s), float(np.min(true[k : j + 1]))))
        k = j + 1
    first = np.flatnonzero(seen)
    first_in = np.flatnonzero(visible & present)
    return Coverage(
        captures=int(t.size),
        captures_in_view=int(np.count_nonzero(visible & present)),
        unseen_in_view_s=float(np.count_nonzero(missed) * period_s),
        episodes=episodes,
        first_detection_s=float(t[first[0]]) if first.size else None,
        first_detection_separation_m=float(true[first[0]]) if first.size else None,
        first_in_view_s=float(t[first_in[0]]) if first_in.size else None,
        seen_from_start=bool(first.size and first[0] == 0),
        person=person,
    )


def coverage_summary(people: list[Coverage]) -> dict[str, Any] | None:
    """``summary.coverage`` of a run: every person's statistics (``people``) and, at the top
    level, the run's worst case: captures; captures with anyone in view; unseen-in-view time
    and episodes summed over the people; the earliest first detection and the least true
    separation at a first detection (None when someone was never detected); seen from the
    start only if everyone was. With one person the top level is that person's."""
    if not people:
        return None
    rows = [c.as_dict() for c in people]
    if len(rows) == 1:
        return {**rows[0], "people": rows}
    firsts = [r["first_detection_true_separation_m"] for r in rows]
    times = [r["first_detection_s"] for r in rows if r["first_detection_s"] is not None]
    ins = [r["first_in_view_s"] for r in rows if r["first_in_view_s"] is not None]
    return {
        "captures": rows[0]["captures"],
        "captures_in_view": max(r["captures_in_view"] for r in rows),
        "unseen_in_view_s": round(sum(r["unseen_in_view_s"] for r in rows), 6),
        "unseen_episodes": [
            {"person": r["person"], **e} for r in rows for e in r["unseen_episodes"]
        ],
        "first_in_view_s": min(ins) if ins else None,
        "first_detection_s": min(times) if times else None,
        "first_detection_true_separation_m": (
            None if any(f is None for f in firsts) else min(firsts)
        ),
        "seen_from_start": all(r["seen_from_start"] for r in rows),
        "people": rows,
    }


def fence_assumptions(
    resolved: ResolvedPipeline, spec: HumanSpec, t_s: FloatArray, who: str = "the person"
) -> list[Assumption]:
    """A person inside a region the cell declares fenced (no person can come from there) is
    a broken assumption: one per fence entered, with when and how deep (the person's
    position inside the polygon, sampled at ``t_s``)."""
    fences = getattr(getattr(resolved, "cell", None), "fences", ()) or ()
    if not fences:
        return []
    t = np.asarray(t_s, dtype=np.float64)
    ts = [w.t for w in spec.waypoints]
    xy = np.column_stack(
        [
            np.interp(t, ts, [w.xy[0] for w in spec.waypoints]),
            np.interp(t, ts, [w.xy[1] for w in spec.waypoints]),
        ]
    )
    out = []
    for fence in fences:
        inside = points_in_polygon(xy, np.asarray(fence.polygon_xy_m, dtype=np.float64))
        if inside.any():
            idx = np.flatnonzero(inside)
            a, b = float(t[idx[0]]), float(t[idx[-1]])
            name = fence.name or "a fenced region"
            out.append(
                Assumption(
                    "fence",
                    f"{who} is inside {name!r}, which the cell declares fenced, from "
                    f"t = {a:.3f} to {b:.3f} s",
                    a,
                    b,
                    b - a,
                    0.0,
                    "s",
                )
            )
    return out


def coverage_assumptions(
    cov: Coverage, braking_start_m: float, who: str = "the person"
) -> list[Assumption]:
    """The broken assumptions :func:`coverage` found (module docstring); ``who`` names the
    person in the messages ("person 2" when a script has several)."""
    out: list[Assumption] = []
    for a, b, d in cov.episodes:
        out.append(
            Assumption(
                "coverage",
                f"coverage: {who} was inside the sensor's reach and field of view but "
                f"unseen from t = {a:.3f} to {b:.3f} s ({b - a:.3f} s, true separation down "
                f"to {d:.3f} m)",
                a,
                b,
                b - a,
                0.0,
                "s",
            )
        )
    d0 = cov.first_detection_separation_m
    if d0 is not None and d0 < braking_start_m - 1e-9 and not cov.seen_from_start:
        t0 = cov.first_detection_s
        out.append(
            Assumption(
                "coverage",
                f"coverage: {who} was first detected at t = {t0:.3f} s, {d0:.3f} m from "
                f"the workspace circle: inside the braking start distance "
                f"({braking_start_m:.3f} m) by {braking_start_m - d0:.3f} m",
                t0,
                t0,
                d0,
                braking_start_m,
                "m",
            )
        )
    return out
