"""The latent Riccati equation on the states that reach the cost (``lqr.cost_closure``, ``lqr.dare``)."""

import numpy as np
import pytest
import scipy.linalg

from dkmpc.control.classic.lqr import cost_closure, dare
from dkmpc.errors import SolverError


def _double_integrator_with_a_loose_mode(coupled: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A discrete double integrator (states 0, 1) beside a mode at 1.05 that no input reaches (state 2);
    ``coupled``: the position reads that mode, so it reaches the cost."""
    dt = 0.1
    A = np.array([[1.0, dt, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.05]])
    if coupled:
        A[0, 2] = 0.01
    B = np.array([[0.5 * dt * dt], [dt], [0.0]])
    Q = np.diag([1.0, 0.1, 0.0])
    R = np.array([[0.01]])
    return A, B, Q, R


def test_the_closure_holds_the_weighted_states_and_what_they_read():
    A, _, Q, _ = _double_integrator_with_a_loose_mode(coupled=False)
    assert cost_closure(A, Q).tolist() == [True, True, False]
    A, _, Q, _ = _double_integrator_with_a_loose_mode(coupled=True)
    assert cost_closure(A, Q).tolist() == [True, True, True]
    # transitively: state 0 reads 1, 1 reads 2; Q weighs only 0
    chain = np.array([[1.0, 1.0, 0.0, 0.0], [0.0, 1.0, 1.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 2.0]])
    assert cost_closure(chain, np.diag([1.0, 0.0, 0.0, 0.0])).tolist() == [True, True, True, False]


def test_a_loose_unstable_mode_the_cost_never_sees_leaves_the_riccati_solution_of_the_rest():
    A, B, Q, R = _double_integrator_with_a_loose_mode(coupled=False)
    P, K, regularised = dare(A, B, Q, R)
    P2 = scipy.linalg.solve_discrete_are(A[:2, :2], B[:2], Q[:2, :2], R)  # the known answer: the integrator alone
    np.testing.assert_allclose(P[:2, :2], P2, rtol=1e-10)
    assert np.all(P[2] == 0.0) and np.all(P[:, 2] == 0.0) and np.all(K[:, 2] == 0.0)
    np.testing.assert_allclose(K[:, :2], np.linalg.solve(R + B[:2].T @ P2 @ B[:2], B[:2].T @ P2 @ A[:2, :2]))
    assert not regularised
    # the closed loop of the integrator is stable; the loose mode keeps its 1.05 (no input reaches it)
    assert np.max(np.abs(np.linalg.eigvals(A[:2, :2] - B[:2] @ K[:, :2]))) < 1.0


def test_the_same_mode_read_by_the_position_is_refused():
    """Negative control: once the cost sees the unreachable unstable mode there is no stabilising solution."""
    A, B, Q, R = _double_integrator_with_a_loose_mode(coupled=True)
    with pytest.raises(SolverError, match="not stabilisable"):
        dare(A, B, Q, R)
