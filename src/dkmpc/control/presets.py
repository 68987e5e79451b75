"""Named DK-MPC settings, derived from the vehicle and the model, and DK-MPC assembled as flown.

A preset is a named set of :class:`~dkmpc.control.dkmpc.latent_config.LatentMPCConfig`
fields (everything but the horizon) for a model and its vehicle. The experiments
fly them, ``dkmpc control info`` reports them and the benchmarks time them, so
all three see the same controller (the measurements that chose them are in
docs/CONTROL.md).

The flight envelope comes from the vehicle and from what the model was trained on,
not from constants (:func:`envelope`): at the soft tilt limit, holding altitude takes
:data:`TILT_THRUST_SHARE` of the thrust the vehicle has beyond its weight, the rest stays for
climbing and attitude, ``1 / cos(tilt) = 1 + TILT_THRUST_SHARE (thrust_to_weight - 1)``
(:func:`tilt_limit_rad`: 47 deg for the Pelican, 31 deg for one that lifts only 1.29 x its
weight, where a fixed 20 % margin left 21 deg); the soft speed limits are the
largest speeds in the model's training data times :data:`SPEED_MARGIN` (a linear
latent model is only right near the states it was trained on; the vehicle itself
is not speed-limited in any useful sense). The reference governor widens its
funnel at the speed limit, so it acts only where a reference asks for more than
that (a raw step), never on a path the vehicle can fly.

* ``default``: the vehicle's rotor-speed bounds (not the training data's
  range), the tracking weights :data:`Q_STATE`, the input weight
  :data:`R_INPUT`, the envelope's soft tilt and speed limits,
  the DARE terminal cost, the reference governor; as flown
  (:func:`preset_pilot`) also the flat path's rotor feed-forward in the
  reference rows of a rotor-state model
  (:class:`~dkmpc.control.dkmpc.feedforward.ReferenceFeedForward`, tilt capped at the
  envelope's) and integral action on the position error
  (:class:`~dkmpc.control.offset_free.IntegralAction`, :data:`INTEGRAL`) for
  offset-free tracking;
* ``obstacles``: ``default`` with :data:`OBSTACLE_ENVELOPE_SHARE` of the
  envelope, plus a soft yaw-rate limit and a soft altitude floor
  (:data:`OBSTACLE_YAW_RATE`, :data:`OBSTACLE_FLOOR`), for flights with
  keep-out spheres;
* ``plain``: :class:`LatentMPCConfig`'s own defaults (the model's training
  range as the input bounds, no state limits, no integral action);
* ``paper``: the paper's own cost (its Eq. 12): an identity weight on the latent
  error to the encoded reference, ``u'Ru`` on the scaled inputs, the stage weight
  at the horizon's end, the vehicle's rotor-speed bounds, nothing else (no
  envelope, no governor, no integral action): what the ``paper`` model preset
  is judged with beside ``default``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from dkmpc.control.base import Controller, Pilot
from dkmpc.control.disturbance import AccelerationObserver, DisturbanceRejection, ObserverGains
from dkmpc.control.dkmpc.feedforward import ReferenceFeedForward
from dkmpc.control.dkmpc.latent_config import DEFAULT_Q_STATE, LatentMPCConfig
from dkmpc.control.dkmpc.latent_mpc import LatentMPC
from dkmpc.control.estimators import estimator_for
from dkmpc.control.offset_free import IntegralAction, IntegralGains
from dkmpc.errors import ConfigError
from dkmpc.koopman.numpy_model import NumpyKoopman
from dkmpc.koopman.ranges import model_training_range
from dkmpc.plant.profiles import PELICAN
from dkmpc.plant.vehicle import Vehicle
from dkmpc.state import NU, NX

#: Share of the thrust beyond the weight that the tilt may take (module docstring, :func:`tilt_limit_rad`).
TILT_THRUST_SHARE = 0.6
#: The speed limits are the model's training speeds times this.
SPEED_MARGIN = 1.25
#: Soft yaw-rate limit with obstacles [rad/s] (pressed by the keep-out rows, the QP otherwise spent
#: the model's small spurious yaw-to-position coupling; docs/CONTROL.md).
OBSTACLE_YAW_RATE = 0.5
#: With obstacles the soft tilt and speed limits (and the governor) are this share of the envelope
#: (docs/CONTROL.md: the full envelope let the keep-out rows tip the vehicle over at long horizons).
OBSTACLE_ENVELOPE_SHARE = 0.4
#: Soft altitude floor with obstacles [m] (with obstacles a short horizon dodged downwards into the ground).
OBSTACLE_FLOOR = {"pz": 0.5}
#: Input weight of the ``default`` and ``obstacles`` presets (docs/CONTROL.md; a lighter one at short horizons
#: tracked fast turns closer but crashed raw steps with two steps of delay at H = 5).
R_INPUT = 3.0
#: Tracking weights of the ``default`` and ``obstacles`` presets: :data:`DEFAULT_Q_STATE` without the
#: roll and pitch references and with a fifth of its roll- and pitch-rate weight (a flat reference's
#: attitude and rates leave out the aerodynamics the model has learned; weighing them pulled fast
#: turns inwards; docs/CONTROL.md, 5).
Q_STATE: dict[str, float] = {**DEFAULT_Q_STATE, "roll": 0.0, "pitch": 0.0, "p": 0.01, "q": 0.01}
#: Integral action of the ``default`` and ``obstacles`` presets (docs/CONTROL.md, 4.3: the gain
#: against wind and mismatch, the turn-rate fade for fast turns, half the shift turning with the path).
INTEGRAL = IntegralGains(
    k_i_per_s=3.0, error_band_m=0.25, speed_band_m_s=0.2, max_shift_m=0.5, turn_rate_rad_s=2.0, path_share=0.5
)
#: The same integral action around NMPC in the experiments (a gain of 3 / s, DK-MPC's, left NMPC a larger
#: periodic offset on a figure-eight in wind than 1 / s did; docs/CONTROL.md), half of it turning with the path
#: as DK-MPC's.
NMPC_INTEGRAL = IntegralGains(k_i_per_s=1.0, error_band_m=0.25, speed_band_m_s=0.2, max_shift_m=0.5, path_share=0.5)
#: The disturbance observer of the ``default`` and ``obstacles`` presets as flown (docs/CONTROL.md,
#: "Disturbance observer").
OBSERVER = ObserverGains(time_constant_s=0.2, max_accel_m_s2=5.0)
#: Bounded step time (docs/CONTROL.md): soft limits and keep-out at 8 spread steps, DAQP capped at 40
#: iterations (a capped step flies the shifted plan), the QP for up to 3 spheres set up beforehand.
STEP_TIME = {"limit_steps": 8, "qp_iter_limit": 40}
OBSTACLE_SLOTS = 3
#: The presets by name.
PRESETS = ("default", "obstacles", "plain", "paper")
#: The ``paper`` preset's fields (module docstring).
PAPER_COST = {"q_latent": (1.0,), "input_penalty": "absolute", "terminal": "q", "governor_distance_m": None}


@dataclass(frozen=True)
class Envelope:
    """The soft flight envelope of a vehicle flown by a model.

    Attributes:
        tilt_rad: soft limit on roll and pitch.
        speed_xy_m_s: soft limit on each horizontal velocity component.
        speed_z_m_s: soft limit on the vertical speed.
    """

    tilt_rad: float
    speed_xy_m_s: float
    speed_z_m_s: float


def tilt_limit_rad(vehicle: Vehicle) -> float:
    """The soft tilt limit of ``vehicle`` [rad]: holding altitude there takes :data:`TILT_THRUST_SHARE` of
    the collective thrust it has beyond its weight at full rotor speed (0 for a vehicle that cannot hover)."""
    excess = vehicle.thrust_to_weight - 1.0
    return math.acos(1.0 / (1.0 + TILT_THRUST_SHARE * excess)) if excess > 0 else 0.0


def envelope(model: NumpyKoopman, vehicle: Vehicle) -> Envelope:
    """The soft envelope of ``model`` flying ``vehicle`` (module docstring).

    The training speeds are read from the model's state scaler (centre +- half range of vx, vy,
    vz: the extremes of its training data; a heading-frame model's horizontal range covers both axes).

    Raises:
        ConfigError: the model has no velocity states, or the vehicle cannot lift its weight.
    """
    if vehicle.thrust_to_weight <= 1.0:
        raise ConfigError(
            f"vehicle {vehicle.name!r} has a thrust-to-weight ratio of {vehicle.thrust_to_weight:.2f}: it cannot "
            "hover, and the presets derive the tilt limit from the thrust beyond the weight"
        )
    names = list(model.state_names)
    if not {"vx", "vy", "vz"} <= set(names):
        raise ConfigError(f"the envelope needs a model with velocity states; this one has {names}")
    c, h = np.asarray(model.s_center, float), np.asarray(model.s_half, float)

    def reach(name: str) -> float:
        i = names.index(name)
        return float(max(abs(c[i] - h[i]), abs(c[i] + h[i])))

    return Envelope(
        tilt_rad=tilt_limit_rad(vehicle),
        speed_xy_m_s=SPEED_MARGIN * max(reach("vx"), reach("vy")),
        speed_z_m_s=SPEED_MARGIN * reach("vz"),
    )


def dkmpc_settings(
    model: NumpyKoopman,
    preset: str = "default",
    vehicle: Vehicle = PELICAN,
    overrides: Mapping[str, Any] | None = None,
    tilt_rad: float | None = None,
) -> dict[str, Any]:
    """The :class:`LatentMPCConfig` fields of ``preset`` on ``model`` flying ``vehicle`` (all but the horizon).

    Args:
        tilt_rad: the envelope's tilt instead of the vehicle's own (:func:`tilt_limit_rad`), e.g. the
            tighter one of a comparison (``obstacles`` flies its share of it).

    Raises:
        ConfigError: an unknown preset, or a tilt that is not in (0, pi/2).
    """
    if preset not in PRESETS:
        raise ConfigError(f"unknown DK-MPC preset {preset!r}; expected one of {list(PRESETS)}")
    if preset == "plain":
        return dict(overrides or {})
    if preset == "paper":
        bounds = {
            "u_min_rad_s": float(vehicle.rotor_speed_min_rad_s),
            "u_max_rad_s": float(vehicle.rotor_speed_max_rad_s),
        }
        return {**PAPER_COST, **bounds, **dict(overrides or {})}
    env = envelope(model, vehicle)
    if tilt_rad is not None:
        if not 0.0 < tilt_rad < math.pi / 2:
            raise ConfigError(f"tilt_rad = {tilt_rad!r}; expected a tilt in (0, pi/2) rad")
        env = Envelope(float(tilt_rad), env.speed_xy_m_s, env.speed_z_m_s)
    if preset == "obstacles":  # dodging is not racing: a share of the envelope
        f = OBSTACLE_ENVELOPE_SHARE
        env = Envelope(f * env.tilt_rad, f * env.speed_xy_m_s, f * env.speed_z_m_s)
    limits = {
        "roll": env.tilt_rad,
        "pitch": env.tilt_rad,
        "vx": env.speed_xy_m_s,
        "vy": env.speed_xy_m_s,
        "vz": env.speed_z_m_s,
    }
    if preset == "obstacles":
        limits["r"] = OBSTACLE_YAW_RATE
    return {
        "u_min_rad_s": float(vehicle.rotor_speed_min_rad_s),
        "u_max_rad_s": float(vehicle.rotor_speed_max_rad_s),
        "q_state": {k: v for k, v in Q_STATE.items() if k in model.state_names},
        "r_input": R_INPUT,
        "state_abs_max": {k: v for k, v in limits.items() if k in model.state_names},
        "state_min": dict(OBSTACLE_FLOOR) if preset == "obstacles" else {},
        "governor_speed_m_s": env.speed_xy_m_s,
        **STEP_TIME,
        "max_obstacles": OBSTACLE_SLOTS if preset == "obstacles" else 0,
        **dict(overrides or {}),
    }


def dkmpc_config(
    model: NumpyKoopman,
    horizon: int,
    preset: str = "default",
    vehicle: Vehicle = PELICAN,
    overrides: Mapping[str, Any] | None = None,
    tilt_rad: float | None = None,
) -> LatentMPCConfig:
    """``preset`` on ``model`` at ``horizon`` as a checked :class:`LatentMPCConfig` (:func:`dkmpc_settings`)."""
    settings = dkmpc_settings(model, preset, vehicle, overrides, tilt_rad)
    return LatentMPCConfig.from_dict({**settings, "horizon": int(horizon)})


def dkmpc_pilot(
    model: NumpyKoopman,
    config: LatentMPCConfig,
    motor_tau_s: float,
    integral: IntegralGains | None = None,
    feedforward_tilt_rad: float | None = None,
    g_m_s2: float = PELICAN.g_m_s2,
    observer: ObserverGains | None = None,
) -> Pilot:
    """DK-MPC on ``model`` with the estimator its model state needs (a rotor observer for a rotor-state
    model); with ``feedforward_tilt_rad`` (the largest reference tilt) a rotor-state model gets the flat
    path's rotor feed-forward (:class:`~dkmpc.control.dkmpc.feedforward.ReferenceFeedForward`); with
    ``observer`` its prediction carries an observed disturbance
    (:class:`~dkmpc.control.disturbance.DisturbanceRejection`), and the whole is wrapped in integral
    action when ``integral`` is given. The pilot's ``tilt_limit_rad`` is the config's soft roll limit
    (``None`` without one)."""
    mpc = LatentMPC(model, config)
    est = estimator_for(model.state_dim, mpc.dt_s, motor_tau_s, mpc.u_hover)
    ctrl: Controller = mpc
    if feedforward_tilt_rad is not None and mpc.state_dim == NX + NU:
        ctrl = ReferenceFeedForward(mpc, feedforward_tilt_rad, g_m_s2)
    if observer is not None:
        ctrl = DisturbanceRejection(ctrl, mpc, AccelerationObserver(observer, mpc.dt_s))
    trained = model_training_range(model.meta, model.s_center, model.s_half, model.heading_frame)
    tilt = config.state_abs_max.get("roll")
    tilt_limit = float(tilt) if tilt is not None else None
    if integral is not None:
        ctrl = IntegralAction(ctrl, integral, mpc.u_min, mpc.u_max)
    return Pilot(ctrl, est, trained, tilt_limit)


def pilot_motor_tau_s(model: NumpyKoopman, vehicle: Vehicle) -> float:
    """The motor time constant a pilot's rotor observer runs with [s]: the model's vehicle facts, else ``vehicle``'s."""
    return float(model.vehicle.motor_tau_s if model.vehicle is not None else vehicle.motor_tau_s)


def preset_pilot(
    model: NumpyKoopman,
    horizon: int,
    preset: str = "default",
    vehicle: Vehicle = PELICAN,
    overrides: Mapping[str, Any] | None = None,
    motor_tau_s: float | None = None,
    *,
    integral: bool = True,
    observer: bool = True,
    tilt_rad: float | None = None,
) -> Pilot:
    """DK-MPC as the experiments fly it: ``preset``'s config at ``horizon``, the estimator, the rotor
    feed-forward, the disturbance observer and the integral action (none of them for ``plain`` and
    ``paper``; no integral action with ``integral=False``, no observer with ``observer=False``).
    ``motor_tau_s`` defaults to the model's vehicle facts, else the vehicle's; ``tilt_rad``: the
    envelope's tilt instead of the vehicle's own (:func:`dkmpc_settings`)."""
    if motor_tau_s is None:
        motor_tau_s = pilot_motor_tau_s(model, vehicle)
    cfg = dkmpc_config(model, horizon, preset, vehicle, overrides, tilt_rad)
    if preset in ("plain", "paper"):
        return dkmpc_pilot(model, cfg, motor_tau_s)
    tilt = float(cfg.state_abs_max.get("roll", tilt_limit_rad(vehicle)))
    return dkmpc_pilot(
        model,
        cfg,
        motor_tau_s,
        INTEGRAL if integral else None,
        tilt,
        vehicle.g_m_s2,
        OBSERVER if observer else None,
    )


@dataclass(frozen=True)
class PilotLayers:
    """A DK-MPC pilot's controller taken apart: DK-MPC and the wrappers around it (``None`` where absent).

    Attributes:
        mpc: the DK-MPC inside. integral: the integral action (outermost). observer: the disturbance
        rejection. feedforward: the rotor feed-forward (innermost wrapper).
    """

    mpc: LatentMPC
    integral: IntegralAction | None
    observer: DisturbanceRejection | None
    feedforward: ReferenceFeedForward | None


def pilot_layers(controller: Controller) -> PilotLayers:
    """The layers of a controller :func:`dkmpc_pilot` assembled (the wrappers' ``inner`` down to DK-MPC).

    Raises:
        ConfigError: no DK-MPC inside, a wrapper :func:`dkmpc_pilot` does not use, or its wrappers twice or in
            another order (what the C export would not compute the same).
    """
    layers, c = [], controller
    while not isinstance(c, LatentMPC):
        if not isinstance(c, (IntegralAction, DisturbanceRejection, ReferenceFeedForward)):
            raise ConfigError(f"{type(c).__name__} is not a layer of a DK-MPC pilot")
        layers.append(c)
        c = c.inner

    order = (IntegralAction, DisturbanceRejection, ReferenceFeedForward)  # dkmpc_pilot's, from the outside in
    ranks = [next(i for i, kind in enumerate(order) if isinstance(w, kind)) for w in layers]
    if ranks != sorted(set(ranks)):
        names = " around ".join(type(w).__name__ for w in layers)
        raise ConfigError(
            f"the wrappers {names} are not dkmpc_pilot's: once each, IntegralAction around DisturbanceRejection "
            "around ReferenceFeedForward"
        )
    ia = next((w for w in layers if isinstance(w, IntegralAction)), None)
    dr = next((w for w in layers if isinstance(w, DisturbanceRejection)), None)
    ff = next((w for w in layers if isinstance(w, ReferenceFeedForward)), None)
    return PilotLayers(c, ia, dr, ff)
