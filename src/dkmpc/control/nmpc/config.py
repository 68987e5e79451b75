"""NMPC's settings (:class:`NMPCConfig`; the controller: :mod:`dkmpc.control.nmpc`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dkmpc.control.dkmpc.latent_config import DEFAULT_Q_STATE
from dkmpc.control.nmpc.model import MODELS
from dkmpc.errors import ConfigError
from dkmpc.state import STATE_NAMES

#: The :attr:`NMPCConfig.reference_tilt` choices.
REFERENCE_TILTS = ("aero", "given")


@dataclass(frozen=True)
class NMPCConfig:
    """NMPC settings.

    Attributes:
        horizon: H [steps]. dt_s: control (and RK4) step [s].
        model: the prediction model (:mod:`dkmpc.control.nmpc.model`): ``"full"`` (default): the
            12-state and the 4 rotor speeds [rad/s], which follow the commands with the first-order
            lag ``motor_tau_s`` [s], and RotorPy's aerodynamic wrench with the vehicle's coefficients
            (rotor drag ``rotor_drag_kd`` and ``induced_drag_kz`` [N/((rad/s)(m/s))], translational lift
            ``translational_lift_kh`` [N/(m/s)^2], flapping ``flap_kflap`` [N m/((rad/s)(m/s))], parasitic
            drag ``drag_cd*`` [N/(m/s)^2]; a vehicle whose coefficients are zero has none), the airspeed
            taken as the vehicle's velocity (no wind); ``"motors"``: the motor lag without the
            aerodynamics (for a plant with ``aero`` off); ``"rigid"``: the nominal model of
            :mod:`dkmpc.plant.nominal` (a command is the rotor speed at once; no aerodynamics).
        measured_rotors: ``state_dim`` 16: :meth:`NMPC.compute` takes the rotor speeds [rad/s] as
            ``x[12:16]`` from its estimator (:class:`~dkmpc.control.estimators.MeasuredRotors` or
            :class:`~dkmpc.control.estimators.RotorObserver`); ``False`` (default): 12, and a model with
            rotor states starts from NMPC's own motor model run on the commands it gave (a 16-entry
            ``x`` is used either way).
        reference_tilt: ``"aero"`` (default): with the ``"full"`` model of a vehicle with aerodynamic
            coefficients, every reference row's roll and pitch [rad] gain the tilt that holds the row's
            acceleration (from the window's velocities) against the model's aerodynamic force at the
            row's velocity and the disturbance set (:func:`~dkmpc.control.nmpc.reference.aero_tilt`):
            the paths the experiments fly are the drag-free flat states, which a model with drag
            follows only with a steady lag; ``"given"``: the rows as given.
        q_state: diagonal state weight by name, physical units (as DK-MPC's).
        terminal: ``"dare"``: ``Q_H`` is the Riccati solution of the LQR of
            the prediction model linearised at hover (the same kind of terminal
            cost DK-MPC uses; zero weight on the rotor speeds' own error);
            ``"q"``: ``Q_H = terminal_factor * Q`` (the rotor speeds unweighted).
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
        tilt_max_rad: a soft limit on the predicted roll and pitch [rad] from the first predicted step on
            (each bounded, as DK-MPC's soft limits are: the penalty ``tilt_quadratic v^2 + tilt_linear v``
            of the excess ``v = max(0, |angle| - tilt_max_rad)`` in the cost, no extra variables, so the
            RTI's QP keeps its structure); ``None`` (default): none.
        tilt_quadratic, tilt_linear: that penalty's weights [1/rad^2, 1/rad]. The defaults (quadratic
            only) held the limit to 0.4 deg on a raw 4 m step and to 0.1 deg on a circle that asks 3 deg
            more than it allows (a 1.29 thrust-to-weight vehicle at 3 m/s on 3 m); a linear term (the
            kink at the limit) made the one-iteration RTI diverge on that circle.
    """

    horizon: int = 10
    dt_s: float = 0.01
    model: str = "full"
    measured_rotors: bool = False
    reference_tilt: str = "aero"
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
    tilt_max_rad: float | None = None
    tilt_quadratic: float = 1e5
    tilt_linear: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.horizon, (int, np.integer)) or self.horizon < 1:
            raise ConfigError(f"NMPCConfig.horizon = {self.horizon!r}; expected an integer >= 1")
        if self.terminal not in ("dare", "q"):
            raise ConfigError(f"NMPCConfig.terminal = {self.terminal!r}; expected 'dare' or 'q'")
        if self.model not in MODELS:
            raise ConfigError(f"NMPCConfig.model = {self.model!r}; expected one of {list(MODELS)}")
        if self.reference_tilt not in REFERENCE_TILTS:
            raise ConfigError(
                f"NMPCConfig.reference_tilt = {self.reference_tilt!r}; expected one of {list(REFERENCE_TILTS)}"
            )
        if not isinstance(self.measured_rotors, bool):
            raise ConfigError(f"NMPCConfig.measured_rotors = {self.measured_rotors!r}; expected True or False")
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
        for name in ("terminal_factor", "obstacle_margin_m", "slack_linear", "tilt_quadratic", "tilt_linear"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"NMPCConfig.{name} = {getattr(self, name)!r}; expected >= 0")
        if self.tilt_max_rad is not None and (
            isinstance(self.tilt_max_rad, bool)
            or not isinstance(self.tilt_max_rad, (int, float))
            or not 0.0 < self.tilt_max_rad < math.pi / 2
        ):
            raise ConfigError(f"tilt_max_rad = {self.tilt_max_rad!r}; expected a tilt in (0, pi/2) rad")
        if self.max_obstacles and self.solver != "ipopt":
            raise ConfigError("NMPC obstacles (max_obstacles > 0) need solver='ipopt'")
        if self.max_obstacles < 0 or self.ipopt_max_iter < 1:
            raise ConfigError("NMPCConfig.max_obstacles must be >= 0 and ipopt_max_iter >= 1")
