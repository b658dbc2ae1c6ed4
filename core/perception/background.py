"""The empty cell as reference: the static background range of every beam or pixel.

A safety laser scanner keeps a reference contour of its empty field; so does svcctl. A
reference holds, per *element* (a beam of a ``LaserScan``, a pixel of an organized
``PointCloud2``), the range ``r_ref`` [m] of the static background seen along it, and the
share of frames in which the element returned at all.

Learning (:func:`learn_reference`), from the frames of one topic:

- ``percentile`` (the default, for a recording in which people move): ``r_ref`` is the
  ``percentile``-th percentile (90) of the element's returns over time. People only ever
  stand *in front of* the background, so they shorten the ranges they occlude; the high
  percentile is the background as long as the element sees it in more than
  ``100 - percentile`` % of the frames (10 %);
- ``empty`` (a recording of the empty cell): the median of the returns (``percentile`` 50).

An element is *referenced* only when its learned range is the background's, i.e. when both
hold (with the tolerance ``tol`` below):

- *agreement*: at least ``agreement_min`` (30 %) of the frames *with information* return
  within ``tol`` of it (a beam that sees open space beyond its range, glass, or only the people
  passing through it, has no consistent range). A scan's invalid readings (NaN, ``-inf``, 0:
  :mod:`svcctl.core.bags.laserscan`) observe nothing, so they neither support nor contradict
  a background and are left out of the share; its no-return beams (``+inf``, REP 117: nothing
  within range) count against it. So a grazing or dark surface that returns sometimes, at one
  range, and reads invalid otherwise (the upper wall of the labelled leg_tracker bags, 15-30 %
  returns) is learned, while a doorway people cross, with nothing within range (``+inf``) or a
  farther room behind it when nobody is in it, stays open. The cost: a scanner reporting "out
  of range" as invalid rather than ``+inf`` makes such a doorway look like that surface; its
  beams then observe nothing behind the learned range (the unobserved floor,
  :mod:`svcctl.core.perception.visibility`), but a person standing exactly in it is taken for
  it;
- *never seen through*: in fewer than ``seen_through_frames`` (2) frames did the element and
  all its neighbours return beyond it by more than ``tol`` (a background cannot be seen
  through; something that stood still while learning, such as a person who waits, can).
  In a scan this applies to elements of a *movable* learned segment: a run of adjacent beams
  whose learned ranges step by at most ``tol`` from one beam to the next, and whose returns
  span at most ``movable_width_max_m`` (1.2 m: two legs a step apart, or a person seen
  side-on) -- what can walk away. The end of a longer surface that sometimes recedes (the edge of
  a door leaf, of a curtain) stays referenced: the frames in which it is not there count as
  *beyond*, below. In an organized cloud (no such segments: a person standing on the floor
  is connected to it) every element seen through loses its reference.

Elements without a reference are open: any return along them is a candidate. An element is
*solid* (its loss of return counts, below) when it returned in at least ``solid_share_min``
(95 %) of the frames. The limit of learning from a populated recording: a person who stands
still during more than ``100 - percentile`` % of it, and is never seen through, is learned
as background; a recording of the empty cell (``empty``) has no such limit.

Checking one frame (:meth:`BackgroundReference.check`), with ``r`` an element's range (NaN: no
return), the tolerance ``tol(r) = tolerance_m + tolerance_per_m * r`` (0.10 m + 1 %) and the
band ``[lo, hi]`` = min and max of ``r_ref`` over the element and its neighbours (the two
adjacent beams; the 3 x 3 pixels), which absorbs an edge's angular jitter:

- ``lo - tol <= r <= hi + tol``: **static** structure, never a person;
- any other return: a **candidate** (in front of the background, where there is none, or
  beyond it);
- ``r > hi + tol`` on a referenced element: also **beyond** the reference (the background is
  not where it was: moved, or it was something that stood still while learning);
- no return on a solid element: **lost**.

``changed_share = (beyond + lost) / referenced`` above ``changed_share_max`` (20 %), or
``matched_share`` = (referenced elements that are static) / referenced below
``matched_share_min`` (50 %): the view has changed (the sensor was moved, turned, covered --
also by a person right in front of it -- or the reference belongs to another
cell): the frame is no measurement, so the robot fails closed as for a silent sensor. A
person within ``tol`` of the background (against a wall) is taken for it: that is the
tolerance's stated cost, except for a person the scan saw walk there
(:mod:`svcctl.core.perception.persistence`).

Files (:func:`save_reference`, :func:`load_reference`): JSON, ``format`` =
``svcctl-background-reference/1``, with the sensor profile's name, the frame id, the element
shape (and the scan geometry or the decoding stride), how it was learned, the check's
settings (editable) and the per-element arrays (``null`` = no reference).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

from ..bags.reader import CloudFrame
from ..errors import InputError
from ..files.atomic import atomic_write_text
from ..files.loading import validate

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

FORMAT = "svcctl-background-reference/1"
#: At most this many frames are used to learn (evenly spread over the recording).
MAX_LEARN_FRAMES = 400
#: The scan geometry of a frame and a reference agree to this much [rad].
ANGLE_TOLERANCE_RAD = 1e-6

Method = Literal["percentile", "empty"]
#: :func:`on_bare_background` looks this far around a position [m] (a 70 mm leg's width).
BARE_RADIUS_M = 0.07


class CheckSettings(BaseModel):
    """How a frame is compared with the reference (module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    tolerance_m: float = Field(
        0.10, ge=0.0, le=2.0, allow_inf_nan=False, description="static band, constant part [m]"
    )
    tolerance_per_m: float = Field(
        0.01, ge=0.0, le=0.5, allow_inf_nan=False, description="static band, per metre [m/m]"
    )
    changed_share_max: float = Field(
        0.2, gt=0.0, le=1.0, description="above this share of beyond + lost elements the view "
        "has changed [-]",
    )  # fmt: skip
    matched_share_min: float = Field(
        0.5, ge=0.0, lt=1.0, description="below this share of referenced elements at their "
        "reference the view has changed [-]",
    )  # fmt: skip
    agreement_min: float = Field(
        0.3, gt=0.0, le=1.0, description="an element whose learned range fewer frames agree "
        "with (within the static band) has no reference [-]",
    )  # fmt: skip
    seen_through_frames: int = Field(
        2, ge=1, description="learning: an element seen beyond its learned range, with its "
        "neighbours, in this many frames has no reference (what it learned moved) [-]",
    )  # fmt: skip
    solid_share_min: float = Field(
        0.95, gt=0.0, le=1.0, description="an element returning in this share of frames is solid"
    )
    movable_width_max_m: float = Field(
        1.2, ge=0.0, le=10.0, allow_inf_nan=False, description="learning, scans: a learned "
        "segment no wider than this can walk away, so it loses its reference when seen "
        "through [m]",
    )  # fmt: skip
    clear_tolerance_m: float = Field(
        0.03, ge=0.0, le=0.5, allow_inf_nan=False, description="persistence: a static return "
        "this much in front of its band's near edge may be a leg pressed into the band [m]",
    )  # fmt: skip
    hidden_leg_min_m: float = Field(
        0.035, gt=0.0, le=1.0, allow_inf_nan=False, description="persistence: adjacent such "
        "returns this wide across may hide a held person's leg [m]",
    )  # fmt: skip


class ReferenceFile(BaseModel):
    """The JSON document of a reference (validated on load)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    format: Literal["svcctl-background-reference/1"]
    sensor: str = Field(description="the sensor profile it was learned with")
    frame_id: str = Field(min_length=1)
    kind: Literal["scan", "organized"]
    shape: list[int] = Field(min_length=1, max_length=2)
    scan_angles_rad: tuple[float, float] | None = Field(
        None, description="scans: (angle_min, angle_increment) [rad]"
    )
    stride: int = Field(1, ge=1, description="organized clouds: decoded every k-th row/column")
    learned: dict[str, Any] = Field(description="bags, topic, frames, method, percentile")
    settings: CheckSettings = Field(default_factory=CheckSettings)
    ranges_m: list[float | None]
    return_share: list[float]

    @model_validator(mode="after")
    def _sizes(self) -> ReferenceFile:
        n = math.prod(self.shape)
        if any(s < 1 for s in self.shape):
            raise ValueError(f"shape must be positive, got {self.shape}")
        if len(self.ranges_m) != n or len(self.return_share) != n:
            raise ValueError(
                f"ranges_m ({len(self.ranges_m)}) and return_share ({len(self.return_share)}) "
                f"must have shape {self.shape} ({n} values)"
            )
        if any(r is not None and not (math.isfinite(r) and r > 0.0) for r in self.ranges_m):
            raise ValueError("ranges_m must be finite and > 0 (null: no reference)")
        if self.kind == "scan" and (len(self.shape) != 1 or self.scan_angles_rad is None):
            raise ValueError("a scan reference has a 1-D shape and scan_angles_rad")
        if self.kind == "organized" and len(self.shape) != 2:
            raise ValueError("an organized reference has shape [height, width]")
        return self


@dataclass(frozen=True)
class BackgroundCheck:
    """One frame against the reference: element masks and the verdict.

    ``static``, ``candidate``, ``beyond``, ``lost`` are element masks (the reference's shape);
    ``changed_share`` = (beyond + lost) / referenced; ``matched_share`` = referenced elements
    that are static / referenced; ``view_changed`` when the first is above the reference's
    ``changed_share_max`` or the second below its ``matched_share_min``; ``candidates`` is
    ``candidate`` aligned with the frame's ``points`` (a scan's row of rays (1, n_beams), or
    its returning beams (M,) when only those are given; an organized cloud's pixels (H, W)),
    as :meth:`Perception.process` takes it: static points still count as observations there,
    but are never clustered into people.
    """

    static: BoolArray
    candidate: BoolArray
    beyond: BoolArray
    lost: BoolArray
    changed_share: float
    matched_share: float
    view_changed: bool
    candidates: BoolArray

    def summary(self) -> dict[str, Any]:
        return {
            "static": int(self.static.sum()),
            "candidates": int(self.candidate.sum()),
            "beyond": int(self.beyond.sum()),
            "lost": int(self.lost.sum()),
            "changed_share": round(self.changed_share, 4),
            "matched_share": round(self.matched_share, 4),
        }


def element_ranges(frame: CloudFrame, source: str = "") -> FloatArray:
    """A frame's range per element [m], NaN where no return: a scan's beams, or the norm of each
    point of an organized cloud (H, W).

    Raises:
        InputError: an unorganized PointCloud2 (its points are no fixed beams or pixels).
    """
    if frame.scan_ranges_m is not None:
        return np.asarray(frame.scan_ranges_m, dtype=np.float64)
    pts = frame.points
    if pts.ndim != 3:
        raise InputError(
            f"topic {frame.topic}: an unorganized PointCloud2 (height 1) has no fixed beams or "
            "pixels: a background reference needs a LaserScan or an organized cloud",
            file=source or None,
        )
    with np.errstate(invalid="ignore", over="ignore"):
        r: FloatArray = np.sqrt(np.sum(np.asarray(pts, dtype=np.float64) ** 2, axis=2))
    r[~np.isfinite(r) | (r <= 0.0)] = np.nan
    return r


def _band(ref: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(lo, hi): min and max of ``ref`` over each element and its neighbours, NaN ignored."""
    pad = np.pad(ref, 1, mode="constant", constant_values=np.nan)
    if ref.ndim == 1:
        views = [pad[i : i + ref.shape[0]] for i in range(3)]
    else:
        h, w = ref.shape
        views = [pad[i : i + h, j : j + w] for i in range(3) for j in range(3)]
    stack = np.stack(views)
    lo: FloatArray = np.fmin.reduce(stack, axis=0)
    hi: FloatArray = np.fmax.reduce(stack, axis=0)
    return lo, hi


def movable_segments(
    ranges: FloatArray, angles: tuple[float, float], settings: CheckSettings
) -> BoolArray:
    """Which beams of a learned scan profile belong to a movable segment (module docstring).

    ``ranges`` (n,) [m], NaN: no reference; ``angles`` = (angle_min, angle_increment) [rad].
    A segment is a maximal run of referenced beams ``i, i+1, ...`` with
    ``|r_{i+1} - r_i| <= tolerance_m + tolerance_per_m * max(r_i, r_{i+1})``; it is movable when
    the diagonal of its returns' bounding box is at most ``movable_width_max_m``.
    """
    n = ranges.shape[0]
    out = np.zeros(n, dtype=bool)
    theta = angles[0] + angles[1] * np.arange(n)
    xy = np.stack([ranges * np.cos(theta), ranges * np.sin(theta)], axis=1)
    s = settings
    with np.errstate(invalid="ignore"):
        step = np.abs(np.diff(ranges))
        joined = step <= s.tolerance_m + s.tolerance_per_m * np.fmax(ranges[1:], ranges[:-1])
    start = 0
    for i in range(1, n + 1):
        if i < n and joined[i - 1]:
            continue
        if np.isfinite(ranges[start]):
            pts = xy[start:i]
            width = float(np.hypot(*(pts.max(axis=0) - pts.min(axis=0))))
            out[start:i] = width <= s.movable_width_max_m
        start = i
    return out


class BackgroundReference:
    """A loaded or learned reference (module docstring); :meth:`check` classifies a frame."""

    def __init__(self, doc: ReferenceFile, path: str | None = None) -> None:
        self.doc = doc
        self.path = path
        self.shape = tuple(doc.shape)
        self.ranges_m = np.array(
            [np.nan if r is None else r for r in doc.ranges_m], dtype=np.float64
        ).reshape(self.shape)
        self.return_share = np.asarray(doc.return_share, dtype=np.float64).reshape(self.shape)
        self.referenced = np.isfinite(self.ranges_m)
        self.solid = self.referenced & (self.return_share >= doc.settings.solid_share_min)
        self.n_referenced = int(self.referenced.sum())
        self.lo, self.hi = _band(self.ranges_m)

    @property
    def settings(self) -> CheckSettings:
        return self.doc.settings

    def _where(self) -> str:
        return self.path or "background reference"

    def _matches(self, frame: CloudFrame, r: FloatArray) -> None:
        doc = self.doc
        problems: list[str] = []
        if frame.frame_id != doc.frame_id:
            problems.append(f"frame {frame.frame_id!r}, the reference's is {doc.frame_id!r}")
        if r.shape != self.shape:
            what = "beams" if doc.kind == "scan" else "pixels (H, W)"
            problems.append(f"{r.shape} {what}, the reference has {self.shape}")
        if doc.kind == "scan" and frame.scan_angles_rad is None:
            problems.append("a PointCloud2, the reference is for a LaserScan")
        if doc.kind == "scan" and frame.scan_angles_rad is not None and doc.scan_angles_rad:
            a0, da = frame.scan_angles_rad
            b0, db = doc.scan_angles_rad
            if abs(a0 - b0) > ANGLE_TOLERANCE_RAD or abs(da - db) > ANGLE_TOLERANCE_RAD:
                problems.append(
                    f"angle_min/increment ({a0:.6f}, {da:.6f}) rad, the reference's are "
                    f"({b0:.6f}, {db:.6f})"
                )
        if doc.kind == "organized" and frame.stride != doc.stride:
            problems.append(f"decoded at stride {frame.stride}, the reference at {doc.stride}")
        if problems:
            raise InputError(
                f"topic {frame.topic} does not fit this reference: its cloud has "
                + "; ".join(problems),
                file=self._where(),
            )

    def check(self, frame: CloudFrame) -> BackgroundCheck:
        """Classify the frame's elements and say whether the view has changed.

        Raises:
            InputError: the frame is not of the reference's sensor (frame id, beams, pixels,
                scan angles, decoding stride).
        """
        r = element_ranges(frame, self._where())
        self._matches(frame, r)
        s = self.doc.settings
        has = np.isfinite(r)
        with np.errstate(invalid="ignore"):
            tol = s.tolerance_m + s.tolerance_per_m * r
            static = has & (r >= self.lo - tol) & (r <= self.hi + tol)
            beyond = has & self.referenced & (r > self.hi + tol)
        candidate = has & ~static  # beyond included: what is there now is not known static
        lost = ~has & self.solid
        n_ref = max(1, self.n_referenced)
        share = float(beyond.sum() + lost.sum()) / n_ref
        matched = float((static & self.referenced).sum()) / n_ref
        # aligned with frame.points: a scan's row of rays (1, n), or only its returns (n_ret,)
        if frame.scan_ranges_m is not None and frame.points.ndim == 2:
            points_mask = candidate[has]
        else:
            points_mask = candidate.reshape(frame.points.shape[:-1])
        return BackgroundCheck(
            static=static,
            candidate=candidate,
            beyond=beyond,
            lost=lost,
            changed_share=share,
            matched_share=matched,
            view_changed=self.n_referenced > 0
            and (share > s.changed_share_max or matched < s.matched_share_min),
            candidates=points_mask,
        )


def on_background(ref: BackgroundReference, xy: FloatArray, check: BackgroundCheck) -> BoolArray:
    """Which positions (K, 2) [m] of a scan's plane lie on the frame's static background.

    A position at range ``rho`` and bearing ``phi`` is on it when the beam nearest ``phi``
    returned static in ``check`` (the frame's check against ``ref``) and ``rho`` lies in that
    beam's static band, ``lo - tol(rho) <= rho <= hi + tol(rho)``: by the reference's stated
    tolerance nothing there can be told from the background (a leg within ``tol`` of a wall is
    taken for the wall). An organized reference: none (its pixels are no positions in a plane).
    """
    out = np.zeros(xy.shape[0], dtype=bool)
    if ref.doc.kind != "scan" or ref.doc.scan_angles_rad is None or xy.shape[0] == 0:
        return out
    a0, da = ref.doc.scan_angles_rad
    rho = np.hypot(xy[:, 0], xy[:, 1])
    k = np.rint((np.arctan2(xy[:, 1], xy[:, 0]) - a0) / da).astype(np.int64)
    ok = (k >= 0) & (k < ref.shape[0])
    kk = k[ok]
    s = ref.settings
    tol = s.tolerance_m + s.tolerance_per_m * rho[ok]
    with np.errstate(invalid="ignore"):
        band = (rho[ok] >= ref.lo[kk] - tol) & (rho[ok] <= ref.hi[kk] + tol)
    out[ok] = check.static[kk] & band
    return out


def on_bare_background(
    ref: BackgroundReference, xy: FloatArray, check: BackgroundCheck, ranges_m: FloatArray
) -> BoolArray:
    """Which positions (K, 2) [m] lie on the frame's *bare* background: on it
    (:func:`on_background`), and no return of the frame within ``BARE_RADIUS_M`` (0.07 m) of
    the position lies ``clear_tolerance_m`` or more in front of its band's near edge. A leg of
    a safety scanner's 70 mm test object there would show at least 35 mm in front of the
    background (:mod:`svcctl.core.perception.persistence`): nobody can stand there.
    ``ranges_m`` (n,) are the frame's beam ranges (NaN: no return)."""
    out = on_background(ref, xy, check)
    if not out.any() or ref.doc.scan_angles_rad is None:
        return out
    a0, da = ref.doc.scan_angles_rad
    r = np.asarray(ranges_m, dtype=np.float64)
    theta = a0 + da * np.arange(r.shape[0])
    with np.errstate(invalid="ignore"):
        pts = np.column_stack([r * np.cos(theta), r * np.sin(theta)])
        front = r < ref.lo - ref.settings.clear_tolerance_m
    for i in np.flatnonzero(out):
        with np.errstate(invalid="ignore"):
            near = np.hypot(pts[:, 0] - xy[i, 0], pts[:, 1] - xy[i, 1]) <= BARE_RADIUS_M
        out[i] = not (near & front).any()
    return out


def _informative(f: CloudFrame, r: FloatArray) -> BoolArray:
    """Which elements of a learning frame carry information (module docstring, *agreement*):
    a scan's returns and no-return rays (a finite ray point beyond its range), not its invalid
    beams; every element of an organized cloud (its NaN pixels count as frames without a
    return, as before)."""
    if f.scan_ranges_m is not None and f.points.ndim == 3 and f.points.shape[1] == r.shape[0]:
        ray_ok: BoolArray = np.all(np.isfinite(f.points[0]), axis=1)
        return ray_ok | np.isfinite(r)
    return np.ones(r.shape, dtype=bool)


def learn_reference(
    frames: Iterable[CloudFrame],
    *,
    sensor: str,
    method: Method = "percentile",
    percentile: float = 90.0,
    settings: CheckSettings | None = None,
    learned: dict[str, Any] | None = None,
    source: str = "",
) -> BackgroundReference:
    """Learn a reference from ``frames`` of one topic (module docstring: the statistic).

    ``method`` ``empty`` uses the median, whatever ``percentile`` says; ``learned`` (bags,
    topic) is stored with it. The caller thins long recordings (:data:`MAX_LEARN_FRAMES`).

    Raises:
        InputError: no frames, frames of different sensors or sizes, unorganized clouds, or a
            percentile outside (0, 100].
    """
    if not 0.0 < percentile <= 100.0:
        raise InputError(f"percentile must be in (0, 100], got {percentile}", field="percentile")
    q = 50.0 if method == "empty" else percentile
    settings = settings or CheckSettings()
    rows: list[NDArray[np.float32]] = []
    informed: list[BoolArray] = []
    first: CloudFrame | None = None
    for f in frames:
        r = element_ranges(f, source)
        if first is None:
            first = f
        elif r.shape != rows[0].shape or f.frame_id != first.frame_id:
            raise InputError(
                f"topic {f.topic}: frames of different sensors ({first.frame_id!r} "
                f"{rows[0].shape}, then {f.frame_id!r} {r.shape}): learn one sensor at a time",
                file=source or None,
            )
        rows.append(r.astype(np.float32))
        informed.append(_informative(f, r))
    if first is None:
        raise InputError("no frames to learn a background reference from", file=source or None)
    stack = np.stack(rows).astype(np.float64)
    share = np.isfinite(stack).mean(axis=0)
    ranges = np.full(stack.shape[1:], np.nan)
    some = share > 0.0
    if some.any():
        ranges[some] = np.nanpercentile(stack[:, some], q, axis=0)
    with np.errstate(invalid="ignore"):
        tol = settings.tolerance_m + settings.tolerance_per_m * ranges
        agreed = (np.abs(stack - ranges) <= tol).sum(axis=0)
    n_informed = np.stack(informed).sum(axis=0)
    agreement = agreed / np.maximum(n_informed, 1)
    ranges[~(agreement >= settings.agreement_min)] = np.nan
    # Seen through: an element returning beyond its neighbourhood's learned range (by more than
    # the tolerance) in a few frames learned something that moved, not the background.
    _, hi = _band(ranges)
    with np.errstate(invalid="ignore"):
        tol = settings.tolerance_m + settings.tolerance_per_m * stack
        beyond = (stack > hi + tol).astype(np.float64)
    # with all its neighbours (one beam flickering at an edge is not seen through)
    seen_beyond = np.stack([_band(b)[0] for b in beyond]).sum(axis=0)
    kind: Literal["scan", "organized"] = "scan" if first.scan_ranges_m is not None else "organized"
    seen_through = seen_beyond >= settings.seen_through_frames
    if kind == "scan" and first.scan_angles_rad is not None:
        seen_through &= movable_segments(ranges, first.scan_angles_rad, settings)
    ranges[seen_through] = np.nan
    doc = ReferenceFile(
        format=FORMAT,
        sensor=sensor,
        frame_id=first.frame_id,
        kind=kind,
        shape=list(stack.shape[1:]),
        scan_angles_rad=first.scan_angles_rad,
        stride=first.stride,
        learned={
            **(learned or {}),
            "frames": len(rows),
            "method": method,
            "percentile": q,
            "statistic": f"per element: the {q:g}th percentile of its returns over the frames",
        },
        settings=settings,
        ranges_m=[None if not math.isfinite(v) else round(float(v), 4) for v in ranges.ravel()],
        return_share=[round(float(v), 4) for v in share.ravel()],
    )
    return BackgroundReference(doc)


def save_reference(ref: BackgroundReference, path: Path) -> None:
    """Write the reference as JSON, atomically."""
    atomic_write_text(path, json.dumps(ref.doc.model_dump(mode="json"), indent=1) + "\n")


def load_reference(path: str | Path) -> BackgroundReference:
    """Read a reference written by :func:`save_reference`.

    Raises:
        InputError: a missing or unreadable file, not JSON, or invalid fields (named).
    """
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("no such background reference file", file=str(p)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read background reference: {exc}", file=str(p)) from None
    except json.JSONDecodeError as exc:
        raise InputError(f"not a JSON background reference: {exc}", file=str(p)) from None
    if not isinstance(data, dict):
        raise InputError("a background reference is a JSON object", file=str(p))
    return BackgroundReference(validate(ReferenceFile, data, p), str(p))
