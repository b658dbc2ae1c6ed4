"""The QP of Eq. 10: piqp (reused workspace) against independent solvers; solution checks."""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers

from svcctl.core.control.qp import BoxQP, PiqpBoxSolver, build_qp, check_solution, make_solver
from svcctl.core.errors import InputError, SolverError


def _random_problem(rng: np.random.Generator) -> BoxQP:
    J = rng.normal(size=(6, 7))
    if rng.random() < 0.3:  # a singular Jacobian: two equal columns
        J[:, 3] = J[:, 2]
    v_des = rng.normal(size=6)
    qd_reg = rng.normal(size=7)
    ub = rng.uniform(0.0, 1.0, 7)
    lb = -rng.uniform(0.0, 1.0, 7)
    if rng.random() < 0.3:
        lb[0] = ub[0] = 0.0  # a zero bound
    return build_qp(J, v_des, qd_reg, 1e-2, lb, ub)  # conditioned enough for 1e-6 agreement


def test_build_qp_is_eq10_in_standard_form() -> None:
    rng = np.random.default_rng(0)
    J, v, r = rng.normal(size=(6, 7)), rng.normal(size=6), rng.normal(size=7)
    w = 1e-7
    qp = build_qp(J, v, r, w, -np.ones(7), np.ones(7))
    x = rng.normal(size=7)
    cost = np.sum((v - J @ x) ** 2) + w * np.sum((r - x) ** 2)
    const = v @ v + w * r @ r
    assert 0.5 * x @ qp.H @ x + qp.g @ x + const == pytest.approx(cost, rel=1e-10)


@pytest.mark.parametrize("other", ["daqp", "quadprog"])
def test_piqp_matches_a_second_solver(other: str) -> None:
    rng = np.random.default_rng(1)
    piqp_solver = PiqpBoxSolver(7)
    for _ in range(200):
        qp = _random_problem(rng)
        x = piqp_solver.solve(qp)
        y = qpsolvers.solve_qp(qp.H, qp.g, lb=qp.lb, ub=qp.ub, solver=other)
        assert y is not None
        np.testing.assert_allclose(x, y, atol=1e-6)
        assert np.all(x >= qp.lb)
        assert np.all(x <= qp.ub)


def test_general_path_uses_any_backend() -> None:
    rng = np.random.default_rng(2)
    qp = _random_problem(rng)
    x = make_solver("daqp", 7).solve(qp)
    np.testing.assert_allclose(x, PiqpBoxSolver(7).solve(qp), atol=1e-6)


def test_unknown_solver_names_the_installed_ones() -> None:
    with pytest.raises(InputError, match=r"not installed; available: .*piqp"):
        make_solver("no-such-solver", 7)


def test_check_solution_rejects_garbage() -> None:
    qp = build_qp(np.eye(6, 7), np.zeros(6), np.zeros(7), 1e-3, -np.ones(7), np.ones(7))
    with pytest.raises(SolverError, match="no solution"):
        check_solution(None, qp, "x")
    with pytest.raises(SolverError, match="finite"):
        check_solution(np.full(7, np.nan), qp, "x")
    with pytest.raises(SolverError, match="leaves its bounds by 1"):
        check_solution(np.full(7, 2.0), qp, "x")
