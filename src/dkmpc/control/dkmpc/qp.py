"""A small QP layer for the condensed MPC problem.

Solves::

    min_x  0.5 x' H x + f' x
    s.t.   lb <= x <= ub                 (simple bounds)
           lbA <= G x <= ubA             (general rows, optional)

with the Hessian ``H`` fixed at construction and the linear term (and the
bounds, and optionally ``G``) updated every solve. Two back-ends:

* ``"daqp"``: DAQP's dense dual active-set solver through ``daqp.Model``; the
  Hessian is factored once in ``setup`` and each step only calls ``update``.
  DAQP silently misreads strided or non-float64 arrays, so everything handed
  to it is copied into float64, C-contiguous buffers owned here.
* ``"osqp"``: OSQP (ADMM) with a fixed sparsity pattern; ``eps`` sets both its
  absolute and relative tolerances (its default 1e-3 is far too loose for
  control: use 1e-6 or tighter when comparing).

:func:`solve_qp_reference` enumerates active sets exactly: a reference for
tests on tiny problems.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import numpy as np

from dkmpc.errors import SolverError

SOLVERS = ("daqp", "osqp")
#: What DAQP and OSQP treat as "no bound".
INF = 1e30


@dataclass
class QPResult:
    """One solve.

    Attributes:
        x: ``(n,)`` solution (meaningless when ``ok`` is false).
        ok: the solver reports an optimal solution and ``x`` is finite.
        status: the solver's own status (int for DAQP, str for OSQP).
        iterations: solver iterations.
        solve_time_s: wall time of the solve call [s].
    """

    x: np.ndarray
    ok: bool
    status: object
    iterations: int
    solve_time_s: float


def _c64(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


class FixedHessianQP:
    """A QP with a fixed Hessian, re-solved with new linear data each step.

    Args:
        hessian: ``(n, n)`` symmetric positive definite (symmetrised here).
        lb, ub: ``(n,)`` simple bounds (use +-:data:`INF` for none).
        G: ``(m, n)`` general constraint rows, or ``None`` for none.
        solver: ``"daqp"`` or ``"osqp"``.
        eps: OSQP tolerance (absolute and relative); ignored by DAQP.
        time_limit_s: solver time limit [s] (``None``: none).
        max_iter: iteration limit.

    Raises:
        SolverError: unknown solver, wrong shapes, or a Hessian that is not
            positive definite.
    """

    def __init__(
        self,
        hessian: np.ndarray,
        lb: np.ndarray,
        ub: np.ndarray,
        G: np.ndarray | None = None,
        *,
        solver: str = "daqp",
        eps: float = 1e-7,
        time_limit_s: float | None = None,
        max_iter: int = 10000,
    ) -> None:
        if solver not in SOLVERS:
            raise SolverError(f"QP solver {solver!r} is not one of {SOLVERS}")
        h = _c64(hessian)
        n = h.shape[0]
        if h.shape != (n, n):
            raise SolverError(f"Hessian has shape {h.shape}; expected square")
        self.H = _c64(0.5 * (h + h.T))
        try:
            np.linalg.cholesky(self.H)
        except np.linalg.LinAlgError as exc:
            raise SolverError("QP Hessian is not positive definite") from exc
        self.n = n
        self.m = 0 if G is None else int(np.shape(G)[0])
        self.solver = solver
        self.eps = float(eps)
        self.time_limit_s = time_limit_s
        self.max_iter = int(max_iter)
        self._lb = _c64(np.broadcast_to(lb, (n,)))
        self._ub = _c64(np.broadcast_to(ub, (n,)))
        self._G = np.zeros((self.m, n)) if G is None else _c64(G)
        if self._G.shape != (self.m, n):
            raise SolverError(f"constraint matrix has shape {self._G.shape}; expected ({self.m}, {n})")
        # buffers handed to the solver: [simple bounds; general rows]
        self._bu = np.empty(n + self.m)
        self._bl = np.empty(n + self.m)
        self._bu[:n], self._bl[:n] = self._ub, self._lb
        self._bu[n:], self._bl[n:] = INF, -INF
        self._f = np.zeros(n)
        if solver == "daqp":
            self._setup_daqp()
        else:
            self._setup_osqp()

    @property
    def lower(self) -> np.ndarray:
        """``(n,)`` the simple lower bounds (a copy)."""
        return self._lb.copy()

    @property
    def upper(self) -> np.ndarray:
        """``(n,)`` the simple upper bounds (a copy)."""
        return self._ub.copy()

    @property
    def rows(self) -> np.ndarray:
        """``(m, n)`` the general rows as set up (a copy)."""
        return self._G.copy()

    @property
    def rows_buffer(self) -> np.ndarray:
        """``(m, n)`` the rows handed to the solver, live: change them in place, then pass this as ``G``."""
        return self._G

    def reset(self) -> None:
        """Forget what earlier solves left in the solver (DAQP's working set, OSQP's warm start)."""
        if self.solver == "daqp":
            self._setup_daqp()
        else:
            self._setup_osqp()

    # ------------------------------------------------------------------ set-up
    def _setup_daqp(self) -> None:
        import daqp

        self._model = daqp.Model()
        self._sense = np.zeros(self.n + self.m, dtype=np.int32)
        flag, _ = self._model.setup(self.H, self._f, self._G, self._bu, self._bl, self._sense)
        if flag < 0:
            raise SolverError(f"DAQP set-up failed with exit flag {flag}")
        settings: dict[str, float] = {"iter_limit": self.max_iter}
        if self.time_limit_s is not None:
            settings["time_limit"] = float(self.time_limit_s)
        self._model.settings = settings

    def _setup_osqp(self) -> None:
        import osqp
        import scipy.sparse as sp

        self._osqp_status_ok = ("solved",)
        P = sp.triu(sp.csc_matrix(self.H), format="csc")
        # keep every entry of G in the pattern so later updates of G fit it
        rows = np.repeat(np.arange(self.m), self.n)
        cols = np.tile(np.arange(self.n), self.m)
        g = sp.csc_matrix((np.ones(rows.size), (rows, cols)), shape=(self.m, self.n))
        A = sp.vstack([sp.identity(self.n, format="csc"), g], format="csc")
        A.sort_indices()  # pyright: ignore[reportAttributeAccessIssue] (scipy's stubs: vstack gives csc here)
        # map the data array of A to G's entries (csc order: column-major)
        a_rows = A.indices  # pyright: ignore[reportAttributeAccessIssue]
        a_cols = np.repeat(np.arange(self.n), np.diff(A.indptr))  # pyright: ignore[reportAttributeAccessIssue]
        self._g_mask = a_rows >= self.n
        self._g_rows = a_rows[self._g_mask] - self.n
        self._g_cols = a_cols[self._g_mask]
        self._Ax = A.data.copy()
        self._Ax[self._g_mask] = self._G[self._g_rows, self._g_cols]
        A.data = self._Ax.copy()
        self._model = osqp.OSQP()
        settings = dict(
            verbose=False,
            eps_abs=self.eps,
            eps_rel=self.eps,
            polishing=True,
            max_iter=self.max_iter,
            warm_starting=True,
        )
        if self.time_limit_s is not None:
            settings["time_limit"] = float(self.time_limit_s)
        self._model.setup(P, self._f, A, self._bl, self._bu, **settings)

    # ------------------------------------------------------------------- solve
    def solve(
        self,
        f: np.ndarray,
        lb: np.ndarray | None = None,
        ub: np.ndarray | None = None,
        lbA: np.ndarray | None = None,
        ubA: np.ndarray | None = None,
        G: np.ndarray | None = None,
    ) -> QPResult:
        """Solve with a new linear term (and optionally new bounds or rows).

        Args:
            f: ``(n,)`` linear term.
            lb, ub: ``(n,)`` new simple bounds, or ``None`` to keep.
            lbA, ubA: ``(m,)`` new row bounds, or ``None`` to keep.
            G: ``(m, n)`` new rows (or :attr:`rows_buffer` after changing it in place), or ``None`` to keep.

        Returns:
            The :class:`QPResult`; a failure is reported, never raised.
        """
        n = self.n
        self._f[:] = f
        self._dirty = any(a is not None for a in (lb, ub, lbA, ubA))
        if lb is not None:
            self._bl[:n] = lb
        if ub is not None:
            self._bu[:n] = ub
        if lbA is not None:
            self._bl[n:] = lbA
        if ubA is not None:
            self._bu[n:] = ubA
        if G is not None and G is not self._G:
            self._G[:] = G
        t0 = time.perf_counter()
        if self.solver == "daqp":
            res = self._solve_daqp(G is not None)
        else:
            res = self._solve_osqp(G is not None)
        res.solve_time_s = time.perf_counter() - t0
        return res

    def _solve_daqp(self, new_g: bool) -> QPResult:
        if new_g:
            self._model.update(f=self._f, A=self._G, bupper=self._bu, blower=self._bl)
        elif self._dirty:
            self._model.update(f=self._f, bupper=self._bu, blower=self._bl)
        else:
            self._model.update(f=self._f)
        x, _, flag, info = self._model.solve()  # pyright: ignore[reportGeneralTypeIssues] (daqp returns a tuple)
        x = np.asarray(x, dtype=float)
        ok = flag > 0 and bool(np.all(np.isfinite(x)))
        return QPResult(x, ok, int(flag), int(info["iterations"]), 0.0)

    def _solve_osqp(self, new_g: bool) -> QPResult:
        if new_g:
            self._Ax[self._g_mask] = self._G[self._g_rows, self._g_cols]
            self._model.update(q=self._f, l=self._bl, u=self._bu, Ax=self._Ax)
        else:
            self._model.update(q=self._f, l=self._bl, u=self._bu)
        r = self._model.solve(raise_error=False)
        x = np.asarray(r.x, dtype=float)
        status = str(r.info.status)
        ok = status in self._osqp_status_ok and x.shape == (self.n,) and bool(np.all(np.isfinite(x)))
        return QPResult(x, ok, status, int(r.info.iter), 0.0)


def solve_qp_reference(
    H: np.ndarray,
    f: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    G: np.ndarray | None = None,
    lbA: np.ndarray | None = None,
    ubA: np.ndarray | None = None,
) -> np.ndarray:
    """Exact solution of a tiny strictly convex QP by active-set enumeration.

    Every constraint (bounds and rows, each side) is written as ``a' x <= b``;
    each subset of at most ``n`` of them is tried as the active set, its KKT
    system solved, and the first primal-feasible point with non-negative
    multipliers returned (unique for strictly convex problems).

    Args:
        H: ``(n, n)`` positive definite. f: ``(n,)``.
        lb, ub: ``(n,)`` bounds (infinite entries are skipped).
        G, lbA, ubA: optional rows ``(m, n)`` and their bounds.

    Returns:
        ``(n,)`` the minimiser.

    Raises:
        SolverError: the problem is too large to enumerate or infeasible.
    """
    n = len(f)
    rows, rhs = [], []
    eye = np.eye(n)
    for i in range(n):
        if np.isfinite(ub[i]) and ub[i] < INF:
            rows.append(eye[i])
            rhs.append(ub[i])
        if np.isfinite(lb[i]) and lb[i] > -INF:
            rows.append(-eye[i])
            rhs.append(-lb[i])
    if G is not None:
        for j in range(G.shape[0]):
            if ubA is not None and ubA[j] < INF:
                rows.append(G[j])
                rhs.append(ubA[j])
            if lbA is not None and lbA[j] > -INF:
                rows.append(-G[j])
                rhs.append(-lbA[j])
    a = np.array(rows).reshape(-1, n)
    b = np.array(rhs)
    if a.shape[0] > 16:
        raise SolverError(f"reference QP enumeration is for <= 16 constraints; got {a.shape[0]}")
    tol = 1e-9
    for k in range(min(n, a.shape[0]) + 1):
        for act in itertools.combinations(range(a.shape[0]), k):
            act = list(act)
            aa = a[act]
            kkt = np.block([[H, aa.T], [aa, np.zeros((k, k))]])
            rhs_v = np.concatenate([-f, b[act]])
            try:
                sol = np.linalg.solve(kkt, rhs_v)
            except np.linalg.LinAlgError:
                continue
            x, lam = sol[:n], sol[n:]
            if np.all(lam >= -tol) and np.all(a @ x <= b + tol * (1 + np.abs(b))):
                return x
    raise SolverError("reference QP: no feasible KKT point (infeasible problem?)")
