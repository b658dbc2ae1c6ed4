"""Point-level sensor faults on clouds: lost points (``nan_points``) and clutter.

Pure functions of the cloud and a seeded ``numpy.random.Generator``; the input is never
modified. Clouds are organized (H, W, 3), NaN for no return, or unorganized (N, 3).
``dropout`` and ``latency`` are timing faults: the simulation loop handles them by not
delivering, or delaying, whole messages.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.floating]


def _check(cloud: NDArray[np.floating]) -> None:
    if cloud.ndim not in (2, 3) or cloud.shape[-1] != 3:
        raise ValueError(f"a cloud is (H, W, 3) or (N, 3); got shape {cloud.shape}")


def drop_points(
    cloud: NDArray[np.floating], fraction: float, rng: np.random.Generator
) -> NDArray[np.floating]:
    """Lose ``round(fraction * n)`` of the cloud's n finite points, chosen at random.

    Organized clouds keep their shape, the lost pixels become NaN; unorganized clouds lose the
    rows (their NaN rows are kept as they are).
    """
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"fraction must be in [0, 1], got {fraction}")
    c = np.asarray(cloud)
    _check(c)
    flat = c.reshape(-1, 3)
    valid = np.flatnonzero(np.isfinite(flat).all(axis=1))
    n_drop = round(fraction * valid.size)
    lost = rng.choice(valid, size=n_drop, replace=False) if n_drop else valid[:0]
    if c.ndim == 2:
        keep = np.ones(flat.shape[0], dtype=bool)
        keep[lost] = False
        return c[keep].copy()
    out = c.copy()
    out.reshape(-1, 3)[lost] = np.nan
    return out


def add_clutter(
    cloud: NDArray[np.floating],
    n_points: int,
    rng: np.random.Generator,
    box_min: ArrayLike,
    box_max: ArrayLike,
) -> NDArray[np.floating]:
    """Add ``n_points`` spurious points drawn uniformly in the box ``[box_min, box_max]`` [m].

    The box is in the cloud's frame. Organized clouds keep their shape: ``n_points`` distinct
    pixels, chosen at random, are overwritten by the clutter (at most H * W); unorganized
    clouds get ``n_points`` rows appended.
    """
    if n_points < 0:
        raise ValueError(f"n_points must be >= 0, got {n_points}")
    lo = np.asarray(box_min, dtype=np.float64).reshape(3)
    hi = np.asarray(box_max, dtype=np.float64).reshape(3)
    if not np.all(hi >= lo):
        raise ValueError(f"box_max {hi.tolist()} must be >= box_min {lo.tolist()} on every axis")
    c = np.asarray(cloud)
    _check(c)
    if c.ndim == 3:
        n_pix = c.shape[0] * c.shape[1]
        if n_points > n_pix:
            raise ValueError(f"cannot put {n_points} clutter points in {n_pix} pixels")
        pts = rng.uniform(lo, hi, size=(n_points, 3)).astype(c.dtype)
        out = c.copy()
        where = rng.choice(n_pix, size=n_points, replace=False)
        out.reshape(-1, 3)[where] = pts
        return out
    pts = rng.uniform(lo, hi, size=(n_points, 3)).astype(c.dtype)
    return np.concatenate([c, pts])
