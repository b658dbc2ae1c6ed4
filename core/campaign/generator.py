"""The person generator: a point of the unit cube -> one approach script.

Every case draws a vector ``u`` in [0, 1)^(D n) (D = :data:`DIM` coordinates, :data:`DIMENSIONS`,
per person; n = ``people.count``) from its own seeded stream
(``numpy.random.default_rng([seed, person_index])``), and :func:`person_params` maps each
person's D coordinates onto the spec's ranges (person 1 is the script's ``[human]``, the others
its ``[[humans]]``; the case's faults come from person 1's coordinates). The random campaign samples ``u`` uniformly; the falsification search
(:mod:`svcctl.core.campaign.search`) moves a distribution over the same cube. So a case is a
pure function of the spec and its index, and the search explores exactly the space the
campaign samples.

Paths (robot base frame, bearing ``theta`` from +x, the person starts ``r0`` from the origin and
comes as close as ``r_c`` to it, body centre):

- ``straight``: radially in to ``r_c``, dwell, radially out;
- ``diagonal``: in along a chord to ``r_c`` at ``theta + s delta`` (delta 15-60 deg), dwell, out
  on the far side at ``theta + 2 s delta``;
- ``zigzag``: toward ``r_c`` in 2-6 legs, alternating ``+-w`` (0.2-0.8 m) across the line, dwell,
  straight out;
- ``circle_then_dive``: in to a radius between ``r_c`` and ``r0``, around it by 45-270 deg
  (10 deg polygon), dive radially to ``r_c``, dwell, out;
- ``stop_and_go``: radially in with 1-3 stops of 0.3-2.0 s on the way, dwell, out.

The person walks every segment at one speed: in ``[speed_min, v_h]``, or, for the share
``beyond_v_h_share`` of cases, in ``(v_h, beyond_v_h_max]`` (the verdict must flag those).

**Fences.** People walk only where the pipeline's cell lets them (``[[cell.fences]]``: floor no
person comes from, e.g. the wall behind the paper cell's robot). Every path is the same shape
rotated by its bearing, so the generator finds the bearings (0.5 deg apart, within the spec's
range) at which the whole route, sampled every 5 cm, keeps its centre :data:`FENCE_CLEARANCE_M`
clear of every fence, and maps the direction coordinate uniformly onto them
(:func:`outside_fences`): the draw stays uniform over where people can be, and still a pure
function of the spec and the index. A route that fits at no bearing (a circle of 180 deg or
more around a robot that stands against a wall) has its shape coordinates ``shape_a`` and
``shape_b`` (arc, width, chord) scaled down in steps of 10% until it does; one that never fits
keeps its draw, and the verdict flags the fence it enters (a broken assumption, not a skip).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from ..config.cell import points_in_polygon
from ..config.scenario import ApproachScript, Fault, Gesture, HumanSpec, Waypoint
from .spec import PATHS, CampaignSpec, FaultSpec, PeopleSpec

FloatArray = NDArray[np.float64]

#: The unit cube's coordinates, in order. ``*_on`` coordinates switch a feature on when below
#: its probability; the others are positions within a range.
DIMENSIONS: tuple[str, ...] = (
    "path", "direction", "start_distance", "closest", "speed", "beyond_on", "dwell", "delay",
    "shape_a", "shape_b", "shape_sign", "urdf_on", "gesture_on", "gesture_time",
    "dropout_on", "dropout_start", "dropout_len",
    "latency_on", "latency_start", "latency_size",
    "nan_on", "nan_start", "nan_size",
    "clutter_on", "clutter_start", "clutter_size",
)  # fmt: skip
DIM = len(DIMENSIONS)
_I = {name: i for i, name in enumerate(DIMENSIONS)}

#: Mixed into the seed of the falsification search's draws (so they never equal a campaign's).
SEARCH_STREAM = 0x5EA4C8


@dataclass(frozen=True)
class PersonParams:
    """The generator's parameters of one case, in physical units (table columns)."""

    path: str
    direction_deg: float
    start_distance_m: float
    closest_m: float
    speed_m_s: float
    beyond_v_h: bool
    dwell_s: float
    delay_s: float
    shape_a: float
    shape_b: float
    shape_sign: int
    model: Literal["urdf", "cylinder"]
    gesture: bool
    dropout: bool
    latency: bool
    nan_points: bool
    clutter: bool

    def as_row(self) -> dict[str, Any]:
        return asdict(self)


def cube_dim(spec: CampaignSpec) -> int:
    """Coordinates of a case's unit-cube point: :data:`DIM` per person."""
    return DIM * spec.people.count


def unit_draw(seed: int, person_index: int, stream: int = 0, count: int = 1) -> FloatArray:
    """The unit-cube point of a case's ``count`` people: its own stream, independent of engine
    and chunking (for one person exactly the first :data:`DIM` draws of that stream)."""
    entropy = [seed, person_index] if stream == 0 else [seed, stream, person_index]
    return np.random.default_rng(entropy).random(DIM * count)


def _lerp(r: tuple[float, float], u: float) -> float:
    return float(r[0] + (r[1] - r[0]) * u)


def _category(weights: list[float], u: float) -> int:
    """Index k with u in the k-th share of the cumulative weights."""
    total = sum(weights)
    acc = 0.0
    for k, w in enumerate(weights):
        acc += w / total
        if u < acc and w > 0.0:
            return k
    return max(k for k, w in enumerate(weights) if w > 0.0)


def person_params(
    u: FloatArray, people: PeopleSpec, faults: FaultSpec, v_h_m_s: float
) -> PersonParams:
    """Map the unit-cube point ``u`` (D,) onto the spec's ranges."""
    p = people
    beyond = bool(u[_I["beyond_on"]] < p.beyond_v_h_share)
    if beyond:
        top = max(p.beyond_v_h_max_m_s, v_h_m_s)
        speed = v_h_m_s + (top - v_h_m_s) * (1.0 - u[_I["speed"]])  # (v_h, top]
    else:
        speed = _lerp((min(p.speed_min_m_s, v_h_m_s), v_h_m_s), u[_I["speed"]])
    urdf = bool(u[_I["urdf_on"]] < p.urdf_share)
    return PersonParams(
        path=PATHS[_category(p.paths.weights(), float(u[_I["path"]]))],
        direction_deg=_lerp(p.direction_deg, u[_I["direction"]]),
        start_distance_m=_lerp(p.start_distance_m, u[_I["start_distance"]]),
        closest_m=_lerp(p.closest_m, u[_I["closest"]]),
        speed_m_s=float(speed),
        beyond_v_h=beyond,
        dwell_s=_lerp(p.dwell_s, u[_I["dwell"]]),
        delay_s=_lerp(p.delay_s, u[_I["delay"]]),
        shape_a=float(u[_I["shape_a"]]),
        shape_b=float(u[_I["shape_b"]]),
        shape_sign=1 if u[_I["shape_sign"]] < 0.5 else -1,
        model="urdf" if urdf else "cylinder",
        gesture=urdf and bool(u[_I["gesture_on"]] < p.gesture_probability),
        dropout=bool(u[_I["dropout_on"]] < faults.dropout),
        latency=bool(u[_I["latency_on"]] < faults.latency),
        nan_points=bool(u[_I["nan_on"]] < faults.nan_points),
        clutter=bool(u[_I["clutter_on"]] < faults.clutter),
    )


def _polar(r: float, theta: float) -> tuple[float, float]:
    return (r * math.cos(theta), r * math.sin(theta))


def _route(pp: PersonParams) -> list[tuple[tuple[float, float], float]]:
    """The path as (point [m], pause there [s]) in walking order, start first."""
    th = math.radians(pp.direction_deg)
    r0, rc, s = pp.start_distance_m, pp.closest_m, pp.shape_sign
    a, b = pp.shape_a, pp.shape_b
    start = _polar(r0, th)
    if pp.path == "straight":
        return [(start, 0.0), (_polar(rc, th), pp.dwell_s), (start, 0.0)]
    if pp.path == "diagonal":
        delta = math.radians(15.0 + 45.0 * a)
        return [
            (start, 0.0),
            (_polar(rc, th + s * delta), pp.dwell_s),
            (_polar(r0, th + 2.0 * s * delta), 0.0),
        ]
    if pp.path == "zigzag":
        legs = 2 + min(4, int(b * 5.0))  # 2..6
        w = 0.2 + 0.6 * a
        p0, p1 = np.array(start), np.array(_polar(rc, th))
        normal = np.array([-math.sin(th), math.cos(th)])
        pts: list[tuple[tuple[float, float], float]] = [(start, 0.0)]
        for k in range(1, legs):
            q = p0 + (p1 - p0) * (k / legs) + normal * (w * s * (1.0 if k % 2 else -1.0))
            pts.append(((float(q[0]), float(q[1])), 0.0))
        pts += [(_polar(rc, th), pp.dwell_s), (start, 0.0)]
        return pts
    if pp.path == "circle_then_dive":
        radius = rc + (r0 - rc) * (0.3 + 0.6 * a)
        arc = math.radians(45.0 + 225.0 * b)
        steps = max(1, math.ceil(math.degrees(arc) / 10.0))
        pts = [(start, 0.0)]
        pts += [(_polar(radius, th + s * arc * k / steps), 0.0) for k in range(steps + 1)]
        end = th + s * arc
        pts += [(_polar(rc, end), pp.dwell_s), (_polar(r0, end), 0.0)]
        return pts
    if pp.path == "stop_and_go":
        stops = 1 + min(2, int(a * 3.0))  # 1..3
        pause = 0.3 + 1.7 * b
        pts = [(start, 0.0)]
        for k in range(1, stops + 1):
            pts.append((_polar(r0 + (rc - r0) * k / (stops + 1), th), pause))
        pts += [(_polar(rc, th), pp.dwell_s), (start, 0.0)]
        return pts
    raise ValueError(f"unknown path {pp.path!r}")


#: Body-centre clearance a generated route keeps from every fence [m] (a person's half-width).
FENCE_CLEARANCE_M = 0.25
_BEARING_STEP_DEG = 0.5
_ROUTE_STEP_M = 0.05


def _route_samples(pp: PersonParams) -> FloatArray:
    """(N, 2) points every :data:`_ROUTE_STEP_M` along the route at bearing 0 [m]."""
    pts = np.array([p for p, _ in _route(replace(pp, direction_deg=0.0))], dtype=np.float64)
    out = [pts[:1]]
    for a, b in itertools.pairwise(pts):
        n = max(1, math.ceil(float(np.hypot(*(b - a))) / _ROUTE_STEP_M))
        out.append(a + (b - a) * (np.arange(1, n + 1)[:, None] / n))
    return np.concatenate(out)


def _clear_of(points: FloatArray, polygon: FloatArray, clearance_m: float) -> NDArray[np.bool_]:
    """Per leading index of ``points`` (..., N, 2): every point outside ``polygon`` (M, 2) and
    at least ``clearance_m`` from its edges."""
    flat = points.reshape(-1, 2)
    inside = points_in_polygon(flat, polygon).reshape(points.shape[:-1])
    x, y = points[..., 0, None], points[..., 1, None]  # (..., N, 1)
    x0, y0 = polygon[:, 0], polygon[:, 1]
    ex, ey = np.roll(x0, -1) - x0, np.roll(y0, -1) - y0
    t = np.clip(((x - x0) * ex + (y - y0) * ey) / np.maximum(ex * ex + ey * ey, 1e-300), 0, 1)
    near = np.hypot(x - (x0 + t * ex), y - (y0 + t * ey)).min(axis=-1) < clearance_m
    return np.asarray(~(inside | near).any(axis=-1), dtype=np.bool_)


def outside_fences(
    pp: PersonParams,
    fences: tuple[FloatArray, ...],
    direction_range_deg: tuple[float, float],
    u_direction: float,
) -> PersonParams:
    """``pp`` with its bearing the ``u_direction`` quantile of the bearings in
    ``direction_range_deg`` at which its route stays clear of every fence polygon (module
    docstring); ``pp`` unchanged when there are no fences or no bearing fits."""
    if not fences:
        return pp
    lo, hi = direction_range_deg
    n = max(1, math.ceil((hi - lo) / _BEARING_STEP_DEG))
    bearings = lo + (hi - lo) * np.arange(n) / n  # [lo, hi): -180 and 180 are one bearing
    th = np.radians(bearings)[:, None]
    for shrink in np.linspace(1.0, 0.0, 11):
        shaped = replace(pp, shape_a=pp.shape_a * shrink, shape_b=pp.shape_b * shrink)
        r = _route_samples(shaped)
        pts = np.stack(
            [
                r[:, 0] * np.cos(th) - r[:, 1] * np.sin(th),
                r[:, 0] * np.sin(th) + r[:, 1] * np.cos(th),
            ],
            axis=-1,
        )  # (bearings, N, 2)
        ok = np.ones(n, dtype=np.bool_)
        for polygon in fences:
            ok &= _clear_of(pts, polygon, FENCE_CLEARANCE_M)
        good = bearings[ok]
        if good.size:
            k = min(good.size - 1, int(u_direction * good.size))
            return replace(shaped, direction_deg=float(good[k]))
    return pp


def _waypoints(pp: PersonParams) -> list[Waypoint]:
    """Timed waypoints: stand ``delay_s`` at the start, then walk the route at ``speed_m_s``."""
    route = _route(pp)
    t = 0.0
    here = route[0][0]
    out = [Waypoint(t=0.0, xy=here)]
    if pp.delay_s > 1e-3:
        t = pp.delay_s
        out.append(Waypoint(t=t, xy=here))
    for point, pause in route[1:]:
        dist = math.hypot(point[0] - here[0], point[1] - here[1])
        if dist / pp.speed_m_s > 1e-3:
            t += dist / pp.speed_m_s
            out.append(Waypoint(t=t, xy=point))
            here = point
        if pause > 1e-3:
            t += pause
            out.append(Waypoint(t=t, xy=here))
    return out


def _faults(u: FloatArray, pp: PersonParams, faults: FaultSpec, duration_s: float) -> list[Fault]:
    out: list[Fault] = []

    def window(start_u: float, length: float) -> tuple[float, float]:
        start = (max(duration_s - length, 0.0)) * start_u
        return start, start + length

    if pp.dropout:
        s, e = window(u[_I["dropout_start"]], _lerp(faults.dropout_s, u[_I["dropout_len"]]))
        out.append(Fault(kind="dropout", start_s=s, end_s=e))
    if pp.latency:
        s, e = window(u[_I["latency_start"]], _lerp(faults.window_s, 0.5))
        lat = _lerp(faults.latency_s, u[_I["latency_size"]])
        out.append(Fault(kind="latency", start_s=s, end_s=e, latency_s=lat))
    if pp.nan_points:
        s, e = window(u[_I["nan_start"]], _lerp(faults.window_s, 0.5))
        frac = _lerp(faults.nan_fraction, u[_I["nan_size"]])
        out.append(Fault(kind="nan_points", start_s=s, end_s=e, fraction=frac))
    if pp.clutter:
        s, e = window(u[_I["clutter_start"]], _lerp(faults.window_s, 0.5))
        lo, hi = faults.clutter_points
        pts = lo + min(hi - lo, int(u[_I["clutter_size"]] * (hi - lo + 1)))
        out.append(Fault(kind="clutter", start_s=s, end_s=e, points=pts))
    return out


def people_params(u: FloatArray, spec: CampaignSpec, v_h_m_s: float) -> list[PersonParams]:
    """Every person's parameters: person k from coordinates ``u[k D:(k + 1) D]``."""
    n = spec.people.count
    if u.shape != (DIM * n,):
        raise ValueError(
            f"a case of {n} people needs {DIM * n} unit-cube coordinates, got {u.shape}"
        )
    return [
        person_params(u[k * DIM : (k + 1) * DIM], spec.people, spec.faults, v_h_m_s)
        for k in range(n)
    ]


def _human(u: FloatArray, pp: PersonParams) -> HumanSpec:
    """One person's script table: the waypoints and, for the URDF human, a reach gesture."""
    wps = _waypoints(pp)
    gestures: list[Gesture] = []
    if pp.gesture:
        # reach toward the robot's base while standing at the closest point
        t_close = next((w.t for w in wps if math.hypot(*w.xy) <= pp.closest_m + 1e-9), wps[-1].t)
        g0 = t_close + 0.1 + max(pp.dwell_s - 0.2, 0.0) * float(u[_I["gesture_time"]]) * 0.5
        gestures.append(Gesture(start_s=g0, end_s=g0 + 1.0, toward_xyz=(0.0, 0.0, 1.0)))
    return HumanSpec(model=pp.model, waypoints=wps, gestures=gestures)


def approach_script(
    u: FloatArray,
    spec: CampaignSpec,
    v_h_m_s: float,
    name: str,
    fences: tuple[FloatArray, ...] = (),
) -> tuple[ApproachScript, PersonParams]:
    """The approach script of the unit-cube point ``u`` under ``spec``, and the parameters of
    its table row: person 1's, with ``beyond_v_h`` true when anyone walks faster than v_h.
    ``fences``: the cell's fence polygons (M, 2) [m], which every route keeps clear of."""
    everyone = [
        outside_fences(pp, fences, spec.people.direction_deg, float(u[k * DIM + _I["direction"]]))
        for k, pp in enumerate(people_params(u, spec, v_h_m_s))
    ]
    humans = [_human(u[k * DIM : (k + 1) * DIM], pp) for k, pp in enumerate(everyone)]
    pp = everyone[0]
    duration = spec.people.duration_s
    others = f" (+{len(everyone) - 1} more people)" if len(everyone) > 1 else ""
    script = ApproachScript(
        name=name,
        description=(
            f"campaign {spec.name}: {pp.path} from {pp.direction_deg:.1f} deg at "
            f"{pp.speed_m_s:.3f} m/s to {pp.closest_m:.3f} m from the base{others}"
        ),
        duration_s=duration,
        human=humans[0],
        humans=humans[1:],
        faults=_faults(u[:DIM], pp, spec.faults, duration),
    )
    return script, replace(pp, beyond_v_h=any(p.beyond_v_h for p in everyone))


def within_assumptions(spec: CampaignSpec) -> CampaignSpec:
    """The spec restricted to the controller's assumptions (the search's space): nobody faster
    than v_h, no latency beyond t_acq, the rigid person (the articulated one's feet stride
    faster than v_h)."""
    people = spec.people.model_copy(update={"beyond_v_h_share": 0.0, "urdf_share": 0.0})
    faults = spec.faults.model_copy(update={"latency": 0.0})
    return spec.model_copy(update={"people": people, "faults": faults})
