"""A synthetic 2D laser scanner: ranges of the capsules' cross-sections in its scan plane.

The scan plane is the sensor's XY plane; beam k points along
``(cos th_k, sin th_k, 0)``, ``th_k = angle_min + k * angle_increment``. A beam in the plane
meets a capsule exactly where the 3D ray does, so each beam is intersected with the capsules
that cross the plane (``|z|`` of the segment within the radius somewhere) by the exact
ray-capsule test of :mod:`svcctl.core.sensing.capsules`; the floor ``z = 0`` of the base
frame is hit only by a tilted scanner. Ranges beyond ``range_max_m`` are "no return"
(``+inf``), nearer than ``range_min_m`` "too close" (``-inf``), as REP 117 has them in
``sensor_msgs/LaserScan``; the others get Gaussian noise of ``noise_std_m``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..config.sensor_profile import ScannerSpec, SensorProfile
from .capsules import as_capsule_arrays

FloatArray = NDArray[np.float64]


class LaserScanner:
    """Scans capsule bodies (base frame) from the pose in ``sensor.extrinsic``; seeded noise."""

    def __init__(self, sensor: SensorProfile, seed: int = 0) -> None:
        self.spec: ScannerSpec
        self.spec, extrinsic = sensor.require_synthetic("scanner", "laser scanner")
        self.sensor = sensor
        sp = self.spec
        self.angles: FloatArray = np.radians(
            sp.angle_min_deg + sp.angle_increment_deg * np.arange(sp.n_beams)
        )
        self.directions: FloatArray = np.stack(
            [np.cos(self.angles), np.sin(self.angles), np.zeros_like(self.angles)], axis=1
        )
        self.base_T_sensor: FloatArray = extrinsic.matrix()
        self._R = self.base_T_sensor[:3, :3].copy()
        self._t = self.base_T_sensor[:3, 3].copy()
        n = self._R[2, :]  # the base z axis in the sensor frame
        nd = self.directions @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            tf = -self._t[2] / nd
        self._floor: FloatArray = np.where((nd < 0.0) & (tf > 0.0), tf, np.inf)
        self._rng = np.random.default_rng(seed)

    @property
    def n_beams(self) -> int:
        return int(self.angles.shape[0])

    def scan(
        self,
        a: ArrayLike,
        b: ArrayLike,
        radius: ArrayLike,
        *,
        floor: bool = True,
        noise: bool = True,
    ) -> FloatArray:
        """Ranges (n_beams,) [m] to the nearest surface, ``+inf`` for no return within range,
        ``-inf`` for a surface nearer than ``range_min_m``.

        Capsules ``a``, ``b`` (K, 3), ``radius`` (K,) in the base frame [m].
        """
        A, B, R = as_capsule_arrays(a, b, radius)
        ranges = self._floor.copy() if floor else np.full(self.n_beams, np.inf)
        a_s = (A - self._t) @ self._R
        b_s = (B - self._t) @ self._R
        za, zb = a_s[:, 2], b_s[:, 2]
        crosses = (np.minimum(za, zb) - R <= 0.0) & (np.maximum(za, zb) + R >= 0.0) & (R > 0)
        if crosses.any():
            a_s, b_s, R = a_s[crosses], b_s[crosses], R[crosses]
            beam, cap = self._candidates(a_s, b_s, R)
            if beam.size:
                t = _first_hits(self.directions[beam], a_s[cap], b_s[cap], R[cap])
                np.minimum.at(ranges, beam, t)
        sp = self.spec
        valid = (ranges >= sp.range_min_m) & (ranges <= sp.range_max_m)
        if noise and sp.noise_std_m > 0.0:
            ranges = ranges + sp.noise_std_m * self._rng.standard_normal(self.n_beams)
        # REP 117: nothing within range is +inf, a surface nearer than range_min is -inf (too
        # close to measure: it observes nothing; +inf would read as free floor behind it)
        too_close = ranges < sp.range_min_m
        out: FloatArray = np.where(valid, ranges, np.where(too_close, -np.inf, np.inf))
        return out

    def _candidates(
        self, a_s: FloatArray, b_s: FloatArray, r: FloatArray
    ) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """(beam, capsule) pairs whose beam may hit the capsule.

        The capsule's trace on the scan plane lies in the hull of the two disks of radius r
        around its endpoints' projections, whose angular span seen from the scanner is
        ``[th_a + lo, th_a + hi]`` with ``lo = min(-dl_a, rel_b - dl_b)``,
        ``hi = max(dl_a, rel_b + dl_b)``, ``rel_b = wrap(th_b - th_a)``,
        ``dl = asin(r / rho)``; a hull containing the scanner spans every beam.
        """
        th_a = np.arctan2(a_s[:, 1], a_s[:, 0])
        th_b = np.arctan2(b_s[:, 1], b_s[:, 0])
        rho_a = np.hypot(a_s[:, 0], a_s[:, 1])
        rho_b = np.hypot(b_s[:, 0], b_s[:, 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            dl_a = np.arcsin(np.clip(r / rho_a, 0.0, 1.0))
            dl_b = np.arcsin(np.clip(r / rho_b, 0.0, 1.0))
        rel_b = _wrap(th_b - th_a)
        lo = np.minimum(-dl_a, rel_b - dl_b)
        hi = np.maximum(dl_a, rel_b + dl_b)
        # Distance from the scanner to the projected segment: within r, every beam may hit.
        w = b_s[:, :2] - a_s[:, :2]
        ww = np.maximum(np.einsum("ki,ki->k", w, w), 1e-300)
        s = np.clip(-np.einsum("ki,ki->k", a_s[:, :2], w) / ww, 0.0, 1.0)
        closest = a_s[:, :2] + s[:, None] * w
        everywhere = (np.hypot(closest[:, 0], closest[:, 1]) <= r) | (hi - lo >= 2 * np.pi)
        inc = np.radians(self.spec.angle_increment_deg)
        th0 = float(self.angles[0])
        n = self.n_beams
        beams: list[NDArray[np.intp]] = []
        caps: list[NDArray[np.intp]] = []
        for k in range(r.shape[0]):
            if everywhere[k]:
                ks = np.arange(n)
            else:
                parts = []
                for shift in (-2 * np.pi, 0.0, 2 * np.pi):
                    k0 = max(int(np.floor((th_a[k] + lo[k] + shift - th0) / inc)), 0)
                    k1 = min(int(np.ceil((th_a[k] + hi[k] + shift - th0) / inc)) + 1, n)
                    if k1 > k0:
                        parts.append(np.arange(k0, k1))
                if not parts:
                    continue
                ks = np.unique(np.concatenate(parts)) if len(parts) > 1 else parts[0]
            beams.append(ks)
            caps.append(np.full(ks.shape[0], k))
        if not beams:
            e = np.zeros(0, dtype=np.intp)
            return e, e
        return np.concatenate(beams), np.concatenate(caps)

    def to_points(self, ranges: ArrayLike) -> FloatArray:
        """Points (N, 3) [m] in the sensor frame (z = 0) of the beams with a finite range."""
        r = np.asarray(ranges, dtype=np.float64).reshape(-1)
        if r.shape[0] != self.n_beams:
            raise ValueError(f"expected {self.n_beams} ranges, got {r.shape[0]}")
        ok = np.isfinite(r)
        out: FloatArray = self.directions[ok] * r[ok, None]
        return out

    def scan_points(
        self,
        a: ArrayLike,
        b: ArrayLike,
        radius: ArrayLike,
        *,
        floor: bool = True,
        noise: bool = True,
    ) -> FloatArray:
        """:meth:`scan` then :meth:`to_points`: the scan as points (N, 3) in the sensor frame."""
        return self.to_points(self.scan(a, b, radius, floor=floor, noise=noise))

    def scan_rays(
        self,
        a: ArrayLike,
        b: ArrayLike,
        radius: ArrayLike,
        *,
        floor: bool = True,
        noise: bool = True,
    ) -> NDArray[np.float32]:
        """:meth:`scan` as one organized row of rays (1, n_beams, 3), sensor frame [m]: a
        return at its point, a beam without return at ``range_max_m`` along it ("nothing within
        range", :func:`rays_from_ranges`)."""
        return rays_from_ranges(self.scan(a, b, radius, floor=floor, noise=noise), self)

    def to_base(self, points_sensor: ArrayLike) -> FloatArray:
        """Points (..., 3) from the sensor frame into the base frame [m]."""
        out: FloatArray = np.asarray(points_sensor, dtype=np.float64) @ self._R.T + self._t
        return out


def rays_from_ranges(ranges: ArrayLike, scanner: LaserScanner) -> NDArray[np.float32]:
    """Ranges (n_beams,) -> rays (1, n_beams, 3) [m], float32: finite ranges as points, ``+inf`` ("no
    return within range", REP 117) as the point at ``range_max_m`` (perception drops it from
    the people and counts the beam as free to its range), ``-inf`` (too close) as NaN like an
    invalid beam (either observes nothing)."""
    r = np.asarray(ranges, dtype=np.float64).reshape(-1)
    far = np.isposinf(r)
    r = np.where(far, scanner.spec.range_max_m * (1.0 + 1e-6), r)
    r = np.where(np.isneginf(r), np.nan, r)  # too close: no point, it observes nothing
    out = (scanner.directions * r[:, None])[None]
    return out.astype(np.float32)  # what a PointCloud2 of the scan carries (record, replay)


def _wrap(x: FloatArray) -> FloatArray:
    """Angles [rad] wrapped into [-pi, pi)."""
    out: FloatArray = (x + np.pi) % (2.0 * np.pi) - np.pi
    return out


def _first_hits(d: FloatArray, a: FloatArray, b: FloatArray, r: FloatArray) -> FloatArray:
    """First hit (M,) of ray ``t d[m]`` from the origin on capsule ``(a[m], b[m], r[m])``.

    The algebra of :mod:`svcctl.core.sensing.capsules` with ``o = 0``; ``inf`` for a miss.
    """
    w = b - a
    ww = np.einsum("mi,mi->m", w, w)
    wd = np.einsum("mi,mi->m", w, d)
    wa = np.einsum("mi,mi->m", w, a)
    pd = np.einsum("mi,mi->m", a, d)
    dd = np.einsum("mi,mi->m", d, d)
    r2 = r * r
    with np.errstate(divide="ignore", invalid="ignore"):
        A = ww * dd - wd * wd
        B = ww * pd - wa * wd
        C = ww * (np.einsum("mi,mi->m", a, a) - r2) - wa * wa
        h = B * B - A * C
        t = C / (B + np.sqrt(h))
        y = t * wd - wa
        best = np.where((h >= 0) & (t > 0) & (y > 0) & (y < ww), t, np.inf)
        for c, bs in ((a, pd), (b, pd + wd)):
            cs = np.einsum("mi,mi->m", c, c) - r2
            hs = bs * bs - dd * cs
            ts = cs / (bs + np.sqrt(hs))
            best = np.where((hs >= 0) & (ts > 0) & (cs > 0) & (ts < best), ts, best)
    return best
