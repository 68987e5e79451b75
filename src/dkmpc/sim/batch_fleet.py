"""B RotorPy vehicles stepped together as one fleet plant (:class:`BatchPlantFleet`).

:class:`BatchPlantFleet` puts :class:`~dkmpc.plant.batch_plant.BatchRotorPyPlant`
behind the :class:`~dkmpc.sim.fleet.FleetPlant` protocol, so
:func:`~dkmpc.sim.closed_loop.run_fleet` flies B vehicles with one vectorised
step instead of B :class:`~dkmpc.plant.rotorpy_plant.RotorPyPlant` steps
(:class:`~dkmpc.sim.fleet.PlantList`). Per vehicle it is that plant with
``integrator="rk4"`` and no rotor noise: each vehicle's wind function is evaluated at
the plant's time before every step, as ``RotorPyPlant`` does, and passed on as the
``(B, 3)`` wind.

A vehicle that crashes (the :class:`~dkmpc.sim.closed_loop.Arena` rule, the one the
loop applies) is frozen from then on (``BatchRotorPyPlant.step``'s ``active``): its
state is kept, its commands ignored, and a state gone non-finite cannot spread.

Round-off: the plant computes each vehicle's row on its own (:mod:`dkmpc.plant.batch_dynamics`),
so a vehicle's trajectory is the same to the last bit whatever the batch size and
its place in the batch, on any CPU (``tests/sim/test_batch_fleet.py`` checks it).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from dkmpc.errors import ConfigError
from dkmpc.plant.batch_plant import BatchRotorPyPlant
from dkmpc.plant.profiles import PELICAN
from dkmpc.plant.vehicle import Vehicle
from dkmpc.sim.closed_loop import Arena
from dkmpc.state import NU, NX

#: A wind profile: time [s] -> ``(3,)`` world wind [m/s]; ``None`` is calm air.
WindFn = Callable[[float], np.ndarray] | None


def outside_arena(arena: Arena, x: np.ndarray) -> np.ndarray:
    """``(B,)`` bools: which states ``x (B, 12)`` break ``arena``'s crash rule (``Arena.check`` for a batch)."""
    lo, hi = np.asarray(arena.lo_m), np.asarray(arena.hi_m)
    with np.errstate(invalid="ignore"):
        bad = ~np.all(np.isfinite(x), axis=1)
        bad |= np.any(x[:, :3] < lo, axis=1) | np.any(x[:, :3] > hi, axis=1)
        tilt = np.arccos(np.clip(np.cos(x[:, 3]) * np.cos(x[:, 4]), -1.0, 1.0))
        bad |= tilt > arena.max_tilt_rad
    return bad


class BatchPlantFleet:
    """``n`` RotorPy vehicles of one kind stepped together, each in its own wind (a fleet plant).

    Args:
        vehicle: the vehicle flown.
        n: number of vehicles B (>= 1).
        dt_s: step [s].
        aero: RotorPy's aerodynamic wrench on (wind acts only with it, as in RotorPy).
        winds: per vehicle a wind profile ``t_s -> (3,)`` [m/s] or ``None`` (calm); default all calm.
        arena: the crash rule that freezes a vehicle (default :class:`~dkmpc.sim.closed_loop.Arena`).
        rk4_substeps: RK4 sub-steps per ``dt_s``.

    Attributes:
        n: B. dt_s: step [s]. vehicle: the vehicle flown.
        active: ``(B,)`` bools, False for the vehicles frozen after a crash.
    """

    def __init__(
        self,
        vehicle: Vehicle = PELICAN,
        n: int = 1,
        dt_s: float = 0.01,
        *,
        aero: bool = True,
        winds: Sequence[WindFn] | None = None,
        arena: Arena | None = None,
        rk4_substeps: int = 2,
    ) -> None:
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ConfigError(f"n = {n!r}; expected an integer number of vehicles >= 1")
        self._winds: list[WindFn] = [None] * int(n) if winds is None else list(winds)
        if len(self._winds) != n or not all(w is None or callable(w) for w in self._winds):
            raise ConfigError(f"winds: expected {n} wind profiles (callables or None); found {len(self._winds)}")
        self.n = int(n)
        self._plant = BatchRotorPyPlant(vehicle, self.n, dt_s=dt_s, aero=aero, rk4_substeps=rk4_substeps)
        self.vehicle = vehicle
        self.dt_s = float(dt_s)
        self._arena = arena or Arena()
        self._windy = [i for i, w in enumerate(self._winds) if w is not None]
        self._active = np.ones(self.n, dtype=bool)

    @property
    def active(self) -> np.ndarray:
        """``(B,)`` bools: the vehicles still flying (not frozen after a crash)."""
        return self._active.copy()

    @property
    def t_s(self) -> float:
        """Simulated time since reset [s]."""
        return self._plant.t_s

    def reset(self, x0: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Start every vehicle from ``x0`` (B, 12), rotors at the hover speed; returns x (B, 12).

        ``rng`` is unused (the plant has no noise); it is part of the fleet protocol.
        """
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (self.n, NX):
            raise ConfigError(f"x0 has shape {x0.shape}; expected ({self.n}, {NX})")
        x = self._plant.reset(x0, self._wind(0.0))
        self._active = np.ones(self.n, dtype=bool)
        self._freeze(x)
        return x

    def step(self, u: np.ndarray) -> np.ndarray:
        """Hold ``u`` (B, 4) [rad/s] for one step (frozen vehicles ignore theirs); returns x (B, 12)."""
        u = np.asarray(u, dtype=float)
        if u.shape != (self.n, NU):
            raise ConfigError(f"u has shape {u.shape}; expected ({self.n}, {NU}) rad/s")
        x = self._plant.step(u, wind_m_s=self._wind(self._plant.t_s), active=self._active)
        self._freeze(x)
        return x

    @property
    def rotor_speeds(self) -> np.ndarray:
        """``(B, 4)`` actual rotor speeds [rad/s]."""
        return self._plant.rotor_speeds

    def _wind(self, t_s: float) -> np.ndarray | None:
        if not self._windy:
            return None
        w = np.zeros((self.n, 3))
        for i in self._windy:
            w[i] = self._winds[i](t_s)  # pyright: ignore[reportOptionalCall] (only the vehicles with a wind)
        return w

    def _freeze(self, x: np.ndarray) -> None:
        """Freeze the vehicles whose state ``x`` (B, 12) is a crash by ``Arena.check`` (the loop's rule)."""
        for i in np.flatnonzero(self._active & outside_arena(self._arena, x)):
            if self._arena.check(x[i]) is not None:  # the batch test flags, the loop's own rule decides
                self._active[i] = False
