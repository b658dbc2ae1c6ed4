"""The person's footprint: minimum-area enclosing ellipse of 2D points, and distances to it.

The paper (Sec. IV, Fig. 4) projects the human point cloud onto the base XY plane and fits a
"circumscribed ellipse"; the separation ``d_s`` is the distance between that ellipse and the
circle that circumscribes the robot workspace. Here the ellipse is the minimum-area (Löwner-John)
ellipse enclosing the points,

    E = { x in R^2 : (x - c)^T A (x - c) <= 1 },   A (2, 2) symmetric positive definite [m^-2],

with area ``pi / sqrt(det A)`` [m^2]. It is found on the convex hull's vertices by an
active-set Newton method on Khachiyan's dual problem (points enter the working set with the
Todd-Yildirim / Khachiyan step, see :func:`_dual_active_set`)

    max_u  log det( sum_i u_i q_i q_i^T ),   q_i = (x_i, 1) in R^3,   u in the unit simplex,

stopped when ``max_i q_i^T M(u)^-1 q_i <= 3 (1 + tol)``, and then scaled exactly: A is divided by
``max_i (x_i - c)^T A (x_i - c)`` over *all* input points, so every point is inside (to rounding)
whatever the iteration reached. The area is then within a factor ``(1 + tol)^(3/2)`` of the
optimum (Khachiyan / Todd's bound for the lifted problem).

Degenerate inputs (documented choice): one distinct point gives a disc of radius
``min_semi_axis_m``; collinear points, or a set whose width across its principal axis is at
most ``min_semi_axis_m``, give a thin ellipse along the principal axis (semi-major axis = half
the extent along it, semi-minor axis = ``min_semi_axis_m``), then scaled to contain every point. Any
semi-axis below ``min_semi_axis_m`` is raised to it (this only enlarges the ellipse).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, QhullError

from ..compiled import jit
from ..robot.workspace import Circle

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

DEFAULT_MIN_SEMI_AXIS_M = 1e-3
DEFAULT_TOLERANCE = 1e-8
_MAX_ITERATIONS = 2_000
_INNER_TOL = 1e-11
_NEWTON_DECREMENT_TOL = 1e-14  # [-] log det gap at which a face counts as solved
_PREFILTER_MIN_POINTS = 200  # below this, qhull on every point is as fast


@dataclass(frozen=True)
class Ellipse:
    """A filled ellipse ``(x - center)^T shape (x - center) <= 1`` in the base XY plane.

    ``center`` (2,) [m]; ``shape`` (2, 2) SPD [m^-2]; ``semi_axes`` (2,) = (a, b), a >= b [m];
    ``angle_rad`` = direction of the a-axis from +X, in (-pi/2, pi/2] [rad]. The fields agree:
    ``shape = R diag(1/a^2, 1/b^2) R^T`` with R the rotation by ``angle_rad``.
    """

    center: FloatArray
    shape: FloatArray
    semi_axes: FloatArray
    angle_rad: float

    @staticmethod
    def from_axes(center: FloatArray, semi_axes: FloatArray, angle_rad: float) -> Ellipse:
        """The ellipse with semi-axes (a, b) [m], a-axis at ``angle_rad`` [rad] from +X."""
        a, b = float(semi_axes[0]), float(semi_axes[1])
        if not (a > 0.0 and b > 0.0 and math.isfinite(a) and math.isfinite(b)):
            raise ValueError(f"semi-axes must be positive and finite, got ({a}, {b})")
        if b > a:
            a, b = b, a
            angle_rad += math.pi / 2
        angle = _wrap_half_turn(angle_rad)
        c, s = math.cos(angle), math.sin(angle)
        R = np.array([[c, -s], [s, c]])
        shape = R @ np.diag([1.0 / (a * a), 1.0 / (b * b)]) @ R.T
        return Ellipse(
            center=_frozen(np.asarray(center, dtype=np.float64).reshape(2)),
            shape=_frozen(0.5 * (shape + shape.T)),
            semi_axes=_frozen(np.array([a, b])),
            angle_rad=angle,
        )

    @staticmethod
    def from_shape(center: FloatArray, shape: FloatArray) -> Ellipse:
        """The ellipse of an SPD shape matrix A (2, 2) [m^-2]; semi-axes are ``1/sqrt(eig(A))``."""
        A = np.asarray(shape, dtype=np.float64).reshape(2, 2)
        A = 0.5 * (A + A.T)
        w, V = np.linalg.eigh(A)  # ascending: w[0] belongs to the major axis
        if not (w[0] > 0.0 and np.all(np.isfinite(w))):
            raise ValueError(f"shape matrix must be symmetric positive definite, eigenvalues {w}")
        angle = _wrap_half_turn(math.atan2(V[1, 0], V[0, 0]))
        return Ellipse(
            center=_frozen(np.asarray(center, dtype=np.float64).reshape(2).copy()),
            shape=_frozen(A),
            semi_axes=_frozen(1.0 / np.sqrt(w)),
            angle_rad=angle,
        )

    @property
    def area_m2(self) -> float:
        """``pi a b`` [m^2]."""
        return math.pi * float(self.semi_axes[0] * self.semi_axes[1])

    def level(self, points: FloatArray) -> FloatArray:
        """``(x - c)^T A (x - c)`` for points (N, 2): <= 1 inside, 1 on the boundary [-].

        Compiled: :func:`max_level_kernel`.
        """
        d = np.asarray(points, dtype=np.float64).reshape(-1, 2) - self.center
        A = self.shape
        out: FloatArray = (
            A[0, 0] * d[:, 0] ** 2 + 2.0 * A[0, 1] * d[:, 0] * d[:, 1] + A[1, 1] * d[:, 1] ** 2
        )
        return out

    def contains(self, points: FloatArray, tol: float = 1e-9) -> BoolArray:
        """Mask (N,) of the points (N, 2) with ``level <= 1 + tol``."""
        out: BoolArray = self.level(points) <= 1.0 + tol
        return out


@dataclass(frozen=True)
class ClosestPoint:
    """The point of an ellipse's boundary curve nearest a query point.

    ``point`` (2,) [m]; ``distance_m`` = |query - point| [m] (to the curve, also from inside);
    ``inside`` = the query lies in the filled ellipse.
    """

    point: FloatArray
    distance_m: float
    inside: bool


@dataclass(frozen=True)
class EllipseCircleDistance:
    """Distance between a filled ellipse and a disc, and where on the ellipse it is reached.

    ``distance_m`` = min |x - y| over x in the ellipse, y in the disc (0 when they overlap) [m].
    ``closest_point_xy`` (2,) [m]: the ellipse point nearest the disc's center (the center itself
    when it lies inside the ellipse).
    """

    distance_m: float
    closest_point_xy: FloatArray


def _frozen(a: FloatArray) -> FloatArray:
    a.setflags(write=False)
    return a


def _wrap_half_turn(angle: float) -> float:
    """An axis direction in (-pi/2, pi/2] [rad]."""
    a = math.remainder(angle, math.pi)
    return math.pi / 2 if a <= -math.pi / 2 else a


def _as_points(points: FloatArray, name: str = "points") -> FloatArray:
    p = np.ascontiguousarray(points, dtype=np.float64)  # the kernels and reductions want rows
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] == 0:
        raise ValueError(f"{name} must have shape (N, 2) with N >= 1, got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be finite (drop NaN/Inf points first)")
    return p


def _thin_ellipse(p: FloatArray, floor: float) -> Ellipse:
    """Ellipse along the principal axis of (nearly) collinear points, minor semi-axis ``floor``."""
    mean = p.mean(axis=0)
    d = p - mean
    _, _, Vt = np.linalg.svd(d, full_matrices=False)
    axis = Vt[0]
    t = d @ axis
    lo, hi = float(t.min()), float(t.max())
    center = mean + 0.5 * (lo + hi) * axis
    half = max(0.5 * (hi - lo), floor)
    return Ellipse.from_axes(center, np.array([half, floor]), math.atan2(axis[1], axis[0]))


def _log_det(M: FloatArray) -> float:
    sign, logdet = np.linalg.slogdet(M)
    return float(logdet) if sign > 0 else -math.inf


def _dual_active_set(x: FloatArray, tol: float) -> tuple[FloatArray, FloatArray]:
    """Minimum-area enclosing ellipse of x (n, 2), n >= 3, affinely spanning the plane.

    Dual: maximise ``h(u) = log det M(u)``, ``M(u) = sum_i u_i q_i q_i^T`` (3, 3), q_i = (x_i, 1),
    over the simplex; ``dh/du_i = g_i = q_i^T M^-1 q_i`` and ``d2h/du_i du_j = -(q_i^T M^-1 q_j)^2``.
    Optimality (Kiefer-Wolfowitz): ``g_i <= 3`` for all i, with equality on the support (at most
    6 points). Active-set method: Newton steps on the simplex face of a small working set W
    (blocking weights leave W), then the most violated point j (largest g_j) enters W with
    Khachiyan's exact line-search step ``lambda = (g_j - 3) / (3 (g_j - 1))``
    (Todd-Yildirim's add step). Stops when ``max_i g_i <= 3 (1 + tol)`` off the working set
    (on it, once its face is solved to a Newton decrement of 1e-14, what remains is rounding),
    which bounds the area
    ratio to the optimum by ``(1 + tol)^(3/2)`` (after the caller's exact scaling). Returns (c, A) with
    ``c = sum u_i x_i`` and ``A = (sum u_i (x_i - c)(x_i - c)^T)^-1 / 2``.

    Compiled: :func:`ellipse_dual_kernel`.
    """
    n = x.shape[0]
    Q = np.empty((n, 3))
    Q[:, :2] = x
    Q[:, 2] = 1.0
    # Start from a large, well-conditioned triangle: the extremes along the principal axis and
    # the farthest points on either side of the line through them.
    _, V = np.linalg.eigh(x.T @ x)
    along = x @ V[:, 1]
    i0, i1 = int(np.argmin(along)), int(np.argmax(along))
    e = x[i1] - x[i0]
    side = e[0] * (x[:, 1] - x[i0, 1]) - e[1] * (x[:, 0] - x[i0, 0])
    W = [i0, i1]
    for k in (int(np.argmax(side)), int(np.argmin(side))):
        if k not in W and abs(float(side[k])) > 1e-9 * float(e @ e):
            W.append(k)
    u = np.full(len(W), 1.0 / len(W))
    Minv = np.eye(3)
    h_u = -math.inf  # h at the current u, when known
    for _ in range(_MAX_ITERATIONS):
        QW = Q[W]
        M = (QW * u[:, None]).T @ QW
        Minv = np.linalg.inv(M)
        G = QW @ Minv @ QW.T
        g = G.diagonal()
        if float(g.max() - g.min()) > 3.0 * _INNER_TOL:
            m = len(W)
            K = np.ones((m + 1, m + 1))
            K[:m, :m] = -(G * G)
            K[m, m] = 0.0
            rhs = np.append(-g, 0.0)
            try:
                D = np.linalg.solve(K, rhs)[:m]
            except np.linalg.LinAlgError:
                D = np.linalg.lstsq(K, rhs, rcond=None)[0][:m]
            slope = float(g @ D)  # directional derivative of h, > 0 for an ascent step
            if slope > _NEWTON_DECREMENT_TOL:  # else the face is solved to rounding
                alpha, block = 1.0, -1
                if D.min() < 0.0:
                    neg = np.flatnonzero(D < 0.0)
                    ratios = -u[neg] / D[neg]
                    k = int(np.argmin(ratios))
                    if ratios[k] < 1.0:
                        alpha, block = float(ratios[k]), int(neg[k])
                h0 = h_u if h_u > -math.inf else _log_det(M)
                un: FloatArray | None = None
                if block >= 0 and alpha <= 1e-12:  # degenerate: the blocking weight leaves
                    un = u.copy()
                while un is None and alpha > 1e-12:
                    trial = u + alpha * D
                    h_t = _log_det((QW * trial[:, None]).T @ QW)
                    if h_t > h0 + 0.25 * alpha * slope:  # strict: no accepting pure rounding
                        un, h_u = trial, h_t
                    else:
                        alpha *= 0.5
                        block = -1
                if un is not None:  # else no progress is possible: the face is solved
                    u = np.maximum(un, 0.0)
                    if block >= 0:
                        u[block] = 0.0
                    if u.min() <= 1e-14:
                        keep = u > 1e-14
                        W = [w for w, kp in zip(W, keep, strict=True) if kp]
                        u = u[keep]
                        h_u = -math.inf
                    u /= u.sum()
                    continue
        g_all = ((Q @ Minv) * Q).sum(axis=1)
        k_max = float(g_all.max())
        if k_max <= 3.0 * (1.0 + tol):
            break
        # Enter the violated local maxima of g along the hull (its vertices are in order):
        # typically every missing support point at once. Khachiyan's step size for each.
        viol = g_all > 3.0 * (1.0 + tol)
        viol[W] = False  # the face is solved: what is left on W is rounding
        if not viol.any():
            break
        local_max = viol & (g_all >= np.roll(g_all, 1)) & (g_all >= np.roll(g_all, -1))
        enter = np.flatnonzero(local_max if local_max.any() else viol)
        if enter.size > 6:
            enter = enter[np.argsort(-g_all[enter])[:6]]
        for j in enter.tolist():
            k_j = float(g_all[j])
            lam = (k_j - 3.0) / (3.0 * (k_j - 1.0)) / enter.size
            u *= 1.0 - lam
            W.append(j)
            u = np.append(u, lam)
        h_u = -math.inf
    xw = x[W]
    c = u @ xw
    d = xw - c
    S = (d * u[:, None]).T @ d  # sum u_i (x_i - c)(x_i - c)^T
    A = np.asarray(np.linalg.inv(S), dtype=np.float64) / 2.0
    return c, A


def _dual_active_set_fast(x: FloatArray, tol: float) -> tuple[FloatArray, FloatArray]:
    """:func:`_dual_active_set` compiled (:func:`svcctl.core.perception.ellipse.ellipse_dual_kernel`, the
    same steps); the numpy reference decides whenever the compiled one cannot (singular
    working set, non-finite result)."""
    try:
        c, A = ellipse_dual_kernel(x, tol, _MAX_ITERATIONS, _INNER_TOL, _NEWTON_DECREMENT_TOL)
    except Exception:  # numba's LinAlgError is not numpy's: let the reference handle it
        return _dual_active_set(x, tol)
    if not (np.all(np.isfinite(c)) and np.all(np.isfinite(A))):
        return _dual_active_set(x, tol)
    return np.asarray(c, dtype=np.float64), np.asarray(A, dtype=np.float64)


def min_area_enclosing_ellipse(
    points: FloatArray,
    *,
    tol: float = DEFAULT_TOLERANCE,
    min_semi_axis_m: float = DEFAULT_MIN_SEMI_AXIS_M,
) -> Ellipse:
    """The minimum-area ellipse enclosing points (N, 2) [m] (the paper's circumscribed ellipse).

    Every input point satisfies ``level(p) <= 1`` up to rounding (the final scaling uses all
    points, not only the hull). Area within ``(1 + tol)^(3/2)`` of the optimum (the dual
    optimality gap), except where ``min_semi_axis_m`` [m] > 0 raises a semi-axis (degenerate or
    nearly degenerate inputs, see the module docstring).
    """
    p = _as_points(points)
    if not min_semi_axis_m > 0.0:
        raise ValueError(f"min_semi_axis_m must be > 0, got {min_semi_axis_m}")
    if not 0.0 < tol < 1.0:
        raise ValueError(f"tol must be in (0, 1), got {tol}")
    origin = p.mean(axis=0)
    x = p - origin  # centred for conditioning
    scale = float(np.max(np.abs(x)))
    if scale <= min_semi_axis_m * 1e-6:
        disc = Ellipse.from_axes(origin, np.array([min_semi_axis_m, min_semi_axis_m]), 0.0)
        return _fit_to(disc, p, min_semi_axis_m)
    try:
        verts = x[_hull_vertices(x)]
    except QhullError:  # fewer than 3 points, or all collinear
        return _fit_to(_thin_ellipse(p, min_semi_axis_m), p, min_semi_axis_m)
    # Width across the principal axis: a set thinner than the semi-axis floor (or than
    # rounding) is treated as a segment; the floor would dominate its ellipse anyway.
    _, V = np.linalg.eigh(verts.T @ verts)
    across = verts @ V[:, 0]
    width = float(across.max() - across.min())
    if width <= min_semi_axis_m or width <= 1e-9 * scale:
        return _fit_to(_thin_ellipse(p, min_semi_axis_m), p, min_semi_axis_m)
    try:
        c, A = _dual_active_set_fast(verts / scale, tol)
    except np.linalg.LinAlgError:  # numerically singular working set: a safe, larger ellipse
        c, A = np.zeros(2), np.linalg.inv(np.cov(verts.T / scale))
    A = A / (scale * scale)
    if not (np.all(np.isfinite(A)) and A[0, 0] > 0.0 and np.linalg.det(A) > 0.0):
        return _fit_to(_thin_ellipse(p, min_semi_axis_m), p, min_semi_axis_m)
    return _fit_to(Ellipse.from_shape(c * scale + origin, A), p, min_semi_axis_m)


def _hull_vertices(x: FloatArray) -> IntArray:
    """Indices of the convex hull's vertices of x (N, 2), counter-clockwise (qhull).

    Above ``_PREFILTER_MIN_POINTS`` points, qhull sees only the subset with the same hull that
    :func:`svcctl.core.perception.ellipse.hull_prefilter_kernel` keeps (about 4% of a person's footprint,
    ~sqrt(N) columns): the result is the same, at a fraction of the cost.

    Raises:
        QhullError: fewer than 3 points, or all collinear.
    """
    n = x.shape[0]
    if n < _PREFILTER_MIN_POINTS:
        out: IntArray = ConvexHull(x).vertices.astype(np.int64)
        return out
    keep = np.empty(n, dtype=np.bool_)
    hull_prefilter_kernel(x, min(128, max(8, math.isqrt(n))), keep)
    idx: IntArray = np.flatnonzero(keep)
    vertices: IntArray = idx[ConvexHull(x[idx]).vertices]
    return vertices


def hull_prefilter_reference(x: FloatArray, n_columns: int) -> BoolArray:
    """Which points of x (N, 2) :func:`svcctl.core.perception.ellipse.hull_prefilter_kernel`
    keeps, written plainly (the kernel's readable reference; the test compares them).

    Split the x-range into ``n_columns`` equal columns; K = each column's lowest and highest
    point (the first of equals). hull(K) lies inside hull(x). Its lower chain is convex and its
    upper chain concave, so over a column they are highest / lowest at the column's edges: a
    point strictly between ``max(lower at the edges) + eps`` and ``min(upper at the edges) -
    eps`` (``eps = 1e-12`` of the extent) is inside hull(K), hence no vertex of hull(x), and
    is dropped. Columns with an edge outside hull(K)'s x-range drop nothing."""
    n = x.shape[0]
    keep = np.ones(n, dtype=bool)
    if n < 4:
        return keep
    x0, x1 = float(x[:, 0].min()), float(x[:, 0].max())
    y0, y1 = float(x[:, 1].min()), float(x[:, 1].max())
    width, extent = x1 - x0, max(x1 - x0, y1 - y0)
    if not (width > 0.0 and extent < math.inf):
        return keep
    column = np.minimum(((x[:, 0] - x0) / width * n_columns).astype(np.int64), n_columns - 1)
    cand: list[int] = []
    for k in range(n_columns):
        members = np.flatnonzero(column == k)
        if members.size:
            low, high = members[np.argmin(x[members, 1])], members[np.argmax(x[members, 1])]
            cand.extend([int(low)] if low == high else [int(low), int(high)])
    ks = np.array(cand, dtype=np.int64)
    by_y = ks[np.argsort(x[ks, 1], kind="mergesort")]
    order = by_y[np.argsort(x[by_y, 0], kind="mergesort")]  # by x, then y
    edges = np.array([x0 + width * (k / n_columns) for k in range(n_columns + 1)])

    def chain(sign: float) -> list[int]:  # Andrew's monotone chain, left to right
        out: list[int] = []
        for i in order.tolist():
            while len(out) >= 2:
                (ox, oy), (ax, ay) = x[out[-2]], x[out[-1]]
                if sign * ((ax - ox) * (x[i, 1] - oy) - (ay - oy) * (x[i, 0] - ox)) > 0.0:
                    break
                out.pop()
            out.append(i)
        return out

    def height(c: list[int], v: float, worst: float) -> float:  # NaN outside its x-range
        if len(c) < 2 or v < x[c[0], 0] or v > x[c[-1], 0]:
            return math.nan
        j = 0
        while j < len(c) - 2 and x[c[j + 1], 0] < v:
            j += 1
        (ax, ay), (bx, by) = x[c[j]], x[c[j + 1]]
        if bx > ax:
            return float(ay + (by - ay) * ((v - ax) / (bx - ax)))
        return float(max(worst * ay, worst * by) * worst)  # a vertical edge: its worst end

    lower = [height(chain(1.0), v, 1.0) for v in edges]
    upper = [height(chain(-1.0), v, -1.0) for v in edges]
    eps = 1e-12 * extent
    for k in range(n_columns):
        a, b, c, d = lower[k], lower[k + 1], upper[k], upper[k + 1]
        if any(math.isnan(e) for e in (a, b, c, d)):
            continue
        inside = (column == k) & (max(a, b) + eps < x[:, 1]) & (x[:, 1] < min(c, d) - eps)
        keep &= ~inside
    return keep


def _max_level(ell: Ellipse, p: FloatArray) -> float:
    """``max(ell.level(p))`` for points p (N, 2), compiled (same rounding) [-]."""
    return float(max_level_kernel(p, ell.center, ell.shape))


def _fit_to(ell: Ellipse, p: FloatArray, floor: float) -> Ellipse:
    """Scale ``ell`` about its center so the farthest point of p is on its boundary, then floor
    the semi-axes at ``floor`` [m]. Every point ends with ``level <= 1`` as :meth:`Ellipse.level`
    computes it."""
    s = _max_level(ell, p)
    if s > 0.0:
        ell = Ellipse.from_shape(ell.center, ell.shape / (s * (1.0 + 1e-15)))
    if ell.semi_axes[1] < floor or ell.semi_axes[0] < floor:
        ell = Ellipse.from_axes(ell.center, np.maximum(ell.semi_axes, floor), ell.angle_rad)
    # The round-trips lose a few ulps, and for a thin ellipse (A ~ 1/floor^2) the level itself
    # rounds by up to ~1e-10: shrink A until every point is inside, with a growing margin.
    s, margin = _max_level(ell, p), 1e-15
    while s > 1.0:
        ell = Ellipse.from_shape(ell.center, ell.shape / (s * (1.0 + margin)))
        s, margin = _max_level(ell, p), margin * 1e3
    return ell


def _robust_length(a: float, b: float) -> float:
    return math.hypot(a, b)


def _get_root(r0: float, z0: float, z1: float, g: float) -> float:
    """Eberly's bisection for s with (r0 z0 / (s + r0))^2 + (z1 / (s + 1))^2 = 1 (s > -1);
    returns sigma = s + 1.

    Bisects on sigma > 0 rather than on s, so a root close to s = -1 (a query near
    the major axis, inside the evolute) keeps full *relative* precision in ``x1 = y1 / sigma``.
    """
    n0 = r0 * z0
    lo = z1  # s0 = z1 - 1
    hi = 1.0 if g < 0.0 else _robust_length(n0, z1)  # s1 = 0, or |(n0, z1)| - 1
    sigma = 0.5 * (lo + hi)
    for _ in range(2200):
        sigma = 0.5 * (lo + hi)
        if sigma in (lo, hi):
            break
        ratio0 = n0 / (sigma - 1.0 + r0)
        ratio1 = z1 / sigma
        gs = ratio0 * ratio0 + ratio1 * ratio1 - 1.0
        if gs > 0.0:
            lo = sigma
        elif gs < 0.0:
            hi = sigma
        else:
            break
    return sigma


def _closest_canonical(e0: float, e1: float, y0: float, y1: float) -> tuple[float, float]:
    """Closest point of the curve x0^2/e0^2 + x1^2/e1^2 = 1 to (y0, y1), e0 >= e1 > 0,
    y0, y1 >= 0 (Eberly, "Distance from a point to an ellipse", robust bisection).

    Coordinates below ``1e-15 e_k`` are taken as 0 (the distance is 1-Lipschitz in the query,
    so this moves it by at most that much) to keep the bisection away from subnormals.
    """
    if y0 < 1e-15 * e0:
        y0 = 0.0
    if y1 < 1e-15 * e1:
        y1 = 0.0
    if y1 > 0.0:
        if y0 > 0.0:
            z0 = y0 / e0
            z1 = y1 / e1
            g = z0 * z0 + z1 * z1 - 1.0
            if g != 0.0:
                r0 = (e0 / e1) ** 2
                sigma = _get_root(r0, z0, z1, g)  # s + 1, to full relative precision
                return r0 * y0 / (sigma - 1.0 + r0), y1 / sigma
            return y0, y1
        return 0.0, e1
    numer0 = e0 * y0
    denom0 = e0 * e0 - e1 * e1
    if numer0 < denom0:
        xde0 = numer0 / denom0
        return e0 * xde0, e1 * math.sqrt(max(0.0, 1.0 - xde0 * xde0))
    return e0, 0.0


def closest_point_on_ellipse(ellipse: Ellipse, point: FloatArray) -> ClosestPoint:
    """The boundary point of ``ellipse`` nearest ``point`` (2,) [m], exact to rounding.

    In the ellipse's canonical frame (a along x', b along y', y = R^T (p - c)) the closest
    point x satisfies ``x_k = e_k^2 y_k / (t + e_k^2)`` with t the root of
    ``sum_k (e_k y_k / (t + e_k^2))^2 = 1``; Eberly's bisection finds t to full precision
    (monotone function, bracket refined until the midpoint no longer changes).
    """
    p = np.asarray(point, dtype=np.float64).reshape(2)
    if not np.all(np.isfinite(p)):
        raise ValueError(f"point must be finite, got {p}")
    a, b = float(ellipse.semi_axes[0]), float(ellipse.semi_axes[1])
    c, s = math.cos(ellipse.angle_rad), math.sin(ellipse.angle_rad)
    dx, dy = float(p[0] - ellipse.center[0]), float(p[1] - ellipse.center[1])
    y0 = c * dx + s * dy
    y1 = -s * dx + c * dy
    x0, x1 = _closest_canonical(a, b, abs(y0), abs(y1))
    x0 = math.copysign(x0, y0)
    x1 = math.copysign(x1, y1)
    q = np.array([ellipse.center[0] + c * x0 - s * x1, ellipse.center[1] + s * x0 + c * x1])
    inside = float(ellipse.level(p[None, :])[0]) <= 1.0  # the same test as contains(tol=0)
    return ClosestPoint(point=q, distance_m=math.hypot(x0 - y0, x1 - y1), inside=bool(inside))


def point_ellipse_distance(ellipse: Ellipse, point: FloatArray) -> float:
    """Distance [m] from ``point`` (2,) to the *filled* ellipse: 0 inside, else to the curve."""
    cp = closest_point_on_ellipse(ellipse, point)
    return 0.0 if cp.inside else cp.distance_m


def ellipse_circle_distance(ellipse: Ellipse, circle: Circle) -> EllipseCircleDistance:
    """Exact distance [m] between the filled ellipse and the disc ``circle``.

    For a convex set E, ``dist(E, disc) = max(0, dist(center, E) - r)``; ``dist(center, E)`` is
    0 when the center is inside E, else the distance to the nearest boundary point
    (:func:`closest_point_on_ellipse`). 0 means overlap.
    """
    c = circle.center
    cp = closest_point_on_ellipse(ellipse, c)
    if cp.inside:
        return EllipseCircleDistance(0.0, c)
    return EllipseCircleDistance(max(0.0, cp.distance_m - circle.radius_m), cp.point)


# Compiled kernels: each transcribes the readable reference its docstring names.


@jit
def ellipse_dual_kernel(
    x: FloatArray, tol: float, max_iter: int, inner_tol: float, newton_tol: float
) -> tuple[FloatArray, FloatArray]:
    """:func:`svcctl.core.perception.ellipse._dual_active_set`, compiled: the dual active-set
    method for the minimum-area enclosing ellipse of x (n, 2). Returns (c (2,), A (2, 2))."""
    n = x.shape[0]
    Q = np.empty((n, 3))
    for i in range(n):
        Q[i, 0], Q[i, 1], Q[i, 2] = x[i, 0], x[i, 1], 1.0
    _, V = np.linalg.eigh(x.T @ x)
    along = x @ V[:, 1]
    i0, i1 = int(np.argmin(along)), int(np.argmax(along))
    e0, e1 = x[i1, 0] - x[i0, 0], x[i1, 1] - x[i0, 1]
    side = e0 * (x[:, 1] - x[i0, 1]) - e1 * (x[:, 0] - x[i0, 0])
    W = np.empty(n + 8, dtype=np.int64)
    u = np.empty(n + 8)
    W[0], W[1] = i0, i1
    m = 2
    for k in (int(np.argmax(side)), int(np.argmin(side))):
        seen = False
        for a in range(m):
            if W[a] == k:
                seen = True
        if not seen and abs(side[k]) > 1e-9 * (e0 * e0 + e1 * e1):
            W[m] = k
            m += 1
    for a in range(m):
        u[a] = 1.0 / m
    Minv = np.eye(3)
    h_u = -math.inf
    for _ in range(max_iter):
        QW = Q[W[:m]]
        uw = u[:m]
        M = (QW * uw.reshape(-1, 1)).T @ QW
        Minv = np.linalg.inv(M)  # type: ignore[assignment]  # stubs widen inv's dtype
        G = QW @ Minv @ QW.T
        g = np.diag(G).copy()
        if g.max() - g.min() > 3.0 * inner_tol:
            K = np.ones((m + 1, m + 1))
            K[:m, :m] = -(G * G)
            K[m, m] = 0.0
            rhs = np.zeros(m + 1)
            rhs[:m] = -g
            D = np.linalg.lstsq(K, rhs)[0][:m]
            slope = float(g @ D)
            if slope > newton_tol:
                alpha, block = 1.0, -1
                if D.min() < 0.0:
                    best = math.inf
                    for a in range(m):
                        if D[a] < 0.0:
                            r = -uw[a] / D[a]
                            if r < best:
                                best, block = r, a
                    if best < 1.0:
                        alpha = best
                    else:
                        block = -1
                if h_u > -math.inf:
                    h0 = h_u
                else:
                    sgn, ld = np.linalg.slogdet(M)
                    h0 = ld if sgn > 0 else -math.inf
                un = uw.copy()
                found = block >= 0 and alpha <= 1e-12
                while not found and alpha > 1e-12:
                    trial = uw + alpha * D
                    sgn, ld = np.linalg.slogdet((QW * trial.reshape(-1, 1)).T @ QW)
                    h_t = ld if sgn > 0 else -math.inf
                    if h_t > h0 + 0.25 * alpha * slope:
                        un, h_u, found = trial, h_t, True
                    else:
                        alpha *= 0.5
                        block = -1
                if found:
                    un = np.maximum(un, 0.0)
                    if block >= 0:
                        un[block] = 0.0
                    if un.min() <= 1e-14:
                        mm = 0
                        for a in range(m):
                            if un[a] > 1e-14:
                                W[mm] = W[a]
                                un[mm] = un[a]
                                mm += 1
                        m = mm
                        un = un[:m].copy()
                        h_u = -math.inf
                    s = un.sum()
                    for a in range(m):
                        u[a] = un[a] / s
                    continue
        g_all = ((Q @ Minv) * Q).sum(axis=1)
        if g_all.max() <= 3.0 * (1.0 + tol):
            break
        viol = g_all > 3.0 * (1.0 + tol)
        for a in range(m):
            viol[W[a]] = False
        if not viol.any():
            break
        local = np.zeros(n, dtype=np.bool_)
        any_local = False
        for i in range(n):
            if viol[i] and g_all[i] >= g_all[i - 1] and g_all[i] >= g_all[(i + 1) % n]:
                local[i] = True
                any_local = True
        enter = np.flatnonzero(local if any_local else viol)
        if enter.size > 6:
            enter = enter[np.argsort(-g_all[enter])[:6]]
        ne = enter.size
        for j in enter:
            if m >= W.shape[0]:
                break
            k_j = g_all[j]
            lam = (k_j - 3.0) / (3.0 * (k_j - 1.0)) / ne
            for a in range(m):
                u[a] *= 1.0 - lam
            W[m] = j
            u[m] = lam
            m += 1
        h_u = -math.inf
    xw = x[W[:m]]
    uw = u[:m]
    c = uw @ xw
    d = xw - c
    S = (d * uw.reshape(-1, 1)).T @ d
    A = np.linalg.inv(S) / 2.0
    return c, A  # type: ignore[return-value, unused-ignore]  # some stubs widen inv's dtype


@jit
def max_level_kernel(x: FloatArray, c: FloatArray, A: FloatArray) -> float:
    """``max_i (x_i - c)^T A (x_i - c)`` over x (N, 2), in the order of
    :meth:`svcctl.core.perception.ellipse.Ellipse.level` (so the same rounding) [-]."""
    best = -math.inf
    for i in range(x.shape[0]):
        d0, d1 = x[i, 0] - c[0], x[i, 1] - c[1]
        v: float = A[0, 0] * d0**2 + 2.0 * A[0, 1] * d0 * d1 + A[1, 1] * d1**2
        if v > best or v != v:  # NaN propagates, as np.max would
            best = v
            if v != v:
                return v
    return best


@jit
def _cross(ox: float, oy: float, ax: float, ay: float, bx: float, by: float) -> float:
    """z of (a - o) x (b - o): > 0 when b is left of the directed line o -> a."""
    return (ax - ox) * (by - oy) - (ay - oy) * (bx - ox)


@jit
def _chain(x: FloatArray, order: Any, sign: float) -> Any:
    """Andrew's monotone chain over x[order] (sorted by x, then y): the lower hull for
    ``sign = 1``, the upper hull for ``sign = -1``, both left to right (indices into x)."""
    out = np.empty(order.shape[0], dtype=np.int64)
    m = 0
    for i in order:
        while m >= 2:
            o, a = out[m - 2], out[m - 1]
            if sign * _cross(x[o, 0], x[o, 1], x[a, 0], x[a, 1], x[i, 0], x[i, 1]) > 0.0:
                break
            m -= 1
        out[m] = i
        m += 1
    return out[:m]


@jit
def _chain_at(x: FloatArray, chain: Any, xb: FloatArray, worst: float) -> FloatArray:
    """The chain's height at each of the sorted abscissae xb [m]; NaN outside its x-range. At a
    vertical edge the ``worst`` (+1: higher, -1: lower) end counts."""
    out = np.full(xb.shape[0], np.nan)
    m = chain.shape[0]
    j = 0
    for b in range(xb.shape[0]):
        v = xb[b]
        if m < 2 or v < x[chain[0], 0] or v > x[chain[m - 1], 0]:
            continue
        while j < m - 2 and x[chain[j + 1], 0] < v:
            j += 1
        ax, ay, bx, by = x[chain[j], 0], x[chain[j], 1], x[chain[j + 1], 0], x[chain[j + 1], 1]
        if bx > ax:
            out[b] = ay + (by - ay) * ((v - ax) / (bx - ax))
        else:
            out[b] = max(worst * ay, worst * by) * worst
    return out


@jit
def hull_prefilter_kernel(x: FloatArray, n_columns: int, keep: BoolArray) -> int:
    """A subset of x (N, 2) with the same convex hull, marked in ``keep`` (N,); returns its size.
    Reference: :func:`svcctl.core.perception.ellipse.hull_prefilter_reference`.

    K = the lowest and the highest point of each of ``n_columns`` equal x-columns: hull(K) lies
    inside hull(x), so a point strictly inside hull(K) is no vertex of hull(x) and can go. Per
    column, the heights of hull(K)'s lower chain L and upper chain U at the column's two edges
    bound an interval ``max(L) + eps < y < min(U) - eps`` (L convex, U concave: the extremes
    over the column are at its edges) whose points are strictly inside and are dropped;
    ``eps = 1e-12`` of the extent [m]. K and every other point stay.
    """
    N: int = x.shape[0]
    keep[:] = True
    if N < 4:
        return N
    x0, x1, y0, y1 = x[0, 0], x[0, 0], x[0, 1], x[0, 1]
    for i in range(N):
        x0, x1 = min(x0, x[i, 0]), max(x1, x[i, 0])
        y0, y1 = min(y0, x[i, 1]), max(y1, x[i, 1])
    width = x1 - x0
    extent = max(width, y1 - y0)
    if not (width > 0.0 and extent < math.inf):
        return N
    column = np.empty(N, dtype=np.int64)
    low = np.full(n_columns, -1, dtype=np.int64)
    high = np.full(n_columns, -1, dtype=np.int64)
    for i in range(N):
        k = min(int((x[i, 0] - x0) / width * n_columns), n_columns - 1)
        column[i] = k
        if low[k] < 0 or x[i, 1] < x[low[k], 1]:
            low[k] = i
        if high[k] < 0 or x[i, 1] > x[high[k], 1]:
            high[k] = i
    cand = np.empty(2 * n_columns, dtype=np.int64)
    m = 0
    for k in range(n_columns):
        if low[k] >= 0:
            cand[m] = low[k]
            m += 1
            if high[k] != low[k]:
                cand[m] = high[k]
                m += 1
    cand = cand[:m]
    by_y = cand[np.argsort(x[cand, 1], kind="mergesort")]
    order = by_y[np.argsort(x[by_y, 0], kind="mergesort")]  # by x, then y
    edges = np.empty(n_columns + 1)
    for k in range(n_columns + 1):
        edges[k] = x0 + width * (k / n_columns)
    lower = _chain_at(x, _chain(x, order, 1.0), edges, 1.0)
    upper = _chain_at(x, _chain(x, order, -1.0), edges, -1.0)
    eps = 1e-12 * extent
    y_lo = np.empty(n_columns)
    y_hi = np.empty(n_columns)
    for k in range(n_columns):
        a, b, c, d = lower[k], lower[k + 1], upper[k], upper[k + 1]
        if a == a and b == b and c == c and d == d:
            y_lo[k], y_hi[k] = max(a, b) + eps, min(c, d) - eps
        else:  # a column edge outside hull(K)'s x-range: drop nothing there
            y_lo[k], y_hi[k] = math.inf, -math.inf
    n_keep: int = N
    for i in range(N):
        k = column[i]
        if y_lo[k] < x[i, 1] < y_hi[k]:
            keep[i] = False
            n_keep -= 1
    return n_keep
