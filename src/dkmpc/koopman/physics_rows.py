"""Entries of the latent ``A`` fixed by the vehicle's physics (``ModelConfig.physics_rows``).

Logs flown under a feedback controller do not identify how the inputs move the vehicle: the
controller makes rotor-speed differences follow the attitude and rate errors, so a least-squares
(or gradient) fit of the angular accelerations on the rotor states learns the controller's reaction
as much as the rotors' moments (on the Crazyflie logs the learned roll moment of a rotor-speed
difference had the wrong sign; docs/MODEL.md). A model that a controller inverts needs that causal
path right, so two sets of entries are taken from physics, linearised at the model's hover, and
the rest of each row is learned:

* **Moments**: the body-rate rows' rotor-state columns, ``d omega = dt I^-1 dM/dw (w - w_h)`` with
  ``dM/dw_j = 2 w_h,j G[1:4, j]``, ``G`` the vehicle's allocation matrix
  (:meth:`~dkmpc.plant.vehicle.Vehicle.allocation_matrix`) with its thrust coefficient rescaled so
  the model's hover carries the weight (``k = m g / sum w_h,j^2``; the torque coefficient keeps its
  ratio to it): the vehicle's geometry, inertia and spin directions, the data's thrust level.
  The rate rows take nothing else but the rates themselves (damping, gyroscopic coupling: learned).
* **Thrust**: the velocity rows' columns of the thrust vector ``T R e3`` (the first three thrust
  observables), ``d v = dt g (T R e3 - e3)``: at hover ``T = 1`` carries the weight by definition.
  The velocity rows take nothing from the rotor states or the learned features (their other state
  and thrust-observable columns, drag and the like, are learned).

* **The thrust vector's own rows**: ``T R e3 [k+1] = T R e3 + dt (q T R e1 - p T R e2) + e3 dT``,
  the change of ``T`` through the rotor states' motor lag (first order at hover).

With ``ModelConfig.physics_translation`` the whole translational chain is the hover linearisation, and
nothing of it is learned (measured necessary on the Crazyflie logs, docs/REAL_FLIGHTS.md: the learned
entries there cancelled the collective's vertical effect, tilted the thrust from rate observables whose
learned rows take a tenth of the rotors' moment, or took the onboard controller's height loop for drag):

* **Velocity rows**: ``v[k+1] = v + dt g (T R e3 - e3)``, no drag or other coupling (the disturbance
  observer and the integral action take what is left).
* **The thrust vector's rows**: horizontal ``T R e3 [k+1] = T R e3 + dt (q e1 - p e2)`` from the body-rate
  states (``T R e1 = e1``, ``T R e2 = e2`` at hover in the heading frame), vertical
  ``T R e3_z [k+1] - 1 = dT/dw (w[k+1] - w_h)`` from the rotor states after the motor lag: a function of the
  rotor speeds, not a second integrator of them (two integrators of the same thrust leave a mode at 1 that
  no input moves, and the Riccati equation of the terminal cost has no solution then).

The inputs then reach the 12-state only through the rotor states (their rows of ``B`` are zero;
the rotor rows are the motor lag of ``motor_rows`` or learned).

In latent coordinates (state part ``(s - s_h) / s_half``, thrust observables unscaled) the entries
are those numbers times ``s_half`` of the column over ``s_half`` of the row.
"""

from __future__ import annotations

import math

import numpy as np

from dkmpc.koopman.config import N_THRUST_FEATURES, ModelConfig
from dkmpc.koopman.spec import VehicleFacts
from dkmpc.plant.vehicle import Vehicle


def moment_matrix(vehicle: VehicleFacts | Vehicle, hover_w: np.ndarray) -> np.ndarray:
    """``(3, 4)`` body angular acceleration per rotor-speed deviation at the hover ``hover_w`` [rad/s^2 per rad/s]
    (module docstring: the thrust coefficient rescaled so ``hover_w`` carries the weight)."""
    v = vehicle.vehicle if isinstance(vehicle, VehicleFacts) else vehicle
    w = np.asarray(hover_w, dtype=float)
    g = v.allocation_matrix()
    scale = v.mass_kg * v.g_m_s2 / (v.k_thrust * float(np.sum(w * w)))  # the data's thrust level
    dm = 2.0 * w[None, :] * g[1:4] * scale  # (3, 4) N m per rad/s
    inertia = np.array([v.ixx_kg_m2, v.iyy_kg_m2, v.izz_kg_m2])
    return dm / inertia[:, None]


def fitted_rows(cfg: ModelConfig) -> list[int]:
    """The rows ``cfg.kinematics_fitted`` fits by least squares once and then holds: the position's."""
    if not cfg.kinematics_fitted:
        return []
    return [0, 1, 2]


def integrator_entries(cfg: ModelConfig) -> tuple[np.ndarray, np.ndarray]:
    """``(fixed (n, n + 4) bool, values (n, n + 4))`` of ``cfg.kinematics_fitted``: the position rows'
    identity on the position (translation invariance) and 0 on the learned features (the rows read
    the state, the fixed observables and the inputs only, so their least-squares fit holds while the
    features train). Nothing is fixed without ``kinematics_fitted``."""
    n = cfg.latent_dim
    fixed = np.zeros((n, n + 4), dtype=bool)
    values = np.zeros((n, n + 4))
    rows = fitted_rows(cfg)
    fixed[rows, cfg.state_dim + cfg.n_fixed_features : n] = True
    if rows:  # p[k+1] = p[k] + (fitted): no position column but its own
        fixed[0:3, 0:3] = True
        values[0:3, 0:3] = np.eye(3)
    return fixed, values


def physics_entries(
    cfg: ModelConfig,
    vehicle: VehicleFacts,
    hover_state: np.ndarray,
    s_half: np.ndarray,
    u_half: np.ndarray,
    dt_s: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``(fixed (n, n + 4) bool, values (n, n + 4))``: which entries of ``[A B]`` physics fixes, and to what.

    Nothing is fixed unless ``cfg.physics_rows``.
    """
    n = cfg.latent_dim
    fixed = np.zeros((n, n + 4), dtype=bool)
    values = np.zeros((n, n + 4))
    if not cfg.physics_rows:
        return fixed, values
    h, hu = np.asarray(s_half, dtype=float), np.asarray(u_half, dtype=float)
    w_h = np.asarray(hover_state, float)[12:16]
    mm = moment_matrix(vehicle, w_h)
    ds = cfg.state_dim
    fixed[:12, n:] = True  # the inputs reach the 12-state through the rotor states only
    fixed[9:12, :n] = True  # the rate rows: the rates' own (learned) columns, the rotors' moments
    fixed[9:12, 9:12] = False
    values[9:12, 12:16] = dt_s * mm * h[None, 12:16] / h[9:12, None]
    fixed[6:9, 12:16] = True  # the velocity rows: no rotor-state or learned-feature columns (value 0)
    fixed[6:9, ds + N_THRUST_FEATURES : n] = True
    if cfg.physics_translation:  # the whole velocity rows: v + dt g (T R e3 - e3)
        fixed[6:9, :n] = True
        values[6:9, 6:9] = np.eye(3)
    for a in range(3):  # velocity rows, thrust-vector columns (the first thrust observables)
        fixed[6 + a, ds + a] = True
        values[6 + a, ds + a] = dt_s * vehicle.vehicle.g_m_s2 / h[6 + a]
    # the thrust vector's own rows: T R e3 + dt (q T R e1 - p T R e2) + e3 dT, dT through the motor lag
    alpha = 1.0 - math.exp(-dt_s / vehicle.motor_tau_s)
    dtdw = 2.0 * w_h / float(np.sum(w_h * w_h))  # dT / dw at hover [1 / (rad/s)]
    for a in range(3):
        fixed[ds + a] = True
        values[ds + a, ds + a] = 1.0
        values[ds + a, ds + 3 + a] = dt_s
        values[ds + a, ds + 6 + a] = -dt_s
    values[ds + 2, 12:16] = -alpha * dtdw * h[12:16]
    values[ds + 2, n:] = alpha * dtdw * hu
    if cfg.physics_translation:  # from the rate and rotor states instead (module docstring)
        values[ds : ds + 3, ds + 3 : ds + 9] = 0.0
        values[ds, 10] = dt_s * h[10]
        values[ds + 1, 9] = -dt_s * h[9]
        values[ds + 2, ds + 2] = 0.0
        values[ds + 2, 12:16] = (1.0 - alpha) * dtdw * h[12:16]
    return fixed, values
