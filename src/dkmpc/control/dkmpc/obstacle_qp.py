"""The QP of a step with keep-out rows: rows that change every step, set up in ``O(m n)``.

With obstacles the keep-out rows of DK-MPC's QP change every step. DAQP forms
``M = A R^{-1}`` for every row whenever any row changes (``O(m n^2)`` for a dense
Hessian ``H = R'R``), so :class:`WhitenedQP` hands it the same QP in whitened
coordinates ``y = R u``, a diagonal Hessian, for which that product is ``O(m n)``;
the fixed rows (the whitened input bounds and state box) are formed once, and the
keep-out rows of each step are written in place into the solver's row buffer from
precomputed whitened position rows. :class:`Whitening` (the inputs' Hessian factored
once) is shared by the layouts of every obstacle count, so a layout for a new count
costs no factorisation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from dkmpc.control.dkmpc.qp import INF, FixedHessianQP, QPResult
from dkmpc.errors import SolverError

if TYPE_CHECKING:
    from dkmpc.control.dkmpc.constraints import BoxRows
    from dkmpc.control.dkmpc.latent_config import LatentMPCConfig


class Whitening:
    """``H_u = R'R`` factored once: ``u = R^{-1} y`` (:attr:`Rinv`, upper triangular).

    Args:
        hessian: ``(nw, nw)`` symmetric positive definite.

    Raises:
        SolverError: a Hessian that is not positive definite.
    """

    def __init__(self, hessian: np.ndarray) -> None:
        h = 0.5 * (np.asarray(hessian, float) + np.asarray(hessian, float).T)
        try:
            L = np.linalg.cholesky(h)
        except np.linalg.LinAlgError as exc:
            raise SolverError("QP Hessian is not positive definite") from exc
        import scipy.linalg

        self.n = h.shape[0]
        self.Rinv = np.ascontiguousarray(scipy.linalg.solve_triangular(L.T, np.eye(self.n)))
        self.RinvT = np.ascontiguousarray(self.Rinv.T)

    def rows(self, G: np.ndarray) -> np.ndarray:
        """``(k, n)`` rows of the original coordinates in the whitened ones (the first ``nw`` columns mapped)."""
        out = np.array(G, dtype=float)
        out[:, : self.n] = G[:, : self.n] @ self.Rinv
        return out


class WhitenedQP:
    """A :class:`FixedHessianQP` whose leading block is solved in whitened coordinates.

    For a Hessian ``[[Hu, 0], [0, D]]`` (``D`` diagonal, here the slacks') the
    variables ``x = [u, s]`` become ``[y, s]`` with ``y = R u``, ``Hu = R' R``:
    DAQP then sees a diagonal Hessian, so new general rows cost ``O(m n)`` to
    set up instead of ``O(m n^2)``. The same QP, the same solution; the simple
    bounds of ``u`` become general rows ``lb <= R^{-1} y <= ub`` (the first ``nw``
    rows of the solver's, before the ``m`` rows ``G``).

    Args:
        hessian: ``(n, n)`` block diagonal as above. lb, ub: ``(n,)`` simple bounds.
        G: ``(m, n)`` general rows in the original coordinates.
        n_white: size of the leading block ``u``.
        max_iter: DAQP's iteration limit.
        whitening: ``Hu`` factored already (shared between layouts); ``None``: factored here.
        G_white: ``G`` in whitened coordinates already (:meth:`white_rows`), or ``None``.

    Raises:
        SolverError: a Hessian that is not of that form or not positive definite.
    """

    def __init__(
        self,
        hessian: np.ndarray,
        lb: np.ndarray,
        ub: np.ndarray,
        G: np.ndarray,
        n_white: int,
        *,
        max_iter: int,
        whitening: Whitening | None = None,
        G_white: np.ndarray | None = None,
    ) -> None:
        h = 0.5 * (np.asarray(hessian, float) + np.asarray(hessian, float).T)
        n, nw = h.shape[0], int(n_white)
        tail = h[nw:, nw:]
        if np.any(h[:nw, nw:] != 0) or np.any(tail != np.diag(np.diag(tail))):
            raise SolverError("WhitenedQP needs a Hessian [[Hu, 0], [0, diagonal]]")
        wh = Whitening(h[:nw, :nw]) if whitening is None else whitening
        if wh.n != nw:
            raise SolverError(f"the whitening is of {wh.n} variables; expected {nw}")
        self.whitening = wh
        self.Rinv = wh.Rinv
        self.n, self.nw, self.m = n, nw, int(G.shape[0])
        G = np.asarray(G, float)
        hy = np.zeros((n, n))
        hy[:nw, :nw] = np.eye(nw)
        hy[nw:, nw:] = tail
        rows = np.zeros((nw + self.m, n))
        rows[:nw, :nw] = self.Rinv
        rows[nw:] = wh.rows(G) if G_white is None else G_white
        lb, ub = np.asarray(lb, float), np.asarray(ub, float)
        lby, uby = np.concatenate([np.full(nw, -INF), lb[nw:]]), np.concatenate([np.full(nw, INF), ub[nw:]])
        self._lbA, self._ubA = np.full(nw + self.m, -INF), np.full(nw + self.m, INF)
        self._lbA[:nw], self._ubA[:nw] = lb[:nw], ub[:nw]
        self.qp = FixedHessianQP(hy, lby, uby, rows, solver="daqp", max_iter=max_iter)
        self._rows = self.qp.rows_buffer  # what DAQP reads: [R^{-1} 0; G_white]
        self.H = h
        self._fy = np.zeros(n)

    def reset(self) -> None:
        """Forget what earlier solves left in the solver (its working set)."""
        self.qp.reset()

    def white_rows(self, G: np.ndarray) -> np.ndarray:
        """``(k, n)`` rows of the original coordinates in the whitened ones."""
        return self.whitening.rows(G)

    def row_block(self, start: int, stop: int | None = None) -> np.ndarray:
        """The whitened ``u`` columns of general rows ``start:stop`` (of ``G``), a live view of the solver's rows:
        write new rows into it, then :meth:`solve` with ``rows_changed=True``."""
        nw = self.nw
        return self._rows[nw + start : nw + self.m if stop is None else nw + stop, :nw]

    def solve(
        self,
        f: np.ndarray,
        lbA: np.ndarray | None = None,
        ubA: np.ndarray | None = None,
        G_white: np.ndarray | None = None,
        *,
        rows_changed: bool = False,
    ) -> QPResult:
        """Solve with the linear term ``f`` (n,), row bounds ``(m,)`` and, optionally, new rows in whitened
        coordinates ``(m, n)`` (:meth:`white_rows`), or rows changed in place (:meth:`row_block`); the
        result is in the original coordinates."""
        nw = self.nw
        fy = self._fy
        fy[nw:] = f[nw:]
        np.dot(self.whitening.RinvT, f[:nw], out=fy[:nw])
        if lbA is not None:
            self._lbA[nw:] = lbA
        if ubA is not None:
            self._ubA[nw:] = ubA
        if G_white is not None:
            self._rows[nw:] = G_white
            rows_changed = True
        res = self.qp.solve(fy, lbA=self._lbA, ubA=self._ubA, G=self._rows if rows_changed else None)
        x = res.x.copy()
        x[:nw] = self.Rinv @ res.x[:nw]
        res.x = x
        res.ok = res.ok and bool(np.all(np.isfinite(x)))
        return res


@dataclass
class QPLayout:
    """One constraint structure's QP and the buffers its solves reuse.

    Attributes:
        qp: the solver object (Hessian factored once).
        n_box: state-box rows. n_slack: slack variables (one per limited state, one for all obstacle rows).
        G: ``(m, 4H + n_slack)`` the rows with their slack columns (the obstacle rows' input columns 0: they
            are formed each step where they are needed, in the whitened QP's row buffer).
        f: ``(4H + n_slack,)`` linear term buffer (the slacks' part fixed).
        ub: ``(m,)`` row bounds buffer. lb: ``(m,)`` all ``-INF``.
        pos_white: with obstacles, the keep-out's
            :meth:`~dkmpc.control.dkmpc.constraints.ObstacleKeepOut.position_rows` in the whitened coordinates of the
            :class:`WhitenedQP`, ``(K, 3, 4H)``; else ``None``.
    """

    qp: FixedHessianQP | WhitenedQP
    n_box: int
    n_slack: int
    G: np.ndarray
    f: np.ndarray
    ub: np.ndarray
    lb: np.ndarray
    pos_white: np.ndarray | None = None

    @property
    def m(self) -> int:
        return self.qp.m


def build_layout(
    hessian: np.ndarray,
    lb_u: np.ndarray,
    ub_u: np.ndarray,
    box: BoxRows | None,
    n_obstacle_rows: int,
    cfg: LatentMPCConfig,
    whitened: tuple[Whitening, np.ndarray | None, np.ndarray | None] | None = None,
) -> QPLayout:
    """DK-MPC's QP for one constraint structure: the inputs' ``hessian`` (4H, 4H) and bounds ``lb_u, ub_u``
    (4H,) [scaled], the state ``box`` rows, ``n_obstacle_rows`` keep-out rows and ``cfg``'s slack weights
    and solver; with ``whitened`` (the shared :class:`Whitening`, the box rows and keep-out position rows
    in its coordinates) a layout with obstacle rows is a :class:`WhitenedQP`.

    One slack per limited state (so a limit the current state already breaks loosens no other), then one
    for all obstacle rows; the states' weigh ``state_slack_factor`` times the obstacles'.
    """
    nU = hessian.shape[0]
    n_box = 0 if box is None else box.G.shape[0]
    nb = 0 if box is None else box.n_states
    n_slack = nb + int(n_obstacle_rows > 0)
    nv = nU + n_slack
    hess = np.zeros((nv, nv))
    hess[:nU, :nU] = hessian
    weight = np.ones(n_slack)
    weight[:nb] = cfg.state_slack_factor
    hess[nU:, nU:] = 2.0 * cfg.slack_quadratic * np.diag(weight)
    lb = np.concatenate([lb_u, np.zeros(n_slack)])
    ub = np.concatenate([ub_u, np.full(n_slack, INF)])
    G = np.zeros((n_box + n_obstacle_rows, nv))
    if box is not None:
        G[:n_box, :nU] = box.G
        G[np.arange(n_box), nU + np.arange(n_box) % nb] = -1.0  # rows: side, step, state (fastest)
    if n_obstacle_rows:
        G[n_box:, nv - 1] = -1.0
    f = np.zeros(nv)
    f[nU:] = cfg.slack_linear * weight
    bounds = (np.zeros(G.shape[0]), np.full(G.shape[0], -INF))
    if n_obstacle_rows and whitened is not None:
        # the keep-out rows change every step: DAQP on a diagonal Hessian sets new rows up in O(m n)
        wh, box_white, pos_white = whitened
        Gw = G.copy()  # the box rows whitened already, the keep-out rows formed each step
        Gw[:n_box, :nU] = 0.0 if box_white is None else box_white
        wqp = WhitenedQP(hess, lb, ub, G, nU, max_iter=cfg.qp_iter_limit, whitening=wh, G_white=Gw)
        return QPLayout(wqp, n_box, n_slack, G, f, *bounds, pos_white)
    qp = FixedHessianQP(
        hess,
        lb,
        ub,
        G if G.shape[0] else None,
        solver=cfg.solver,
        eps=cfg.osqp_eps,
        time_limit_s=cfg.time_limit_s,
        max_iter=cfg.qp_iter_limit,
    )
    return QPLayout(qp, n_box, n_slack, G, f, *bounds)
