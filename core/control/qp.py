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

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError, SolverError
from ..fast import polish_kernel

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
    """Eq. 10 in standard form (see module doc); fills ``out`` in place when given."""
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
