"""Linear-quadratic building blocks: the latent LQR and the condensed predictions.

For ``z[k+1] = A z[k] + B u[k]`` and a stacked input ``U = [u_0; ...; u_{H-1}]``
the condensed prediction is ``z_k = Phi_k z_0 + Gamma_k U`` for ``k = 0..H``.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from dkmpc.errors import SolverError


def prediction_matrices(A: np.ndarray, B: np.ndarray, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Condensed prediction ``z_k = Phi[k] z0 + Gamma[k] U``.

    Args:
        A: ``(n, n)``. B: ``(n, m)``. horizon: ``H >= 1``.

    Returns:
        ``Phi (H+1, n, n)`` and ``Gamma (H+1, n, H*m)`` (``Gamma[0] = 0``).
    """
    n, m = B.shape
    phi = np.empty((horizon + 1, n, n))
    gam = np.zeros((horizon + 1, n, horizon * m))
    phi[0] = np.eye(n)
    for k in range(1, horizon + 1):
        phi[k] = A @ phi[k - 1]
        gam[k] = A @ gam[k - 1]
        gam[k][:, (k - 1) * m : k * m] = B
    return phi, gam


def cost_closure(A: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """``(n,)`` bool: the latent states ``Q`` weighs and every state their dynamics read, transitively.

    The states outside it never reach the cost: whatever they do, the cost of a plan is the same.
    """
    weighed = np.abs(np.asarray(Q)) > 0
    seen = np.asarray(weighed.any(axis=0) | weighed.any(axis=1), dtype=bool)
    while True:
        grown = seen | (np.abs(A[seen]) > 0).any(axis=0)
        if bool((grown == seen).all()):
            return seen
        seen = np.asarray(grown, dtype=bool)


def dare(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """Infinite-horizon discrete LQR: Riccati solution and gain.

    Minimises ``sum_k z_k' Q z_k + u_k' R u_k``; the optimal input is
    ``u = -K z``. The equation is solved on the states of :func:`cost_closure`
    only (``P`` and ``K`` are zero on the others, which never reach the cost:
    exact, and a mode there that is neither stable nor reachable by the inputs
    does not make the problem unsolvable). If it has no stabilising solution with
    ``Q`` itself (latent modes that Q does not see and that are not stable),
    it is retried once with ``Q + 1e-6 max(diag Q) I``.

    Args:
        A: ``(n, n)``. B: ``(n, m)``. Q: ``(n, n)`` PSD. R: ``(m, m)`` PD.

    Returns:
        ``P (n, n)``, ``K (m, n)`` and whether ``Q`` had to be regularised.

    Raises:
        SolverError: no stabilising solution even after regularisation
            (the model is not stabilisable).
    """
    keep = cost_closure(A, Q)
    if not keep.all():
        n = A.shape[0]
        p_s, k_s, regularised = dare(A[np.ix_(keep, keep)], B[keep], Q[np.ix_(keep, keep)], R)
        P, K = np.zeros((n, n)), np.zeros((B.shape[1], n))
        P[np.ix_(keep, keep)], K[:, keep] = p_s, k_s
        return P, K, regularised
    regularised = False
    for attempt in range(2):
        q = Q if attempt == 0 else Q + 1e-6 * max(float(np.max(np.diag(Q))), 1e-12) * np.eye(len(Q))
        try:
            P = scipy.linalg.solve_discrete_are(A, B, q, R)
        except (np.linalg.LinAlgError, ValueError):
            regularised = True
            continue
        P = 0.5 * (P + P.T)
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        rho = float(np.max(np.abs(np.linalg.eigvals(A - B @ K))))
        if np.all(np.isfinite(P)) and rho < 1.0:
            return P, K, regularised
        regularised = True
    raise SolverError(
        "the latent Riccati equation has no stabilising solution: the model's (A, B) is not "
        "stabilisable; use terminal='q' or 'none'"
    )
