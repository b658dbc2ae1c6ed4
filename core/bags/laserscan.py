"""``sensor_msgs/LaserScan`` to points in the scan plane, and back.

Beam ``i`` points at ``theta_i = angle_min + i * angle_increment`` [rad] in the scan frame's XY
plane; its return at range ``r_i`` [m] is ``(r_i cos theta_i, r_i sin theta_i, 0)``.

What a beam without a return says (:func:`scan_to_rays`, the reader's decoding), after REP 117
("Informational Distance Measurements", ros.org/reps/rep-0117.html):

- ``+inf``: *no return*, "no information within the useful range of the sensor but likely no
  object within range": the beam observed free space up to ``range_max``. It becomes the
  point at ``range_max * (1 + 1e-6)`` along the beam, which perception never clusters (it is
  beyond the range) and the unobserved-floor rule counts as free up to the range
  (:mod:`svcctl.core.perception.visibility`);
- ``NaN`` (an erroneous measurement), ``-inf`` (too close to measure: something may block the
  beam), and any finite range outside ``[range_min, range_max]`` (the message definition says
  such values are to be discarded; legacy drivers use 0 or codes below ``range_min`` for
  errors, and a finite value beyond ``range_max`` is no REP 117 code): the beam observed
  *nothing*, an all-NaN point. A covered or blinded scanner therefore shows as invalid beams,
  never as free space;
- except where no leg fits between the valid beams around an invalid run
  (:func:`bridge_invalid_runs`): a real scanner drops single beams (the leg_tracker demo:
  3.5 per scan, mostly one beam between two ``+inf``), and a one-beam strip of "unobserved"
  floor 3 cm wide, reaching into the room, is no place a person can stand unseen.

:func:`scan_to_points` keeps only the returns (the message definition's reading).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import numpy.typing as npt

from .messages import LASERSCAN, make_header

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

Points = npt.NDArray[np.float32]


class LaserScanLike(Protocol):
    """The parts of ``sensor_msgs/LaserScan`` the decoder reads (any typestore's class)."""

    @property
    def angle_min(self) -> float: ...
    @property
    def angle_increment(self) -> float: ...
    @property
    def range_min(self) -> float: ...
    @property
    def range_max(self) -> float: ...
    @property
    def ranges(self) -> npt.NDArray[np.float32] | Sequence[float]: ...


def scan_valid_mask(msg: LaserScanLike) -> npt.NDArray[np.bool_]:
    """Which beams returned: finite and inside ``[range_min, range_max]``; shape ``(n_beams,)``."""
    r = np.asarray(msg.ranges, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        return np.isfinite(r) & (r >= float(msg.range_min)) & (r <= float(msg.range_max))


def scan_ranges(msg: LaserScanLike) -> Points:
    """The beams' ranges [m] as float32 ``(n_beams,)``, NaN where :func:`scan_valid_mask` says
    the beam has no return."""
    r = np.asarray(msg.ranges, dtype=np.float32).copy()
    r[~scan_valid_mask(msg)] = np.nan
    return r


def scan_to_points(msg: LaserScanLike) -> Points:
    """The returns of ``msg`` as float32 ``(M, 3)`` points [m] in the scan frame (z = 0)."""
    r = np.asarray(msg.ranges, dtype=np.float64)
    keep = scan_valid_mask(msg)
    theta = float(msg.angle_min) + np.arange(r.size, dtype=np.float64) * float(msg.angle_increment)
    rk, tk = r[keep], theta[keep]
    out = np.zeros((rk.size, 3), dtype=np.float32)
    out[:, 0] = rk * np.cos(tk)
    out[:, 1] = rk * np.sin(tk)
    return out


#: A no-return beam (``+inf``) becomes the point this factor beyond ``range_max`` (float32-safe).
NO_RETURN_FACTOR = 1.0 + 1e-6


#: A leg is at least this wide [m] at a scanner's height: the detection capability of safety
#: laser scanners for leg detection (70 mm, IEC 61496-3 and ISO 13855's leg-detection case).
LEG_WIDTH_M = 0.07


def bridge_invalid_runs(
    ranges: npt.NDArray[np.float64],
    far: npt.NDArray[np.bool_],
    angle_increment: float,
    range_max: float,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
    """Fill the runs of invalid beams no leg fits through -> (ranges, no-return mask).

    ``ranges`` (n,) [m]: a return, or NaN (no return or invalid); ``far`` (n,): no return
    (``+inf``). A run of ``k`` invalid beams (NaN and not ``far``) between two valid beams
    (a return, or ``far``) is observed up to ``rho_f``, the nearer of the two's free distances
    (a return's range; ``range_max`` for ``far``), when the two are at most
    :data:`LEG_WIDTH_M` apart there, ``(k + 1) * |angle_increment| * rho_f <= LEG_WIDTH_M``: a
    leg standing in the gap within ``rho_f`` crosses one of them. The run then takes the nearer
    neighbour's reading: no return (``far``), or a return at ``rho_f`` (the object that
    neighbour hit, one beam wider: only conservative). Runs at either end of the scan, and
    wider gaps, stay invalid.
    """
    r = ranges.copy()
    far = far.copy()
    n = r.size
    ok = np.isfinite(r) | far
    free = np.where(far, range_max, r)
    step = abs(float(angle_increment))
    i = 0
    while i < n:
        if ok[i]:
            i += 1
            continue
        j = i
        while j < n and not ok[j]:
            j += 1
        if i > 0 and j < n:
            near = i - 1 if free[i - 1] <= free[j] else j
            rho_f = float(free[near])
            if (j - i + 1) * step * rho_f <= LEG_WIDTH_M:
                if far[near]:
                    far[i:j] = True
                else:
                    r[i:j] = rho_f
        i = j
    return r, far


def scan_to_rays(msg: LaserScanLike) -> Points:
    """Every beam of ``msg`` as one organized row float32 ``(1, n_beams, 3)`` [m], scan frame
    (z = 0): a return at its point, ``+inf`` at ``range_max * NO_RETURN_FACTOR`` along the beam,
    every other beam all-NaN, runs of invalid beams no leg fits through bridged
    (module docstring: REP 117, :func:`bridge_invalid_runs`)."""
    r = np.asarray(msg.ranges, dtype=np.float64)
    r, far = bridge_invalid_runs(
        np.where(scan_valid_mask(msg), r, np.nan),
        np.isposinf(r),
        float(msg.angle_increment),
        float(msg.range_max),
    )
    r[far] = float(msg.range_max) * NO_RETURN_FACTOR
    theta = float(msg.angle_min) + np.arange(r.size, dtype=np.float64) * float(msg.angle_increment)
    out = np.zeros((1, r.size, 3), dtype=np.float32)
    out[0, :, 0] = r * np.cos(theta)
    out[0, :, 1] = r * np.sin(theta)
    out[0, :, 2] = np.where(np.isnan(r), np.nan, 0.0)
    return out


def encode_laserscan(
    ranges: npt.ArrayLike,
    *,
    typestore: Typestore,
    stamp_ns: int,
    frame_id: str,
    angle_min: float,
    angle_increment: float,
    range_min: float,
    range_max: float,
    scan_time: float = 0.0,
    time_increment: float = 0.0,
) -> Any:
    """A ``sensor_msgs/msg/LaserScan`` of ``typestore``; ``ranges`` [m] one per beam.

    ``angle_max = angle_min + (n - 1) * angle_increment`` [rad]; intensities are left empty.

    Raises:
        ValueError: ``ranges`` is not one-dimensional.
    """
    r = np.asarray(ranges, dtype=np.float32)
    if r.ndim != 1:
        raise ValueError(f"ranges must be one-dimensional, not shape {r.shape}")
    return typestore.types[LASERSCAN](
        header=make_header(typestore, stamp_ns, frame_id),
        angle_min=float(angle_min),
        angle_max=float(angle_min + max(r.size - 1, 0) * angle_increment),
        angle_increment=float(angle_increment),
        time_increment=float(time_increment),
        scan_time=float(scan_time),
        range_min=float(range_min),
        range_max=float(range_max),
        ranges=r,
        intensities=np.zeros(0, dtype=np.float32),
    )
