"""Nonlinear MPC on the first-principles nominal model (the paper's baseline).

Multiple shooting on the nominal model's RK4 step at the control rate::

    min  sum_{k=0}^{H-1} (x_k - r_k)' Q (x_k - r_k) + du_k' R du_k + (x_H - r_H)' Q_H (x_H - r_H)
         + sum_{k,m} (rho s_km^2 + w s_km)
    s.t. x_0 = x,  x_{k+1} = F(x_k, u_k) + E d,  u_min <= u_k <= u_max,
         |p_k - c_km|^2 >= (r_m + margin)^2 - s_km,  s_km >= 0      (obstacles, optional)

with ``du_k = (u_k - u_hover) / u_scale`` (``u_scale`` half the input range, as
a min-max scaler would use), ``Q_H = terminal_factor * Q`` and ``E d`` a constant
acceleration disturbance ``d`` (zero unless an observer sets it, :meth:`NMPC.set_disturbance`;
``E`` moves the positions by ``d dt^2 / 2`` and the velocities by ``d dt``, as in DK-MPC:
:func:`~dkmpc.control.dkmpc.condensed.acceleration_step`). Two solver
set-ups:

* ``"ipopt"``: CasADi + IPOPT (exact Hessian, MUMPS), warm-started from the
  shifted previous primal and dual solution.
* ``"fast"``: real-time iteration: CasADi's ``sqpmethod`` with ONE SQP
  iteration per step, a Gauss-Newton Hessian (the cost's own constant
  Hessian; the dynamics' curvature is dropped, which keeps every QP convex)
  and a structure-exploiting QP solver (``qpsol``, default HPIPM), started
  from the shifted previous solution.

A solve that fails (IPOPT not converged, QP failure, non-finite result) gives
the shifted previous plan (``Status.FALLBACK_PLAN``) or hover
(``Status.FALLBACK_HOVER``); the solver's own status is kept in
``last_solver_status``.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dkmpc.control.base import ControlResult, ObstacleWindow, Status
from dkmpc.control.classic.lqr import dare
from dkmpc.control.disturbance import disturbance_vector
from dkmpc.control.dkmpc.condensed import acceleration_step
from dkmpc.control.dkmpc.latent_config import DEFAULT_Q_STATE
from dkmpc.errors import ConfigError
from dkmpc.plant.nominal import casadi_rk4
from dkmpc.plant.profiles import PELICAN
from dkmpc.plant.vehicle import Vehicle
from dkmpc.state import NU, NX, STATE_NAMES

FAR_M = 1e3  # where unused obstacle slots are parked


@dataclass(frozen=True)
class NMPCConfig:
    """NMPC settings.

    Attributes:
        horizon: H [steps]. dt_s: control (and RK4) step [s].
        q_state: diagonal state weight by name, physical units (as DK-MPC's).
        terminal: ``"dare"``: ``Q_H`` is the Riccati solution of the LQR of
            the nominal model linearised at hover (the same kind of terminal
            cost DK-MPC uses); ``"q"``: ``Q_H = terminal_factor * Q``.
        terminal_factor: see ``terminal``.
        r_input: weight on ``(u - u_hover) / u_scale`` (scalar or 4).
        u_min_rad_s, u_max_rad_s: input bounds; ``None``: the vehicle's limits.
        solver: ``"ipopt"`` or ``"fast"`` (RTI, see module docstring).
        qpsol: QP solver of the ``"fast"`` set-up (``"hpipm"``, ``"qrqp"``, ``"osqp"``...).
        ipopt_tol: IPOPT tolerance. ipopt_max_iter: IPOPT iteration limit.
        max_obstacles: obstacle slots built into the problem (0: none). Only
            with ``solver="ipopt"``: one Gauss-Newton iteration on the non-convex
            keep-out constraints diverged in our tests (and HPIPM's structure
            detection cannot place the slacks).
        obstacle_margin_m: extra clearance [m].
        slack_quadratic, slack_linear: obstacle slack penalty ``rho s^2 + w s``.
    """

    horizon: int = 10
    dt_s: float = 0.01
    q_state: Mapping[str, float] = field(default_factory=lambda: dict(DEFAULT_Q_STATE))
    terminal: str = "dare"
    terminal_factor: float = 10.0
    r_input: Any = 1.0
    u_min_rad_s: Any = None
    u_max_rad_s: Any = None
    solver: str = "ipopt"
    qpsol: str = "hpipm"
    ipopt_tol: float = 1e-6
    ipopt_max_iter: int = 100
    max_obstacles: int = 0
    obstacle_margin_m: float = 0.1
    slack_quadratic: float = 1e5
    slack_linear: float = 1e5

    def __post_init__(self) -> None:
        if not isinstance(self.horizon, (int, np.integer)) or self.horizon < 1:
            raise ConfigError(f"NMPCConfig.horizon = {self.horizon!r}; expected an integer >= 1")
        if self.terminal not in ("dare", "q"):
            raise ConfigError(f"NMPCConfig.terminal = {self.terminal!r}; expected 'dare' or 'q'")
        if self.solver not in ("ipopt", "fast"):
            raise ConfigError(f"NMPCConfig.solver = {self.solver!r}; expected 'ipopt' or 'fast'")
        bad = sorted(set(self.q_state) - set(STATE_NAMES))
        if bad:
            raise ConfigError(f"NMPCConfig.q_state names {bad} are not states; expected some of {list(STATE_NAMES)}")
        if any((not np.isfinite(v)) or v < 0 for v in self.q_state.values()):
            raise ConfigError(f"NMPCConfig.q_state = {dict(self.q_state)}; expected finite weights >= 0")
        r = np.asarray(self.r_input, float)
        if r.shape not in ((), (4,)) or np.any(r <= 0) or not np.all(np.isfinite(r)):
            raise ConfigError(f"NMPCConfig.r_input = {self.r_input!r}; expected 1 or 4 positive numbers")
        for name in ("dt_s", "ipopt_tol", "slack_quadratic"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"NMPCConfig.{name} = {getattr(self, name)!r}; expected > 0")
        for name in ("terminal_factor", "obstacle_margin_m", "slack_linear"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"NMPCConfig.{name} = {getattr(self, name)!r}; expected >= 0")
        if self.max_obstacles and self.solver != "ipopt":
            raise ConfigError("NMPC obstacles (max_obstacles > 0) need solver='ipopt'")
        if self.max_obstacles < 0 or self.ipopt_max_iter < 1:
            raise ConfigError("NMPCConfig.max_obstacles must be >= 0 and ipopt_max_iter >= 1")


class NMPC:
    """Nonlinear MPC baseline (implements :class:`~dkmpc.control.base.Controller`).

    Args:
        vehicle: the vehicle's constants (the nominal model's).
        config: the controller's settings.
    """

    def __init__(self, vehicle: Vehicle = PELICAN, config: NMPCConfig | None = None) -> None:
        import casadi as ca

        self.vehicle = p = vehicle
        self.config = cfg = config or NMPCConfig()
        self.dt_s = float(cfg.dt_s)
        self.H = self.horizon = H = cfg.horizon
        self.state_dim = NX
        lo = p.u_min if cfg.u_min_rad_s is None else np.broadcast_to(np.asarray(cfg.u_min_rad_s, float), (4,))
        hi = p.u_max if cfg.u_max_rad_s is None else np.broadcast_to(np.asarray(cfg.u_max_rad_s, float), (4,))
        if np.any(lo >= hi):
            raise ConfigError(f"NMPC input bounds [{lo}, {hi}] rad/s are empty")
        self.u_min, self.u_max = np.array(lo, float), np.array(hi, float)
        self.u_hover = np.clip(p.hover_input, self.u_min, self.u_max)
        u_scale = 0.5 * (self.u_max - self.u_min)
        F = casadi_rk4(p, self.dt_s)
        M = cfg.max_obstacles
        self.M = M
        q = np.array([float(cfg.q_state.get(n, 0.0)) for n in STATE_NAMES])
        r = np.broadcast_to(np.asarray(cfg.r_input, float), (4,))
        # decision variables in stage order (x0, u0, x1, u1, ..., xH, slacks)
        x0 = ca.SX.sym("x0p", NX)
        X = [x0] + [ca.SX.sym(f"x{k}", NX) for k in range(1, H + 1)]  # x_0 is the parameter
        U = [ca.SX.sym(f"u{k}", NU) for k in range(H)]
        S = ca.SX.sym("s", H * M)
        R = ca.SX.sym("ref", NX, H + 1)
        C = ca.SX.sym("obs_c", 3, H * M)
        rad = ca.SX.sym("obs_r", M)
        dist = ca.SX.sym("dist", 3)  # an acceleration disturbance [m/s^2] (set_disturbance), zero by default
        kick = ca.mtimes(ca.DM(acceleration_step(self.dt_s)), dist)
        J = 0
        g = []
        for k in range(H):
            e = X[k] - R[:, k]
            du = (U[k] - self.u_hover) / u_scale
            J += ca.dot(q * e, e) + ca.dot(r * du, du)
            g.append(F(X[k], U[k]) + kick - X[k + 1])
        self.P = self._terminal_weight(F, q, r / u_scale**2)
        e = X[H] - R[:, H]
        J += ca.dot(e, ca.mtimes(ca.DM(self.P), e))
        n_eq = NX * H
        g_obs = []
        for k in range(H):
            for m in range(M):
                d = X[k + 1][:3] - C[:, k * M + m]
                g_obs.append(ca.dot(d, d) - (rad[m] + cfg.obstacle_margin_m) ** 2 + S[k * M + m])
        if M:
            J += cfg.slack_quadratic * ca.dot(S, S) + cfg.slack_linear * ca.sum1(S)
        parts = [U[0]]
        for k in range(1, H + 1):
            parts += [X[k]] + ([U[k]] if k < H else [])
        parts += [S]
        w = ca.vertcat(*parts)
        pvec = ca.vertcat(x0, ca.vec(R), ca.vec(C), rad, dist)
        gv = ca.vertcat(*g, *g_obs)
        nlp = {"x": w, "p": pvec, "f": J, "g": gv}
        self._nw, self._ng, self._n_eq = int(w.shape[0]), int(gv.shape[0]), n_eq
        self._lbg = np.concatenate([np.zeros(n_eq), np.zeros(H * M)])
        self._ubg = np.concatenate([np.zeros(n_eq), np.full(H * M, np.inf)])
        stage = NX + NU  # layout u0, x1, u1, ..., x_H, slacks
        self._ix = np.array([NU + (k - 1) * stage + np.arange(NX) for k in range(1, H + 1)])
        self._iu = np.array([k * stage + np.arange(NU) for k in range(H)])
        lbw, ubw = np.full(self._nw, -np.inf), np.full(self._nw, np.inf)
        lbw[self._iu.reshape(-1)] = np.tile(self.u_min, H)
        ubw[self._iu.reshape(-1)] = np.tile(self.u_max, H)
        lbw[self._nw - H * M :] = 0.0
        self._lbw, self._ubw = lbw, ubw
        if cfg.solver == "ipopt":
            opts = {
                "print_time": False,
                "ipopt": {
                    "print_level": 0,
                    "sb": "yes",
                    "tol": cfg.ipopt_tol,
                    "acceptable_tol": 1e-4,
                    "max_iter": cfg.ipopt_max_iter,
                    "warm_start_init_point": "yes",
                    "warm_start_bound_push": 1e-6,
                    "warm_start_mult_bound_push": 1e-6,
                    "mu_init": 1e-3,
                },
            }
            self._solver = ca.nlpsol("nmpc_ipopt", "ipopt", nlp, opts)
        else:
            lam_f = ca.SX.sym("lam_f")
            lam_g = ca.SX.sym("lam_g", gv.shape[0])
            hess = lam_f * ca.hessian(J, w)[0]  # Gauss-Newton: the cost's Hessian only
            hess_lag = ca.Function(
                "nlp_hess_l", [w, pvec, lam_f, lam_g], [hess], ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]
            )
            qpsol = self.qpsol = cfg.qpsol
            qp_opts: dict[str, Any] = {"error_on_fail": False}
            if qpsol == "hpipm":
                qp_opts.update({"hpipm": {"iter_max": 100, "warm_start": 0}})
            elif qpsol == "qrqp":
                qp_opts.update({"print_iter": False, "print_header": False})
            elif qpsol == "osqp":
                qp_opts.update({"osqp": {"verbose": False, "eps_abs": 1e-6, "eps_rel": 1e-6}})
            opts = {
                "print_time": False,
                "print_header": False,
                "print_iteration": False,
                "print_status": False,
                "max_iter": 1,
                "max_iter_ls": 0,
                "hess_lag": hess_lag,
                "error_on_fail": False,
                "qpsol": qpsol,
                "qpsol_options": qp_opts,
            }
            self._solver = ca.nlpsol("nmpc_rti", "sqpmethod", nlp, opts)
        self.last_solver_status = ""
        self.reset()

    def _terminal_weight(self, F, q: np.ndarray, r_phys: np.ndarray) -> np.ndarray:
        import casadi as ca

        if self.config.terminal == "q":
            return self.config.terminal_factor * np.diag(q)
        xs, us = ca.SX.sym("x", NX), ca.SX.sym("u", NU)
        jac = ca.Function("hover_linearisation", [xs, us], [ca.jacobian(F(xs, us), xs), ca.jacobian(F(xs, us), us)])
        A, B = (np.asarray(m) for m in jac(np.zeros(NX), self.u_hover))
        return dare(A, B, np.diag(q), np.diag(r_phys))[0]

    def set_disturbance(self, accel_m_s2: np.ndarray | None) -> None:
        """Predict with a constant acceleration ``accel_m_s2`` (3,) (world frame) [m/s^2] added to the nominal
        model's from the next step on (``None``: none); a disturbance observer sets it
        (:class:`~dkmpc.control.disturbance.DisturbanceRejection`), as for DK-MPC.

        Raises:
            ConfigError: not 3 finite numbers.
        """
        if accel_m_s2 is None:
            self._dist[:] = 0.0
            return
        self._dist[:] = disturbance_vector(accel_m_s2)

    def reset(self) -> None:
        """Forget the warm start, the previous plan and the disturbance."""
        self._dist = np.zeros(3)
        self._w = None
        self._lam_g = None
        self._lam_x = None
        self._plan_age = 0
        self._plan = None  # (H, 4) rad/s

    def _obstacle_parameters(self, obstacles: ObstacleWindow | None) -> tuple[np.ndarray, np.ndarray]:
        """The OCP's obstacle parameters: centres ``(3, H M)`` and radii ``(M,)``, unused slots parked far away.

        Raises:
            ConfigError: a window of the wrong length or more obstacles than slots.
        """
        H, M = self.H, self.M
        cc = np.full((3, H * M), FAR_M)
        rr = np.ones(M)
        if obstacles is None or obstacles.count == 0:
            return cc, rr
        if obstacles.steps != H + 1:
            raise ConfigError(f"obstacles over {obstacles.steps} steps; expected {H + 1}")
        if obstacles.count > M:
            raise ConfigError(f"{obstacles.count} obstacles but NMPCConfig.max_obstacles = {M}")
        k_m = obstacles.count
        full = np.full((H, M, 3), FAR_M)
        full[:, :k_m] = obstacles.centers_m[1:]
        rr[:k_m] = obstacles.radii_m
        return full.reshape(H * M, 3).T, rr

    def _initial_guess(self, x: np.ndarray) -> np.ndarray:
        if self._w is not None:
            w = self._w.copy()
            xs, us = w[self._ix], w[self._iu]
            w[self._ix] = np.vstack([xs[1:], xs[-1:]])
            w[self._iu] = np.vstack([us[1:], us[-1:]])
            return w
        w = np.zeros(self._nw)
        w[self._ix] = x
        w[self._iu] = self.u_hover
        return w

    def compute(self, x: np.ndarray, ref: np.ndarray, obstacles: ObstacleWindow | None = None) -> ControlResult:
        """One NMPC step.

        Args:
            x: ``(12,)`` current state. ref: ``(H+1, 12)`` reference states.
            obstacles: keep-out spheres over the horizon (needs ``max_obstacles`` slots), or ``None``.
        """
        t0 = time.perf_counter()
        x = np.asarray(x, float)
        ref = np.asarray(ref, float)
        if x.shape != (NX,) or ref.shape[:1] != (self.H + 1,) or ref.ndim != 2 or ref.shape[1] < NX:
            raise ConfigError(f"NMPC got x {x.shape}, ref {ref.shape}; expected (12,) and ({self.H + 1}, 12)")
        ok = bool(np.all(np.isfinite(x)) and np.all(np.isfinite(ref[:, :NX])))
        sol = None
        if ok:
            w0 = self._initial_guess(x)
            cc, rr = self._obstacle_parameters(obstacles)
            p = np.concatenate([x, ref[:, :NX].reshape(-1), cc.T.reshape(-1), rr, self._dist])
            args: dict[str, np.ndarray] = dict(x0=w0, p=p, lbx=self._lbw, ubx=self._ubw, lbg=self._lbg, ubg=self._ubg)
            if self._lam_g is not None and self._lam_x is not None:
                args["lam_g0"], args["lam_x0"] = self._lam_g, self._lam_x
            try:
                sol = self._solver(**args)
                stats = self._solver.stats()
            except RuntimeError as exc:  # a CasADi evaluation error: report, do not raise
                sol, stats = None, {"return_status": f"error: {exc}"}
            self.last_solver_status = str(stats.get("return_status", ""))
            if sol is not None:
                w = np.asarray(sol["x"]).reshape(-1)
                ok = bool(np.all(np.isfinite(w))) and self._accept(stats)
            else:
                ok = False
        if ok and sol is not None:
            self._w = w
            self._lam_g = np.asarray(sol["lam_g"]).reshape(-1)
            self._lam_x = np.asarray(sol["lam_x"]).reshape(-1)
            self._plan = np.clip(w[self._iu], self.u_min, self.u_max)
            self._plan_age = 0
            u, status, pred = self._plan[0], Status.OK, np.vstack([x, w[self._ix]])
        elif self._plan is not None and self._plan_age < self.H - 1:
            self._plan = np.vstack([self._plan[1:], self._plan[-1:]])
            self._plan_age += 1
            u, status, pred = self._plan[0], Status.FALLBACK_PLAN, None
        else:
            self._plan, self._w, self._lam_g = None, None, None
            u, status, pred = self.u_hover, Status.FALLBACK_HOVER, None
        u = np.clip(np.asarray(u, float), self.u_min, self.u_max)
        return ControlResult(
            u=u.copy(),
            status=status,
            solve_time_s=time.perf_counter() - t0,
            predicted_x=None if pred is None else np.array(pred),
        )

    def _accept(self, stats: dict) -> bool:
        status = str(stats.get("return_status", ""))
        if self.config.solver == "ipopt":
            return bool(stats.get("success", False)) or status == "Solved_To_Acceptable_Level"
        # RTI stops after its one iteration by design; only a failed QP is a failure
        return status in (
            "Maximum_Iterations_Exceeded",
            "Solve_Succeeded",
            "Search_Direction_Becomes_Too_Small",
            "Maximum_iterations_reached",
        ) or bool(stats.get("success", False))
