"""Fly controllers on plants along references: the one closed loop.

:func:`run_fleet` flies ``B`` vehicles at once (a :class:`FleetPlant` and a
:class:`FleetController`); :func:`run_closed_loop` is the same loop for one
vehicle, one controller and its estimator (what the experiments fly), and the
simulated training flights (:mod:`dkmpc.sim.datagen`) fly through it too.

At every step ``k`` (the plant's rate) the sensors measure each vehicle and
its estimator turns the measurement into the controller's state, the
controller gets that state, ``reference.window(k, H)`` (``H`` its horizon; a
controller without one gets ``min_window`` rows) and the obstacles over the
horizon, and its command is held for one plant step. A
:class:`~dkmpc.sim.world.SignalChain` puts sensor noise and bias and
measurement and actuation delays between plant and controller, the same for
every controller (default: none; the estimator sees the plant's state and the
plant applies each command at once). A vehicle's run stops when it crashes
(:class:`Arena`: a non-finite state, below the floor, out of the arena box,
tilt beyond the limit); :class:`ExitStatus` says how each run ended.

A command that is NaN or outside the input bounds breaks the controller
contract: it is recorded as a bug (:attr:`Status.BUG_NONFINITE` /
:attr:`Status.BUG_OUT_OF_BOUNDS`) and replaced by the previous command /
clipped.

While the loop flies, Python's cyclic garbage collector is held off (:func:`collector_held`; it
runs again afterwards, and reference counting frees everything else as usual): with torch and
CasADi loaded a full collection takes tens of milliseconds, and one that fell inside a step was the
step time's worst case (docs/CONTROL.md).
"""

from __future__ import annotations

import gc
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from dkmpc.control.base import Controller, Estimator, Measurement, ObstacleWindow, Status
from dkmpc.errors import ConfigError
from dkmpc.plant.base import Plant
from dkmpc.progress import progress_bar
from dkmpc.sim.fleet import FleetController, FleetPlant, PilotFleet, PlantList
from dkmpc.sim.obstacles import ObstacleSet
from dkmpc.sim.references import Reference, StepSegment
from dkmpc.sim.world import SignalChain
from dkmpc.state import NU, NX


class ExitStatus(StrEnum):
    """How a run ended."""

    COMPLETED = "completed"
    NONFINITE = "non-finite state"
    BELOW_FLOOR = "below floor"
    LEFT_ARENA = "left the arena"
    TILT = "tilt beyond the limit"


@dataclass(frozen=True)
class Arena:
    """The flight volume and the crash rule: leaving it ends a run.

    Attributes:
        lo_m: ``(3,)`` lower corner [m]; ``lo_m[2]`` is the floor.
        hi_m: ``(3,)`` upper corner [m].
        max_tilt_rad: tilt (angle of the body z axis from vertical) counted as a crash [rad].
    """

    lo_m: tuple[float, float, float] = (-20.0, -20.0, 0.0)
    hi_m: tuple[float, float, float] = (20.0, 20.0, 20.0)
    max_tilt_rad: float = float(np.deg2rad(80.0))

    def __post_init__(self) -> None:
        if len(self.lo_m) != 3 or len(self.hi_m) != 3 or np.any(np.asarray(self.lo_m) >= np.asarray(self.hi_m)):
            raise ConfigError(f"arena needs lo_m < hi_m per axis (3 each); found {self.lo_m}, {self.hi_m}")
        if not 0 < self.max_tilt_rad < np.pi:
            raise ConfigError(f"max_tilt_rad must be in (0, pi); found {self.max_tilt_rad}")

    def check(self, x: np.ndarray) -> tuple[ExitStatus, str] | None:
        """``(status, description)`` when state ``x`` (12,) is a crash, else ``None``."""
        if not np.all(np.isfinite(x)):
            return ExitStatus.NONFINITE, "non-finite state"
        if x[2] < self.lo_m[2]:
            return ExitStatus.BELOW_FLOOR, f"below floor (z = {x[2]:.2f} m < {self.lo_m[2]:.2f} m)"
        lo, hi = np.asarray(self.lo_m), np.asarray(self.hi_m)
        if np.any(x[:3] < lo) or np.any(x[:3] > hi):
            return ExitStatus.LEFT_ARENA, f"left the arena at ({x[0]:.2f}, {x[1]:.2f}, {x[2]:.2f}) m"
        tilt = float(np.arccos(np.clip(np.cos(x[3]) * np.cos(x[4]), -1.0, 1.0)))
        if tilt > self.max_tilt_rad:
            return ExitStatus.TILT, f"tilt {np.rad2deg(tilt):.0f} deg beyond {np.rad2deg(self.max_tilt_rad):.0f} deg"
        return None


@dataclass
class ClosedLoopResult:
    """One vehicle's run. N = steps flown (fewer than planned after a crash).

    Attributes:
        controller: controller name.
        horizon: controller horizon H, or ``None`` when it has none.
        dt_s: step [s].
        t_s: ``(N+1,)`` times [s].
        x: ``(N+1, 12)`` states.
        u: ``(N, 4)`` the commands the plant applied [rad/s] (the commands sent, delayed by the
            actuation delay, hover before the first arrived).
        rotor_speeds: ``(N+1, 4)`` the plant's actual rotor speeds [rad/s].
        ref: ``(N+1, 12)`` reference states the run is scored against.
        status: ``N`` controller statuses.
        solve_time_s: ``(N,)`` time per step [s]: wall clock of the estimator and controller call.
        cpu_time_s: ``(N,)`` the same calls' CPU time of the thread [s], where the fleet measured it.
        exit: how the run ended. crash_reason: a description of the crash, or ``None``.
        reference_kind: the reference's ``kind``.
        segments: step segments of a step-sequence reference.
        u_min, u_max: ``(4,)`` input bounds [rad/s].
        n_planned: steps that were planned.
        predicted_x: per step ``(H+1, 12)`` predictions (when recorded) else ``None``.
        obstacle_centers: ``(N+1, M, 3)`` true obstacle centres [m] or ``None``.
        obstacle_radii: ``(M,)`` [m] or ``None``.
        clearance_m: ``(N+1, M)`` vehicle-to-surface distance [m] or ``None``.
        vehicle_radius_m: vehicle radius used in the clearance [m].
        bugs: one line per guarded command.
        commands: ``(N, 4)`` the commands the controller sent [rad/s] (after the bug guard), or
            ``None`` where not recorded; equal to ``u`` without actuation delay.
        range_excess: the channels of the flight outside the training range of the controller's model
            (:func:`dkmpc.koopman.ranges.range_excess`, filled by the experiments), empty when none or
            when the controller has no model.
        tilt_limit_rad: the tilt limit the pilot flew with (:attr:`~dkmpc.control.base.Pilot.tilt_limit_rad`,
            filled by the experiments), ``None``: none or not recorded.
        backend: what computed the steps (:attr:`~dkmpc.control.base.Pilot.backend`, filled by the
            experiments): ``"python"`` or ``"c"``.
    """

    controller: str
    horizon: int | None
    dt_s: float
    t_s: np.ndarray
    x: np.ndarray
    u: np.ndarray
    rotor_speeds: np.ndarray
    ref: np.ndarray
    status: list[Status]
    solve_time_s: np.ndarray
    exit: ExitStatus
    crash_reason: str | None
    reference_kind: str
    u_min: np.ndarray
    u_max: np.ndarray
    n_planned: int
    segments: tuple[StepSegment, ...] = ()
    predicted_x: list[np.ndarray | None] | None = None
    obstacle_centers: np.ndarray | None = None
    obstacle_radii: np.ndarray | None = None
    clearance_m: np.ndarray | None = None
    vehicle_radius_m: float = 0.0
    bugs: list[str] = field(default_factory=list)
    commands: np.ndarray | None = None
    cpu_time_s: np.ndarray | None = None
    range_excess: list[dict] = field(default_factory=list)
    tilt_limit_rad: float | None = None
    backend: str = "python"

    @property
    def n_steps(self) -> int:
        """Steps flown N."""
        return self.u.shape[0]

    @property
    def crashed(self) -> bool:
        """Whether the run ended in a crash."""
        return self.exit is not ExitStatus.COMPLETED


@contextmanager
def collector_held() -> Iterator[None]:
    """Python's cyclic garbage collector off for the block, back to what it was after it."""
    was_on = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_on:
            gc.enable()


def run_closed_loop(
    plant: Plant,
    controller: Controller,
    reference: Reference,
    x0: np.ndarray,
    *,
    duration_s: float,
    estimator: Estimator | None = None,
    rng: np.random.Generator | None = None,
    signals: SignalChain | None = None,
    obstacles: ObstacleSet | None = None,
    arena: Arena | None = None,
    vehicle_radius_m: float = 0.0,
    min_window: int = 2,
    record_predictions: bool = False,
    name: str | None = None,
    progress: bool = False,
) -> ClosedLoopResult:
    """Fly ``controller`` (fed by ``estimator``) on ``plant`` along ``reference`` for ``duration_s``.

    Args:
        plant: the vehicle (its ``dt_s`` sets the loop rate; must equal the reference's).
        controller: the controller (reset here).
        reference: what to follow; scored against ``reference.states``.
        x0: ``(12,)`` initial state.
        duration_s: flight time [s] (N = round(duration_s / dt_s) steps).
        estimator: turns measurements into the controller's state (default: the measured state).
        rng: passed to ``plant.reset``; the sensors draw from children of it (spawned after the
            reset; default: seeded with 0).
        signals: sensors and delays between plant and controller (default: none).
        obstacles: moving spheres, or ``None``.
        arena: crash box and tilt limit (default :class:`Arena`).
        vehicle_radius_m: added to every obstacle radius, for the controller and the clearance [m].
        min_window: reference rows for a controller without a horizon (>= 1).
        record_predictions: keep every ``predicted_x``.
        name: controller name in the result (default: its class name).
        progress: report progress on stderr (a bar on a terminal).

    Returns:
        The run, truncated at a crash.
    """
    (res,) = run_fleet(
        PlantList([plant]),
        PilotFleet([controller], None if estimator is None else [estimator]),
        [reference],
        np.asarray(x0, dtype=float)[None],
        duration_s=duration_s,
        rng=rng,
        signals=signals,
        obstacles=obstacles,
        arena=arena,
        vehicle_radius_m=vehicle_radius_m,
        min_window=min_window,
        record_predictions=record_predictions,
        names=[name or type(controller).__name__],
        progress=progress,
    )
    return res


def run_fleet(
    plant: FleetPlant,
    controller: FleetController,
    references: Sequence[Reference],
    x0: np.ndarray,
    *,
    duration_s: float,
    rng: np.random.Generator | None = None,
    obstacles: ObstacleSet | None = None,
    arena: Arena | None = None,
    vehicle_radius_m: float = 0.0,
    min_window: int = 2,
    record_predictions: bool = False,
    names: Sequence[str] | None = None,
    signals: SignalChain | None = None,
    progress: bool = False,
) -> list[ClosedLoopResult]:
    """Fly ``B`` vehicles, vehicle ``i`` along ``references[i]`` from ``x0[i]`` (see the module docstring).

    Args are those of :func:`run_closed_loop`, per vehicle where plural; the obstacles are shared.
    A crashed vehicle's run stops there (the plant keeps stepping it at hover, unrecorded).

    Returns:
        One :class:`ClosedLoopResult` per vehicle.
    """
    arena = arena or Arena()
    B, dt_s = int(plant.n), float(plant.dt_s)
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (B, NX):
        raise ConfigError(f"x0 must have shape ({B}, 12) for {B} vehicle(s); found {x0.shape}")
    if len(references) != B or controller.n != B:
        raise ConfigError(f"{B} plants, {controller.n} controllers and {len(references)} references; expected equal")
    for r in references:
        if abs(r.dt_s - dt_s) > 1e-12:
            raise ConfigError(f"reference dt_s {r.dt_s} differs from the plant's {dt_s}")
    ctrl_dt_s = float(controller.dt_s)
    if abs(ctrl_dt_s - dt_s) > 1e-9 * dt_s:
        raise ConfigError(
            f"the controller runs at {1 / ctrl_dt_s:.4g} Hz (dt {ctrl_dt_s:.6g} s; a model's rate is its data's) "
            f"but the loop at {1 / dt_s:.4g} Hz (dt {dt_s:.6g} s); expected one rate"
        )
    if duration_s <= 0 or min_window < 1:
        raise ConfigError(f"need duration_s > 0 and min_window >= 1; found {duration_s}, {min_window}")
    n = round(duration_s / dt_s)
    horizon = controller.horizon
    rows = horizon + 1 if horizon else min_window
    lo, hi = plant.vehicle.u_min, plant.vehicle.u_max
    hover = plant.vehicle.hover_input

    xs = np.empty((n + 1, B, NX))
    ws = np.empty((n + 1, B, NU))
    us = np.empty((n, B, NU))
    sent = np.empty((n, B, NU))
    times = np.empty((n, B))
    cpu = np.full((n, B), np.nan)
    status: list[list[Status]] = [[] for _ in range(B)]
    preds: list[list[np.ndarray | None]] | None = [[] for _ in range(B)] if record_predictions else None
    bugs: list[list[str]] = [[] for _ in range(B)]
    xs[0] = plant.reset(x0, rng)
    ws[0] = plant.rotor_speeds
    signals = signals or SignalChain()
    chain = signals.start(np.tile(hover, (B, 1)), rng)  # spawned after the reset: a plant's own children come first
    controller.reset()
    u_prev = np.tile(hover, (B, 1))
    steps = np.zeros(B, dtype=int)  # steps flown by each vehicle
    ended: list[tuple[ExitStatus, str] | None] = [arena.check(xs[0, i]) for i in range(B)]
    refs = np.empty((B, rows, NX))
    radii = None if obstacles is None else obstacles.radii + vehicle_radius_m
    desc = (names or ["fleet"])[0] if B == 1 else f"{B} vehicles"
    bar = progress_bar(n, desc, unit="step", enabled=progress, leave=False)
    with collector_held():  # no cyclic garbage collection inside a timed step (module docstring)
        k = 0
        while k < n and any(e is None for e in ended):
            for i, r in enumerate(references):
                refs[i] = r.window(k, rows - 1)
            window = (
                None if obstacles is None or radii is None else ObstacleWindow(obstacles.centers(k, rows - 1), radii)
            )
            if signals.ideal:
                meas = [Measurement(xs[k, i], ws[k, i]) for i in range(B)]
            else:
                meas = chain.measurements(xs[k], ws[k])
            out = controller.compute(meas, refs, window)
            u = out.u
            for i in range(B):
                if ended[i] is not None:
                    u[i] = hover
                    continue
                st = out.status[i]
                if not np.all(np.isfinite(u[i])):
                    bugs[i].append(f"step {k}: non-finite command {u[i].tolist()!r}")
                    u[i], st = u_prev[i], Status.BUG_NONFINITE
                elif np.any(u[i] < lo - 1e-6) or np.any(u[i] > hi + 1e-6):
                    bugs[i].append(
                        f"step {k}: command {np.round(u[i], 2).tolist()} outside [{lo[0]:.1f}, {hi[0]:.1f}] rad/s"
                    )
                    u[i], st = np.clip(u[i], lo, hi), Status.BUG_OUT_OF_BOUNDS
                status[i].append(st)
                if preds is not None:
                    p = out.predicted_x[i]
                    preds[i].append(None if p is None else np.array(p, dtype=float))
            controller.commit(u)
            applied = chain.actuate(u)
            us[k], sent[k], times[k] = applied, u, out.solve_time_s
            if out.cpu_time_s is not None:
                cpu[k] = out.cpu_time_s
            with np.errstate(all="ignore"):  # a crashed vehicle may go non-finite; it is not recorded
                xs[k + 1] = plant.step(applied)
            ws[k + 1] = plant.rotor_speeds
            u_prev = u.copy()
            k += 1
            for i in range(B):
                if ended[i] is None:
                    steps[i] = k
                    ended[i] = arena.check(xs[k, i])
            bar.update(1)
    bar.close()

    results = []
    for i in range(B):
        m = int(steps[i])
        ref = references[i]
        centers = clearance = rad = None
        if obstacles is not None:
            centers = obstacles.trajectory(m + 1)
            rad = obstacles.radii.copy()
            clearance = np.linalg.norm(centers - xs[: m + 1, i, None, :3], axis=2) - rad[None] - vehicle_radius_m
        end = ended[i]
        results.append(
            ClosedLoopResult(
                controller=(names or [f"vehicle{j}" for j in range(B)])[i],
                horizon=horizon,
                dt_s=dt_s,
                t_s=np.arange(m + 1) * dt_s,
                x=xs[: m + 1, i].copy(),
                u=us[:m, i].copy(),
                rotor_speeds=ws[: m + 1, i].copy(),
                ref=ref.states(m + 1),
                status=status[i],
                solve_time_s=times[:m, i].copy(),
                cpu_time_s=None if np.isnan(cpu[:m, i]).any() else cpu[:m, i].copy(),
                exit=ExitStatus.COMPLETED if end is None else end[0],
                crash_reason=None if end is None else end[1],
                reference_kind=ref.kind,
                u_min=lo.copy(),
                u_max=hi.copy(),
                n_planned=n,
                segments=ref.segments,
                predicted_x=None if preds is None else preds[i],
                obstacle_centers=centers,
                obstacle_radii=rad,
                clearance_m=clearance,
                vehicle_radius_m=float(vehicle_radius_m),
                bugs=bugs[i],
                commands=sent[:m, i].copy(),
            )
        )
    return results
