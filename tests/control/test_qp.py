"""The QP layer agrees with an exact active-set enumeration."""

import numpy as np
import pytest

from dkmpc.control.dkmpc.qp import INF, FixedHessianQP, solve_qp_reference
from dkmpc.errors import SolverError


def _random_problem(rng, n, m):
    M = rng.normal(size=(n, n))
    H = M @ M.T + 0.5 * np.eye(n)
    lb = -rng.uniform(0.05, 0.5, n)
    ub = rng.uniform(0.05, 0.5, n)
    G = rng.normal(size=(m, n)) if m else None
    ubA = rng.uniform(0.0, 0.3, m) if m else None
    lbA = np.full(m, -INF) if m else None
    return H, lb, ub, G, lbA, ubA


@pytest.mark.parametrize("solver", ["daqp", "osqp"])
@pytest.mark.parametrize("m", [0, 3])
def test_matches_reference_with_active_constraints(solver, m):
    rng = np.random.default_rng(11 + m)
    n_active = 0
    for _trial in range(12):
        H, lb, ub, G, lbA, ubA = _random_problem(rng, 4, m)
        qp = FixedHessianQP(H, lb, ub, G, solver=solver, eps=1e-10)
        for _ in range(3):  # several linear terms on the same factored Hessian
            f = rng.normal(scale=3.0, size=4)
            ref = solve_qp_reference(H, f, lb, ub, G, lbA, ubA)
            res = qp.solve(f, lbA=lbA, ubA=ubA)
            assert res.ok, res.status
            np.testing.assert_allclose(res.x, ref, atol=1e-6)
            n_active += int(np.sum(np.isclose(ref, lb) | np.isclose(ref, ub)))
    assert n_active > 20  # the test really exercises active bounds


@pytest.mark.parametrize("solver", ["daqp", "osqp"])
def test_new_rows_and_bounds_each_solve(solver):
    rng = np.random.default_rng(5)
    H, lb, ub, G, _lbA, _ubA = _random_problem(rng, 3, 2)
    qp = FixedHessianQP(H, lb, ub, G, solver=solver, eps=1e-10)
    for _ in range(5):
        G2 = rng.normal(size=(2, 3))
        lb2, ub2 = lb * rng.uniform(0.5, 1, 3), ub * rng.uniform(0.5, 1, 3)
        lbA2, ubA2 = -rng.uniform(0.1, 0.2, 2), rng.uniform(0.0, 0.1, 2)
        f = rng.normal(scale=2.0, size=3)
        res = qp.solve(f, lb=lb2, ub=ub2, lbA=lbA2, ubA=ubA2, G=G2)
        ref = solve_qp_reference(H, f, lb2, ub2, G2, lbA2, ubA2)
        np.testing.assert_allclose(res.x, ref, atol=1e-6)


def test_unconstrained_interior_equals_newton_step():
    rng = np.random.default_rng(2)
    H, *_ = _random_problem(rng, 5, 0)
    f = rng.normal(scale=0.01, size=5)
    qp = FixedHessianQP(H, np.full(5, -INF), np.full(5, INF))
    np.testing.assert_allclose(qp.solve(f).x, np.linalg.solve(H, -f), atol=1e-10)


def test_strided_inputs_are_copied_safely():
    rng = np.random.default_rng(3)
    H, lb, ub, *_ = _random_problem(rng, 4, 0)
    big = np.zeros((8, 8))
    big[::2, ::2] = H
    qp = FixedHessianQP(big[::2, ::2], lb[::1], ub)
    f = np.repeat(rng.normal(size=4), 2)[::2]  # a strided view
    np.testing.assert_allclose(qp.solve(f).x, solve_qp_reference(H, f, lb, ub), atol=1e-8)


def test_bad_inputs_raise():
    with pytest.raises(SolverError, match="not one of"):
        FixedHessianQP(np.eye(2), -np.ones(2), np.ones(2), solver="cplex")
    with pytest.raises(SolverError, match="positive definite"):
        FixedHessianQP(-np.eye(2), -np.ones(2), np.ones(2))


def test_reset_forgets_the_working_set():
    # min 1/2 x'x + f'x with x >= 0 and f = 1: the solution has every x on its lower bound 0
    n = 6
    qp = FixedHessianQP(np.eye(n), np.zeros(n), np.full(n, INF))
    f = np.ones(n)
    cold = qp.solve(f)
    warm = qp.solve(f)  # the working set of the first solve is already the solution's
    qp.reset()
    again = qp.solve(f)
    for r in (cold, warm, again):
        assert r.ok
        np.testing.assert_allclose(r.x, 0.0, atol=1e-12)
    assert cold.iterations >= n and warm.iterations < cold.iterations  # the warm start is real
    assert again.iterations == cold.iterations  # and reset gives the cold solve back
