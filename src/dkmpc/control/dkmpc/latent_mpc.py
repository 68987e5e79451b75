"""DK-MPC: linear MPC on the deep Koopman latent model, condensed to a small QP.

Decision variables: ``U = [u_0 .. u_{H-1}]`` in the model's *scaled* input
coordinates, plus one slack per limited state and one for all obstacle rows.
Cost (``z`` latent, ``r`` encoded reference, ``u`` scaled inputs)::

    sum_{k=1}^{H-1} (z_k - r_k)' W (z_k - r_k) + (z_H - r_H)' P (z_H - r_H)
  + sum_{k=0}^{H-1} (u_k - u_bar)' R (u_k - u_bar) + (u_k - u_{k-1})' S (u_k - u_{k-1})
  + rho s^2 + w s   per slack s >= 0

``W = C' diag(s_half^2 q) C`` with ``C`` the linear state read-out (exact for a state-inclusive
encoder, the decoder's Jacobian at hover otherwise), or a latent diagonal given directly; ``P`` the
latent DARE solution (default), ``W`` or 0; ``u_bar`` the hover input (``input_penalty="deviation"``)
or 0 (``"absolute"``, the paper's u'Ru); ``u_{-1}`` the previous command.

A step is composed of small parts, each testable on its own:

1. reference shaping (:mod:`dkmpc.control.dkmpc.shaping`): the governor, then obstacles' deflection;
2. the heading frame (:class:`~dkmpc.control.dkmpc.frame.HeadingFrame`) of a heading-frame model: state,
   references, obstacles and the keep-out's linearisation path go into the current state's frame;
3. the condensed problem (:class:`~dkmpc.control.dkmpc.condensed.CondensedProblem`): one encoder call
   and one matrix-vector product give the QP's linear term;
4. the constraint objects (:mod:`dkmpc.control.dkmpc.constraints`) give their rows;
5. the QP: the unconstrained minimiser when it meets every row (then it is the exact solution), else
   DAQP (:class:`~dkmpc.control.dkmpc.qp.FixedHessianQP`); a failed solve falls back to the shifted
   previous plan, then to hover;
6. the predicted plan goes back to the world frame.

Without obstacles the step is also a few maps of one vector (:attr:`LatentMPC.step_data`,
:mod:`dkmpc.control.dkmpc.step_data`), which the C export reads: the compiled backend
(:mod:`dkmpc.export.backend`) flies that, this class is its reference. The controller takes the model
state (the 12-state, and the rotor speeds of a rotor-state model: :mod:`dkmpc.control.estimators`).
"""

from __future__ import annotations

import functools
import math
import time

import numpy as np

from dkmpc.control.base import ControlResult, ObstacleWindow, Rollout, Status
from dkmpc.control.classic.lqr import dare
from dkmpc.control.disturbance import disturbance_vector
from dkmpc.control.dkmpc.condensed import CondensedProblem, StageCost, acceleration_input, plan_in_world
from dkmpc.control.dkmpc.constraints import BoxRows, ObstacleKeepOut, StateBox, spread_steps
from dkmpc.control.dkmpc.encoder import FastEncoder, WindowEncodings
from dkmpc.control.dkmpc.frame import HeadingFrame, yaw_vector
from dkmpc.control.dkmpc.info import qp_info
from dkmpc.control.dkmpc.latent_config import LatentMPCConfig, resolve_model_constants
from dkmpc.control.dkmpc.obstacle_qp import QPLayout, WhitenedQP, Whitening, build_layout
from dkmpc.control.dkmpc.shaping import ReferenceGovernor, deflect_reference, govern_reference
from dkmpc.control.dkmpc.step_data import StepData, keep_out_data, step_data
from dkmpc.errors import ConfigError
from dkmpc.koopman.numpy_model import NumpyKoopman
from dkmpc.state import NU, NX, STATE_NAMES


class LatentMPC:
    """The DK-MPC controller (implements :class:`~dkmpc.control.base.Controller`).

    Args:
        model: the latent model.
        config: the controller's settings.

    Raises:
        ConfigError: weights, bounds or options that do not fit the model.
        SolverError: the QP cannot be set up or the DARE has no solution.
    """

    def __init__(self, model: NumpyKoopman, config: LatentMPCConfig | None = None) -> None:
        self.model = model
        self.config = cfg = config or LatentMPCConfig()
        self.dt_s = float(model.dt_s)
        self.horizon = H = cfg.horizon
        self.state_dim = ds = model.state_dim
        self.n = n = model.latent_dim
        consts = resolve_model_constants(model, cfg)
        self.C = consts.C  # (ds, n): s_sc ~ C z + c0
        self.u_hover = consts.u_hover  # (4,) rad/s
        self.lb_u, self.ub_u = consts.lb_sc, consts.ub_sc  # (4,) scaled
        self.u_min, self.u_max = model.unscale_u(self.lb_u), model.unscale_u(self.ub_u)
        self.W = consts.W
        quad = tuple(model.state_names[:NX]) == STATE_NAMES
        for needs, what in (
            (cfg.governor_distance_m is not None, "the reference governor"),
            (model.heading_frame, "the heading frame"),
        ):
            if needs and not quad:
                raise ConfigError(f"{what} needs a model whose states start with {list(STATE_NAMES)}")
        self._quad = quad
        # references: the model's states, or the 12-state (a rotor-state model's rotor references at hover,
        # a 12-state model taking the 12 states of a 16-column reference)
        self._ref_widths = tuple(sorted({ds, NX, NX + NU})) if quad and ds in (NX, NX + NU) else (ds,)

        A, B = np.asarray(model.A, float), np.asarray(model.B, float)
        R = np.diag(np.broadcast_to(np.asarray(cfg.r_input, float), (NU,)))
        S = np.diag(np.broadcast_to(np.asarray(cfg.r_rate, float), (NU,)))
        self.dare_regularised = False
        if cfg.terminal == "dare":
            self.P, self.K, self.dare_regularised = dare(A, B, self.W, R)
        elif cfg.terminal == "q":
            self.P = self.W.copy()
        else:
            self.P = np.zeros((n, n))
        u_bar = model.scale_u(self.u_hover) if cfg.input_penalty == "deviation" else np.zeros(NU)
        stage = StageCost(consts.W, consts.Wsc if consts.stage_via_state else None)
        dist = acceleration_input(consts.C, model.s_half, self.dt_s) if quad else None
        self.problem = CondensedProblem(
            A, B, consts.C, consts.c0, model.s_center, model.s_half, stage, self.P, R, S, u_bar, H, dist
        )
        steps = spread_steps(H, cfg.limit_steps)
        self._box = StateBox(cfg.state_abs_max, cfg.state_min).rows(self.problem, model.state_names, steps)
        limit_steps = None if cfg.limit_steps is None else tuple(int(k) for k in steps)
        self.keep_out = ObstacleKeepOut(cfg.obstacle_margin_m, cfg.obstacle_lookahead_s, H, self.dt_s, limit_steps)
        self._vel = [model.state_names.index(v) for v in ("vx", "vy", "vz")] if quad else []
        self._keep_out_rows = self.keep_out.position_rows(self.problem, self._vel) if quad else np.zeros((0, 3, NU * H))
        self._keep_out_free = self.keep_out.free_rows(self.problem, self._vel) if quad else None
        self._keep_out_dist = self.keep_out.free_dist_rows(self.problem, self._vel) if quad else None
        d, gov = cfg.governor_distance_m, (cfg.governor_speed_m_s, cfg.governor_yaw_rad, cfg.governor_yaw_rate_rad_s)
        self.governor = None if d is None else ReferenceGovernor(d, *gov)
        self._gov_limits = None if self.governor is None else self.governor.limits(H, self.dt_s)
        self.frame = HeadingFrame(ds) if model.heading_frame else None
        #: the encoder on the hot path
        self.encoder = FastEncoder(model, max_rows=H + 2)
        self._ref_codes = WindowEncodings(self.encoder)
        self._z2, self._s2 = np.empty((2, n)), np.empty((2, ds))
        nU = NU * H
        self._zu = np.empty(n + nU)
        self._lb_tile, self._ub_tile = np.tile(self.lb_u, H), np.tile(self.ub_u, H)
        self._u_mid, self._u_rad = 0.5 * (self._lb_tile + self._ub_tile), 0.5 * (self._ub_tile - self._lb_tile)
        self._layouts: dict[int, QPLayout] = {}
        self._whitening: Whitening | None = None  # obstacle QPs are whitened (obstacle_qp): factored once here
        if quad and cfg.solver == "daqp" and cfg.time_limit_s is None:
            self._whitening = wh = Whitening(self.problem.hessian)
            self._pos_white = (self._keep_out_rows.reshape(-1, nU) @ wh.Rinv).reshape(-1, 3, nU)
            self._box_white = None if self._box is None else self._box.G @ wh.Rinv
        self._ko_flat = np.ascontiguousarray(self._keep_out_rows.reshape(-1, nU))
        self.solve_counts = {"unconstrained": 0, "qp": 0}
        self.reset()  # before the QPs are set up: nothing of a solve to forget yet
        for m in range(cfg.max_obstacles + 1):  # set up now, not in the first step a limit or a sphere binds
            self.layout(self.keep_out.row_count(m) if quad else 0)

    # ---------------------------------------------------------------- set-up
    def layout(self, n_obstacle_rows: int) -> QPLayout:
        """The QP for a constraint structure (built once per number of obstacle rows)."""
        if n_obstacle_rows not in self._layouts:
            cfg, wh = self.config, self._whitening
            self._layouts[n_obstacle_rows] = build_layout(
                self.problem.hessian,
                self._lb_tile,
                self._ub_tile,
                self._box,
                n_obstacle_rows,
                cfg,
                None if wh is None else (wh, self._box_white, self._pos_white),
            )
        return self._layouts[n_obstacle_rows]

    @functools.cached_property
    def step_data(self) -> StepData | None:
        """The step as maps of one vector and, with obstacle slots, the keep-out's rows and QP
        (:mod:`dkmpc.control.dkmpc.step_data`; built when first asked: the C export reads it, the step does
        not), or ``None`` where it has no such form (not the quadrotor's states, a latent stage cost, no
        unconstrained shortcut)."""
        cfg, ds = self.config, self.state_dim
        if not (cfg.unconstrained_shortcut and self._quad and ds in (NX, NX + NU) and self.problem.stage.on_states):
            return None
        gov, model, slots = self._gov_limits, self.model, cfg.max_obstacles
        ko = None
        if slots > 0:
            lay = self.layout(self.keep_out.row_count(slots))
            ko = keep_out_data(self.keep_out, self.problem, self._vel, lay, slots, cfg.deflect_reference)
        return step_data(self.problem, self._box, model.heading_frame, self.u_hover, self.lb_u, self.ub_u, gov, ko)

    @property
    def box(self) -> BoxRows | None:
        """The state box's rows (``None`` without limits)."""
        return self._box

    def reset(self) -> None:
        """Forget the previous plan, command, reference encodings and the QP solver's working set (start at hover)."""
        for lay in self._layouts.values():
            lay.qp.reset()
        self._plan: np.ndarray | None = None  # (H, 4) scaled inputs
        self._plan_age = 0
        #: (H+1, 3) last predicted positions [m], world frame, or the plan's rollout (not computed yet)
        self._path: np.ndarray | Rollout | None = None
        self._u_prev = self.model.scale_u(self.u_hover)
        self._ref_codes.reset()
        self._disturbance: np.ndarray | None = None  # (3,) world frame [m/s^2] (_dist_world, or None)
        self._d: np.ndarray | None = None  # (3,) the same in the model's frame, this step
        self._dist_world, self._dist_frame = np.zeros(3), np.zeros(3)

    @property
    def disturbance_m_s2(self) -> np.ndarray | None:
        """``(3,)`` the acceleration disturbance the prediction carries (world frame) [m/s^2] (a copy), or ``None``."""
        return None if self._disturbance is None else self._disturbance.copy()

    def set_disturbance(self, accel_m_s2: np.ndarray | None) -> None:
        """Predict with a constant acceleration ``accel_m_s2`` (3,) (world frame) [m/s^2] added to the model's
        from the next step on (``None``: none); a disturbance observer sets it
        (:class:`~dkmpc.control.disturbance.DisturbanceRejection`).

        Raises:
            ConfigError: a model whose states are not the quadrotor's, or not 3 finite numbers.
        """
        if accel_m_s2 is None:
            self._disturbance = None
            return
        if not self._quad or self.problem.dist_linear is None:
            raise ConfigError(f"a disturbance needs a model whose states start with {list(STATE_NAMES)}")
        self._dist_world[:] = disturbance_vector(accel_m_s2)
        self._disturbance = self._dist_world

    @property
    def last_command(self) -> np.ndarray:
        """``(4,)`` the command sent last [rad/s] (hover after ``reset``)."""
        return self.model.unscale_u(self._u_prev)

    # ------------------------------------------------------------------ step
    def compute(self, x: np.ndarray, ref: np.ndarray, obstacles: ObstacleWindow | None = None) -> ControlResult:
        """One DK-MPC step (see :class:`~dkmpc.control.base.Controller`).

        Args:
            x: ``(state_dim,)`` current model state (12-state, then rotor speeds for a rotor-state model).
            ref: ``(H+1, 12)`` reference states, or ``(H+1, state_dim)`` with reference rotor speeds.
            obstacles: keep-out spheres over the horizon, or ``None``.

        Returns:
            The first input of the plan, clipped to the bounds; a failed or non-finite solve gives the
            shifted previous plan or hover. ``predicted_x`` is ``(H+1, 12)`` (world frame).
        """
        t0 = time.perf_counter()
        x, ref = np.asarray(x, float), np.asarray(ref, float)
        H, ds = self.horizon, self.state_dim
        if x.shape != (ds,) or ref.ndim != 2 or ref.shape[0] != H + 1 or ref.shape[1] not in self._ref_widths:
            raise ConfigError(
                f"compute got x {x.shape} and ref {ref.shape}; expected ({ds},) and ({H + 1}, "
                f"{' or '.join(str(w) for w in self._ref_widths)})"
            )
        if obstacles is not None and (obstacles.steps != H + 1 or not self._quad):
            raise ConfigError(
                f"obstacles over {obstacles.steps} steps for a horizon of {H}; expected {H + 1} (and a quadrotor model)"
            )
        self._d = self._disturbance_in_frame(x)
        if self._gov_limits is not None:
            ref = govern_reference(x, ref, self._gov_limits)
        if obstacles is not None and self.config.deflect_reference:
            ref = deflect_reference(ref, obstacles.centers_m, obstacles.radii_m, self.config.obstacle_margin_m)
        ref = ref[:, :ds]  # a 12-state model takes the 12 states of a 16-column reference
        path = self._path if obstacles is not None else None
        if path is not None and not isinstance(path, np.ndarray):  # the last plan's positions, computed now
            path = self._path = path.positions()
        if self.frame is not None:
            fr = self.frame.at(x)
            if obstacles is not None:
                obstacles = ObstacleWindow(fr.positions(obstacles.centers_m), obstacles.radii_m)
                path = None if path is None else fr.positions(path)
            res = self._step(fr.states(x), fr.states(ref), obstacles, path)
        else:
            res = self._step(x, ref, obstacles, path)
        p = plan_in_world(res, x, self.frame)
        self._path = self._path if p is None else p  # the plan's path (the last one kept while there is none)
        res.solve_time_s = time.perf_counter() - t0
        return res

    def _disturbance_in_frame(self, x: np.ndarray) -> np.ndarray | None:
        """The disturbance in the model's frame at the state ``x`` (turned by its yaw in the heading frame)."""
        a = self._disturbance
        return a if a is None or self.frame is None else yaw_vector(a, float(x[5]), self._dist_frame)

    def _linear_term(self, s0: np.ndarray, sr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``z0`` and the QP's linear term (one encoder call, one matrix-vector product)."""
        n, pb = self.n, self.problem
        if pb.stage.on_states:
            s2 = self._s2
            s2[0] = s0
            s2[1, : sr.shape[1]] = sr[-1]
            if sr.shape[1] < self.state_dim:  # 12-column references of a rotor-state model: rotors at hover
                s2[1, sr.shape[1] :] = self.u_hover
            z2 = self.encoder.encode(s2, self._z2)
            m = pb.linear_map(sr.shape[1], self.u_hover)
            v = np.empty(m.shape[1])
            v[: 2 * n] = z2.reshape(-1)
            v[2 * n : -NU - 1] = sr[1:-1].reshape(-1)
            z0 = z2[0].copy()
        else:
            if sr.shape[1] != self.state_dim:  # rotor references at hover
                sr = np.hstack([sr, np.tile(self.u_hover, (sr.shape[0], 1))])
            z0 = self.encoder.encode(s0[None], self._z2[:1])[0].copy()
            zr = self._ref_codes.encode(sr)
            m = pb.linear_map(pb.stage_width())
            v = np.empty(m.shape[1])
            v[:n], v[n : 2 * n] = z0, zr[-1]
            v[2 * n : -NU - 1] = zr[1:-1].reshape(-1)
        v[-NU - 1 : -1] = self._u_prev
        v[-1] = 1.0
        f = m @ v
        if self._d is not None and pb.dist_linear is not None:
            f += pb.dist_linear @ self._d
        return z0, f

    def _step(
        self, s0: np.ndarray, sr: np.ndarray, obstacles: ObstacleWindow | None, path: np.ndarray | None
    ) -> ControlResult:
        """Constraints, solve, fallbacks, prediction: a step on states in the model's frame."""
        z0, f = self._linear_term(s0, sr)
        return self._solve_and_finish(f, z0, obstacles, path, s0)

    def _solve_and_finish(
        self,
        f: np.ndarray,
        z0: np.ndarray,
        obstacles: ObstacleWindow | None,
        path: np.ndarray | None,
        s0: np.ndarray | None,
        shortcut: bool = True,
    ) -> ControlResult:
        """The constraint rows at ``z0``, the QP on the linear term ``f``, then :meth:`_finish`."""
        n_obs = 0 if obstacles is None else self.keep_out.row_count(obstacles.count)
        lay = self._layouts.get(n_obs) or self.layout(n_obs)
        nrm = None
        if lay.m:
            if self._box is not None:
                self._box.bounds(z0, lay.ub[: lay.n_box], self._d)
            if obstacles is not None and n_obs and s0 is not None:
                ko, free, kd = self.keep_out, self._keep_out_free, self._keep_out_dist
                shift = None if self._d is None or kd is None else kd @ self._d
                nrm, lay.ub[lay.n_box :] = ko.normals(self.problem, self._vel, z0, obstacles, path, s0[:3], free, shift)
        ok = math.isfinite(float(f @ f)) and (lay.m == 0 or bool(np.isfinite(lay.ub).all()))
        U = self._solve(lay, f, shortcut, nrm) if ok else None
        return self._finish(U, z0, ok)

    def _finish(
        self, U: np.ndarray | None, z0: np.ndarray, ok: bool, pred: np.ndarray | Rollout | None = None
    ) -> ControlResult:
        """The plan ``U`` (4H,) or, for ``None`` (a failed solve), the fallbacks; the command and prediction.

        ``pred`` is the prediction along ``U`` when the caller has it already (or a rollout of it).
        """
        if U is not None:
            self._plan, self._plan_age, status = U.reshape(self.horizon, NU), 0, Status.OK
            u_sc = self._plan[0]
        elif self._plan is not None and self._plan_age < self.horizon - 1:
            self._plan = np.vstack([self._plan[1:], self._plan[-1:]])
            self._plan_age += 1
            u_sc, status = self._plan[0], Status.FALLBACK_PLAN
            pred = None
        else:
            self._plan = None
            u_sc = np.clip(self.model.scale_u(self.u_hover), self.lb_u, self.ub_u)
            status = Status.FALLBACK_HOVER
            pred = None
        if pred is None and ok:
            pred = self._predict(z0, self._plan)
        u = u_sc * self.model.u_half
        u += self.model.u_center
        np.minimum(np.maximum(u, self.u_min, out=u), self.u_max, out=u)
        self._u_prev = u_sc.copy()  # u_sc lies inside the scaled bounds already
        if pred is None or isinstance(pred, np.ndarray):
            return ControlResult(u=u, status=status, solve_time_s=0.0, predicted_x=pred)
        return ControlResult(u=u, status=status, solve_time_s=0.0, rollout=pred)

    def _solve(
        self, lay: QPLayout, f: np.ndarray, shortcut: bool = True, normals: np.ndarray | None = None
    ) -> np.ndarray | None:
        """``(4H,)`` the QP's solution (inside the input bounds), or ``None`` if the solver failed.

        ``normals``: the keep-out normals ``(K, M, 3)`` of a layout with obstacle rows.
        For a strictly convex QP, the unconstrained minimiser (with zero slack,
        whose own optimum is zero because its linear weight is >= 0) is THE
        solution whenever it satisfies every constraint; checking that costs a
        few small products (keep-out rows on positions), far less than a solve.
        """
        nU, nb = NU * self.horizon, lay.n_box
        if self.config.unconstrained_shortcut and shortcut:
            U = self.problem.unconstrained(f, self._zu[self.n :])
            feasible = bool((np.abs(U - self._u_mid) <= self._u_rad).all())
            if feasible and nb:
                feasible = bool((lay.G[:nb, :nU] @ U <= lay.ub[:nb]).all())
            if feasible and normals is not None:
                pu = (self._ko_flat @ U).reshape(normals.shape[0], 1, 3)
                feasible = bool((-(normals * pu).sum(axis=2).reshape(-1) <= lay.ub[nb:]).all())
            if feasible:
                self.solve_counts["unconstrained"] += 1
                return U.copy()
        self.solve_counts["qp"] += 1
        lay.f[:nU] = f
        qp = lay.qp
        if isinstance(qp, WhitenedQP):
            if normals is not None and lay.pos_white is not None:  # this step's keep-out rows, in place
                np.negative(np.einsum("kmi,kiu->kmu", normals, lay.pos_white).reshape(-1, nU), out=qp.row_block(nb))
            res = qp.solve(lay.f, lbA=lay.lb, ubA=lay.ub, rows_changed=normals is not None)
        else:
            G = None
            if normals is not None:
                G = lay.G.copy()
                G[nb:, :nU] = -np.einsum("kmi,kiu->kmu", normals, self._keep_out_rows).reshape(-1, nU)
            res = qp.solve(lay.f, lbA=lay.lb if lay.m else None, ubA=lay.ub if lay.m else None, G=G)
        if not res.ok:
            return None
        return np.minimum(np.maximum(res.x[:nU], self._lb_tile), self._ub_tile)

    def _predict(self, z0: np.ndarray, plan: np.ndarray | None) -> np.ndarray | Rollout:
        """The states predicted along ``plan`` (hover if none), model frame: a rollout (quadrotor, linear read-out)."""
        m = self.model
        U = np.tile(m.scale_u(self.u_hover), self.horizon) if plan is None else plan.reshape(-1)
        if m.state_inclusive or not m.decoder_layers:
            if self._quad:
                return self.problem.rollout(z0, U, self._d)
            zu = self._zu
            zu[: self.n], zu[self.n :] = z0, U
            return self.problem.predict(zu, self._d)
        return m.decode(self.problem.latents(z0, U, self._d))[:, :NX]

    # ------------------------------------------------------------------ info
    def qp_info(self) -> dict:
        """Size and conditioning of the QP without obstacles (:func:`~dkmpc.control.dkmpc.info.qp_info`)."""
        return qp_info(self)
