"""Rotor states from the commands: what a model with ``rotor_source = "commands"`` calls its rotor states.

DK-MPC estimates a rotor-state model's rotor speeds with a first-order motor model run on its own
commands (:class:`dkmpc.control.estimators.RotorObserver`). A model trained on the same estimate
(rather than on a rotor-speed sensor) sees in training what the controller gives it in flight, has
rotor states wherever the log has commands (the Crazyflie logs whose motor-1 rpm sensor dropped out
included), and its rotor rows are exactly the motor lag. The estimate is started at the first
command of each flight (the flights begin airborne, near hover).
"""

from __future__ import annotations

import math

import numpy as np

from dkmpc.data.flight import Flight, FlightSet
from dkmpc.errors import ConfigError


def lagged_commands(u: np.ndarray, dt_s: float, motor_tau_s: float) -> np.ndarray:
    """``(T, 4)`` commands [rad/s] through ``w[k+1] = w[k] + alpha (u[k] - w[k])``, ``w[0] = u[0]``,
    ``alpha = 1 - exp(-dt / tau)`` (the observer's recursion)."""
    if not (dt_s > 0 and motor_tau_s > 0 and math.isfinite(motor_tau_s)):
        raise ConfigError(f"lagged commands need dt_s > 0 and a finite motor_tau_s > 0; found {dt_s}, {motor_tau_s}")
    u = np.asarray(u, dtype=float)
    alpha = 1.0 - math.exp(-dt_s / motor_tau_s)
    w = np.empty_like(u)
    w[0] = u[0]
    for k in range(len(u) - 1):
        w[k + 1] = w[k] + alpha * (u[k] - w[k])
    return w


def model_rotor_flights(fs: FlightSet, rotor_states: bool, rotor_source: str, motor_tau_s: float) -> FlightSet:
    """``fs`` with the rotor states a model of ``rotor_states`` and ``rotor_source`` knows: the commands through
    the motor lag (:func:`with_command_rotor_states`) where it learned those, else ``fs`` as it is."""
    if rotor_states and rotor_source == "commands":
        return with_command_rotor_states(fs, motor_tau_s)
    return fs


def with_command_rotor_states(fs: FlightSet, motor_tau_s: float) -> FlightSet:
    """The flights with their rotor speeds replaced by :func:`lagged_commands` (meta says so)."""
    flights = []
    for f in fs:
        meta = {**f.meta, "rotor_speeds": f"commands through a {motor_tau_s} s motor lag"}
        flights.append(Flight(f.t_s, f.x, f.u, lagged_commands(f.u, f.dt_s, motor_tau_s), meta))
    return FlightSet(flights, dict(fs.meta))
