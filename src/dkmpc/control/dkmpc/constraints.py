"""DK-MPC's soft constraints, each an object that gives its rows from explicit inputs.

Both act on the linear state read-out of the condensed prediction
(``s_sc,k = C (Phi_k z0 + Gamma_k U) + c0``, :class:`~dkmpc.control.dkmpc.condensed.CondensedProblem`):

* :class:`StateBox`: ``lo_j <= s_j,k <= hi_j`` on named model states at steps
  k = 1..H (tilt, speed, an altitude floor), one slack per limited state;
* :class:`ObstacleKeepOut`: each sphere's tangent halfspace about a path,
  ``n'(p_k - c_k) >= r + margin - s``, all rows sharing one slack, plus an
  optional look-ahead row past the horizon's end.

A row reads ``G U - s <= ub``; the QP layer (:mod:`dkmpc.control.dkmpc.latent_mpc`)
adds the slack columns.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from dkmpc.control.base import ObstacleWindow
from dkmpc.control.dkmpc.condensed import CondensedProblem
from dkmpc.errors import ConfigError

#: Bound of a box side that is not limited (a state with only a lower limit): never reached.
UNBOUNDED = 1e6


@dataclass(frozen=True)
class BoxRows:
    """The state box's rows: ``G U - s <= b0 - E z0 - D d`` (both sides, the chosen steps, the state fastest).

    Attributes:
        G: ``(2 K nb, 4H)``. E: ``(2 K nb, n)``. b0: ``(2 K nb,)``.
        D: ``(2 K nb, nd)`` how a constant disturbance ``d`` moves the rows, or ``None`` (a problem without
            disturbance maps, :class:`~dkmpc.control.dkmpc.condensed.CondensedProblem`).
        n_states: nb, the limited states (one slack each).
        state_index: ``(nb,)`` their model-state indices.
        steps: ``(K,)`` the prediction steps (1..H) the rows are at.
        hi, lo: ``(nb,)`` the limits in physical units (``±UNBOUNDED`` for a side without one).
    """

    G: np.ndarray
    E: np.ndarray
    b0: np.ndarray
    n_states: int
    state_index: np.ndarray
    steps: np.ndarray
    hi: np.ndarray
    lo: np.ndarray
    D: np.ndarray | None = None

    def bounds(self, z0: np.ndarray, out: np.ndarray, d: np.ndarray | None = None) -> np.ndarray:
        """The right-hand sides at the current latent ``z0`` (n,) and disturbance ``d`` (nd,), into ``out``."""
        np.subtract(self.b0, self.E @ z0, out=out)
        if d is not None and self.D is not None:
            out -= self.D @ d
        return out

    def flat_index(self, width: int) -> np.ndarray | None:
        """Where the rows' states sit in a flattened ``(H+1, width)`` prediction (upper-side row order),
        or ``None`` when a limited state is not among its first ``width`` states."""
        if int(self.state_index.max()) >= width:
            return None
        return (self.steps[:, None] * width + self.state_index[None, :]).reshape(-1)

    @property
    def upper(self) -> np.ndarray:
        """``(K nb,)`` the upper limits in :meth:`flat_index` order."""
        return np.tile(self.hi, self.steps.size)

    @property
    def lower(self) -> np.ndarray:
        """``(K nb,)`` the lower limits in :meth:`flat_index` order."""
        return np.tile(self.lo, self.steps.size)


def spread_steps(horizon: int, count: int | None) -> np.ndarray:
    """``(K,)`` prediction steps 1..H for state limits: all of them, or ``count`` spread over the horizon.

    With ``count < H`` the steps follow a geometric spacing from 1 to H, each at least one past the one
    before (and leaving room for the rest): dense where the plan's first moves are, sparse where the
    prediction is long-range; 1 and H are always among them. ``count >= H`` (or ``None``) gives every step.
    """
    if count is None or count >= horizon:
        return np.arange(1, horizon + 1)
    if count < 2:
        raise ConfigError(f"limit_steps = {count}; expected at least 2 (the first and the last step)")
    steps = [1]
    for i in range(1, count):
        target = round(horizon ** (i / (count - 1)))
        steps.append(min(max(steps[-1] + 1, target), horizon - (count - 1 - i)))
    return np.array(steps, dtype=int)


@dataclass(frozen=True)
class StateBox:
    """Soft limits on named model states.

    Attributes:
        abs_max: ``|s_j| <= value`` by name.
        minimum: ``s_j >= value`` by name (combined with ``abs_max`` where both name a state).
    """

    abs_max: Mapping[str, float]
    minimum: Mapping[str, float]

    @property
    def names(self) -> list[str]:
        """The limited states, ``abs_max``'s first."""
        return list(self.abs_max) + [k for k in self.minimum if k not in self.abs_max]

    def rows(
        self, problem: CondensedProblem, state_names: Sequence[str], steps: np.ndarray | None = None
    ) -> BoxRows | None:
        """The rows on ``problem``'s prediction at ``steps`` (default every step 1..H), or ``None`` without limits.

        Raises:
            ConfigError: a name that is not one of ``state_names``.
        """
        limited = self.names
        if not limited:
            return None
        bad = sorted(set(limited) - set(state_names))
        if bad:
            raise ConfigError(
                f"state limits name {bad}, which are not model states; expected some of {list(state_names)}"
            )
        idx = np.array([list(state_names).index(nm) for nm in limited])
        hi = np.array([self.abs_max.get(nm, UNBOUNDED) for nm in limited], float)
        lo = np.array(
            [max(-self.abs_max.get(nm, UNBOUNDED), self.minimum.get(nm, -UNBOUNDED)) for nm in limited], float
        )
        sh, sc = problem.s_half[idx], problem.s_center[idx]
        ks = np.arange(1, problem.horizon + 1) if steps is None else np.asarray(steps, dtype=int)
        K = ks.size
        cphi, cgam = problem.cphi[ks][:, idx], problem.cgam[ks][:, idx]  # (K, nb, n), (K, nb, nU)
        g = (sh[None, :, None] * cgam).reshape(-1, problem.nU)
        e = (sh[None, :, None] * cphi).reshape(-1, problem.n)
        off = np.tile(sh * problem.c0[idx] + sc, K)
        D = None
        if problem.cpsi is not None:
            dd = (sh[None, :, None] * problem.cpsi[ks][:, idx]).reshape(-1, problem.cpsi.shape[2])
            D = np.vstack([dd, -dd])
        return BoxRows(
            G=np.vstack([g, -g]),
            E=np.vstack([e, -e]),
            b0=np.concatenate([np.tile(hi, K) - off, off - np.tile(lo, K)]),
            n_states=int(idx.size),
            state_index=idx,
            steps=ks,
            hi=hi,
            lo=lo,
            D=D,
        )


@dataclass(frozen=True)
class ObstacleKeepOut:
    """Linearised keep-out spheres.

    ``n`` is the unit vector from each obstacle centre to the path the rows are
    linearised about (the previous plan's predicted positions, shifted by one
    step, or the current position before there is a plan); the keep-out ball is
    replaced by its tangent halfspace there. With a look-ahead
    ``tau = lookahead_s - H dt > 0`` one more row per obstacle asks the same of
    the plan's end extrapolated at its predicted velocity, ``p_H + tau v_H``,
    against the obstacle extrapolated at its last velocity, ``c_H + tau (c_H -
    c_{H-1}) / dt``: a closing speed then counts as extra margin (``tau`` times
    it), so a short horizon brakes or turns away before the obstacle is within
    reach of the plan.

    Attributes:
        margin_m: extra clearance kept from each sphere [m].
        lookahead_s: time from now the keep-out is extrapolated to [s] (0: off).
        horizon: H. dt_s: step [s].
        steps: the prediction steps (1..H, with H) that carry rows; ``None``: every step.
    """

    margin_m: float
    lookahead_s: float
    horizon: int
    dt_s: float
    steps: tuple[int, ...] | None = None

    @property
    def tau_s(self) -> float:
        """How far past the horizon's end the keep-out is extrapolated [s] (0: not at all)."""
        return max(0.0, float(self.lookahead_s) - self.horizon * self.dt_s)

    def row_count(self, n_obstacles: int) -> int:
        """Rows for ``n_obstacles`` spheres: ``H M``, plus ``M`` look-ahead rows when :attr:`tau_s` > 0."""
        return (len(self.step_index) + int(self.tau_s > 0)) * n_obstacles

    @cached_property
    def keep_out_steps(self) -> np.ndarray:
        """``(K,)`` :attr:`step_index`, computed once."""
        return self.step_index

    @cached_property
    def linearisation_steps(self) -> np.ndarray:
        """``(K,)`` the shifted path's rows the keep-out rows are linearised at (one step on, at most H)."""
        return np.minimum(self.step_index + 1, self.horizon)

    @property
    def step_index(self) -> np.ndarray:
        """``(K,)`` the prediction steps (1..H) with keep-out rows (all of them unless :attr:`steps` says)."""
        return np.arange(1, self.horizon + 1) if self.steps is None else np.asarray(self.steps, dtype=int)

    def position_rows(self, problem: CondensedProblem, velocity_index: Sequence[int]) -> np.ndarray:
        """``(K, 3, 4H)``: the predicted position of each keep-out step (the look-ahead one last) is
        ``position_rows @ U`` plus the free response."""
        iv = list(velocity_index)
        ph, vh = problem.s_half[:3], problem.s_half[iv]
        cgam = problem.cgam[1:]
        pg = ph[None, :, None] * cgam[self.step_index - 1, :3]  # (K, 3, nU)
        if self.tau_s > 0:
            pg = np.concatenate([pg, (pg[-1] + self.tau_s * vh[:, None] * cgam[-1, iv])[None]])
        return pg

    def rows(
        self,
        problem: CondensedProblem,
        velocity_index: Sequence[int],
        z0: np.ndarray,
        obstacles: ObstacleWindow,
        path_m: np.ndarray | None,
        position_m: np.ndarray,
        position_rows: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The rows ``G U - s <= ub`` for every step (and look-ahead) and sphere.

        Args are those of :meth:`normals`; ``position_rows``: :meth:`position_rows`, if at hand.

        Returns:
            ``rows (K M, 4H)`` and ``ub (K M,)``: steps first, obstacle fastest, look-ahead rows last.
        """
        nrm, rhs = self.normals(problem, velocity_index, z0, obstacles, path_m, position_m)
        pg = self.position_rows(problem, velocity_index) if position_rows is None else position_rows
        return -np.einsum("kmi,kiu->kmu", nrm, pg).reshape(-1, problem.nU), rhs

    def free_rows(self, problem: CondensedProblem, velocity_index: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """``(rows, offset)``: ``rows @ z0 + offset`` is the free response the keep-out needs, the positions at
        :attr:`step_index` (step-major) and, with a look-ahead, the velocity at step H [m, m/s]."""
        iv = list(velocity_index)
        ks = self.step_index
        ph, pc = problem.s_half[:3], problem.s_half[:3] * problem.c0[:3] + problem.s_center[:3]
        rows = [(ph[None, :, None] * problem.cphi[ks][:, :3]).reshape(-1, problem.n)]
        off = [np.tile(pc, ks.size)]
        if self.tau_s > 0:
            vh = problem.s_half[iv]
            rows.append(vh[:, None] * problem.cphi[problem.horizon][iv])
            off.append(vh * problem.c0[iv] + problem.s_center[iv])
        return np.ascontiguousarray(np.vstack(rows)), np.concatenate(off)

    def free_dist_rows(self, problem: CondensedProblem, velocity_index: Sequence[int]) -> np.ndarray | None:
        """``(rows of free_rows, nd)``: how a constant disturbance moves :meth:`free_rows`'s free response
        (``None`` for a problem without disturbance maps)."""
        if problem.cpsi is None:
            return None
        iv, ks = list(velocity_index), self.step_index
        rows = [(problem.s_half[:3][None, :, None] * problem.cpsi[ks][:, :3]).reshape(-1, problem.cpsi.shape[2])]
        if self.tau_s > 0:
            rows.append(problem.s_half[iv][:, None] * problem.cpsi[problem.horizon][iv])
        return np.ascontiguousarray(np.vstack(rows))

    def normals(
        self,
        problem: CondensedProblem,
        velocity_index: Sequence[int],
        z0: np.ndarray,
        obstacles: ObstacleWindow,
        path_m: np.ndarray | None,
        position_m: np.ndarray,
        free: tuple[np.ndarray, np.ndarray] | None = None,
        free_shift: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The keep-out halfspaces: unit normals ``(K, M, 3)`` and right-hand sides ``(K M,)``.

        Args:
            problem: the condensed prediction.
            velocity_index: model-state indices of vx, vy, vz.
            z0: ``(n,)`` current latent.
            obstacles: the spheres over the horizon (``H+1`` rows), same frame as the path.
            path_m: ``(H+1, 3)`` the previous plan's predicted positions [m], or ``None``.
            position_m: ``(3,)`` the current position [m] (the path while there is no plan).
            free: :meth:`free_rows`, if at hand.
            free_shift: what a disturbance adds to the free response (:meth:`free_dist_rows` times ``d``).

        Row ``(k, m)`` reads ``-n_km' (position_rows_k U) - s <= rhs_km``.
        """
        c, r = obstacles.centers_m, obstacles.radii_m
        tau, ks, lin_at = self.tau_s, self.keep_out_steps, self.linearisation_steps
        K, look = ks.size, int(self.tau_s > 0)
        P, off = self.free_rows(problem, velocity_index) if free is None else free
        fr = P @ z0
        fr += off
        if free_shift is not None:
            fr += free_shift
        p_free, cc, lin = np.empty((K + look, 3)), np.empty((K + look, c.shape[1], 3)), np.empty((K + look, 3))
        p_free[:K] = fr[: 3 * K].reshape(K, 3)  # free-response positions at the rows' steps
        np.take(c, ks, axis=0, out=cc[:K])
        # linearise about the previous plan shifted by one step (where it is, before there is a plan)
        lin[:K] = position_m if path_m is None else path_m[lin_at]
        if look:  # the look-ahead row: the plan's end and the obstacles extrapolated by tau
            p_free[K] = p_free[K - 1] + tau * fr[3 * K :]
            c_prev = c[-2] if c.shape[0] > 1 else c[-1]
            cc[K] = c[-1] + tau * (c[-1] - c_prev) / self.dt_s
            v_lin = 0.0 if path_m is None or path_m.shape[0] < 2 else (path_m[-1] - path_m[-2]) / self.dt_s
            lin[K] = lin[K - 1] + tau * v_lin
        d = lin[:, None, :] - cc  # (K, M, 3)
        norm = np.sqrt(np.einsum("kmi,kmi->km", d, d))
        on_centre = norm <= 1e-9
        nrm = d / np.maximum(norm, 1e-12)[..., None]
        if on_centre.any():
            nrm[on_centre] = (1.0, 0.0, 0.0)
        rhs = np.einsum("kmi,kmi->km", nrm, p_free[:, None, :] - cc)
        rhs -= r + self.margin_m
        return nrm, rhs.reshape(-1)
