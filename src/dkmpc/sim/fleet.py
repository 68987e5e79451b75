"""Fleets: ``B`` vehicles flown by one closed loop (:func:`dkmpc.sim.closed_loop.run_fleet`).

A :class:`FleetPlant` steps ``B`` vehicles at once and a :class:`FleetController`
controls them; :class:`PlantList` and :class:`PilotFleet` make a fleet of
independent plants and of per-vehicle controllers with their estimators (what
a single-vehicle run is: a fleet of one); a vectorised plant or controller
implements the protocols directly.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from dkmpc.control.base import Controller, Estimator, Measurement, ObstacleWindow, StateOnly, Status
from dkmpc.errors import ConfigError
from dkmpc.plant.base import Plant
from dkmpc.plant.vehicle import Vehicle
from dkmpc.state import NU


class FleetPlant(Protocol):
    """``B`` vehicles of one :class:`~dkmpc.plant.vehicle.Vehicle` stepped together.

    Attributes:
        n: the number of vehicles B. dt_s: step [s]. vehicle: the vehicle flown.
    """

    @property
    def n(self) -> int: ...

    @property
    def dt_s(self) -> float: ...

    @property
    def vehicle(self) -> Vehicle: ...

    def reset(self, x0: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Start every vehicle from ``x0`` (B, 12), rotors at hover; returns x (B, 12)."""
        ...

    def step(self, u: np.ndarray) -> np.ndarray:
        """Hold commands ``u`` (B, 4) [rad/s] for one step; returns x (B, 12)."""
        ...

    @property
    def rotor_speeds(self) -> np.ndarray:
        """``(B, 4)`` actual rotor speeds [rad/s]."""
        ...


@dataclass
class FleetStep:
    """What a fleet controller returns each step: ``u (B, 4)``, ``B`` statuses, ``(B,)`` step times [s]
    (wall clock of each vehicle's estimator and controller call), per vehicle the predicted states or
    ``None``, and optionally ``(B,)`` the same calls' CPU time of the thread [s] (without the time other
    processes on the machine took; a virtual machine's own pauses may still show in it)."""

    u: np.ndarray
    status: list[Status]
    solve_time_s: np.ndarray
    predicted_x: list[np.ndarray | None]
    cpu_time_s: np.ndarray | None = None


class FleetController(Protocol):
    """Controls ``B`` vehicles: per vehicle an estimator and a controller, or one vectorised law.

    Attributes:
        n: B. dt_s: control period [s]. horizon: H, or ``None``.
    """

    @property
    def n(self) -> int: ...

    @property
    def dt_s(self) -> float: ...

    @property
    def horizon(self) -> int | None: ...

    def reset(self) -> None:
        """Forget every internal state."""
        ...

    def compute(
        self, measurements: Sequence[Measurement], refs: np.ndarray, obstacles: ObstacleWindow | None
    ) -> FleetStep:
        """One step from the ``B`` measurements and the reference windows ``refs (B, H+1, 12)``."""
        ...

    def commit(self, u: np.ndarray) -> None:
        """The commands ``u (B, 4)`` applied this step (after the loop's bug guard)."""
        ...


class PlantList:
    """Independent plants flown as a fleet, one after the other each step.

    Args:
        plants: one :class:`~dkmpc.plant.base.Plant` per vehicle (same vehicle and step).
    """

    def __init__(self, plants: Sequence[Plant]) -> None:
        if not plants:
            raise ConfigError("a fleet needs at least one plant")
        self.plants = list(plants)
        self.n = len(self.plants)
        self.dt_s = float(self.plants[0].dt_s)
        self.vehicle = self.plants[0].vehicle
        if any(p.dt_s != self.dt_s or p.vehicle != self.vehicle for p in self.plants):
            raise ConfigError("the plants of a fleet must share their vehicle and step")

    def reset(self, x0: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        return np.stack([p.reset(x, rng) for p, x in zip(self.plants, x0)])

    def step(self, u: np.ndarray) -> np.ndarray:
        return np.stack([p.step(ui) for p, ui in zip(self.plants, u)])

    @property
    def rotor_speeds(self) -> np.ndarray:
        return np.stack([p.rotor_speeds for p in self.plants])


class PilotFleet:
    """Per-vehicle controllers, each fed by its estimator (:class:`FleetController`).

    Args:
        controllers: one per vehicle (same step and horizon).
        estimators: one per vehicle (default :class:`~dkmpc.control.base.StateOnly`).
    """

    def __init__(self, controllers: Sequence[Controller], estimators: Sequence[Estimator] | None = None) -> None:
        self.controllers = list(controllers)
        self.estimators = list(estimators) if estimators is not None else [StateOnly() for _ in self.controllers]
        self.n = len(self.controllers)
        if not self.n or len(self.estimators) != self.n:
            raise ConfigError(f"{self.n} controllers and {len(self.estimators)} estimators; expected one each, >= 1")
        for c, e in zip(self.controllers, self.estimators):
            if e.state_dim != c.state_dim:
                raise ConfigError(f"an estimator gives {e.state_dim} states; its controller takes {c.state_dim}")
        self.dt_s = float(self.controllers[0].dt_s)
        self.horizon = self.controllers[0].horizon

    def reset(self) -> None:
        for c, e in zip(self.controllers, self.estimators):
            c.reset()
            e.reset()

    def compute(
        self, measurements: Sequence[Measurement], refs: np.ndarray, obstacles: ObstacleWindow | None
    ) -> FleetStep:
        u = np.empty((self.n, NU))
        times, cpu = np.empty(self.n), np.empty(self.n)
        status, preds = [], []
        for i, (c, e) in enumerate(zip(self.controllers, self.estimators)):
            c0 = time.thread_time()
            t0 = time.perf_counter()
            res = c.compute(e.estimate(measurements[i]), refs[i], obstacles)
            times[i] = time.perf_counter() - t0
            cpu[i] = time.thread_time() - c0
            u[i] = np.asarray(res.u, dtype=float).reshape(-1) if np.size(res.u) == NU else np.nan
            status.append(Status(res.status))
            preds.append(res.predicted_x)
        return FleetStep(u, status, times, preds, cpu)

    def commit(self, u: np.ndarray) -> None:
        for e, ui in zip(self.estimators, u):
            e.update(ui)
