"""Nonlinear MPC on a first-principles model of the vehicle (the paper's baseline).

Multiple shooting on the prediction model's step at the control rate::

    min  sum_{k=0}^{H-1} (x_k - r_k)' Q (x_k - r_k) + du_k' R du_k + e_H' Q_H e_H
         + sum_{k,m} (rho s_km^2 + w s_km)
    s.t. s_0 = s,  s_{k+1} = F(s_k, u_k) + E d,  u_min <= u_k <= u_max,
         |p_k - c_km|^2 >= (r_m + margin)^2 - s_km,  s_km >= 0      (obstacles, optional)

The model (:mod:`dkmpc.control.nmpc.model`, ``NMPCConfig.model``) is ``"full"`` by default: the
12-state ``x_k`` and the four rotor speeds ``w_k`` (``s_k = [x_k, w_k]``), the commands ``u_k``
followed through the motor lag, and RotorPy's aerodynamic wrench (rotor drag, induced drag,
translational lift, flapping, parasitic drag) with the vehicle's coefficients, the airspeed being
the vehicle's velocity; ``"rigid"`` is the nominal model (``s_k = x_k``, the command taken as the
rotor speed, no aerodynamics). The rotor speeds ``s_0`` starts from are the ones the state given to
:meth:`NMPC.compute` carries (16 entries), else NMPC's own motor model run on the commands it gave
(as :class:`~dkmpc.control.estimators.RotorObserver`). With the full model the references' roll and
pitch gain the tilt the drag takes (:mod:`dkmpc.control.nmpc.reference`, ``reference_tilt``).
``du_k = (u_k - u_hover) / u_scale`` (``u_scale`` half the input range, as a min-max scaler would
use); the terminal error ``e_H`` is ``x_H - r_H`` and, with rotor states, ``w_H - u_end`` (the rotor
speeds' distance from the command they settle to: ``u_end`` the last command of the previous plan,
hover at first; a parameter, as HPIPM takes no cost across stages), ``Q_H`` the DARE solution of
the model linearised at hover or ``terminal_factor * Q``; ``E d`` is a constant acceleration
disturbance ``d`` (zero unless an observer sets it, :meth:`NMPC.set_disturbance`; ``E`` moves the
positions by ``d dt^2 / 2`` and the velocities by ``d dt``, as in DK-MPC:
:func:`~dkmpc.control.dkmpc.condensed.acceleration_step`).
Two solver set-ups:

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
from typing import Any

import numpy as np

from dkmpc.control.base import ControlResult, ObstacleWindow, Status
from dkmpc.control.classic.lqr import dare
from dkmpc.control.disturbance import disturbance_vector
from dkmpc.control.dkmpc.condensed import acceleration_step
from dkmpc.control.nmpc.config import NMPCConfig
from dkmpc.control.nmpc.model import casadi_step, has_aero, rotor_step, state_size
from dkmpc.control.nmpc.reference import aero_tilt
from dkmpc.errors import ConfigError
from dkmpc.plant.profiles import PELICAN
from dkmpc.plant.vehicle import Vehicle
from dkmpc.state import NU, NX, STATE_NAMES

__all__ = ["NMPC", "NMPCConfig"]

FAR_M = 1e3  # where unused obstacle slots are parked
#: HPIPM's complementarity tolerance with rotor states (``res_m_max``; its default 1e-8 is not reached there).
HPIPM_COMPLEMENTARITY = 1e-7


class NMPC:
    """Nonlinear MPC baseline (implements :class:`~dkmpc.control.base.Controller`).

    Args:
        vehicle: the vehicle's constants (the prediction model's).
        config: the controller's settings.
        residual: a learned acceleration residual added to the prediction model
            (:class:`~dkmpc.control.nmpc.residual.ResidualModel`, learned on ``config.model`` of ``vehicle``).

    Attributes:
        model_states: the length of the model's state (12, or 16 with the rotor speeds).
        rotor_speeds: ``(4,)`` the rotor speeds NMPC's own motor model expects now [rad/s] (from the
            commands it gave; the next step starts from them unless its state carries measured ones).
    """

    def __init__(self, vehicle: Vehicle = PELICAN, config: NMPCConfig | None = None, residual: Any = None) -> None:
        import casadi as ca

        self.vehicle = p = vehicle
        self.config = cfg = config or NMPCConfig()
        if residual is not None and residual.nmpc_model != cfg.model:
            raise ConfigError(
                f"the residual corrects NMPC's {residual.nmpc_model!r} model; this NMPC flies {cfg.model!r}"
            )
        self.residual = residual
        self.dt_s = float(cfg.dt_s)
        self.H = self.horizon = H = cfg.horizon
        self.state_dim = NX + NU if cfg.measured_rotors else NX
        self.model = cfg.model
        self._shape_tilt = cfg.model == "full" and cfg.reference_tilt == "aero" and has_aero(p)
        if self._shape_tilt:  # its kernel compiled (or loaded) now, not in a flight's first step
            aero_tilt(np.zeros((2, NX)), p, self.dt_s)
        self.model_states = nxm = state_size(cfg.model)
        lo = p.u_min if cfg.u_min_rad_s is None else np.broadcast_to(np.asarray(cfg.u_min_rad_s, float), (4,))
        hi = p.u_max if cfg.u_max_rad_s is None else np.broadcast_to(np.asarray(cfg.u_max_rad_s, float), (4,))
        if np.any(lo >= hi):
            raise ConfigError(f"NMPC input bounds [{lo}, {hi}] rad/s are empty")
        self.u_min, self.u_max = np.array(lo, float), np.array(hi, float)
        self.u_hover = np.clip(p.hover_input, self.u_min, self.u_max)
        u_scale = 0.5 * (self.u_max - self.u_min)
        F = self._step = casadi_step(p, self.dt_s, cfg.model, residual.casadi() if residual is not None else None)
        M = cfg.max_obstacles
        self.M = M
        q = np.array([float(cfg.q_state.get(n, 0.0)) for n in STATE_NAMES])
        r = np.broadcast_to(np.asarray(cfg.r_input, float), (4,))
        # decision variables in stage order (s0, u0, s1, u1, ..., sH, slacks)
        x0 = ca.SX.sym("x0p", nxm)
        X = [x0] + [ca.SX.sym(f"x{k}", nxm) for k in range(1, H + 1)]  # s_0 is the parameter
        U = [ca.SX.sym(f"u{k}", NU) for k in range(H)]
        S = ca.SX.sym("s", H * M)
        R = ca.SX.sym("ref", NX, H + 1)
        C = ca.SX.sym("obs_c", 3, H * M)
        rad = ca.SX.sym("obs_r", M)
        dist = ca.SX.sym("dist", 3)  # an acceleration disturbance [m/s^2] (set_disturbance), zero by default
        w_term = ca.SX.sym("w_term", nxm - NX)  # where the rotor speeds settle at the end: the last plan's end
        kick = ca.mtimes(ca.DM(acceleration_step(self.dt_s, nxm)), dist)
        J = 0
        g = []
        for k in range(H):
            e = X[k][:NX] - R[:, k]
            du = (U[k] - self.u_hover) / u_scale
            J += ca.dot(q * e, e) + ca.dot(r * du, du)
            g.append(F(X[k], U[k]) + kick - X[k + 1])
        self.P = self._terminal_weight(F, q, r / u_scale**2)
        e = X[H][:NX] - R[:, H]
        if nxm > NX:  # the rotor speeds against the command they settle to (module docstring)
            e = ca.vertcat(e, X[H][NX:] - w_term)
        J += ca.dot(e, ca.mtimes(ca.DM(self.P), e))
        n_eq = nxm * H
        g_obs = []
        for k in range(H):
            for m in range(M):
                d = X[k + 1][:3] - C[:, k * M + m]
                g_obs.append(ca.dot(d, d) - (rad[m] + cfg.obstacle_margin_m) ** 2 + S[k * M + m])
        if M:
            J += cfg.slack_quadratic * ca.dot(S, S) + cfg.slack_linear * ca.sum1(S)
        if cfg.tilt_max_rad is not None:  # the soft tilt limit's penalty (NMPCConfig.tilt_max_rad)
            for k in range(1, H + 1):
                for j in (3, 4):  # roll, pitch
                    v = ca.fmax(0, ca.fabs(X[k][j]) - cfg.tilt_max_rad)
                    J += cfg.tilt_quadratic * v * v + cfg.tilt_linear * v
        parts = [U[0]]
        for k in range(1, H + 1):
            parts += [X[k]] + ([U[k]] if k < H else [])
        parts += [S]
        w = ca.vertcat(*parts)
        pvec = ca.vertcat(x0, ca.vec(R), ca.vec(C), rad, dist, w_term)
        gv = ca.vertcat(*g, *g_obs)
        nlp = {"x": w, "p": pvec, "f": J, "g": gv}
        self._nw, self._ng, self._n_eq = int(w.shape[0]), int(gv.shape[0]), n_eq
        self._lbg = np.concatenate([np.zeros(n_eq), np.zeros(H * M)])
        self._ubg = np.concatenate([np.zeros(n_eq), np.full(H * M, np.inf)])
        stage = nxm + NU  # layout u0, s1, u1, ..., s_H, slacks
        self._ix = np.array([NU + (k - 1) * stage + np.arange(nxm) for k in range(1, H + 1)])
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
                hp: dict[str, Any] = {"iter_max": 100, "warm_start": 0}
                if nxm > NX:  # with the rotor states its complementarity residual stalls above the default
                    hp["res_m_max"] = HPIPM_COMPLEMENTARITY  # 1e-8: 100 iterations for what it had after 4
                qp_opts.update({"hpipm": hp})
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

        nxm = self.model_states
        q_model = np.concatenate([q, np.zeros(nxm - NX)])  # the rotor speeds' own error is not weighed
        if self.config.terminal == "q":
            return self.config.terminal_factor * np.diag(q_model)
        xs, us = ca.SX.sym("x", nxm), ca.SX.sym("u", NU)
        jac = ca.Function("hover_linearisation", [xs, us], [ca.jacobian(F(xs, us), xs), ca.jacobian(F(xs, us), us)])
        hover = np.concatenate([np.zeros(NX), self.u_hover[: nxm - NX]])  # at rest, the rotors at hover
        A, B = (np.asarray(m) for m in jac(hover, self.u_hover))
        return dare(A, B, np.diag(q_model), np.diag(r_phys))[0]

    def set_disturbance(self, accel_m_s2: np.ndarray | None) -> None:
        """Predict with a constant acceleration ``accel_m_s2`` (3,) (world frame) [m/s^2] added to the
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
        """Forget the warm start, the previous plan and the disturbance; the motor model back to hover."""
        self._rotors = self.vehicle.hover_input.copy()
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

    @property
    def rotor_speeds(self) -> np.ndarray:
        """``(4,)`` the rotor speeds NMPC's motor model expects now [rad/s] (a copy)."""
        return self._rotors.copy()

    def model_state(self, x: np.ndarray) -> np.ndarray:
        """The model's state ``s_0`` for the state ``x`` (12 or 16 entries): the 12-state and, for a model with
        rotor states, the rotor speeds ``x`` carries, else those of NMPC's motor model."""
        x = np.asarray(x, float)
        if self.model_states == NX:
            return x[:NX].copy()
        return np.concatenate([x[:NX], x[NX:] if x.shape[0] > NX else self._rotors])

    def rollout(self, s0: np.ndarray, commands: np.ndarray) -> np.ndarray:
        """``(K+1, n)`` the model's prediction from the model state ``s0`` (n, :attr:`model_states`) under the
        commands ``(K, 4)`` [rad/s], with the disturbance set now (what the OCP's equality rows compute)."""
        s = np.asarray(s0, float).copy()
        kick = acceleration_step(self.dt_s, self.model_states) @ self._dist
        out = [s]
        for u in np.asarray(commands, float):
            s = np.asarray(self._step(s, u)).reshape(-1) + kick
            out.append(s)
        return np.array(out)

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
            x: ``(12,)`` current state, or ``(16,)`` with the rotor speeds [rad/s] (the model with rotor states
                starts from them; from NMPC's own motor model with a 12-state).
            ref: ``(H+1, 12)`` reference states.
            obstacles: keep-out spheres over the horizon (needs ``max_obstacles`` slots), or ``None``.

        Returns:
            The command; ``predicted_x`` ``(H+1, 12)`` the predicted 12-states.
        """
        t0 = time.perf_counter()
        x = np.asarray(x, float)
        ref = np.asarray(ref, float)
        if x.shape not in ((NX,), (NX + NU,)) or ref.shape[:1] != (self.H + 1,) or ref.ndim != 2 or ref.shape[1] < NX:
            raise ConfigError(f"NMPC got x {x.shape}, ref {ref.shape}; expected (12,) or (16,) and ({self.H + 1}, 12)")
        s0 = self.model_state(x)
        if self._shape_tilt:  # the drag-free reference's tilt made the model's (NMPCConfig.reference_tilt)
            ref = aero_tilt(ref, self.vehicle, self.dt_s)
        ok = bool(np.all(np.isfinite(s0)) and np.all(np.isfinite(ref[:, :NX])))
        sol = None
        if ok:
            w0 = self._initial_guess(s0)
            cc, rr = self._obstacle_parameters(obstacles)
            w_term = w0[self._iu[-1]] if self.model_states > NX else np.zeros(0)
            p = np.concatenate([s0, ref[:, :NX].reshape(-1), cc.T.reshape(-1), rr, self._dist, w_term])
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
            u, status, pred = self._plan[0], Status.OK, np.vstack([s0, w[self._ix]])[:, :NX]
        elif self._plan is not None and self._plan_age < self.H - 1:
            self._plan = np.vstack([self._plan[1:], self._plan[-1:]])
            self._plan_age += 1
            u, status, pred = self._plan[0], Status.FALLBACK_PLAN, None
        else:
            self._plan, self._w, self._lam_g = None, None, None
            u, status, pred = self.u_hover, Status.FALLBACK_HOVER, None
        u = np.clip(np.asarray(u, float), self.u_min, self.u_max)
        if self.model_states > NX:  # the motor model follows the command given, from where this step started
            start = s0[NX:] if np.all(np.isfinite(s0[NX:])) else self._rotors
            self._rotors = rotor_step(start, u, self.dt_s, self.vehicle.motor_tau_s)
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
