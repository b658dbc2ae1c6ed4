"""Capsules (sphere-swept segments) and the exact ray-capsule intersection.

A capsule is the set of points within ``r`` [m] of the segment ``[a, b]``. Bodies (the person,
the robot) are lists of capsules: arrays ``a`` (K, 3), ``b`` (K, 3), ``radius`` (K,). This is
the same shape as :class:`svcctl.core.robot.body.Capsules`, so the sensors accept either.

Ray ``p(t) = o + t d`` against capsule ``(a, b, r)``, with ``w = b - a`` and ``q = o - a``:

- the infinite cylinder around the axis: ``|q + t d|^2 |w|^2 - ((q + t d) . w)^2 = r^2 |w|^2``,
  i.e. ``A t^2 - 2 B t + C = 0`` with
  ``A = |w|^2 |d|^2 - (w . d)^2``, ``B = (w . q)(w . d) - |w|^2 (d . q)``,
  ``C = |w|^2 (|q|^2 - r^2) - (w . q)^2``; its nearer root ``t = C / (B + sqrt(B^2 - A C))``
  (the cancellation-free form, valid also for a ray parallel to the axis, ``A = 0``) is a hit on
  the body when the foot of the point on the axis lies inside the segment,
  ``0 < (q + t d) . w < |w|^2``;
- the two end spheres: ``|d|^2 t^2 - 2 (d . (c - o)) t + |c - o|^2 - r^2 = 0``, nearer root.

The first hit is the smallest positive candidate. Rays that start inside a capsule report no hit
(a sensor is never inside a body).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


class CapsuleLike(Protocol):
    """Anything with capsule arrays: ``a`` (K, 3), ``b`` (K, 3), ``radius`` (K,) [m]."""

    @property
    def a(self) -> FloatArray: ...

    @property
    def b(self) -> FloatArray: ...

    @property
    def radius(self) -> FloatArray: ...


@dataclass(frozen=True)
class CapsuleSet:
    """K capsules: segments ``a[k]``-``b[k]`` (K, 3) [m] with ``radius[k]`` (K,) [m].

    ``names[k]`` says which body part capsule k models. Frame: the robot base frame unless
    said otherwise.
    """

    a: FloatArray
    b: FloatArray
    radius: FloatArray
    names: tuple[str, ...]

    def __post_init__(self) -> None:
        k = len(self.names)
        if self.a.shape != (k, 3) or self.b.shape != (k, 3) or self.radius.shape != (k,):
            raise ValueError(
                f"capsule arrays must be a (K, 3), b (K, 3), radius (K,) with K = {k} names; "
                f"got {self.a.shape}, {self.b.shape}, {self.radius.shape}"
            )

    def __len__(self) -> int:
        return len(self.names)

    @staticmethod
    def concat(sets: Sequence[CapsuleLike]) -> CapsuleSet:
        """One set holding every capsule of ``sets``, in order (names ``"?"`` if absent)."""
        names: list[str] = []
        for s in sets:
            names.extend(getattr(s, "names", ("?",) * len(s.radius)))
        if not sets:
            return CapsuleSet(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), ())
        return CapsuleSet(
            np.concatenate([np.asarray(s.a, dtype=np.float64).reshape(-1, 3) for s in sets]),
            np.concatenate([np.asarray(s.b, dtype=np.float64).reshape(-1, 3) for s in sets]),
            np.concatenate([np.asarray(s.radius, dtype=np.float64).reshape(-1) for s in sets]),
            tuple(names),
        )


def as_capsule_arrays(
    a: ArrayLike, b: ArrayLike, radius: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Validate and convert capsule arrays to float64 ``a`` (K, 3), ``b`` (K, 3), ``r`` (K,)."""
    A = np.asarray(a, dtype=np.float64).reshape(-1, 3)
    B = np.asarray(b, dtype=np.float64).reshape(-1, 3)
    R = np.asarray(radius, dtype=np.float64).reshape(-1)
    if A.shape != B.shape or A.shape[0] != R.shape[0]:
        raise ValueError(
            f"capsule arrays disagree: a {A.shape}, b {B.shape}, radius {R.shape} "
            "(expected (K, 3), (K, 3), (K,))"
        )
    if not (np.isfinite(A).all() and np.isfinite(B).all() and np.isfinite(R).all()):
        raise ValueError("capsule arrays must be finite")
    if (R < 0.0).any():
        raise ValueError("capsule radii must be >= 0")
    return A, B, R


def ray_capsule_distance(
    origin: ArrayLike, directions: ArrayLike, a: ArrayLike, b: ArrayLike, radius: ArrayLike
) -> FloatArray:
    """Ray parameter ``t`` (N, K) of the first hit of ray n on capsule k, ``inf`` for a miss.

    ``origin`` (3,) or (N, 3) [m], ``directions`` (N, 3) (any length: the hit point is
    ``origin + t * directions[n]``), capsules ``a``, ``b`` (K, 3), ``radius`` (K,) [m].
    Float64 reference implementation (see the module docstring for the algebra).
    """
    A_, B_, R = as_capsule_arrays(a, b, radius)
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)[:, None, :]  # (N, 1, 3)
    o = np.broadcast_to(np.asarray(origin, dtype=np.float64), (d.shape[0], 3))[:, None, :]
    w = (B_ - A_)[None, :, :]  # (1, K, 3)
    q = o - A_[None, :, :]  # (N, K, 3)
    ww = np.sum(w * w, axis=-1)
    wd = np.sum(w * d, axis=-1)
    wq = np.sum(w * q, axis=-1)
    dq = np.sum(d * q, axis=-1)
    dd = np.sum(d * d, axis=-1)
    qq = np.sum(q * q, axis=-1)
    r2 = (R * R)[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        Aq = ww * dd - wd * wd
        Bq = wq * wd - ww * dq
        Cq = ww * (qq - r2) - wq * wq
        h = Bq * Bq - Aq * Cq
        t_body = Cq / (Bq + np.sqrt(h))
        y = wq + t_body * wd
        body_ok = (h >= 0.0) & (t_body > 0.0) & (y > 0.0) & (y < ww) & np.isfinite(t_body)
        best = np.where(body_ok, t_body, np.inf)
        for c in (A_, B_):
            oc = c[None, :, :] - o  # (N, K, 3)
            bs = np.sum(d * oc, axis=-1)
            cs = np.sum(oc * oc, axis=-1) - r2
            hs = bs * bs - dd * cs
            ts = cs / (bs + np.sqrt(hs))
            ok = (hs >= 0.0) & (ts > 0.0) & (cs > 0.0) & np.isfinite(ts)
            best = np.where(ok & (ts < best), ts, best)
    inside = _inside(o[:, 0, :], A_, B_, R)
    best[inside] = np.inf
    out: FloatArray = best
    return out


def _inside(points: FloatArray, a: FloatArray, b: FloatArray, r: FloatArray) -> NDArray[np.bool_]:
    """Mask (N, K): point n lies inside capsule k."""
    w = b - a
    ww = np.maximum(np.sum(w * w, axis=-1), 1e-300)
    q = points[:, None, :] - a[None, :, :]
    s = np.clip(np.sum(q * w[None], axis=-1) / ww, 0.0, 1.0)
    diff = q - s[:, :, None] * w[None]
    out: NDArray[np.bool_] = np.sum(diff * diff, axis=-1) < (r * r)[None, :]
    return out
