"""A synthetic depth camera: organized point clouds of capsule bodies and the floor.

Pinhole model from the profile's field of view: ``f_x = (W / 2) / tan(fov_h / 2)``,
``f_y = (H / 2) / tan(fov_v / 2)``, principal point at the image center
``c_x = (W - 1) / 2``, ``c_y = (H - 1) / 2``. Pixel ``(row i, column j)`` looks along
``d_ij = (u_j, v_i, 1)`` in the optical frame (z forward, x right, y down) with
``u_j = (j - c_x) / f_x``, ``v_i = (i - c_y) / f_y``. With the camera at the origin and ``d``
of unit depth, the ray parameter of a hit *is* its depth ``z``, and the point is ``z * d``.

Rendering, per frame (the camera is static, so the rays and the floor's depth image are
computed once):

1. the capsules (base frame) are moved into the optical frame; those entirely behind the
   camera, beyond the far range, or outside a side plane of the view frustum are dropped;
2. each capsule is cut into 1-8 pieces along its axis (as many as make the sum of the pieces'
   screen rectangles smallest), and each piece's screen rectangle is bounded exactly by the
   tangent planes of its two end spheres (a capsule is their convex hull). A piece that
   comes closer than ``eps = range_min_m`` to the camera plane has no such bound; every hit
   nearer than ``eps`` reads "no return" anyway, and a capsule farther than ``eps * |d_corner|``
   from the optical center cannot be hit at a depth below ``eps`` by any pixel's ray (such a
   point would lie in the frustum's tip), so only its part with ``z >= eps`` matters, bounded
   by projecting the corners of its box clipped to ``z >= eps``. A piece reaching into the
   frustum's tip (a body part within ``eps * |d_corner|``, ~0.65 m for the Kinect, of the
   lens) is cast over the whole image: correct, but such frames cost a few full-image passes;
3. every pixel of every rectangle is intersected with its whole capsule (exact ray-capsule
   intersection, :mod:`svcctl.core.sensing.capsules`), all rectangles at once in one flat
   float32 batch;
4. the nearest hit per pixel wins (z-buffer), over the floor plane ``z = 0`` of the base frame;
5. depths outside ``[range_min_m, range_max_m]`` become "no return" (NaN); the others get
   Gaussian noise along their ray, ``sigma(z) = noise_std_m + noise_growth_per_m * (z - 1 m)``
   (clipped at 0), and are turned into points ``z * d``.

Range limits and the noise model apply to the depth ``z`` (the distance along the optical
axis), which is what a depth camera reports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..config.sensor_profile import CameraSpec, SensorProfile
from .capsules import CapsuleLike, as_capsule_arrays
from .noise import NormalSource

FloatArray = NDArray[np.float64]
F32Array = NDArray[np.float32]
IntArray = NDArray[np.intp]

_MAX_PIECES = 8
_PIECE_OVERHEAD_PX = 400.0  # cost of one more rectangle, in pixels' worth of work
_RECT_MARGIN_PX = 1


@dataclass(frozen=True)
class ScreenRects:
    """Screen rectangles of capsule pieces: rows ``[r0, r1)``, columns ``[c0, c1)``.

    ``capsule[p]`` is the capsule piece p belongs to. Shapes (P,).
    """

    capsule: IntArray
    r0: IntArray
    r1: IntArray
    c0: IntArray
    c1: IntArray

    @property
    def pixels(self) -> int:
        return int(np.sum((self.r1 - self.r0) * (self.c1 - self.c0)))


class DepthCamera:
    """Renders capsule bodies and the floor into an organized cloud in the sensor frame.

    ``sensor`` must be a depth camera with an extrinsic (its pose in the base frame). ``seed``
    seeds the depth noise; two cameras with the same profile and seed render the same frames.
    """

    def __init__(self, sensor: SensorProfile, seed: int = 0) -> None:
        self.spec: CameraSpec
        self.spec, extrinsic = sensor.require_synthetic("camera", "depth camera")
        self.sensor = sensor
        cam = self.spec
        self.width = cam.width_px
        self.height = cam.height_px
        self.fx = (cam.width_px / 2.0) / np.tan(np.radians(cam.fov_horizontal_deg) / 2.0)
        self.fy = (cam.height_px / 2.0) / np.tan(np.radians(cam.fov_vertical_deg) / 2.0)
        self.cx = (cam.width_px - 1) / 2.0
        self.cy = (cam.height_px - 1) / 2.0
        self.base_T_sensor: FloatArray = extrinsic.matrix()
        self._R = self.base_T_sensor[:3, :3].copy()
        self._t = self.base_T_sensor[:3, 3].copy()
        H, W = self.height, self.width
        u = ((np.arange(W) - self.cx) / self.fx).astype(np.float32)
        v = ((np.arange(H) - self.cy) / self.fy).astype(np.float32)
        self._u_img: F32Array = np.ascontiguousarray(np.broadcast_to(u[None, :], (H, W)))
        self._v_img: F32Array = np.ascontiguousarray(np.broadcast_to(v[:, None], (H, W)))
        self._dd_img: F32Array = (self._u_img**2 + self._v_img**2 + 1.0).astype(np.float32)
        self._u_flat = self._u_img.reshape(-1)
        self._v_flat = self._v_img.reshape(-1)
        self._dd_flat = self._dd_img.reshape(-1)
        self._pix_img: NDArray[np.int32] = np.arange(H * W, dtype=np.int32).reshape(H, W)
        self._floor_depth: F32Array = self._floor_depth_image()
        self._no_depth: F32Array = np.full((H, W), np.inf, dtype=np.float32)
        self._nan_depth: F32Array = np.full((H, W), np.nan, dtype=np.float32)
        in_range = (self._floor_depth >= cam.range_min_m) & (self._floor_depth <= cam.range_max_m)
        self._floor_depth_ranged: F32Array = np.where(
            in_range, self._floor_depth, np.float32(np.nan)
        ).astype(np.float32)
        self._noise = NormalSource(seed, H * W)
        self._no_noise: F32Array = np.zeros(H * W, dtype=np.float32)
        self._no_signs: NDArray[np.uint32] = np.zeros(H * W, dtype=np.uint32)
        # Inward unit normals (4, 3) of the frustum's side planes through the optical center,
        # half a pixel outside the outermost pixel rays.
        u_lo, u_hi = (-0.5 - self.cx) / self.fx, (W - 0.5 - self.cx) / self.fx
        v_lo, v_hi = (-0.5 - self.cy) / self.fy, (H - 0.5 - self.cy) / self.fy
        planes = np.array(
            [[1.0, 0.0, -u_lo], [-1.0, 0.0, u_hi], [0.0, 1.0, -v_lo], [0.0, -1.0, v_hi]]
        )
        self._frustum: FloatArray = planes / np.linalg.norm(planes, axis=1, keepdims=True)
        # Depth below which every hit is "no return" anyway (range_min), floored at 1 mm.
        self._eps = max(cam.range_min_m, 1e-3)
        self._corner_norm = float(
            np.sqrt(1.0 + ((W - 1 - self.cx) / self.fx) ** 2 + ((H - 1 - self.cy) / self.fy) ** 2)
        ) * (1.0 + 1e-6)
        self.last_rects: ScreenRects | None = None
        #: False: render with the numpy references (:func:`_cast_into`, :meth:`_cloud_reference`)
        #: instead of their compiled transcriptions (the same bits; for tests)
        self.compiled = True

    # -- geometry ---------------------------------------------------------------------------

    def rays(self) -> F32Array:
        """Ray directions ``(u, v, 1)`` per pixel, (H, W, 3), in the optical frame."""
        return np.stack([self._u_img, self._v_img, np.ones_like(self._u_img)], axis=-1)

    def to_sensor(self, points_base: ArrayLike) -> FloatArray:
        """Points (N, 3) from the base frame into the sensor frame [m]."""
        p = np.asarray(points_base, dtype=np.float64).reshape(-1, 3)
        out: FloatArray = (p - self._t) @ self._R
        return out

    def to_base(self, points_sensor: ArrayLike) -> FloatArray:
        """Points (..., 3) from the sensor frame into the base frame [m] (NaN stays NaN)."""
        p = np.asarray(points_sensor, dtype=np.float64)
        out: FloatArray = p @ self._R.T + self._t
        return out

    def project(self, points_sensor: ArrayLike) -> FloatArray:
        """Pixel coordinates (N, 2) = (column, row) of points (N, 3) in the sensor frame."""
        p = np.asarray(points_sensor, dtype=np.float64).reshape(-1, 3)
        out: FloatArray = np.stack(
            [self.cx + self.fx * p[:, 0] / p[:, 2], self.cy + self.fy * p[:, 1] / p[:, 2]],
            axis=1,
        )
        return out

    def _floor_depth_image(self) -> F32Array:
        """Depth (H, W) of the base plane z = 0 along each pixel's ray, inf where missed.

        In the sensor frame the plane is ``n . p + t_z = 0`` with ``n = R^T e_z`` (the base z
        axis seen from the sensor), so ``z = -t_z / (n . d)`` for ``n . d < 0``.
        """
        n = self._R[2, :]  # R^T e_z
        nd = n[0] * self._u_img.astype(np.float64) + n[1] * self._v_img + n[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            z = -self._t[2] / nd
        z = np.where((nd < 0.0) & (z > 0.0) & np.isfinite(z), z, np.inf)
        out: F32Array = z.astype(np.float32)
        return out

    def screen_rects(self, a_s: FloatArray, b_s: FloatArray, r: FloatArray) -> ScreenRects:
        """Screen rectangles bounding capsules given in the sensor frame (see module doc).

        Compiled: :func:`svcctl.core.sensing.depth_camera.rects_kernel` (the same steps per
        capsule, the same rectangles; were a last-bit difference in the trigonometry ever to
        move a bound, it would move within the bound's one-pixel margin, and the depth image
        would not show it: every pixel is cast against its whole capsule)."""
        K = r.shape[0]
        W, H = self.width, self.height
        if K == 0:
            e = np.zeros(0, dtype=np.intp)
            return ScreenRects(e, e, e, e, e)
        # Bounds of each end sphere, pixel units: column range and row range.
        ends = np.concatenate([a_s, b_s])  # (2K, 3)
        rr = np.concatenate([r, r])
        clo, chi = _sphere_span(ends[:, 0], ends[:, 2], rr, self.fx, self.cx, W)
        rlo, rhi = _sphere_span(ends[:, 1], ends[:, 2], rr, self.fy, self.cy, H)
        # Choose the number of pieces per capsule from the projected end-sphere boxes.
        ca, cb = (clo[:K] + chi[:K]) / 2, (clo[K:] + chi[K:]) / 2
        ra_, rb_ = (rlo[:K] + rhi[:K]) / 2, (rlo[K:] + rhi[K:]) / 2
        du, dv = np.abs(cb - ca), np.abs(rb_ - ra_)
        wu = np.maximum(chi[:K] - clo[:K], chi[K:] - clo[K:])
        wv = np.maximum(rhi[:K] - rlo[:K], rhi[K:] - rlo[K:])
        n = np.arange(1, _MAX_PIECES + 1)[None, :]
        cost = n * ((du[:, None] / n + wu[:, None]) * (dv[:, None] / n + wv[:, None]))
        cost = cost + _PIECE_OVERHEAD_PX * n
        pieces = np.argmin(cost, axis=1) + 1
        pieces = np.where(np.isfinite(du + dv + wu + wv), pieces, 1)
        cap = np.repeat(np.arange(K), pieces)
        offs = np.cumsum(pieces) - pieces
        k_in = np.arange(cap.shape[0]) - offs[cap]
        s0 = (k_in / pieces[cap])[:, None]
        s1 = ((k_in + 1) / pieces[cap])[:, None]
        w = b_s - a_s
        p0 = a_s[cap] + s0 * w[cap]
        p1 = a_s[cap] + s1 * w[cap]
        pe = np.concatenate([p0, p1])
        pr = np.concatenate([r[cap], r[cap]])
        P = cap.shape[0]
        clo, chi = _sphere_span(pe[:, 0], pe[:, 2], pr, self.fx, self.cx, W)
        rlo, rhi = _sphere_span(pe[:, 1], pe[:, 2], pr, self.fy, self.cy, H)
        c0 = np.minimum(clo[:P], clo[P:])
        c1 = np.maximum(chi[:P], chi[P:])
        r0 = np.minimum(rlo[:P], rlo[P:])
        r1 = np.maximum(rhi[:P], rhi[P:])
        m = _RECT_MARGIN_PX
        c0 = np.clip(np.floor(c0) - m, 0, W).astype(np.intp)
        c1 = np.clip(np.ceil(c1) + m + 1, 0, W).astype(np.intp)
        r0 = np.clip(np.floor(r0) - m, 0, H).astype(np.intp)
        r1 = np.clip(np.ceil(r1) + m + 1, 0, H).astype(np.intp)
        # Pieces reaching closer than eps to the camera plane (where the sphere bound fails):
        # only their part with z >= eps can be seen (module doc), bounded through its box.
        pr_ = r[cap]
        near = np.minimum(p0[:, 2], p1[:, 2]) - pr_ < self._eps
        if near.any():
            lo3 = np.minimum(p0[near], p1[near]) - pr_[near, None]
            hi3 = np.maximum(p0[near], p1[near]) + pr_[near, None]
            zlo = np.maximum(lo3[:, 2], self._eps)
            zhi = np.maximum(hi3[:, 2], self._eps)
            us = np.stack([lo3[:, 0] / zlo, lo3[:, 0] / zhi, hi3[:, 0] / zlo, hi3[:, 0] / zhi])
            vs = np.stack([lo3[:, 1] / zlo, lo3[:, 1] / zhi, hi3[:, 1] / zlo, hi3[:, 1] / zhi])
            cn0 = np.clip(np.floor(self.cx + self.fx * us.min(axis=0)) - m, 0, W)
            cn1 = np.clip(np.ceil(self.cx + self.fx * us.max(axis=0)) + m + 1, 0, W)
            rn0 = np.clip(np.floor(self.cy + self.fy * vs.min(axis=0)) - m, 0, H)
            rn1 = np.clip(np.ceil(self.cy + self.fy * vs.max(axis=0)) + m + 1, 0, H)
            seen = hi3[:, 2] >= self._eps
            c0[near] = np.where(seen, cn0, 0).astype(np.intp)
            c1[near] = np.where(seen, cn1, 0).astype(np.intp)
            r0[near] = np.where(seen, rn0, 0).astype(np.intp)
            r1[near] = np.where(seen, rn1, 0).astype(np.intp)
            # A piece within reach of the frustum's tip may be hit anywhere at depth < eps.
            at_lens = self._lens_clearance(p0, p1, pr_) <= 0.0
            c0[at_lens], r0[at_lens], c1[at_lens], r1[at_lens] = 0, 0, W, H
        keep = (c1 > c0) & (r1 > r0)
        return ScreenRects(cap[keep], r0[keep], r1[keep], c0[keep], c1[keep])

    def _rects_fast(self, a_s: FloatArray, b_s: FloatArray, r: FloatArray) -> ScreenRects:
        """:meth:`screen_rects` compiled (:func:`svcctl.core.sensing.depth_camera.rects_kernel`)."""
        out = np.empty((5, _MAX_PIECES * r.shape[0]), dtype=np.intp)
        m = rects_kernel(
            np.ascontiguousarray(a_s), np.ascontiguousarray(b_s), np.ascontiguousarray(r),
            self.fx, self.cx, self.fy, self.cy, self.width, self.height, self._eps,
            self._corner_norm, out,
        )  # fmt: skip
        return ScreenRects(out[0, :m], out[1, :m], out[2, :m], out[3, :m], out[4, :m])

    def _lens_clearance(self, a_s: FloatArray, b_s: FloatArray, r: FloatArray) -> FloatArray:
        """Distance [m] from each capsule to the frustum's tip of depth eps (<= 0: reaches)."""
        w = b_s - a_s
        ww = np.maximum(np.sum(w * w, axis=1), 1e-300)
        s = np.clip(-np.sum(a_s * w, axis=1) / ww, 0.0, 1.0)
        dist = np.linalg.norm(a_s + s[:, None] * w, axis=1) - r
        out: FloatArray = dist - self._eps * self._corner_norm
        return out

    # -- rendering --------------------------------------------------------------------------

    def render_depth(
        self, a: ArrayLike, b: ArrayLike, radius: ArrayLike, *, floor: bool = True
    ) -> F32Array:
        """Noise-free depth image (H, W) [m] of the nearest surface, inf where nothing is hit.

        Capsules ``a``, ``b`` (K, 3), ``radius`` (K,) are in the base frame [m]. No range
        limits are applied here.
        """
        return self._depth(a, b, radius, floor=floor, limits=False)

    def _depth(
        self, a: ArrayLike, b: ArrayLike, radius: ArrayLike, *, floor: bool, limits: bool
    ) -> F32Array:
        """Depth image; with ``limits``, NaN wherever the nearest surface is out of range."""
        A, B, R = as_capsule_arrays(a, b, radius)
        if limits:
            depth = (self._floor_depth_ranged if floor else self._nan_depth).copy()
        else:
            depth = (self._floor_depth if floor else self._no_depth).copy()
        a_s, b_s = self.to_sensor(A), self.to_sensor(B)
        # Cull capsules entirely behind the camera, or entirely beyond the far range (what
        # they would hide is even farther, so the pixel reads "no return" either way).
        zmin = np.minimum(a_s[:, 2], b_s[:, 2]) - R
        zmax = np.maximum(a_s[:, 2], b_s[:, 2]) + R
        live = (zmax > 0.0) & (zmin <= self.spec.range_max_m) & (R > 0.0)
        # ... or entirely outside one of the four side planes of the view frustum.
        sd = np.maximum(a_s @ self._frustum.T, b_s @ self._frustum.T)  # (K, 4)
        live &= np.all(sd + R[:, None] >= 0.0, axis=1)
        idx = np.flatnonzero(live)
        if idx.size == 0:
            self.last_rects = ScreenRects(*(np.zeros(0, dtype=np.intp),) * 5)
            return depth
        a_s, b_s, R = a_s[idx], b_s[idx], R[idx]
        rects = (
            self.screen_rects(a_s, b_s, R) if not self.compiled else self._rects_fast(a_s, b_s, R)
        )
        self.last_rects = rects
        if rects.capsule.size == 0:
            return depth
        front = (np.minimum(a_s[:, 2], b_s[:, 2]) - R > 0.0)[rects.capsule]
        rng = (self.spec.range_min_m, self.spec.range_max_m) if limits else None
        too_close = False
        if not self.compiled:  # the readable reference of cast_kernel
            for robust, sel in ((False, front), (True, ~front)):
                if sel.any():
                    sub = ScreenRects(
                        rects.capsule[sel], rects.r0[sel], rects.r1[sel], rects.c0[sel],
                        rects.c1[sel],
                    )  # fmt: skip
                    too_close |= _cast_into(depth, sub, a_s, b_s, R, self, robust, rng)
        else:
            z_lim = np.array(rng if rng is not None else (0.0, 0.0), dtype=np.float32)
            too_close = cast_kernel(
                depth, rects.capsule, rects.r0, rects.r1, rects.c0, rects.c1, ~front,
                _capsule_params(a_s, b_s, R), self._u_img, self._v_img, self._dd_img,
                rng is not None, z_lim,
            )  # fmt: skip
        if too_close:  # hits nearer than range_min were written as -1: no return
            depth[depth < 0.0] = np.nan
        return depth

    def render(
        self,
        a: ArrayLike,
        b: ArrayLike,
        radius: ArrayLike,
        *,
        floor: bool = True,
        noise: bool = True,
    ) -> F32Array:
        """Organized cloud (H, W, 3) float32 in the sensor frame [m], NaN for no return.

        Capsules ``a``, ``b`` (K, 3), ``radius`` (K,) in the base frame [m] (concatenate the
        person's and the robot's). Only the nearest surface along each pixel's ray is seen.
        """
        depth = self._depth(a, b, radius, floor=floor, limits=True)
        return self._cloud(depth, noise)

    def render_bodies(
        self, *bodies: CapsuleLike, floor: bool = True, noise: bool = True
    ) -> F32Array:
        """:meth:`render` of several capsule sets (the person, the robot...) together."""
        if not bodies:
            return self.render(
                np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), floor=floor, noise=noise
            )
        a = np.concatenate([np.asarray(s.a, dtype=np.float64).reshape(-1, 3) for s in bodies])
        b = np.concatenate([np.asarray(s.b, dtype=np.float64).reshape(-1, 3) for s in bodies])
        r = np.concatenate([np.asarray(s.radius, dtype=np.float64).reshape(-1) for s in bodies])
        return self.render(a, b, r, floor=floor, noise=noise)

    def cloud_from_depth(self, depth: F32Array, *, noise: bool = True) -> F32Array:
        """Range limits, depth noise and back-projection of a depth image (H, W) [m].

        Returns (H, W, 3) float32 in the sensor frame, NaN where ``depth`` is outside
        ``[range_min_m, range_max_m]`` (validity is decided on the noise-free depth).
        """
        cam = self.spec
        valid = depth >= np.float32(cam.range_min_m)
        valid &= depth <= np.float32(cam.range_max_m)
        z = np.where(valid, depth, np.float32(np.nan)).astype(np.float32, copy=False)
        return self._cloud(z, noise)

    def _cloud(self, z: F32Array, noise: bool) -> F32Array:
        """Noise and back-projection of a range-limited depth image (NaN: no return); z is
        modified in place. Compiled: :func:`svcctl.core.sensing.depth_camera.cloud_kernel`."""
        if not self.compiled:
            return self._cloud_reference(z, noise)
        cam = self.spec
        out = np.empty((self.height, self.width, 3), dtype=np.float32)
        g, s0 = cam.noise_growth_per_m, cam.noise_std_m
        noisy = noise and (s0 > 0.0 or g > 0.0)
        mags, signs = self._noise.draw_parts() if noisy else (self._no_noise, self._no_signs)
        coef = np.array([g, s0 - g], dtype=np.float32)
        clamp = s0 < g * (1.0 - cam.range_min_m)
        cloud_kernel(z, self._u_img, self._v_img, mags, signs, coef, noisy, clamp, out)
        return out

    def _cloud_reference(self, z: F32Array, noise: bool) -> F32Array:
        """:meth:`_cloud` in numpy (the reference of
        :func:`svcctl.core.sensing.depth_camera.cloud_kernel`)."""
        cam = self.spec
        if noise and (cam.noise_std_m > 0.0 or cam.noise_growth_per_m > 0.0):
            g, s0 = cam.noise_growth_per_m, cam.noise_std_m
            # sigma(z) = s0 + g (z - 1) = g z + (s0 - g) >= 0 for z >= 1 - s0 / g.
            sigma = np.float32(g) * z
            sigma += np.float32(s0 - g)
            if s0 < g * (1.0 - cam.range_min_m):
                np.maximum(sigma, np.float32(0.0), out=sigma)
            sigma *= self._noise.draw().reshape(z.shape)
            z += sigma
        out = np.empty((self.height, self.width, 3), dtype=np.float32)
        np.multiply(self._u_img, z, out=out[..., 0])
        np.multiply(self._v_img, z, out=out[..., 1])
        out[..., 2] = z
        return out

    def sigma(self, depth: ArrayLike) -> FloatArray:
        """Depth noise standard deviation [m] at depth [m]."""
        z = np.asarray(depth, dtype=np.float64)
        cam = self.spec
        out: FloatArray = np.maximum(cam.noise_std_m + cam.noise_growth_per_m * (z - 1.0), 0.0)
        return out


def _sphere_span(
    x: FloatArray, z: FloatArray, r: FloatArray, f: float, c: float, size: int
) -> tuple[FloatArray, FloatArray]:
    """Pixel-coordinate interval ``[lo, hi]`` covering spheres seen in one image axis.

    The sphere's extent in ``u = x / z`` is bounded by the two planes through the camera's
    other axis tangent to it: angles ``atan2(x, z) -+ asin(r / sqrt(x^2 + z^2))``, clipped to
    the half-space in front of the camera. A sphere containing that axis spans everything.
    """
    rho = np.hypot(x, z)
    with np.errstate(invalid="ignore", divide="ignore"):
        delta = np.arcsin(np.clip(r / np.maximum(rho, 1e-300), 0.0, 1.0))
    theta = np.arctan2(x, z)
    lim = np.pi / 2 - 1e-6
    lo_ang = np.clip(theta - delta, -lim, lim)
    hi_ang = np.clip(theta + delta, -lim, lim)
    lo = c + f * np.tan(lo_ang)
    hi = c + f * np.tan(hi_ang)
    span_all = (rho <= r) | (z + r <= 0.0)
    lo = np.where(span_all & (z + r > 0.0), -1.0, lo)
    hi = np.where(span_all & (z + r > 0.0), float(size), hi)
    # Entirely behind the camera plane: an empty interval.
    behind = z + r <= 0.0
    lo = np.where(behind, float(size) + 10.0, lo)
    hi = np.where(behind, -10.0, hi)
    return np.clip(lo, -1.0, size + 1.0), np.clip(hi, -1.0, size + 1.0)


def _capsule_params(a_s: FloatArray, b_s: FloatArray, r: FloatArray) -> F32Array:
    """(11, K) float32 per-capsule constants of the ray-capsule test (:func:`_cast_into`):
    ``a`` (3 rows), ``w = b - a`` (3), ``|w|^2``, ``w . a``, ``C``, ``|a|^2 - r^2``,
    ``|b|^2 - r^2``, computed in float64."""
    w = b_s - a_s
    ww = np.sum(w * w, axis=1)
    wa = np.sum(w * a_s, axis=1)
    aa = np.sum(a_s * a_s, axis=1)
    bb = np.sum(b_s * b_s, axis=1)
    r2 = r * r
    C = ww * (aa - r2) - wa * wa
    out: F32Array = np.stack(
        [a_s[:, 0], a_s[:, 1], a_s[:, 2], w[:, 0], w[:, 1], w[:, 2], ww, wa, C, aa - r2, bb - r2]
    ).astype(np.float32)
    return out


def _cast_into(
    depth: F32Array,
    rects: ScreenRects,
    a_s: FloatArray,
    b_s: FloatArray,
    r: FloatArray,
    cam: DepthCamera,
    robust: bool,
    limits: tuple[float, float] | None,
) -> bool:
    """Intersect every pixel of every rectangle with its capsule; z-min into ``depth``.

    Sensor frame, ray ``t d`` with ``d = (u, v, 1)`` so ``t`` is the depth. With ``w = b - a``:
    ``pd = d . a``, ``wd = d . w``, ``A = |w|^2 |d|^2 - wd^2``, ``B = |w|^2 pd - (w . a) wd``,
    ``C = |w|^2 (|a|^2 - r^2) - (w . a)^2``; body ``t = C / (B + sqrt(B^2 - A C))`` if
    ``0 < t wd - w . a < |w|^2``; caps ``t = c_s / (b_s + sqrt(b_s^2 - |d|^2 c_s))`` with
    ``b_s = pd`` or ``pd + wd`` and ``c_s = |a|^2 - r^2`` or ``|b|^2 - r^2``; the cap tested
    is the one on the side of the cylinder root (a convex capsule's first hit is its entry).
    With every capsule in front of the camera plane every real root is positive (its point has
    ``z > 0``); ``robust`` adds the ``t > 0`` checks for capsules that cross that plane.

    With ``limits = (z_min, z_max)`` (``depth`` then holds NaN for "no return"), hits beyond
    ``z_max`` become NaN (whatever they hide is farther still) and hits nearer than ``z_min``
    are written as -1 (they hide what is behind them); returns whether any was.

    The readable reference of :func:`svcctl.core.sensing.depth_camera.cast_kernel` (the same
    float32 operations pixel by pixel, so the same depths bit for bit), used when
    ``DepthCamera.compiled`` is false.
    """
    k = rects.capsule
    hh = rects.r1 - rects.r0
    ww_ = rects.c1 - rects.c0
    sizes = hh * ww_
    # Per-capsule constants (float64 -> float32), then one row per parameter, repeated per pixel.
    params = _capsule_params(a_s, b_s, r)[:, k]
    pr = np.repeat(params, sizes, axis=1)
    ax, ay, az, wx, wy, wz, pww, pwa, pC, csa, csb = pr
    pix = np.concatenate(
        [
            cam._pix_img[r0:r1, c0:c1].ravel()
            for r0, r1, c0, c1 in zip(
                rects.r0.tolist(),
                rects.r1.tolist(),
                rects.c0.tolist(),
                rects.c1.tolist(),
                strict=True,
            )
        ]
    )
    u = cam._u_flat[pix]
    v = cam._v_flat[pix]
    dd = cam._dd_flat[pix]
    nan = np.float32(np.nan)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        pd = ax * u
        pd += ay * v
        pd += az
        wd = wx * u
        wd += wy * v
        wd += wz
        A = pww * dd
        A -= wd * wd
        B = pww * pd
        B -= pwa * wd
        h = B * B
        h -= A * pC
        np.sqrt(h, out=h)
        h += B
        t = np.divide(pC, h, out=h)  # nearer root on the infinite cylinder
        y = t * wd
        y -= pwa  # (foot of the hit on the axis - a) . w
        # The end sphere on the side of that root (IQ's capsule test): a if y <= 0, else b.
        far = y >= pww
        bs = np.where(far, pd + wd, pd)
        cs = np.where(far, csb, csa)
        on_body = pww - y
        on_body *= y  # > 0 iff 0 < y < |w|^2
        if robust:
            on_body[~(t > 0.0)] = -1.0
        t = np.where(on_body > 0.0, t, nan)
        hs = bs * bs
        hs -= dd * cs
        np.sqrt(hs, out=hs)
        hs += bs
        ts = np.divide(cs, hs, out=hs)
        if robust:
            ts[~(ts > 0.0)] = nan
        np.fmin(t, ts, out=t)
        too_close = False
        if limits is not None:
            t = np.where(t <= np.float32(limits[1]), t, nan)
            near = t < np.float32(limits[0])
            if near.any():
                t[near] = -1.0
                too_close = True
    o = 0
    for r0, r1, c0, c1, n in zip(
        rects.r0.tolist(),
        rects.r1.tolist(),
        rects.c0.tolist(),
        rects.c1.tolist(),
        sizes.tolist(),
        strict=True,
    ):
        view = depth[r0:r1, c0:c1]
        np.fmin(view, t[o : o + n].reshape(r1 - r0, c1 - c0), out=view)
        o += n
    return too_close


# Compiled kernels: each transcribes the readable reference its docstring names.


@numba.njit(cache=True, error_model="numpy")
def cast_kernel(
    depth: F32Array, cap: IntArray, r0: IntArray, r1: IntArray, c0: IntArray, c1: IntArray,
    robust: NDArray[np.bool_], params: F32Array, u_img: F32Array, v_img: F32Array,
    dd_img: F32Array, limited: bool, z_lim: F32Array,
) -> bool:  # fmt: skip
    """:func:`svcctl.core.sensing.depth_camera._cast_into` pixel by pixel: every pixel (i, j)
    of rectangle p (rows ``[r0, r1)``, columns ``[c0, c1)``) is intersected with capsule
    ``cap[p]`` (its constants ``params[:, cap[p]]``, :func:`_capsule_params`) in the same
    float32 operations, in the same order (so the same bits), with the ``t > 0`` checks where
    ``robust[p]``; the nearest hit goes into ``depth`` by ``fmin``. With ``limited``, hits
    beyond ``z_lim[1]`` are NaN and nearer than ``z_lim[0]`` are -1; returns whether any was.
    Division by zero and the square root of a negative give inf / NaN as in numpy."""
    nan = np.float32(np.nan)
    zmin, zmax = z_lim[0], z_lim[1]
    too_close = False
    for p in range(cap.shape[0]):
        k = cap[p]
        ax, ay, az = params[0, k], params[1, k], params[2, k]
        wx, wy, wz = params[3, k], params[4, k], params[5, k]
        pww, pwa, pC, csa, csb = (
            params[6, k],
            params[7, k],
            params[8, k],
            params[9, k],
            params[10, k],
        )
        rob = robust[p]
        for i in range(r0[p], r1[p]):
            for j in range(c0[p], c1[p]):
                u, v, dd = u_img[i, j], v_img[i, j], dd_img[i, j]
                pd = ax * u + ay * v + az
                wd = wx * u + wy * v + wz
                A = pww * dd - wd * wd
                B = pww * pd - pwa * wd
                t = pC / (np.sqrt(B * B - A * pC) + B)  # nearer root on the infinite cylinder
                y = t * wd - pwa
                far = y >= pww
                bs = pd + wd if far else pd
                cs = csb if far else csa
                on_body = (pww - y) * y
                if rob and not t > 0.0:
                    on_body = np.float32(-1.0)
                if not on_body > 0.0:
                    t = nan
                ts = cs / (np.sqrt(bs * bs - dd * cs) + bs)
                if rob and not ts > 0.0:
                    ts = nan
                t = np.fmin(t, ts)
                if limited:
                    if not t <= zmax:
                        t = nan
                    elif t < zmin:
                        t = np.float32(-1.0)
                        too_close = True
                depth[i, j] = np.fmin(depth[i, j], t)
    return too_close


@numba.njit(cache=True)
def cloud_kernel(
    z: F32Array, u_img: F32Array, v_img: F32Array, mags: F32Array, signs: NDArray[np.uint32],
    coef: F32Array, noisy: bool, clamp: bool, out: F32Array,
) -> None:  # fmt: skip
    """:meth:`svcctl.core.sensing.depth_camera.DepthCamera._cloud_reference` in one pass, in its
    float32 operations: with ``noisy``, ``z += max(coef[0] z + coef[1], 0) n`` (the max only
    with ``clamp``), n the pixel's N(0, 1) draw (:meth:`~.noise.NormalSource.draw`'s value:
    its magnitude ``mags[k]`` negated where the top bit of ``signs[k]`` is set, k = i W + j);
    then ``out[i, j] = (u z, v z, z)``. ``z`` (H, W) is modified in place."""
    g, c = coef[0], coef[1]
    zero = np.float32(0.0)
    W = z.shape[1]
    for i in range(z.shape[0]):
        for j in range(W):
            zz = z[i, j]
            if noisy:
                k = i * W + j
                n = -mags[k] if signs[k] & np.uint32(0x80000000) else mags[k]
                sigma = g * zz + c
                if clamp:
                    sigma = np.maximum(sigma, zero)
                zz = zz + sigma * n
                z[i, j] = zz
            out[i, j, 0] = u_img[i, j] * zz
            out[i, j, 1] = v_img[i, j] * zz
            out[i, j, 2] = zz


@numba.njit(cache=True)
def _span_1(x: float, z: float, r: float, f: float, c: float, size: int) -> tuple[float, float]:
    """:func:`_sphere_span` of one sphere."""
    rho = math.hypot(x, z)
    delta = math.asin(min(max(r / max(rho, 1e-300), 0.0), 1.0))
    theta = math.atan2(x, z)
    lim = math.pi / 2 - 1e-6
    lo = c + f * math.tan(min(max(theta - delta, -lim), lim))
    hi = c + f * math.tan(min(max(theta + delta, -lim), lim))
    if z + r <= 0.0:  # entirely behind the camera plane: an empty interval
        lo, hi = size + 10.0, -10.0
    elif rho <= r:
        lo, hi = -1.0, float(size)
    return min(max(lo, -1.0), size + 1.0), min(max(hi, -1.0), size + 1.0)


@numba.njit(cache=True)
def rects_kernel(
    a_s: FloatArray, b_s: FloatArray, r: FloatArray, fx: float, cx: float, fy: float,
    cy: float, W: int, H: int, eps: float, corner_norm: float, out: IntArray,
) -> int:  # fmt: skip
    """:meth:`svcctl.core.sensing.depth_camera.DepthCamera.screen_rects` capsule by capsule:
    rows (capsule, r0, r1, c0, c1) of ``out`` (5, 8 K) for each piece with a non-empty
    rectangle, in the same order; returns their number. As there, when some piece reaches
    closer than ``eps`` to the camera plane, every piece within reach of the frustum's tip
    spans the whole image."""
    m = 0
    M = _RECT_MARGIN_PX
    at_lens = np.zeros(out.shape[1], dtype=np.bool_)
    any_near = False
    for k in range(r.shape[0]):
        ax, ay, az = a_s[k, 0], a_s[k, 1], a_s[k, 2]
        bx, by, bz = b_s[k, 0], b_s[k, 1], b_s[k, 2]
        rk = r[k]
        cla, cha = _span_1(ax, az, rk, fx, cx, W)
        rla, rha = _span_1(ay, az, rk, fy, cy, H)
        clb, chb = _span_1(bx, bz, rk, fx, cx, W)
        rlb, rhb = _span_1(by, bz, rk, fy, cy, H)
        du = abs((clb + chb) / 2 - (cla + cha) / 2)
        dv = abs((rlb + rhb) / 2 - (rla + rha) / 2)
        wu = max(cha - cla, chb - clb)
        wv = max(rha - rla, rhb - rlb)
        pieces = 1
        if math.isfinite(du + dv + wu + wv):
            best = math.inf
            for n in range(1, _MAX_PIECES + 1):
                cost = n * ((du / n + wu) * (dv / n + wv)) + _PIECE_OVERHEAD_PX * n
                if cost < best:
                    best, pieces = cost, n
        wx, wy, wz = bx - ax, by - ay, bz - az
        for kin in range(pieces):
            s0 = kin / pieces
            s1 = (kin + 1) / pieces
            p0x, p0y, p0z = ax + s0 * wx, ay + s0 * wy, az + s0 * wz
            p1x, p1y, p1z = ax + s1 * wx, ay + s1 * wy, az + s1 * wz
            l0, h0 = _span_1(p0x, p0z, rk, fx, cx, W)
            l1, h1 = _span_1(p1x, p1z, rk, fx, cx, W)
            v0, g0 = _span_1(p0y, p0z, rk, fy, cy, H)
            v1, g1 = _span_1(p1y, p1z, rk, fy, cy, H)
            c0 = int(min(max(math.floor(min(l0, l1)) - M, 0), W))
            c1 = int(min(max(math.ceil(max(h0, h1)) + M + 1, 0), W))
            r0 = int(min(max(math.floor(min(v0, v1)) - M, 0), H))
            r1 = int(min(max(math.ceil(max(g0, g1)) + M + 1, 0), H))
            if min(p0z, p1z) - rk < eps:  # the sphere bound fails: the box clipped to z >= eps
                any_near = True
                lx, ly, lz = min(p0x, p1x) - rk, min(p0y, p1y) - rk, min(p0z, p1z) - rk
                hx, hy, hz = max(p0x, p1x) + rk, max(p0y, p1y) + rk, max(p0z, p1z) + rk
                zlo, zhi = max(lz, eps), max(hz, eps)
                u_lo = min(min(lx / zlo, lx / zhi), min(hx / zlo, hx / zhi))
                u_hi = max(max(lx / zlo, lx / zhi), max(hx / zlo, hx / zhi))
                v_lo = min(min(ly / zlo, ly / zhi), min(hy / zlo, hy / zhi))
                v_hi = max(max(ly / zlo, ly / zhi), max(hy / zlo, hy / zhi))
                if hz >= eps:
                    c0 = int(min(max(math.floor(cx + fx * u_lo) - M, 0), W))
                    c1 = int(min(max(math.ceil(cx + fx * u_hi) + M + 1, 0), W))
                    r0 = int(min(max(math.floor(cy + fy * v_lo) - M, 0), H))
                    r1 = int(min(max(math.ceil(cy + fy * v_hi) + M + 1, 0), H))
                else:
                    c0 = c1 = r0 = r1 = 0
            # within reach of the frustum's tip (DepthCamera._lens_clearance <= 0)
            qx, qy, qz = p1x - p0x, p1y - p0y, p1z - p0z
            qq = max(qx * qx + qy * qy + qz * qz, 1e-300)
            t = min(max(-(p0x * qx + p0y * qy + p0z * qz) / qq, 0.0), 1.0)
            ex, ey, ez = p0x + t * qx, p0y + t * qy, p0z + t * qz
            at_lens[m] = math.sqrt(ex * ex + ey * ey + ez * ez) - rk - eps * corner_norm <= 0.0
            out[0, m], out[1, m], out[2, m], out[3, m], out[4, m] = k, r0, r1, c0, c1
            m += 1
    kept = 0
    for p in range(m):
        if any_near and at_lens[p]:  # may be hit anywhere at depth < eps
            out[1, p], out[2, p], out[3, p], out[4, p] = 0, H, 0, W
        if out[2, p] > out[1, p] and out[4, p] > out[3, p]:
            for f in range(5):
                out[f, kept] = out[f, p]
            kept += 1
    return kept
