"""``sensor_msgs/LaserScan`` to points in the scan plane, and back.

Beam ``i`` points at ``theta_i = angle_min + i * angle_increment`` [rad] in the scan frame's XY
plane; its return at range ``r_i`` [m] is ``(r_i cos theta_i, r_i sin theta_i, 0)``. Beams
without a return (NaN, +-Inf) or outside ``[range_min, range_max]`` are dropped, as the
LaserScan message definition says readers must.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import numpy.typing as npt

from svcctl.core.bags.messages import LASERSCAN, make_header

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
