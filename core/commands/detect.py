"""``svcctl detect``: perception alone, frame by frame, to check what svcctl sees in a recording.

For each cloud or scan of the topic: its stamp, the background check when a reference is
given (:mod:`svcctl.core.perception.background`; a frame whose view changed has no people: it
is no measurement), and the people perception finds, each as its footprint ellipse
(``center_xy_m``, semi-axes ``axes_m``, ``angle_rad`` of the major axis from +X, ``points``,
``legs`` paired) in two frames:

- the cloud's own frame (its XY plane: a scan's plane), when the cloud is placed in the robot
  base frame by a rotation about z only (a scanner mounted level) or cannot be placed at all.
  Perception then runs in the cloud's frame with the pipeline's settings for the sensor but
  no crop box or floor: every return within range is considered;
- the robot base frame (``base``), where the cloud can be placed (tf or the sensor profile's
  extrinsic, as in ``replay``): the same ellipse moved rigidly. A cloud placed otherwise (a
  tilted depth camera) is detected in the base frame with the replay's crop box and floor,
  and its cloud-frame fields are null.

With a scan reference, people who walk into its static band persist there
(:mod:`svcctl.core.perception.persistence`): a held person is listed with its reach disc as
footprint, ``points`` 0 and ``held_s`` the time since it was last seen (null for a detected
person); the counts include them.

Self-filter: when the bags hold one ``JointState`` topic naming the robot's joints and the
cloud is placed, the robot's own returns (within its capsules + margin, posed at the latest
recorded joint state) are removed as in ``replay``; otherwise the robot, if in view, counts
as a person (``self_filter`` in the JSON says which).

The picture (:func:`plot_detections`) draws the frames of a time span in the cloud's frame
(the base frame when the cloud-frame XY is not a footprint plane): static returns grey,
candidate returns coloured, the ellipses.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..bags.failures import bag_error
from ..bags.reader import BagSet, CloudFrame, open_bags
from ..config.pipeline import PipelineOverrides, ResolvedPipeline, resolve_pipeline
from ..errors import BagError
from ..perception.background import (
    BackgroundCheck,
    BackgroundReference,
    element_ranges,
    load_reference,
    on_background,
    on_bare_background,
)
from ..perception.ellipse import Ellipse
from ..perception.persistence import Held, Persistence, move_ellipse, planar
from ..perception.pipeline import Perception, PerceptionConfig, Person
from ..robot.body import RobotBody
from ..robot.workspace import Circle
from .labels import DEFAULT_STEP_M, assign_labels, read_labels, score
from .replay import (
    FramePlacer,
    clock_value,
    decode_stride,
    overrides_with_sensor,
    perception_config,
    recorded_joint_states,
)

FloatArray = NDArray[np.float64]


@dataclass
class FrameDetection:
    """One frame's detection; ``points_xy``/``static`` only for frames kept for the picture."""

    t_s: float
    stamp_s: float
    people: list[dict[str, Any]]
    background: dict[str, Any] | None
    view_changed: bool
    ellipses: list[Ellipse] = field(default_factory=list)
    bag_time_s: float = 0.0
    points_xy: FloatArray | None = None
    static: NDArray[np.bool_] | None = None
    check: BackgroundCheck | None = None
    ranges_m: FloatArray | None = None


@dataclass
class DetectOutcome:
    """The ``--json`` document and the frames (for the picture)."""

    doc: dict[str, Any]
    frames: list[FrameDetection]
    plot_frame: str


def _ellipse_doc(e: Ellipse) -> dict[str, Any]:
    return {
        "center_xy_m": [round(float(v), 4) for v in e.center],
        "axes_m": [round(float(v), 4) for v in e.semi_axes],
        "angle_rad": round(float(e.angle_rad), 4),
    }


def _cloud_frame_config(
    resolved: ResolvedPipeline, shape: tuple[int, ...], scan_range_max_m: float | None
) -> PerceptionConfig:
    """The sensor's perception settings without crop box or floor (module docstring)."""
    cfg = perception_config(resolved, shape, scan_range_max_m)
    big = cfg.range_max_m + 1.0
    return cfg.model_copy(
        update={
            "roi_min_xyz_m": (-big, -big, -big),
            "roi_max_xyz_m": (big, big, big),
            "floor_height_m": -big,
            "floor_margin_m": 0.0,
        }
    )


def _returns(f: CloudFrame) -> NDArray[np.bool_]:
    """Which elements of the frame returned: a scan's beams with a range (not its no-return
    rays), an organized cloud's finite pixels; shaped like the reference's elements."""
    if f.scan_ranges_m is not None:
        out: NDArray[np.bool_] = np.isfinite(f.scan_ranges_m)
        return out
    finite: NDArray[np.bool_] = np.all(np.isfinite(f.points), axis=-1)
    return finite


def detect_bags(
    paths: Sequence[Path],
    topic: str | None = None,
    pipeline: str | Path | None = None,
    *,
    sensor: str | Path | None = None,
    overrides: dict[str, Any] | PipelineOverrides | None = None,
    reference: str | Path | BackgroundReference | None = None,
    keep_points: Callable[[float], bool] | None = None,
    labels: str | None = None,
) -> DetectOutcome:
    """Detect the people of every frame of ``topic`` (module docstring).

    ``overrides``: pipeline overrides (``sensor`` wins), as for ``replay_bags``.
    ``labels``: a PoseArray topic of annotated positions, scored against the footprints
    (:mod:`svcctl.core.commands.labels`; the document gets ``labels`` and each frame its positions).
    ``keep_points(t_s)`` -> whether to keep the frame's points for the picture (``t_s`` from
    the first frame's stamp).

    Raises:
        InputError: bad pipeline, sensor or reference, unreadable bag, no such topic, a
            frame that does not fit the reference, or labels in another frame than the
            detections.
    """
    resolved = resolve_pipeline(pipeline, overrides_with_sensor(overrides, sensor))
    perception_config(resolved)  # an ideal sensor fails here
    if reference is not None and not isinstance(reference, BackgroundReference):
        reference = load_reference(reference)
    z_d = resolved.sensor.position_uncertainty_m
    no_circle = Circle((0.0, 0.0), 0.0)
    frames: list[FrameDetection] = []
    cache: dict[tuple[bytes, tuple[int, ...], str, float | None], Perception] = {}
    placed: dict[str, str] = {}
    frame_id = base_frame = ""
    in_base = False  # some frame was detected in the base frame (a tilted sensor)
    origin: float | None = None
    hold = (
        Persistence(reference, resolved.config.controller.v_h_m_s)
        if reference is not None and reference.doc.kind == "scan"
        else None
    )
    with open_bags(list(paths)) as bags:
        states, self_filter = recorded_joint_states(bags, resolved)
        body = RobotBody(resolved.robot) if states is not None else None
        first = next(bags.iter_clouds(topic), None)
        if first is None:
            raise bag_error(bags.source, f"topic {topic or '?'} has no messages")
        name = first.topic
        placer = FramePlacer(bags.tf_tree(), resolved.robot, resolved.sensor, bags.source, name)
        base_frame = placer.root
        for f in bags.iter_clouds(name, stride=decode_stride(resolved)):
            value = clock_value(f.stamp_s, f.bag_time_s)
            origin = value if origin is None else origin
            t_rel = round(value - origin, 9)
            frame_id = frame_id or f.frame_id
            try:
                T: FloatArray | None = placer.place(f.frame_id, value)
            except BagError:
                T = None
            placed.setdefault(
                f.frame_id, "not placed" if T is None else placer.how.get(f.frame_id, "?")
            )
            candidates = None
            check: BackgroundCheck | None = None
            bg: dict[str, Any] | None = None
            view_changed = False
            static: NDArray[np.bool_] | None = None
            if reference is not None:
                check = reference.check(f)
                bg, view_changed = check.summary(), check.view_changed
                candidates = check.candidates
                static = check.static[_returns(f)].ravel()
            in_cloud = T is None or planar(T)
            in_base = in_base or not in_cloud
            shape = f.points.shape if f.points.ndim == 3 else ()
            key = (
                b"" if in_cloud or T is None else T.tobytes(),
                shape,
                "cloud" if in_cloud else "base",
                f.scan_range_max_m,
            )
            perception = cache.get(key)
            if perception is None:
                if in_cloud:
                    cfg = _cloud_frame_config(resolved, f.points.shape, f.scan_range_max_m)
                    M = np.eye(4)
                else:
                    assert T is not None
                    cfg = perception_config(resolved, f.points.shape, f.scan_range_max_m)
                    M = T
                if f.stride > 1:
                    cfg = cfg.model_copy(update={"decimation": 1})
                perception = cache[key] = Perception(cfg, M, no_circle, z_d)
            capsules = None
            if states is not None and body is not None and T is not None:
                k = max(0, int(np.searchsorted(states[0], value, side="right")) - 1)
                capsules = body.capsules(states[1][k])
                if in_cloud:  # the capsules in the cloud's frame: R^T (p - t)
                    R, t = T[:3, :3], T[:3, 3]
                    capsules = dataclasses.replace(
                        capsules, a=(capsules.a - t) @ R, b=(capsules.b - t) @ R
                    )
            people: list[Person] = (
                []
                if view_changed
                else list(perception.process(f.points, capsules, candidates).people)
            )
            held: list[Held] = []
            if hold is not None and check is not None and not view_changed and in_cloud:
                ranges = element_ranges(f)
                held = hold.step(value, ranges, check, [p.ellipse for p in people])
            docs: list[dict[str, Any]] = []
            ellipses: list[Ellipse] = []
            for p in people:
                if in_cloud:
                    base = None if T is None else _ellipse_doc(move_ellipse(p.ellipse, T))
                    docs.append(
                        {
                            **_ellipse_doc(p.ellipse),
                            "points": p.n_points,
                            "legs": p.legs,
                            "held_s": None,
                            "base": base,
                        }
                    )
                else:
                    docs.append(
                        {"center_xy_m": None, "axes_m": None, "angle_rad": None,
                         "points": p.n_points, "legs": p.legs, "held_s": None,
                         "base": _ellipse_doc(p.ellipse)}
                    )  # fmt: skip
                ellipses.append(p.ellipse)
            for h in held:  # in the cloud's frame (persistence runs there)
                e = h.ellipse
                base = None if T is None else _ellipse_doc(move_ellipse(e, T))
                docs.append(
                    {**_ellipse_doc(e), "points": 0, "legs": 0, "held_s": round(h.age_s, 3),
                     "base": base}
                )  # fmt: skip
                ellipses.append(e)
            det = FrameDetection(t_rel, value, docs, bg, view_changed, ellipses)
            det.bag_time_s = f.bag_time_s
            if labels is not None and not view_changed:
                det.check = check  # which labels lie on the static background
                if f.scan_ranges_m is not None:
                    det.ranges_m = element_ranges(f)
            if keep_points is not None and keep_points(t_rel):
                raw = np.asarray(f.points, dtype=np.float64).reshape(-1, 3)
                ok = _returns(f).ravel()
                if in_cloud:
                    xy = raw[ok, :2]
                else:
                    assert T is not None
                    xy = (raw[ok] @ T[:3, :3].T + T[:3, 3])[:, :2]
                det.points_xy = xy
                det.static = static if static is not None else np.zeros(xy.shape[0], dtype=bool)
            frames.append(det)
        source = bags.source
        label_doc, label_frames = _labels(
            bags, labels, frames, in_base, frame_id, reference, resolved
        )
    counts = [len(fr.people) for fr in frames]
    doc: dict[str, Any] = {
        "frame_id": frame_id,
        "base_frame": base_frame,
        "placed": placed,
        "source": source,
        "topic": name,
        "sensor": resolved.sensor.name,
        "reference": None if reference is None else reference.path,
        "self_filter": self_filter,
        "summary": {
            "frames": len(frames),
            "people_per_frame": np.bincount(counts).tolist() if counts else [],
            "mean_people_per_frame": round(float(np.mean(counts)), 3) if counts else 0.0,
            "view_changed_frames": sum(1 for fr in frames if fr.view_changed),
            "held_people": sum(1 for fr in frames for p in fr.people if p["held_s"] is not None),
        },
        "frames": [
            {
                "stamp_s": round(fr.stamp_s, 9),
                "t_s": fr.t_s,
                "view_changed": fr.view_changed,
                "background": fr.background,
                "people": fr.people,
                **extra,
            }
            for fr, extra in zip(frames, label_frames, strict=True)
        ],
    }
    if label_doc is not None:
        doc["labels"] = label_doc
    doc["detected_in"] = "base frame" if in_base else "cloud frame"
    return DetectOutcome(doc, frames, base_frame if in_base else frame_id)


def _labels(
    bags: BagSet,
    topic: str | None,
    frames: Sequence[FrameDetection],
    in_base: bool,
    frame_id: str,
    reference: BackgroundReference | None,
    resolved: ResolvedPipeline,
) -> tuple[dict[str, Any] | None, list[dict[str, Any]]]:
    """Score the labels of ``topic`` (None: no labels) against the frames' footprints; with a
    reference, also say which lie on the frame's static background."""
    if topic is None:
        return None, [{} for _ in frames]
    msgs = read_labels(bags, topic)
    frames_of = {m.frame_id for m in msgs if m.xy.size}
    if in_base or frames_of - {frame_id}:
        where = "the base frame" if in_base else repr(frame_id)
        raise bag_error(
            bags.source,
            f"--labels {topic}: positions in {sorted(frames_of)}, the people in {where}: "
            "labels must be in the cloud's frame",
        )
    owned = assign_labels(
        msgs,
        np.array([fr.stamp_s for fr in frames]),
        np.array([fr.bag_time_s for fr in frames]),
    )
    on_bg = on_bare = None
    if reference is not None:
        ref = reference

        def on_bg(i: int, xy: FloatArray) -> NDArray[np.bool_]:
            check = frames[i].check
            if check is None:  # the view changed: nothing is known static
                return np.zeros(xy.shape[0], dtype=bool)
            return on_background(ref, xy, check)

        def on_bare(i: int, xy: FloatArray) -> NDArray[np.bool_]:
            check, r = frames[i].check, frames[i].ranges_m
            if check is None or r is None or ref.doc.kind != "scan":
                return np.zeros(xy.shape[0], dtype=bool)
            return on_bare_background(ref, xy, check, r)

    legs = resolved.sensor.legs
    return score(
        owned,
        [fr.ellipses for fr in frames],
        [len(fr.people) for fr in frames],
        topic,
        on_bg,
        legs.step_length_max_m if legs is not None else DEFAULT_STEP_M,
        on_bare,
    )


def plot_detections(
    frames: Sequence[FrameDetection], path: Path, *, frame_id: str, title: str = ""
) -> int:
    """Draw the frames that kept their points: static returns grey, the others coloured by
    time, and every ellipse; written atomically as PNG. -> the number of frames drawn."""
    from ..report.plots import _new_figure, _save

    shown = [fr for fr in frames if fr.points_xy is not None]
    fig, (ax,) = _new_figure(1, title)
    if shown:
        t0, t1 = shown[0].t_s, shown[-1].t_s
        import matplotlib as mpl

        colors = mpl.colormaps["viridis"]
        for fr in shown:
            assert fr.points_xy is not None
            assert fr.static is not None
            xy, st = fr.points_xy, fr.static
            c = colors(0.0 if t1 <= t0 else (fr.t_s - t0) / (t1 - t0))
            ax.scatter(xy[st, 0], xy[st, 1], s=1.5, color="0.75", linewidths=0)
            ax.scatter(xy[~st, 0], xy[~st, 1], s=3.0, color=c, linewidths=0)
            theta = np.linspace(0.0, 2.0 * math.pi, 64)
            for e in fr.ellipses:
                a, b = e.semi_axes
                ca, sa = math.cos(e.angle_rad), math.sin(e.angle_rad)
                x = e.center[0] + a * np.cos(theta) * ca - b * np.sin(theta) * sa
                y = e.center[1] + a * np.cos(theta) * sa + b * np.sin(theta) * ca
                ax.plot(x, y, color=c, linewidth=0.8)
        ax.set_title(
            f"{len(shown)} frame(s), t = {t0:.2f}-{t1:.2f} s: static grey, candidates and "
            "people's footprints coloured by time",
            fontsize=9,
        )
    ax.plot([0.0], [0.0], marker="^", color="k")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(f"x [m] ({frame_id})")
    ax.set_ylabel(f"y [m] ({frame_id})")
    ax.grid(True, linewidth=0.3)
    _save(fig, path)
    return len(shown)
