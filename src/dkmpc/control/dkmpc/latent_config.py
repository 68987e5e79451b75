"""DK-MPC's configuration and what it resolves to on a given model."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
import scipy.optimize

from dkmpc.errors import ConfigError
from dkmpc.koopman.numpy_model import NumpyKoopman

#: Default tracking weights in physical units (1/m^2, 1/rad^2, s^2/m^2, s^2/rad^2):
#: position and velocity weighted, attitude and rates lightly (flatness-derived
#: attitude references never match the model exactly).
DEFAULT_Q_STATE: dict[str, float] = {
    "px": 100.0,
    "py": 100.0,
    "pz": 100.0,
    "roll": 1.0,
    "pitch": 1.0,
    "yaw": 20.0,
    "vx": 5.0,
    "vy": 5.0,
    "vz": 5.0,
    "p": 0.05,
    "q": 0.05,
    "r": 0.5,
}


def _vec4(name: str, v) -> None:
    a = np.asarray(v, dtype=float)
    if a.shape not in ((), (4,)) or not np.all(np.isfinite(a)):
        raise ConfigError(f"LatentMPCConfig.{name} = {v!r}; expected a finite number or 4 numbers")


@dataclass(frozen=True)
class LatentMPCConfig:
    """DK-MPC settings.

    Attributes:
        horizon: prediction horizon H [steps].
        q_state: diagonal tracking weight per model-state name, in physical
            units; mapped to the latent space through the linear read-out
            (``W = C' diag(s_half^2 q) C``). Names missing from it weigh 0.
        q_latent: if given, a diagonal latent weight (length n) used instead
            of ``q_state``, as the paper does (``(1.0,)`` alone means identity).
        r_input: weight on the scaled inputs' deviation (scalar or 4).
        r_rate: weight on scaled input changes ``u_k - u_{k-1}`` (scalar or 4).
        input_penalty: ``"deviation"`` penalises ``u - u_hover``; ``"absolute"``
            penalises ``u`` itself (the paper's ``u'Ru``, in scaled inputs).
        terminal: ``"dare"`` (latent LQR Riccati solution), ``"q"`` (stage
            weight) or ``"none"``.
        u_min_rad_s, u_max_rad_s: rotor-speed bounds (scalar or 4); ``None``:
            the model's training range (its input scaler's min and max).
        u_hover_rad_s: hover rotor speed; ``None``: the model's hover (its
            ``vehicle.hover_input_rad_s``, the input of its latent origin), else,
            for a model without vehicle facts, its own equilibrium estimate.
        solver: ``"daqp"`` or ``"osqp"``.
        osqp_eps: OSQP tolerance.
        time_limit_s: QP time limit [s] (``None``: none).
        state_abs_max: soft limits ``|s_j| <= value`` on predicted model
            states by name (e.g. ``{"roll": 0.5, "pitch": 0.5, "vx": 3}``).
        state_min: soft lower limits ``s_j >= value`` by name (e.g. an altitude
            floor ``{"pz": 0.5}``); combined with ``state_abs_max`` where both
            name a state. Same slack and penalty as the box.
        slack_quadratic, slack_linear: penalty ``rho s^2 + w s`` per slack.
        state_slack_factor: the state box's slack weighs this many times the
            obstacles' (both terms): > 1 makes the tilt and speed limits win
            when they and the keep-out cannot both hold, so the vehicle brakes
            or passes closer rather than tilting beyond the envelope.
        obstacle_margin_m: extra clearance kept from each obstacle [m].
        obstacle_lookahead_s: the keep-out also holds for the plan's end
            extrapolated at its predicted velocity up to this time from now
            [s] (one more row per obstacle while ``horizon dt`` is shorter;
            0: off); see :class:`~dkmpc.control.dkmpc.constraints.ObstacleKeepOut`.
        deflect_reference: with obstacles, push every (governed) reference
            row out of each obstacle's ``radius + obstacle_margin_m`` ball
            before planning, so the plan tracks a reference that goes around
            (or waits) and the keep-out rows are rarely the only thing that
            steers; see :func:`~dkmpc.control.dkmpc.shaping.deflect_reference`.
        governor_distance_m: reference governor: each window row's position
            is pulled to within ``governor_distance_m + k dt governor_speed_m_s``
            of the vehicle's current position (row k), so a raw step asks for
            a bounded move; ``None`` turns the governor off.
        governor_speed_m_s: how fast the governed funnel widens along the
            window [m/s] (above any speed the smooth paths ask for).
        governor_yaw_rad, governor_yaw_rate_rad_s: the same for yaw [rad, rad/s].
        unconstrained_shortcut: skip the solver when the unconstrained
            minimiser already satisfies every constraint (then it is the QP's
            exact solution); ``False`` always calls the solver.
        limit_steps: the soft state limits and the obstacle keep-out hold at this
            many prediction steps spread over the horizon (geometrically: dense at
            its start, always the first and the last;
            :func:`~dkmpc.control.dkmpc.constraints.spread_steps`); ``None``: at every
            step. Fewer rows make a constrained step cheaper.
        qp_iter_limit: DAQP's iteration limit: a solve that reaches it counts as
            failed and the shifted previous plan flies (``Status.FALLBACK_PLAN``);
            the solver keeps its working set, so the next step goes on from it.
        max_obstacles: the QP for steps with 1..max_obstacles keep-out spheres is
            set up at construction, so the first step with obstacles sets nothing
            up (more spheres than that still fly: their QP is set up in that step).

    This class's controller is the NumPy reference; the fast backend is the exported C step
    (:mod:`dkmpc.export.backend`).
    """

    horizon: int = 10
    q_state: Mapping[str, float] = field(default_factory=lambda: dict(DEFAULT_Q_STATE))
    q_latent: tuple[float, ...] | None = None
    r_input: Any = 1.0
    r_rate: Any = 0.0
    input_penalty: str = "deviation"
    terminal: str = "dare"
    u_min_rad_s: Any = None
    u_max_rad_s: Any = None
    u_hover_rad_s: float | None = None
    solver: str = "daqp"
    osqp_eps: float = 1e-6
    time_limit_s: float | None = None
    state_abs_max: Mapping[str, float] = field(default_factory=dict)
    state_min: Mapping[str, float] = field(default_factory=dict)
    slack_quadratic: float = 1e4
    slack_linear: float = 3e4
    state_slack_factor: float = 1.0
    obstacle_margin_m: float = 0.5
    obstacle_lookahead_s: float = 0.5
    deflect_reference: bool = True
    governor_distance_m: float | None = 0.3
    governor_speed_m_s: float = 1.5
    governor_yaw_rad: float = 0.3
    governor_yaw_rate_rad_s: float = 1.0
    unconstrained_shortcut: bool = True
    limit_steps: int | None = None
    qp_iter_limit: int = 10000
    max_obstacles: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.horizon, (int, np.integer)) or self.horizon < 1:
            raise ConfigError(f"LatentMPCConfig.horizon = {self.horizon!r}; expected an integer >= 1")
        if self.input_penalty not in ("deviation", "absolute"):
            raise ConfigError(f"input_penalty = {self.input_penalty!r}; expected 'deviation' or 'absolute'")
        if self.terminal not in ("dare", "q", "none"):
            raise ConfigError(f"terminal = {self.terminal!r}; expected 'dare', 'q' or 'none'")
        if self.solver not in ("daqp", "osqp"):
            raise ConfigError(f"solver = {self.solver!r}; expected 'daqp' or 'osqp'")
        for name in ("r_input", "r_rate"):
            _vec4(name, getattr(self, name))
        if np.any(np.asarray(self.r_input, float) <= 0) or np.any(np.asarray(self.r_rate, float) < 0):
            raise ConfigError(
                f"r_input = {self.r_input!r}, r_rate = {self.r_rate!r}; expected r_input > 0, r_rate >= 0"
            )
        for name in ("u_min_rad_s", "u_max_rad_s"):
            if getattr(self, name) is not None:
                _vec4(name, getattr(self, name))
        for name, mapping in (("q_state", self.q_state), ("state_abs_max", self.state_abs_max)):
            for k, v in mapping.items():
                if not np.isfinite(v) or v < 0 or (name == "state_abs_max" and v == 0):
                    raise ConfigError(f"{name}[{k!r}] = {v!r}; expected a finite value > 0")
        for k, v in self.state_min.items():
            if not np.isfinite(v):
                raise ConfigError(f"state_min[{k!r}] = {v!r}; expected a finite value")
            if k in self.state_abs_max and v >= self.state_abs_max[k]:
                raise ConfigError(
                    f"state_min[{k!r}] = {v!r} is not below state_abs_max[{k!r}] = "
                    f"{self.state_abs_max[k]!r}; the soft limits are empty"
                )
        if self.q_latent is not None and (len(self.q_latent) == 0 or min(self.q_latent) < 0):
            raise ConfigError(f"q_latent = {self.q_latent!r}; expected non-negative weights")
        for name in ("slack_quadratic", "slack_linear", "osqp_eps", "obstacle_margin_m", "obstacle_lookahead_s"):
            if getattr(self, name) < 0 or not np.isfinite(getattr(self, name)):
                raise ConfigError(f"{name} = {getattr(self, name)!r}; expected a finite value >= 0")
        if not (self.state_slack_factor > 0 and np.isfinite(self.state_slack_factor)):
            raise ConfigError(f"state_slack_factor = {self.state_slack_factor!r}; expected a finite value > 0")
        if self.slack_quadratic <= 0:
            raise ConfigError("slack_quadratic must be > 0 (it keeps the QP strictly convex)")
        if self.governor_distance_m is not None and not (
            self.governor_distance_m > 0 and np.isfinite(self.governor_distance_m)
        ):
            raise ConfigError(
                f"governor_distance_m = {self.governor_distance_m!r}; expected a finite value > 0 or None"
            )
        for name in ("governor_speed_m_s", "governor_yaw_rad", "governor_yaw_rate_rad_s"):
            if not (getattr(self, name) > 0 and np.isfinite(getattr(self, name))):
                raise ConfigError(f"{name} = {getattr(self, name)!r}; expected a finite value > 0")
        if self.limit_steps is not None and (
            not isinstance(self.limit_steps, (int, np.integer)) or self.limit_steps < 2
        ):
            raise ConfigError(f"limit_steps = {self.limit_steps!r}; expected an integer >= 2 or None")
        if not isinstance(self.qp_iter_limit, (int, np.integer)) or self.qp_iter_limit < 1:
            raise ConfigError(f"qp_iter_limit = {self.qp_iter_limit!r}; expected an integer >= 1")
        if not isinstance(self.max_obstacles, (int, np.integer)) or self.max_obstacles < 0:
            raise ConfigError(f"max_obstacles = {self.max_obstacles!r}; expected an integer >= 0")
        if self.time_limit_s is not None and self.time_limit_s <= 0:
            raise ConfigError(f"time_limit_s = {self.time_limit_s!r}; expected > 0 or None")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> LatentMPCConfig:
        """Build from a mapping (e.g. a JSON file); unknown keys are a ConfigError."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"unknown LatentMPCConfig keys {unknown}; expected some of {sorted(known)}")
        d = dict(d)
        for k in ("q_latent",):
            if d.get(k) is not None:
                d[k] = tuple(d[k])
        return cls(**d)


@dataclass
class ModelConstants:
    """What a config resolves to on one model (see :func:`resolve_model_constants`)."""

    C: np.ndarray  # (ds, n) linear state read-out, s_sc ~ C z + c0
    c0: np.ndarray  # (ds,)
    u_hover: np.ndarray  # (4,) rad/s
    lb_sc: np.ndarray  # (4,) scaled input bounds
    ub_sc: np.ndarray
    W: np.ndarray  # (n, n) latent stage weight
    Wsc: np.ndarray  # (ds, ds) stage weight on scaled states
    stage_via_state: bool  # stage cost needs only the scaled reference states


def hover_state(model: NumpyKoopman, w_rad_s: float | np.ndarray) -> np.ndarray:
    """``(state_dim,)`` hover at the origin (rotor speeds ``w``, a number or ``(4,)``, if modelled)."""
    s = np.zeros(model.state_dim)
    if model.rotor_states:
        s[12:] = w_rad_s
    return s


def estimate_hover(model: NumpyKoopman, lo: float, hi: float) -> float:
    """The equal rotor speed that makes hover at the origin closest to a fixed point.

    Minimises ``||(A - I) phi(s_hover(w)) + B u_sc(w)||`` over ``w`` in
    ``[lo, hi]`` [rad/s].
    """
    A, B = model.A, model.B
    eye = np.eye(model.latent_dim)

    def resid(w: float) -> float:
        z = model.encode(hover_state(model, w)[None])[0]
        return float(np.linalg.norm((A - eye) @ z + B @ model.scale_u(np.full(4, w))))

    r = scipy.optimize.minimize_scalar(resid, bounds=(lo, hi), method="bounded", options={"xatol": 1e-6})
    return float(r.x)


def _readout(model: NumpyKoopman, u_hover: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ds, n = model.state_dim, model.latent_dim
    if model.state_inclusive or not model.decoder_layers:
        C = np.zeros((ds, n))
        C[:, :ds] = np.eye(ds)
        return C, np.asarray(model.z_offset[:ds], float).copy()
    z_h = model.encode(hover_state(model, u_hover)[None])[0]
    eps = 1e-5
    dz = np.eye(n) * eps
    s_sc = lambda z: (model.decode(z) - model.s_center) / model.s_half
    C = ((s_sc(z_h + dz) - s_sc(z_h - dz)) / (2 * eps)).T
    return C, s_sc(z_h[None])[0] - C @ z_h


def resolve_model_constants(model: NumpyKoopman, cfg: LatentMPCConfig) -> ModelConstants:
    """Bounds, hover input, read-out and stage weight of ``cfg`` on ``model``.

    Raises:
        ConfigError: state names unknown to the model, a wrong latent weight
            length, or empty/infeasible input bounds.
    """
    names = tuple(model.state_names)
    checks = [("state_abs_max", cfg.state_abs_max), ("state_min", cfg.state_min)]
    if cfg.q_latent is None:
        checks.append(("q_state", cfg.q_state))
    for key, mapping in checks:
        bad = sorted(set(mapping) - set(names))
        if bad:
            raise ConfigError(f"{key} names {bad} are not model states; expected some of {list(names)}")
    u_lo = (
        model.u_center - model.u_half
        if cfg.u_min_rad_s is None
        else np.broadcast_to(np.asarray(cfg.u_min_rad_s, float), (4,))
    )
    u_hi = (
        model.u_center + model.u_half
        if cfg.u_max_rad_s is None
        else np.broadcast_to(np.asarray(cfg.u_max_rad_s, float), (4,))
    )
    if np.any(u_lo >= u_hi):
        raise ConfigError(f"input bounds [{u_lo}, {u_hi}] rad/s are empty; expected min < max")
    if cfg.u_hover_rad_s is not None:
        u_hover = np.full(4, float(cfg.u_hover_rad_s))
    elif model.vehicle is not None:  # the model's own hover, its latent origin
        u_hover = np.array(model.vehicle.hover_input_rad_s, dtype=float)
    else:
        u_hover = np.full(4, estimate_hover(model, float(np.max(u_lo)), float(np.min(u_hi))))
    if np.any(u_hover < u_lo) or np.any(u_hover > u_hi):
        raise ConfigError(f"hover speeds {np.round(u_hover, 1)} rad/s lie outside the input bounds [{u_lo}, {u_hi}]")
    C, c0 = _readout(model, u_hover)
    n = model.latent_dim
    if cfg.q_latent is not None:
        q = np.asarray(cfg.q_latent, float)
        if q.shape == (1,):
            q = np.full(n, q[0])
        if q.shape != (n,):
            raise ConfigError(f"q_latent has {q.shape[0]} weights; expected 1 or the latent dimension {n}")
        W, Wsc = np.diag(q), np.zeros((model.state_dim, model.state_dim))
    else:
        qs = np.array([float(cfg.q_state.get(nm, 0.0)) for nm in names])
        Wsc = np.diag(qs * np.asarray(model.s_half, float) ** 2)
        W = C.T @ Wsc @ C
    return ModelConstants(
        C=C,
        c0=c0,
        u_hover=u_hover,
        lb_sc=np.asarray(model.scale_u(u_lo), float),
        ub_sc=np.asarray(model.scale_u(u_hi), float),
        W=0.5 * (W + W.T),
        Wsc=Wsc,
        stage_via_state=bool(cfg.q_latent is None and model.state_inclusive),
    )
