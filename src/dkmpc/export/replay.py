"""Recorded closed-loop flights that controllers are replayed on (benchmarks, ``dkmpc export --verify``).

A :class:`RecordedFlight` holds, per step, what a controller was given: the
12-state measurement, the reference window and (for the avoid scenarios) the
obstacle window, recorded at the longest horizon asked for so that a shorter
horizon replays the first rows of each window (``window(k, H)`` of a reference
is the first ``H+1`` rows of ``window(k, H_max)``).

The flights are flown by DK-MPC (the scenario's preset) on the nominal model
with the motors' first-order lag (:func:`dkmpc.plant.nominal.rk4_step`): fast,
and close enough to the true plant for what a replay measures (step times, and
the equality of two implementations of one controller).

Scenarios (:data:`SCENARIOS`):

* ``circle``: the 1 m radius circle at 1 m/s (the benchmark's reference flight);
* ``fast_circle``: a 2 m radius circle at 3 m/s;
* ``fast_figure_eight``: the figure-eight of ``dkmpc track`` (1.5 m half-width) at 3 m/s (the soft limits of
  the preset's envelope bind on most steps);
* ``raw_steps``: the raw 1 m position steps and the 45 deg yaw step of
  ``experiments/stabilize.py`` (the governor and the soft limits bind);
* ``moving_target``: the chase of ``dkmpc moving-target`` (the target's state extrapolated at constant
  velocity each step, :class:`~dkmpc.sim.references.MovingTarget`, from its start offset);
* ``wind_circle``: the 1 m/s circle of radius 1 m in a steady wind, as a constant acceleration of
  :data:`WIND_ACCEL_M_S2` on the vehicle (the disturbance observer and the integral action take it up);
* ``avoid_crossing``, ``avoid_head_on``: the avoid scenarios of
  ``experiments/avoid.py``, known obstacle futures, the ``obstacles`` preset.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dkmpc.control.base import Measurement, ObstacleWindow, Pilot
from dkmpc.errors import ConfigError
from dkmpc.plant.nominal import rk4_step
from dkmpc.plant.vehicle import Vehicle
from dkmpc.sim.obstacles import ObstacleSet
from dkmpc.sim.references import MovingTarget, Reference, circle, figure_eight, step_sequence
from dkmpc.sim.scenarios import STEP_TARGETS, TARGET_START_OFFSET_M, avoid_scenario, hover_at, target_path
from dkmpc.state import NX

SCENARIOS = (
    "circle",
    "fast_circle",
    "fast_figure_eight",
    "raw_steps",
    "moving_target",
    "wind_circle",
    "avoid_crossing",
    "avoid_head_on",
)
#: The steady wind of ``wind_circle``, as the acceleration its drag gives the vehicle [m/s^2] (world frame).
WIND_ACCEL_M_S2 = (1.5, -1.0, 0.0)
#: Which DK-MPC preset each scenario flies (:mod:`dkmpc.control.presets`).
SCENARIO_PRESET = {s: ("obstacles" if s.startswith("avoid_") else "default") for s in SCENARIOS}
#: Hold per set-point of the raw steps [s] (stabilize's 4 s, shortened: the transients are what matters here).
STEP_HOLD_S = 2.5


@dataclass(frozen=True)
class RecordedFlight:
    """What a controller saw at each step of one flight.

    Attributes:
        name: the scenario.
        x: ``(T, 12)`` measured states.
        refs: ``(T, Hr+1, 12)`` reference windows (``Hr`` the recorded horizon).
        centers_m: ``(T, Hr+1, M, 3)`` obstacle centres [m], or ``None``.
        radii_m: ``(M,)`` obstacle radii (vehicle radius included) [m], or ``None``.
    """

    name: str
    x: np.ndarray
    refs: np.ndarray
    centers_m: np.ndarray | None = None
    radii_m: np.ndarray | None = None

    def __post_init__(self) -> None:
        T = self.x.shape[0]
        if self.x.shape != (T, NX) or self.refs.ndim != 3 or self.refs.shape[0] != T or self.refs.shape[2] != NX:
            raise ConfigError(
                f"recorded flight: x {self.x.shape}, refs {self.refs.shape}; expected (T, 12), (T, H+1, 12)"
            )
        if (self.centers_m is None) != (self.radii_m is None):
            raise ConfigError("recorded flight: obstacle centres and radii go together")

    @property
    def steps(self) -> int:
        """T, the recorded steps."""
        return int(self.x.shape[0])

    @property
    def horizon(self) -> int:
        """The longest horizon the windows serve."""
        return int(self.refs.shape[1] - 1)

    def window(self, k: int, horizon: int) -> np.ndarray:
        """``(H+1, 12)`` the reference window of step ``k`` for horizon ``H``."""
        if horizon > self.horizon:
            raise ConfigError(f"flight recorded for horizons up to {self.horizon}; asked for {horizon}")
        return self.refs[k, : horizon + 1]

    def obstacles(self, k: int, horizon: int) -> ObstacleWindow | None:
        """The obstacle window of step ``k`` for horizon ``H`` (``None`` without obstacles)."""
        if self.centers_m is None or self.radii_m is None:
            return None
        return ObstacleWindow(self.centers_m[k, : horizon + 1], self.radii_m)


def scenario(name: str, dt_s: float, vehicle_radius_m: float) -> tuple[Reference, ObstacleSet | None, float]:
    """The reference, the obstacles (or ``None``) and the duration [s] of scenario ``name``."""
    if name in ("circle", "wind_circle"):
        return circle(1.0, 1.0, (0.0, 0.0, 1.5), duration_s=8.0, dt_s=dt_s), None, 8.0
    if name == "fast_circle":
        return circle(2.0, 3.0, (0.0, 0.0, 1.5), duration_s=8.0, dt_s=dt_s, ramp_s=1.0), None, 8.0
    if name == "fast_figure_eight":
        return figure_eight(1.5, 3.0, (0.0, 0.0, 1.5), duration_s=8.0, dt_s=dt_s), None, 8.0
    if name == "moving_target":
        return MovingTarget(target_path(8.0, dt_s)), None, 8.0
    if name == "raw_steps":
        ref = step_sequence(np.asarray(STEP_TARGETS, float), STEP_HOLD_S, dt_s)
        return ref, None, ref.duration_s
    if name in ("avoid_crossing", "avoid_head_on"):
        ref, obstacles = avoid_scenario(name.removeprefix("avoid_"), 10.0, dt_s)
        obstacles.radii = obstacles.radii + vehicle_radius_m
        return ref, obstacles, 10.0
    raise ConfigError(f"unknown replay scenario {name!r}; expected one of {list(SCENARIOS)}")


def record_flight(
    name: str,
    pilot: Pilot,
    vehicle: Vehicle,
    *,
    max_steps: int | None = None,
    on_step: Callable[[int], None] | None = None,
) -> RecordedFlight:
    """Fly scenario ``name`` with ``pilot`` on the nominal model with motor lag and record what it saw.

    Args:
        name: one of :data:`SCENARIOS`.
        pilot: the controller and its estimator (its horizon sets the recorded window length).
        vehicle: the vehicle flown (nominal model constants, motor time constant, hover).
        max_steps: stop after this many steps (``None``: the whole scenario).
        on_step: called with each step index (progress).
    """
    ctrl, est = pilot.controller, pilot.estimator
    H = ctrl.horizon
    if H is None:
        raise ConfigError("record_flight needs a controller with a horizon")
    dt = float(ctrl.dt_s)
    ref, obstacles, duration = scenario(name, dt, vehicle.radius_m)
    n = round(duration / dt)
    if max_steps is not None:
        n = min(n, int(max_steps))
    x = hover_at(ref, TARGET_START_OFFSET_M if name == "moving_target" else (0.0, 0.0, 0.0))
    w = np.asarray(vehicle.hover_input, float).copy()
    alpha = 1.0 - np.exp(-dt / vehicle.motor_tau_s)
    wind = np.asarray(WIND_ACCEL_M_S2 if name == "wind_circle" else (0.0, 0.0, 0.0), dtype=float)
    ctrl.reset()
    est.reset()
    xs, refs, centers = np.empty((n, NX)), np.empty((n, H + 1, NX)), []
    for k in range(n):
        xs[k], refs[k] = x, ref.window(k, H)
        win = None
        if obstacles is not None:
            c = obstacles.centers(k, H)
            centers.append(c)
            win = ObstacleWindow(c, obstacles.radii)
        u = ctrl.compute(est.estimate(Measurement(x)), refs[k], win).u
        est.update(u)
        w = w + alpha * (u - w)
        x = rk4_step(x, w, dt, vehicle)
        x[:3] += 0.5 * dt * dt * wind  # the wind's constant acceleration over the step
        x[6:9] += dt * wind
        if on_step is not None:
            on_step(k)
    cm = np.array(centers) if obstacles is not None else None
    return RecordedFlight(name, xs, refs, cm, None if obstacles is None else obstacles.radii.copy())
