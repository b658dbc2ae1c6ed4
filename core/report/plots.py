r"""Report figures (the paper's Fig. 5 and Fig. 6, a mode comparison) and ``summary.md``.

Figures are drawn on a bare :class:`matplotlib.figure.Figure` with an Agg canvas: no pyplot,
no global state, safe from threads and headless. Each PNG is rendered into memory and written
atomically (:mod:`svcctl.core.files.atomic`).

Input ``columns`` are the simulation timeseries (``t_s``, ``t_col_s``, ``t_stop_s``,
``qd_j``, ``qd_brake_j``, ...), float arrays of equal length. Non-finite samples (inf, NaN) are
never drawn: they leave gaps in the lines.

- Fig. 5 (braking): top, the time to collision :math:`t_{col}` and the stop time
  :math:`t_{stop}` (Eq. 3 at the actual velocity), the braking threshold
  :math:`t_{stop} + \Delta t + t_{acq}` and a vertical line where braking begins
  (first :math:`t_{col} \le t_{stop} + \Delta t + t_{acq}`); bottom, the velocity of the most
  constrained joint inside its safe band :math:`[-|\dot q_{brake}|, |\dot q_{brake}|]` (Eq. 6).
- Fig. 6 (workspace sharing): separation, desired operational velocity, tracking error and
  joints 1 and 3 in their bands; periods where the trajectory is slowed (``time_scale < 1``)
  are shaded.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import NDArray

from ..files.atomic import atomic_write_bytes, atomic_write_text

__all__ = [
    "braking_onset_index",
    "fig6_phases",
    "merge_chatter",
    "most_constrained_joint",
    "plot_compare",
    "plot_fig5",
    "plot_fig6",
    "write_summary_markdown",
]

FloatArray = NDArray[np.float64]

FIGSIZE_IN = (10.0, 7.0)
DPI = 150
#: Fig. 5's time axis is clipped here unless the stop time itself is larger (t_col can be inf).
T_AXIS_CLIP_S = 2.0
BAND_COLOR = "#d62728"
BAND_ALPHA = 0.18
SLOW_COLOR = "#7f7f7f"
SLOW_ALPHA = 0.12
MAX_EVENT_ROWS = 500


# --------------------------------------------------------------------------------------------
# helpers


def _col(columns: Mapping[str, Any], name: str) -> FloatArray | None:
    """The column as a 1-D float array, or None when absent."""
    if name not in columns:
        return None
    return np.asarray(columns[name], dtype=np.float64).reshape(-1)


def _need(columns: Mapping[str, Any], name: str) -> FloatArray:
    arr = _col(columns, name)
    if arr is None:
        raise KeyError(f"timeseries column {name!r} is missing")
    return arr


def _finite(y: FloatArray) -> FloatArray:
    """``y`` with inf replaced by NaN, so matplotlib breaks the line there."""
    out = np.array(y, dtype=np.float64, copy=True)
    out[~np.isfinite(out)] = np.nan
    return out


def _any_finite(y: FloatArray | None) -> bool:
    return y is not None and bool(np.isfinite(y).any())


def _joints(columns: Mapping[str, Any]) -> list[int]:
    """1-based indices j with both ``qd_j`` and ``qd_brake_j`` present."""
    found = []
    j = 1
    while f"qd_{j}" in columns:
        if f"qd_brake_{j}" in columns:
            found.append(j)
        j += 1
    return found


def _new_figure(nrows: int, title: str) -> tuple[Figure, list[Axes]]:
    fig = Figure(figsize=FIGSIZE_IN, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, 1, sharex=True, squeeze=False)[:, 0]
    if title:
        fig.suptitle(title)
    return fig, list(axes)


def _save(fig: Figure, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    atomic_write_bytes(path, buf.getvalue())


def _set_xlim(ax: Axes, t: FloatArray) -> None:
    ft = t[np.isfinite(t)]
    if ft.size >= 2 and ft.max() > ft.min():
        ax.set_xlim(float(ft.min()), float(ft.max()))


def _sym_ylim(ax: Axes, *arrays: FloatArray | None, margin: float = 1.1) -> None:
    vals = [np.abs(a[np.isfinite(a)]) for a in arrays if a is not None]
    peak = max((float(v.max()) for v in vals if v.size), default=0.0)
    lim = peak * margin if peak > 0 else 1.0
    ax.set_ylim(-lim, lim)


def _runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """Inclusive index ranges [i0, i1] of consecutive True samples."""
    if mask.size == 0:
        return []
    m = np.concatenate([[False], mask.astype(bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _slowed_spans(columns: Mapping[str, Any], t: FloatArray) -> list[tuple[float, float]]:
    """Time intervals where ``time_scale < 1`` (each covering its last period)."""
    scale = _col(columns, "time_scale")
    if scale is None or scale.shape != t.shape:
        return []
    with np.errstate(invalid="ignore"):
        mask = np.isfinite(scale) & (scale < 1.0 - 1e-9)
    spans = []
    for i0, i1 in _runs(mask):
        t0 = float(t[i0])
        t1 = float(t[i1 + 1]) if i1 + 1 < t.size else float(t[i1])
        if i1 + 1 >= t.size and t.size >= 2:  # extend the final sample by one period
            t1 += float(t[-1] - t[-2])
        if math.isfinite(t0) and math.isfinite(t1):
            spans.append((t0, t1))
    return spans


def _shade(ax: Axes, spans: Sequence[tuple[float, float]], *, label: bool) -> None:
    for k, (t0, t1) in enumerate(spans):
        ax.axvspan(
            t0,
            t1,
            color=SLOW_COLOR,
            alpha=SLOW_ALPHA,
            linewidth=0,
            label="slowed (time_scale < 1)" if label and k == 0 else None,
        )


def _band(
    ax: Axes,
    t: FloatArray,
    brake: FloatArray,
    *,
    label: str | None,
    edge: str,
    hatch: str | None = None,
) -> None:
    b = np.abs(brake)
    ok = np.isfinite(b) & np.isfinite(t)
    if not ok.any():
        return
    ax.fill_between(
        t,
        -np.where(ok, b, 0.0),
        np.where(ok, b, 0.0),
        where=ok,
        facecolor=BAND_COLOR if hatch is None else "none",
        edgecolor=BAND_COLOR,
        alpha=BAND_ALPHA if hatch is None else 0.45,
        hatch=hatch,
        linewidth=0,
        label=label,
    )
    ax.plot(t, _finite(b), color=edge, linewidth=0.6, alpha=0.7)
    ax.plot(t, -_finite(b), color=edge, linewidth=0.6, alpha=0.7)


# --------------------------------------------------------------------------------------------
# analysis shared with the figures


def braking_onset_index(
    t_col_s: FloatArray, t_stop_s: FloatArray, *, dt_s: float, t_acq_s: float
) -> int | None:
    r"""First sample with :math:`t_{col} \le t_{stop} + \Delta t + t_{acq}`, or None.

    NaN samples never count; an infinite :math:`t_{col}` (nobody in view) never triggers.
    """
    tc = np.asarray(t_col_s, dtype=np.float64)
    ts = np.asarray(t_stop_s, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        hit = np.flatnonzero(tc <= ts + dt_s + t_acq_s)
    return int(hit[0]) if hit.size else None


def most_constrained_joint(columns: Mapping[str, Any]) -> int | None:
    r"""1-based joint whose :math:`|\dot q_j| / |\dot q_{brake,j}|` peaks highest.

    Only samples where the band is actually shrunk count, i.e. :math:`|\dot q_{brake,j}|`
    below its maximum over the run (Eq. 5 saturates at :math:`\dot q_{max,j}`, so that maximum
    is the joint's velocity limit whenever the band ever saturates). If no band ever shrinks,
    the plain peak ratio decides. A zero band with a moving joint counts as an infinite ratio.
    Peaks equal to within 1e-6 (several joints riding their bands) are separated by the mean ratio
    over the same samples, then by the lower index.
    Returns None when no joint has both ``qd_j`` and ``qd_brake_j``.
    """
    joints = _joints(columns)
    if not joints:
        return None
    constrained: dict[int, tuple[float, float]] = {}
    overall: dict[int, tuple[float, float]] = {}
    for j in joints:
        qd = np.abs(_need(columns, f"qd_{j}"))
        b = np.abs(_need(columns, f"qd_brake_{j}"))
        if qd.shape != b.shape:
            continue
        ok = np.isfinite(qd) & np.isfinite(b)
        if not ok.any():
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(b > 0, qd / np.where(b > 0, b, 1.0), np.where(qd > 0, np.inf, 0.0))
        overall[j] = _peak_and_mean(ratio[ok])
        bmax = float(b[ok].max())
        shrunk = ok & (b < bmax * (1.0 - 1e-9))
        if shrunk.any():
            constrained[j] = _peak_and_mean(ratio[shrunk])
    pool = constrained or overall
    if not pool:
        return joints[0]
    return max(pool, key=lambda k: (*pool[k], -k))


def _peak_and_mean(ratio: FloatArray) -> tuple[float, float]:
    """(peak rounded to 1e-6, mean with inf capped at 1e6) of the utilisation ratios."""
    peak = float(ratio.max())
    peak = peak if math.isinf(peak) else round(peak, 6)
    return peak, float(np.minimum(ratio, 1e6).mean())


# --------------------------------------------------------------------------------------------
# figures


def plot_fig5(
    columns: Mapping[str, NDArray[np.float64]],
    path: Path,
    *,
    joint: int | None = None,
    t_acq_s: float,
    dt_s: float,
    title: str = "",
    braking_began_s: Sequence[float] | None = None,
    joint_names: Sequence[str] | None = None,
) -> None:
    r"""The paper's Fig. 5: time to collision vs stop time, and the critical joint in its band.

    ``joint`` is 1-based; None picks :func:`most_constrained_joint`. Needs ``t_s``, ``t_col_s``
    and ``t_stop_s``; the bottom panel needs ``qd_j`` and ``qd_brake_j``. ``braking_began_s``:
    the run's ``braking_began`` events (the first period a safe bound limits the robot), drawn
    as the braking lines so the figure and the events agree; without them, the first sample
    with :math:`t_{col} \le t_{stop} + \Delta t + t_{acq}` (:func:`braking_onset_index`).
    ``joint_names`` label the joint by name.
    """
    t = _need(columns, "t_s")
    t_col = _need(columns, "t_col_s")
    t_stop = _need(columns, "t_stop_s")
    threshold = t_stop + dt_s + t_acq_s
    if joint is None:
        joint = most_constrained_joint(columns)
    elif f"qd_{joint}" not in columns or f"qd_brake_{joint}" not in columns:
        raise KeyError(f"joint {joint}: columns qd_{joint} / qd_brake_{joint} are missing")

    fig, (ax_t, ax_q) = _new_figure(2, title)
    onset = braking_onset_index(t_col, t_stop, dt_s=dt_s, t_acq_s=t_acq_s)

    # top: t_col (blue), t_stop (red), threshold (dashed)
    fin_thr = threshold[np.isfinite(threshold)]
    y_top = max(T_AXIS_CLIP_S, 1.15 * float(fin_thr.max()) if fin_thr.size else 0.0)
    ax_t.plot(
        t, _finite(t_col), color="tab:blue", linewidth=1.4, label=r"time to collision $t_{col}$"
    )
    with np.errstate(invalid="ignore"):
        off_scale = np.where(t_col > y_top, y_top, np.nan)
    if np.isfinite(off_scale).any():
        ax_t.plot(
            t,
            off_scale,
            color="tab:blue",
            linewidth=2.5,
            linestyle=":",
            clip_on=False,
            label=rf"$t_{{col}}$ > {y_top:.3g} s (off scale / inf)",
        )
    ax_t.plot(
        t, _finite(t_stop), color="tab:red", linewidth=1.4, label=r"stop time $t_{stop}$ (Eq. 3)"
    )
    ax_t.plot(
        t,
        _finite(threshold),
        color="tab:red",
        linewidth=1.0,
        linestyle="--",
        label=rf"$t_{{stop}} + \Delta t + t_{{acq}}$ ($\Delta t$={dt_s * 1e3:.3g} ms, "
        rf"$t_{{acq}}$={t_acq_s * 1e3:.3g} ms)",
    )
    ax_t.set_ylim(0.0, y_top)
    ax_t.set_ylabel("time [s]")
    ax_t.grid(True, alpha=0.3)

    # bottom: the joint in its band
    if joint is not None:
        qd = _need(columns, f"qd_{joint}")
        brake = _need(columns, f"qd_brake_{joint}")
        _band(
            ax_q,
            t,
            brake,
            label=rf"safe band $\pm|\dot q_{{brake,{joint}}}|$ (Eq. 5-6)",
            edge=BAND_COLOR,
        )
        ax_q.plot(t, _finite(qd), color="tab:blue", linewidth=1.4, label=rf"$\dot q_{{{joint}}}$")
        _sym_ylim(ax_q, qd, brake)
        ax_q.set_ylabel(f"joint {joint} velocity [rad/s]")
    else:
        ax_q.text(0.5, 0.5, "no joint velocity data", transform=ax_q.transAxes, ha="center")
        ax_q.set_ylabel("joint velocity [rad/s]")
    ax_q.grid(True, alpha=0.3)
    ax_q.set_xlabel("time [s]")

    if braking_began_s is not None:
        onsets = [float(x) for x in braking_began_s if math.isfinite(float(x))]
    elif onset is not None and math.isfinite(float(t[onset])):
        onsets = [float(t[onset])]
    else:
        onsets = []
    for n, t_on in enumerate(onsets):
        for k, ax in enumerate((ax_t, ax_q)):
            label = None
            if k == 0 and n == 0:
                first = f"braking began (t = {t_on:.3f} s"
                label = first + (f", {len(onsets)} times)" if len(onsets) > 1 else ")")
            ax.axvline(t_on, color="k", linewidth=1.0, label=label)
    if joint is not None and joint_names is not None and joint - 1 < len(joint_names):
        ax_q.set_ylabel(f"{joint_names[joint - 1]} velocity [rad/s]")
    _set_xlim(ax_t, t)
    _outside_legend(ax_t)
    _outside_legend(ax_q)
    _save(fig, path)


def _outside_legend(ax: Axes, ncols: int = 1) -> None:
    """The legend beside the axes (never over the data)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(
            loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0,
            ncols=ncols,
        )  # fmt: skip


#: A "full speed" phase shorter than this between two others is a pause, not a phase [s].
MIN_PHASE_S = 1.0
_COLOURS = {
    "full speed": "#2ca02c",
    "approach: braking": "#ff7f0e",
    "stopped": "#d62728",
    "close work, slowed": "#9467bd",
}


def fig6_phases(
    events: Sequence[Mapping[str, Any]], t_end_s: float
) -> list[tuple[float, float, str, str]]:
    """The paper's phases (Fig. 6) from the run's events, as ``(start_s, end_s, label, colour)``:
    full speed; ``approach: braking`` (the first braking after full speed); ``stopped``;
    ``close work, slowed`` (resumed, or braking again, after a stop); full speed again once
    braking is released. Stop/resume chatter (:func:`merge_chatter`) and full-speed pauses
    shorter than ``MIN_PHASE_S`` do not open a phase."""
    marks: list[tuple[float, str]] = [(0.0, "full speed")]
    stopped_once = False
    for ev in merge_chatter(events):
        kind = str(ev.get("kind", ""))
        t = float(ev.get("t_s", 0.0))
        if kind.endswith("then stop/resume chatter"):
            kind = str(ev.get("ends"))
            t = float(ev.get("until_s", t))
        if not 0.0 <= t <= t_end_s:
            continue
        label = {
            "braking_began": "close work, slowed" if stopped_once else "approach: braking",
            "stopped": "stopped",
            "resumed": "close work, slowed",
            "braking_released": "full speed",
        }.get(kind)
        if kind == "stopped":
            stopped_once = True
        if label is not None:
            marks.append((t, label))
    spans = [
        (t0, marks[k + 1][0] if k + 1 < len(marks) else t_end_s, label)
        for k, (t0, label) in enumerate(marks)
    ]
    kept: list[tuple[float, float, str]] = []
    for k, (t0, t1, label) in enumerate(spans):
        pause = label == "full speed" and 0 < k < len(spans) - 1 and t1 - t0 < MIN_PHASE_S
        if t1 <= t0 or pause:
            continue
        if kept and (kept[-1][2] == label or kept[-1][1] < t0):
            a, _, lab = kept.pop()
            if lab == label:
                kept.append((a, t1, label))
                continue
            kept.append((a, t0, lab))
        kept.append((t0, t1, label))
    return [(a, b, lab, _COLOURS[lab]) for a, b, lab in kept]


def plot_fig6(
    columns: Mapping[str, NDArray[np.float64]],
    path: Path,
    *,
    title: str = "",
    events: Sequence[Mapping[str, Any]] | None = None,
    joint_names: Sequence[str] | None = None,
) -> None:
    """The paper's Fig. 6: separation, v_des, tracking error, joints 1 and 3 in their bands.

    Any missing column leaves its panel empty; slowed periods (``time_scale < 1``) are shaded;
    with the run's ``events``, the paper's phases (:func:`fig6_phases`) are marked along the
    top and by vertical lines.
    """
    t = _need(columns, "t_s")
    fig, (ax_s, ax_v, ax_e, ax_q) = _new_figure(4, title)
    spans = _slowed_spans(columns, t)
    for k, ax in enumerate((ax_s, ax_v, ax_e, ax_q)):
        _shade(ax, spans, label=k == 0)
        ax.grid(True, alpha=0.3)
    ft = t[np.isfinite(t)]
    if events and ft.size:
        for k, (t0, t1, label, colour) in enumerate(fig6_phases(events, float(ft.max()))):
            ax_s.axvspan(t0, t1, ymin=0.94, ymax=1.0, color=colour, alpha=0.6, linewidth=0)
            if t1 - t0 >= 0.08 * (float(ft.max()) - float(ft.min())):
                ax_s.text(
                    0.5 * (t0 + t1), 1.02, label, transform=ax_s.get_xaxis_transform(),
                    ha="center", va="bottom", fontsize=7,
                )  # fmt: skip
            if k:
                for ax in (ax_s, ax_v, ax_e, ax_q):
                    ax.axvline(t0, color=colour, linewidth=0.8, linestyle=":")

    sep = _col(columns, "separation_m")
    sep_true = _col(columns, "separation_true_m")
    if _any_finite(sep):
        assert sep is not None
        ax_s.plot(t, _finite(sep), color="tab:blue", linewidth=1.3, label="used by controller")
    if _any_finite(sep_true):
        assert sep_true is not None
        ax_s.plot(t, _finite(sep_true), color="k", linewidth=1.0, linestyle="--", label="true")
    ax_s.set_ylabel("separation [m]")
    ax_s.set_ylim(bottom=0.0)

    v_des = _col(columns, "v_des_m_s")
    if _any_finite(v_des):
        assert v_des is not None
        ax_v.plot(t, _finite(v_des), color="tab:green", linewidth=1.3, label=r"$v_{des}$")
    ax_v.set_ylabel(r"$v_{des}$ [m/s]")

    err = _col(columns, "tracking_error_m")
    if _any_finite(err):
        assert err is not None
        ax_e.plot(t, _finite(err) * 1e3, color="tab:purple", linewidth=1.3, label="tracking error")
    ax_e.set_ylabel("tracking error [mm]")
    ax_e.set_ylim(bottom=0.0)

    plotted: list[FloatArray] = []
    for j, color, hatch in ((1, "tab:blue", None), (3, "tab:orange", "///")):
        qd = _col(columns, f"qd_{j}")
        brake = _col(columns, f"qd_brake_{j}")
        if brake is not None:
            _band(
                ax_q,
                t,
                brake,
                label=rf"safe band $\pm|\dot q_{{brake,{j}}}|$",
                edge=color,
                hatch=hatch,
            )
            plotted.append(brake)
        if qd is not None:
            ax_q.plot(t, _finite(qd), color=color, linewidth=1.3, label=rf"$\dot q_{{{j}}}$")
            plotted.append(qd)
    _sym_ylim(ax_q, *plotted)
    ax_q.set_ylabel("joint velocity [rad/s]")
    ax_q.set_xlabel("time [s]")

    if joint_names is not None and len(joint_names) >= 3:
        ax_q.set_ylabel(f"{joint_names[0]}, {joint_names[2]}\nvelocity [rad/s]")
    _set_xlim(ax_s, t)
    for ax in (ax_s, ax_v, ax_e, ax_q):
        _outside_legend(ax)
    _save(fig, path)


def plot_compare(
    runs: Mapping[str, Mapping[str, NDArray[np.float64]]], path: Path, title: str = ""
) -> None:
    """Several controller modes on one scenario: separation, task progress, v_des per mode.

    ``runs`` maps a mode label to its timeseries columns; the separation panel shows the true
    separation of the first run (``separation_m`` when it has no true one).
    """
    if not runs:
        raise ValueError("plot_compare needs at least one run")
    fig, (ax_s, ax_p, ax_v) = _new_figure(3, title)
    first_name, first = next(iter(runs.items()))
    t0 = _need(first, "t_s")
    sep = _col(first, "separation_true_m")
    label = f"true separation ({first_name})"
    if not _any_finite(sep):
        sep, label = _col(first, "separation_m"), f"separation used ({first_name})"
    if sep is not None and _any_finite(sep):
        ax_s.plot(t0, _finite(sep), color="k", linewidth=1.2, label=label)
        ax_s.legend(loc="upper right", fontsize=8)
    ax_s.set_ylabel("separation [m]")
    ax_s.set_ylim(bottom=0.0)

    t_min, t_max = math.inf, -math.inf
    for k, (name, cols) in enumerate(runs.items()):
        t = _need(cols, "t_s")
        ft = t[np.isfinite(t)]
        if ft.size:
            t_min, t_max = min(t_min, float(ft.min())), max(t_max, float(ft.max()))
        color = f"C{k % 10}"
        prog = _col(cols, "task_progress")
        if prog is not None:
            ax_p.plot(t, _finite(prog), color=color, linewidth=1.3, label=name)
        v = _col(cols, "v_des_m_s")
        if v is not None:
            ax_v.plot(t, _finite(v), color=color, linewidth=1.3, label=name)
    ax_p.set_ylabel("task progress [0..1]")
    ax_p.set_ylim(-0.02, 1.05)
    ax_v.set_ylabel(r"$v_{des}$ [m/s]")
    ax_v.set_xlabel("time [s]")
    for ax in (ax_s, ax_p, ax_v):
        ax.grid(True, alpha=0.3)
    for ax in (ax_p, ax_v):
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize=8)
    if math.isfinite(t_min) and t_max > t_min:
        ax_s.set_xlim(t_min, t_max)
    _save(fig, path)


# --------------------------------------------------------------------------------------------
# summary.md

#: (key, label, unit, scale, decimals) for the key-figures table, in order.
_SUMMARY_ROWS: tuple[tuple[str, str, str, float, int], ...] = (
    ("violations", "Violation periods", "periods", 1.0, 0),
    ("first_violation_s", "First violation", "s", 1.0, 3),
    ("complete", "Run complete", "", 1.0, 0),
    ("duration_s", "Duration", "s", 1.0, 2),
    ("cycles", "Control periods", "", 1.0, 0),
    ("min_separation_m", "Min separation (true)", "m", 1.0, 3),
    ("min_measured_separation_m", "Min separation (measured)", "m", 1.0, 3),
    ("min_time_to_collision_s", "Min time to collision", "s", 1.0, 3),
    ("max_stop_time_s", "Max stop time (Eq. 3, actual velocity)", "s", 1.0, 3),
    ("max_braking_rollout_s", "Max braking roll-out (monitor)", "s", 1.0, 3),
    ("max_tracking_error_m", "Max tracking error", "mm", 1e3, 2),
    ("rms_tracking_error_m", "RMS tracking error", "mm", 1e3, 2),
    ("rate_limiter_clipped_cycles", "Rate-limiter clipped periods", "periods", 1.0, 0),
    ("braking_fallbacks", "Braking fallbacks", "periods", 1.0, 0),
    ("out_of_order_skipped", "Out-of-order messages skipped", "", 1.0, 0),
)
#: Stop/resume events closer than this are chatter, merged into one summary.md row [s].
CHATTER_S = 0.1


def _fmt(value: Any, scale: float = 1.0) -> str:
    """A table cell: None/NaN as n/a, inf as ∞, bools as yes/no, floats to 4 significant."""
    if value is None:
        return "n/a"
    if isinstance(value, bool | np.bool_):
        return "yes" if value else "no"
    if isinstance(value, int | np.integer):
        return str(int(value)) if scale == 1.0 else _fmt(float(value), scale)
    if isinstance(value, float | np.floating):
        x = float(value)
        if math.isnan(x):
            return "n/a"
        if math.isinf(x):
            return "∞" if x > 0 else "-∞"
        x *= scale
        return f"{x:.4g}" if abs(x) >= 1e-3 or x == 0 else f"{x:.3e}"
    if isinstance(value, list | tuple):
        if not value:
            return "none"
        return "; ".join(_fmt(v) for v in value)
    if isinstance(value, Mapping):
        return ", ".join(f"{k}={_fmt(v)}" for k, v in value.items()) or "none"
    return str(value)


def _cell(text: str) -> str:
    """Escape a markdown table cell."""
    return text.replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    out = ["| " + " | ".join(_cell(h) for h in header) + " |"]
    out.append("|" + "|".join(" --- " for _ in header) + "|")
    out += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return out


def _verdict(summary: Mapping[str, Any]) -> list[str]:
    """The verdict headline (summary.md's first line) and its reasons, one bullet each."""
    from ..run.verdict import HEADLINES, verdict_reasons

    computed, why = verdict_reasons(summary)
    v = str(summary.get("verdict") or computed)
    reasons = list(summary.get("verdict_reasons") or why)
    lines = [f"# Verdict: {HEADLINES.get(v, v.upper())}", ""]
    lines += [f"- {r}" for r in reasons]
    return lines + ([""] if reasons else [])


def _num(value: Any, decimals: int, scale: float = 1.0) -> str:
    """A number rounded to ``decimals`` places (n/a, ∞ kept)."""
    if value is None or isinstance(value, bool):
        return _fmt(value)
    if isinstance(value, int | float | np.integer | np.floating):
        x = float(value)
        if not math.isfinite(x):
            return _fmt(x)
        return f"{x * scale:.{decimals}f}"
    return _fmt(value)


def merge_chatter(
    events: Sequence[Mapping[str, Any]], within_s: float = CHATTER_S
) -> list[dict[str, Any]]:
    """Events with each run of ``stopped`` / ``resumed`` closer than ``within_s`` merged into
    one ``stop/resume chatter`` event (first time, last time, count); the others unchanged."""
    out: list[dict[str, Any]] = []
    i = 0
    evs = list(events)
    while i < len(evs):
        e = evs[i]
        if e.get("kind") in ("stopped", "resumed"):
            j = i
            while (
                j + 1 < len(evs)
                and evs[j + 1].get("kind") in ("stopped", "resumed")
                and float(evs[j + 1]["t_s"]) - float(evs[j]["t_s"]) < within_s
            ):
                j += 1
            if j > i:
                last = evs[j]
                out.append(
                    {
                        "t_s": e["t_s"],
                        "kind": f"{e['kind']}, then stop/resume chatter",
                        "until_s": last["t_s"],
                        "events": j - i + 1,
                        "ends": last["kind"],
                    }
                )
                i = j + 1
                continue
        out.append(dict(e))
        i += 1
    return out


def _when(a: Mapping[str, Any]) -> str:
    t0, t1 = a.get("start_s"), a.get("end_s")
    if t0 is None:
        return "n/a"
    if t1 is None or abs(float(t1) - float(t0)) < 5e-4:
        return f"{float(t0):.3f} s"
    return f"{float(t0):.3f}–{float(t1):.3f} s"


def write_summary_markdown(report: Mapping[str, Any], path: Path, plots: list[str]) -> None:
    """Write the human-readable ``summary.md`` for a report dict (see ``report.build_report``).

    The first line is the verdict; then what was run and judged against, the assumptions,
    coverage, task usefulness, key figures (rounded, with units), sensing accuracy, events
    (stop/resume chatter merged), the worst-case stop time per joint, and the plots
    (``plots``: image file names relative to ``path``'s folder, embedded in order).
    """
    summary: Mapping[str, Any] = report.get("summary") or {}
    stop: Mapping[str, Any] = report.get("stop_time") or {}
    events: Sequence[Mapping[str, Any]] = report.get("events") or []
    workspace: Mapping[str, Any] = report.get("workspace") or {}
    pipeline: Mapping[str, Any] = report.get("pipeline") or {}
    replay: Mapping[str, Any] = report.get("replay") or report.get("audit") or {}

    name = pipeline.get("name")
    lines = _verdict(summary)
    lines += [f"## svcctl run summary{f': {name}' if name else ''}", ""]

    info: list[tuple[str, str]] = []
    if replay:
        bags = replay.get("bags") or [replay.get("source")]
        info.append(("Recording", ", ".join(str(b) for b in bags)))
        topic = replay.get("topic") or replay.get("cloud_topic")
        info.append(("Cloud topic", _fmt(topic)))
        if "joint_states_topic" in replay:
            info.append(("Joint-state topic", _fmt(replay.get("joint_states_topic"))))
        info.append(("Sensor profile", _fmt(replay.get("sensor_choice") or pipeline.get("sensor"))))
        info.append(
            (
                "Judged against",
                _fmt(
                    replay.get("judged_against")
                    or "the measured separation (no ground truth in a recording)"
                ),
            )
        )
    else:
        for key, label in (("sensor", "Sensor profile"), ("scenario", "Scenario")):
            if pipeline.get(key) is not None:
                info.append((label, _fmt(pipeline.get(key))))
        if "summary" in report and summary.get("coverage") is not None:
            info.append(
                (
                    "Judged against",
                    "the true separation of the scripted person (synthetic run)",
                )
            )
    if pipeline.get("robot") is not None:
        info.append(("Robot", _fmt(pipeline.get("robot"))))
    for role, name in (pipeline.get("parts") or {}).items():
        info.append((f"NOT SHIPPED: {role}", f"`{name}` (this verdict is about that part)"))
    if pipeline.get("mode") is not None:
        info.append(("Controller mode", _fmt(pipeline.get("mode"))))
    if "dt_s" in pipeline:
        info.append(("Control period Δt", f"{_num(pipeline.get('dt_s'), 1, 1e3)} ms"))
    if "t_acq_s" in pipeline:
        info.append(("Sensor latency t_acq", f"{_num(pipeline.get('t_acq_s'), 1, 1e3)} ms"))
    if "v_h_m_s" in pipeline:
        info.append(("Human speed v_h", f"{_num(pipeline.get('v_h_m_s'), 2)} m/s"))
    if workspace:
        c = workspace.get("center_xy")
        ctr = (
            f"({_num(c[0], 3)}, {_num(c[1], 3)})"
            if isinstance(c, list | tuple) and len(c) == 2
            else _fmt(c)
        )
        info.append(
            ("Workspace circle", f"center {ctr} m, radius {_num(workspace.get('radius_m'), 3)} m")
        )
    if summary.get("braking_start_distance_m") is not None:
        info.append(
            (
                "Braking start distance (full speed)",
                f"{_num(summary.get('braking_start_distance_m'), 3)} m",
            )
        )
    if info:
        lines += ["### What was run", "", *_table(("item", "value"), info), ""]

    lines += ["### Assumptions", ""]
    assumptions = list(summary.get("assumptions") or [])
    if assumptions:
        a_rows = []
        for a in assumptions:
            unit = str(a.get("unit") or "")
            a_rows.append(
                (
                    _fmt(a.get("kind")),
                    _when(a),
                    f"{_num(a.get('value'), 3)} {unit}".strip(),
                    f"{_num(a.get('limit'), 3)} {unit}".strip(),
                    _fmt(a.get("message")),
                )
            )
        lines += _table(("assumption", "when", "observed", "assumed", "detail"), a_rows)
    elif summary.get("assumption_violations"):
        lines += [f"- {m}" for m in summary["assumption_violations"]]
    else:
        lines.append("Every assumption checked held.")
    lines.append("")

    cov = summary.get("coverage")
    if isinstance(cov, Mapping) and cov:
        lines += ["### Coverage", ""]
        labels = {
            "captures": ("Sensor captures", "", 0),
            "captures_in_view": ("Captures with the person in reach and field of view", "", 0),
            "unseen_in_view_s": ("Time unseen while in reach and field of view", "s", 3),
            "first_in_view_s": ("First fully in view", "s", 3),
            "first_detection_s": ("First detected", "s", 3),
            "first_detection_true_separation_m": ("True separation at first detection", "m", 3),
            "frames": ("Frames", "", 0),
            "frames_with_a_person": ("Frames with a person", "", 0),
            "first_detection_measured_separation_m": (
                "Measured separation at first detection",
                "m",
                3,
            ),
        }
        c_rows = [
            (label, _num(cov[k], d), unit) for k, (label, unit, d) in labels.items() if k in cov
        ]
        lines += [*_table(("quantity", "value", "unit"), c_rows), ""]

    task = summary.get("task_usefulness")
    if isinstance(task, Mapping) and task:
        lines += ["### Task", ""]
        comp = task.get("task_completion")
        t_rows = [
            ("Task completion", _num(comp, 1, 100.0), "%"),
            ("Task time", _num(task.get("task_time_s"), 2), "s"),
            ("Nominal task time (nobody around)", _num(task.get("nominal_task_time_s"), 2), "s"),
            ("Time lost", _num(task.get("time_lost_s"), 2), "s"),
        ]
        if "max_joint_speed_rad_s" in task:
            t_rows.append(("Max joint speed", _num(task.get("max_joint_speed_rad_s"), 3), "rad/s"))
        lines += _table(("quantity", "value", "unit"), t_rows)
        if task.get("flag"):
            lines += ["", f"**{task['flag']}**"]
        lines.append("")

    k_rows = []
    for key, label, unit, scale, dec in _SUMMARY_ROWS:
        if key in summary:
            k_rows.append((label, _num(summary[key], dec, scale), unit))
    if k_rows:
        lines += ["### Key figures", "", *_table(("quantity", "value", "unit"), k_rows), ""]

    sensing = summary.get("sensing")
    if isinstance(sensing, Mapping) and sensing:
        lines += ["### Sensing accuracy (person within 1 m)", ""]
        srows = [("Frames", _num(sensing.get("frames_within_1m"), 0), "")]
        for key, label in (
            ("median_abs_error_m", "Median absolute error"),
            ("worst_abs_error_m", "Worst absolute error"),
            ("worst_over_m", "Worst overstatement (measured above true)"),
            ("tolerance_m", "Stated tolerance Z_d"),
        ):
            if key in sensing:
                srows.append((label, _num(sensing[key], 3), "m"))
        if "within_tolerance" in sensing:
            srows.append(("Within tolerance", _fmt(sensing["within_tolerance"]), ""))
        lines += [*_table(("quantity", "value", "unit"), srows), ""]

    lines += ["### Events", ""]
    merged = merge_chatter(events)
    if merged:
        ev_rows = []
        for ev in merged[:MAX_EVENT_ROWS]:
            detail = ", ".join(
                f"{k}={_num(v, 3) if isinstance(v, float) else _fmt(v)}"
                for k, v in ev.items()
                if k not in ("t_s", "kind")
            )
            ev_rows.append((_num(ev.get("t_s"), 3), _fmt(ev.get("kind")), detail))
        lines += _table(("t [s]", "event", "details"), ev_rows)
        if len(merged) > MAX_EVENT_ROWS:
            lines.append(f"\n… {len(merged) - MAX_EVENT_ROWS} more events in report.json")
        lines += [
            "",
            "*braking_began*: the first period a safe bound (Eq. 5-6) limits the robot, as in "
            "Fig. 5; stop/resume events closer than "
            f"{CHATTER_S * 1e3:.0f} ms are merged (report.json lists each).",
        ]
    else:
        lines.append("No events.")
    lines.append("")

    lines += ["### Worst-case stop time (Eq. 3 at full speed)", ""]
    per_joint = stop.get("per_joint_worst_case_s")
    limiting = stop.get("limiting_joint")
    joint_names = list(stop.get("joints") or [])
    if isinstance(per_joint, list | tuple) and per_joint:
        st_rows = []
        for i, v in enumerate(per_joint, start=1):
            jn = joint_names[i - 1] if i - 1 < len(joint_names) else f"joint {i}"
            limiting_here = jn == limiting if joint_names else v == stop.get("worst_case_s")
            mark = " (limiting)" if limiting_here else ""
            st_rows.append((f"{jn}{mark}", _num(v, 3)))
        lines += _table(("joint", "worst-case t_stop [s]"), st_rows)
        lines.append("")
    lines.append(
        f"Limiting joint: {_fmt(limiting)}; worst case: {_num(stop.get('worst_case_s'), 3)} s"
    )
    lines.append("")

    if plots:
        lines += ["### Plots", ""]
        for p in plots:
            lines += [f"![{p}]({p})", ""]

    atomic_write_text(path, "\n".join(lines).rstrip("\n") + "\n")
