r"""The QP of Eq. 10, built by one function and solved by another.

.. math::

    \dot q_{opt} = \arg\min_{\dot q} \|v_{des} - J \dot q\|^2
                   + \omega_{reg} \|\dot q_{reg} - \dot q\|^2
    \quad \text{s.t.} \quad \dot q_{lb} \le \dot q \le \dot q_{ub}

In the standard form :math:`\min \tfrac12 x^T H x + g^T x`:
:math:`H = 2 (J^T J + \omega_{reg} I)` (n, n) and
:math:`g = -2 (J^T v_{des} + \omega_{reg} \dot q_{reg})` (n,), with J (6, n), v_des (6,).
The box comes from :func:`svcctl.core.braking.safe_bounds.command_bounds` (position and safe bounds,
Eq. 6, expressed on the velocity).

:class:`PiqpBoxSolver` keeps one piqp dense workspace and updates it in place every period;
:class:`QpsolversBoxSolver` goes through ``qpsolvers`` for any other backend. Both check the
solution (finite, inside the box) and raise :class:`SolverError` otherwise: an unchecked
solution is never passed on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from ..compiled import jit
from ..errors import InputError, SolverError

FloatArray = NDArray[np.float64]

#: How far outside its box a solution may be before it is rejected [rad/s].
BOX_TOLERANCE = 1e-6


@dataclass
class BoxQP:
    """min 1/2 x^T H x + g^T x s.t. lb <= x <= ub; H (n, n), g, lb, ub (n,)."""

    H: FloatArray
    g: FloatArray
    lb: FloatArray
    ub: FloatArray


def build_qp(
    J: FloatArray,
    v_des: FloatArray,
    qd_reg: FloatArray,
    w_reg: float,
    lb: FloatArray,
    ub: FloatArray,
    out: BoxQP | None = None,
) -> BoxQP:
    """Eq. 10 in standard form (see module doc); fills ``out`` in place when given.

    Compiled: :func:`qp_kernel`.
    """
    n = J.shape[1]
    if out is None:
        out = BoxQP(np.zeros((n, n), order="F"), np.zeros(n), np.zeros(n), np.zeros(n))
    np.matmul(J.T, J, out=out.H)
    out.H.flat[:: n + 1] += w_reg
    out.H *= 2.0
    np.matmul(J.T, v_des, out=out.g)
    out.g += w_reg * qd_reg
    out.g *= -2.0
    out.lb[:] = lb
    out.ub[:] = ub
    return out


def check_solution(x: FloatArray | None, qp: BoxQP, solver: str) -> FloatArray:
    """The solution, clipped into its box, or SolverError if it is missing or wrong."""
    if x is None:
        raise SolverError(f"{solver}: no solution")
    if x.shape != qp.lb.shape:
        raise SolverError(f"{solver}: solution is not a finite vector of shape {qp.lb.shape}")
    worst = float(np.max(np.maximum(qp.lb - x, x - qp.ub)))  # NaN for a NaN entry
    if not worst <= BOX_TOLERANCE:
        if worst != worst:
            raise SolverError(f"{solver}: solution is not a finite vector of shape {qp.lb.shape}")
        raise SolverError(f"{solver}: solution leaves its bounds by {worst:.3g} rad/s")
    return np.minimum(np.maximum(x, qp.lb), qp.ub)


class BoxSolver(Protocol):
    name: str

    def solve(self, qp: BoxQP) -> FloatArray: ...


class PiqpBoxSolver:
    """piqp's dense solver with a workspace reused across periods (the fast path)."""

    name = "piqp"

    def __init__(self, n: int) -> None:
        import piqp

        self._piqp = piqp
        self._solver = piqp.DenseSolver()
        self._solver.settings.verbose = False
        self._solver.settings.eps_abs = 1e-10
        self._solver.settings.eps_rel = 1e-10
        self._n = n
        self._ready = False

    def solve(self, qp: BoxQP) -> FloatArray:
        s = self._solver
        if not self._ready:
            s.setup(P=qp.H, c=qp.g, x_l=qp.lb, x_u=qp.ub)
            self._ready = True
        else:
            s.update(P=qp.H, c=qp.g, x_l=qp.lb, x_u=qp.ub)
        status = s.solve()
        if status != self._piqp.PIQP_SOLVED:
            self._ready = False  # start afresh next time
            raise SolverError(f"piqp: {status}")
        x = check_solution(np.asarray(s.result.x, dtype=np.float64), qp, self.name)
        polish_kernel(qp.H, qp.g, qp.lb, qp.ub, x, 1e-7)  # keeps x when it cannot refine
        return x


def polish(x: FloatArray, qp: BoxQP, tol: float = 1e-7) -> FloatArray:
    """Refine an interior-point solution on its active set (exact KKT solve).

    Variables within ``tol`` of a bound are fixed there; the free ones solve
    ``H_ff x_f = -(g_f + H_fa x_a)``. The refined point is kept only if it stays in the box and
    its multipliers have the right signs (so it is the exact optimum); otherwise ``x`` is kept.

    Compiled: :func:`polish_kernel`.
    """
    at_lb = x <= qp.lb + tol
    at_ub = x >= qp.ub - tol
    fixed = at_lb | at_ub
    y = np.where(at_lb, qp.lb, np.where(at_ub, qp.ub, x))
    free = ~fixed
    if free.any():
        Hff = qp.H[np.ix_(free, free)]
        rhs = -(qp.g[free] + qp.H[np.ix_(free, fixed)] @ y[fixed])
        try:
            y[free] = np.linalg.solve(Hff, rhs)
        except np.linalg.LinAlgError:
            return x
    grad = qp.H @ y + qp.g  # KKT: grad = mu_lb - mu_ub on the active set
    ok = (
        np.all(y >= qp.lb - 1e-12)
        and np.all(y <= qp.ub + 1e-12)
        and np.all(grad[at_lb & ~at_ub] >= -1e-9)
        and np.all(grad[at_ub & ~at_lb] <= 1e-9)
    )
    return np.clip(y, qp.lb, qp.ub) if ok else x


class QpsolversBoxSolver:
    """Any qpsolvers backend, called afresh each period (the general path)."""

    def __init__(self, name: str) -> None:
        import qpsolvers

        if name not in qpsolvers.available_solvers:
            raise InputError(
                f"QP solver {name!r} is not installed; available: "
                f"{', '.join(sorted(qpsolvers.available_solvers))}",
                field="controller.solver",
            )
        self._qpsolvers = qpsolvers
        self.name = name

    def solve(self, qp: BoxQP) -> FloatArray:
        try:
            x = self._qpsolvers.solve_qp(
                np.ascontiguousarray(qp.H), qp.g, lb=qp.lb, ub=qp.ub, solver=self.name
            )
        except Exception as exc:  # a backend's own failure: reported, never passed on
            raise SolverError(f"{self.name}: {type(exc).__name__}: {exc}") from exc
        return check_solution(None if x is None else np.asarray(x, dtype=np.float64), qp, self.name)


def make_solver(name: str, n: int) -> BoxSolver:
    """piqp with a reused workspace, or any installed qpsolvers backend by name."""
    if name == "piqp":
        return PiqpBoxSolver(n)
    return QpsolversBoxSolver(name)


def cholesky_factor(M: FloatArray) -> FloatArray | None:
    """The lower factor L (n, n) of ``M = L L^T``, or None when ``M`` (n, n) is not positive
    definite: numpy's ``np.linalg.cholesky``, which the compiled path's one Cholesky
    transcribes row by row. Compiled: :func:`cholesky_kernel`."""
    try:
        L = np.asarray(np.linalg.cholesky(M), dtype=np.float64)
    except np.linalg.LinAlgError:
        return None
    return L


def cholesky_solve(L: FloatArray, b: FloatArray) -> FloatArray:
    """``x = (L L^T)^{-1} b`` (n,) with a lower factor ``L`` (:func:`cholesky_factor`): the
    forward solve ``L y = b``, then the back solve ``L^T x = y``.
    Compiled: :func:`cholesky_solve_kernel`."""
    return np.asarray(np.linalg.solve(L.T, np.linalg.solve(L, b)), dtype=np.float64)


# Compiled kernels: each transcribes the readable reference its docstring names.


@jit
def cholesky_kernel(M: FloatArray, L: FloatArray) -> bool:
    """``M = L L^T`` (n, n), the lower factor written into ``L`` (zeros above the diagonal on
    entry); False when ``M`` is not positive definite. The reference is
    :func:`cholesky_factor` (numpy's ``np.linalg.cholesky``); :func:`cholesky_solve_kernel`
    solves with the factor. The one Cholesky of the compiled path: Eq. 10's optimum
    (:func:`qp_kernel`) and the active-set polish (:func:`polish_kernel`) share it."""
    n = M.shape[0]
    for i in range(n):
        for j in range(i + 1):
            acc = M[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            if i == j:
                if acc <= 0.0:
                    return False
                L[i, i] = math.sqrt(acc)
            else:
                L[i, j] = acc / L[j, j]
    return True


@jit
def cholesky_solve_kernel(L: FloatArray, b: FloatArray, x: FloatArray) -> None:
    """``x = (L L^T)^{-1} b`` (n,) with :func:`cholesky_kernel`'s factor: forward, then back
    substitution in place (reference: :func:`cholesky_solve`)."""
    n = b.shape[0]
    for i in range(n):
        acc = b[i]
        for k in range(i):
            acc -= L[i, k] * x[k]
        x[i] = acc / L[i, i]
    for i in range(n - 1, -1, -1):
        acc = x[i]
        for k in range(i + 1, n):
            acc -= L[k, i] * x[k]
        x[i] = acc / L[i, i]


@jit
def qp_kernel(
    J: FloatArray,
    v_fb: FloatArray,
    v_traj: FloatArray,
    qd_reg: FloatArray,
    w_reg: float,
    qd_brake: FloatArray,
    s_override: float,
    s_prev: float,
    s_rise: float,
    lo: FloatArray,
    hi: FloatArray,
    safe_lo: FloatArray,
    safe_hi: FloatArray,
    H: FloatArray,
    g: FloatArray,
    u: FloatArray,
) -> tuple[float, bool, bool]:
    """Eq. 10 without bounds and the time scaling of :mod:`svcctl.core.control.controller`.

    Fills ``H = 2 (J^T J + w I)`` and ``g = -2 (J^T v_des + w qd_reg)`` for the box QP (as
    :func:`build_qp` builds them, with
    ``v_des = v_fb + s v_traj``) and ``u = -H^{-1} g``, the unconstrained optimum. ``s`` is
    ``min(1, min_i qd_brake_i / |u_ff,i|, s_prev + s_rise)`` (``s_override`` replaces the band
    when it is not NaN: the baselines). Returns (s, u inside [lo, hi], a safe bound binds).
    """
    m, n = J.shape
    rhs_fb = np.empty(n)
    rhs_ff = np.empty(n)
    for i in range(n):
        sf = 0.0
        st = 0.0
        for r in range(m):
            sf += J[r, i] * v_fb[r]
            st += J[r, i] * v_traj[r]
        rhs_fb[i] = 2.0 * (sf + w_reg * qd_reg[i])
        rhs_ff[i] = 2.0 * st
        for j in range(i, n):
            h = 0.0
            for r in range(m):
                h += J[r, i] * J[r, j]
            H[i, j] = 2.0 * h
            H[j, i] = 2.0 * h
        H[i, i] += 2.0 * w_reg
    # Cholesky H = L L^T, then both solves.
    L = np.zeros((n, n))
    if not cholesky_kernel(H, L):
        return 0.0, False, True
    u_fb = np.empty(n)
    u_ff = np.empty(n)
    cholesky_solve_kernel(L, rhs_fb, u_fb)
    cholesky_solve_kernel(L, rhs_ff, u_ff)
    if math.isnan(s_override):
        s_band = math.inf
        for i in range(n):
            need = abs(u_ff[i])
            if need > 1e-12:
                s_band = min(s_band, qd_brake[i] / need)
    else:
        s_band = s_override
    s = max(min(1.0, s_band, s_prev + s_rise), 0.0)
    inside = True
    binds = s < 1.0
    for i in range(n):
        u[i] = u_fb[i] + s * u_ff[i]
        g[i] = -(rhs_fb[i] + s * rhs_ff[i])
        if not (lo[i] <= u[i] <= hi[i]):  # also False for NaN
            inside = False
        if u[i] > safe_hi[i] or u[i] < safe_lo[i]:
            binds = True
    return s, inside, binds


@jit
def polish_kernel(H: FloatArray, g: FloatArray, lb: FloatArray, ub: FloatArray, x: FloatArray,
                  tol: float) -> bool:  # fmt: skip
    """:func:`svcctl.core.control.qp.polish` in place: refine ``x`` on its active set (exact KKT).

    Returns False (``x`` untouched) when the refined point leaves the box or a multiplier
    has the wrong sign; then the caller keeps the solver's ``x``.
    """
    n = x.shape[0]
    y = x.copy()
    free = np.empty(n, dtype=np.bool_)
    nf = 0
    for i in range(n):
        if x[i] <= lb[i] + tol:
            y[i] = lb[i]
            free[i] = False
        elif x[i] >= ub[i] - tol:
            y[i] = ub[i]
            free[i] = False
        else:
            free[i] = True
            nf += 1
    if nf > 0:
        idx = np.empty(nf, dtype=np.int64)
        k = 0
        for i in range(n):
            if free[i]:
                idx[k] = i
                k += 1
        M = np.empty((nf, nf))
        rhs = np.empty(nf)
        for a in range(nf):
            i = idx[a]
            acc = -g[i]
            for j in range(n):
                if not free[j]:
                    acc -= H[i, j] * y[j]
            rhs[a] = acc
            for b in range(nf):
                M[a, b] = H[i, idx[b]]
        L = np.zeros((nf, nf))  # Cholesky of the free block
        if not cholesky_kernel(M, L):
            return False
        z = np.empty(nf)
        cholesky_solve_kernel(L, rhs, z)
        for a in range(nf):
            y[idx[a]] = z[a]
    for i in range(n):
        if y[i] < lb[i] - 1e-12 or y[i] > ub[i] + 1e-12:
            return False
        if not free[i]:
            grad = g[i]
            for j in range(n):
                grad += H[i, j] * y[j]
            at_lb = y[i] == lb[i]
            at_ub = y[i] == ub[i]
            if at_lb and not at_ub and grad < -1e-9:
                return False
            if at_ub and not at_lb and grad > 1e-9:
                return False
    for i in range(n):
        x[i] = min(max(y[i], lb[i]), ub[i])
    return True
