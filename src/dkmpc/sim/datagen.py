"""Simulated flights: the true plant flown by the SE3 controller on random excitation paths.

Every flight is one random episode of :mod:`dkmpc.sim.excitation`; RotorPy's SE3
command plus filtered random rotor dither (a few % of hover speed) is clipped to
the rotor bounds, applied, and logged as ``u``, with the plant's rotor speeds.
The flights fly through the experiments' closed loop
(:func:`dkmpc.sim.closed_loop.run_fleet`, its crash rule :class:`~dkmpc.sim.closed_loop.Arena`),
many at a time: by default a batch of flights is one
:class:`~dkmpc.sim.batch_fleet.BatchPlantFleet` (RotorPy's dynamics vectorised over
the batch) flown by one :class:`~dkmpc.control.classic.se3_batch.BatchSE3`; with
``batched=False`` each flight has its own ``RotorPyPlant`` and ``SE3Controller``
(the reference: the batched path equals it to round-off). ``n_flights`` flights
are always written: a flight that crashes is replaced by a newly seeded one (its
path, dither and wind drawn again), and the set's meta says which were redrawn
and why.

Seeded: flight ``i`` draws from ``SeedSequence(seed).spawn(n)[i]``, its ``a``-th
redraw from ``SeedSequence(seed, spawn_key=(i, a))``, so the result depends
neither on the number of workers nor on the batch size (bit for bit, on either path).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from dkmpc.control.base import Measurement, ObstacleWindow, Status
from dkmpc.control.classic.se3 import SE3Controller
from dkmpc.control.classic.se3_batch import BatchSE3
from dkmpc.data.flight import Flight, FlightSet
from dkmpc.errors import ConfigError
from dkmpc.plant.profiles import PELICAN
from dkmpc.plant.rotorpy_plant import RotorPyPlant
from dkmpc.plant.vehicle import Vehicle
from dkmpc.progress import progress_bar
from dkmpc.sim.batch_fleet import BatchPlantFleet
from dkmpc.sim.closed_loop import Arena, ClosedLoopResult, run_fleet
from dkmpc.sim.excitation import EPISODES, _unit, dither, excitation_path
from dkmpc.sim.fleet import FleetPlant, FleetStep, PlantList
from dkmpc.sim.references import Reference
from dkmpc.workers import die_with

#: Redraws of one flight before the simulation gives up on it.
MAX_REDRAWS = 20
#: Flights flown together in one fleet (one worker's batch) on the sequential path ...
BATCH_FLIGHTS = 16
#: ... and on the batched one (its cost per vehicle-step falls with the batch; benchmarks/datagen.py --split).
BATCH_FLIGHTS_BATCHED = 64


@dataclass(frozen=True)
class DataSettings:
    """How the flights are drawn (see :func:`simulate_flights`)."""

    duration_s: float = 30.0
    dt_s: float = 0.01
    aero: bool = True
    wind_max_m_s: float = 0.0
    dither: tuple[float, float] = (0.02, 0.06)
    max_speed_m_s: float = 3.0
    max_tilt_deg: float = 30.0
    integrator: str = "rk4"

    def __post_init__(self) -> None:
        if not self.duration_s >= 2 * self.dt_s:
            raise ConfigError(f"duration_s = {self.duration_s}; expected at least two steps of {self.dt_s} s")
        if len(self.dither) != 2 or not 0 <= self.dither[0] <= self.dither[1] < 0.5:
            raise ConfigError(f"dither = {self.dither}; expected (lo, hi) with 0 <= lo <= hi < 0.5")
        if not self.max_speed_m_s > 0 or not 0 < self.max_tilt_deg < 60:
            raise ConfigError(
                f"max_speed_m_s {self.max_speed_m_s}, max_tilt_deg {self.max_tilt_deg}; expected > 0 and in (0, 60)"
            )
        if self.integrator not in ("RK45", "rk4"):
            raise ConfigError(f"integrator {self.integrator!r}; expected 'RK45' or 'rk4'")
        if not self.wind_max_m_s >= 0:
            raise ConfigError(f"wind_max_m_s = {self.wind_max_m_s}; expected >= 0")


@dataclass(frozen=True)
class FlightDraw:
    """Everything random about one flight (drawn by :func:`draw_flight`)."""

    index: int
    attempt: int
    episode: str
    reference: np.ndarray  # (T+1, 12)
    dither: np.ndarray  # (T, 4) rad/s
    dither_frac: float
    time_scale: float
    wind_mean_m_s: np.ndarray  # (3,)
    gust_amp_m_s: np.ndarray  # (3,)
    gust_hz: float

    def wind(self) -> Callable[[float], np.ndarray] | None:
        """``t_s -> (3,)`` the flight's wind [m/s], or ``None`` in calm air."""
        if not np.any(self.wind_mean_m_s):
            return None
        wm, ga, gh = self.wind_mean_m_s.copy(), self.gust_amp_m_s.copy(), self.gust_hz
        return lambda t: wm + ga * math.sin(2 * math.pi * gh * t)


def flight_seed(seed: int, index: int, attempt: int) -> np.random.SeedSequence:
    """The seed of flight ``index``'s ``attempt``-th draw (0: the first)."""
    if attempt == 0:
        return np.random.SeedSequence(int(seed), spawn_key=(int(index),))
    return np.random.SeedSequence(int(seed), spawn_key=(int(index), int(attempt)))


def draw_flight(seed: int, index: int, attempt: int, vehicle: Vehicle, s: DataSettings) -> FlightDraw:
    """Draw flight ``index``'s path, wind and dither (attempt ``attempt``)."""
    rng = np.random.default_rng(flight_seed(seed, index, attempt))
    episode = EPISODES[int(rng.integers(len(EPISODES)))]
    max_acc = vehicle.g_m_s2 * math.tan(math.radians(s.max_tilt_deg))
    ref, scale = excitation_path(rng, episode, s.duration_s, s.dt_s, s.max_speed_m_s, max_acc)
    wind_mean = np.zeros(3)
    if s.wind_max_m_s > 0:
        w_dir = _unit(rng)
        w_dir[2] *= 0.2
        wind_mean = rng.uniform(0, s.wind_max_m_s) * w_dir / np.linalg.norm(w_dir)
    gust_hz = float(rng.uniform(0.05, 0.3))
    dith, frac = dither(rng, ref.shape[0] - 1, s.dither, vehicle.hover_speed_rad_s, s.dt_s)
    return FlightDraw(
        index, attempt, episode, ref, dith, float(frac), float(scale), wind_mean, 0.2 * wind_mean, gust_hz
    )


class DitheredSE3:
    """RotorPy's SE3 controller plus each flight's rotor dither, clipped to the rotor bounds (a fleet controller).

    Args:
        vehicle: the vehicle flown. dt_s: step [s].
        dithers: per flight ``(T, 4)`` dither [rad/s] added at step k.
        batched: one :class:`~dkmpc.control.classic.se3_batch.BatchSE3` for the whole fleet (equal to the
            per-flight :class:`~dkmpc.control.classic.se3.SE3Controller` to round-off) instead of one
            ``SE3Controller`` per flight.
    """

    horizon = None

    def __init__(self, vehicle: Vehicle, dt_s: float, dithers: Sequence[np.ndarray], batched: bool = False) -> None:
        self.n = len(dithers)
        self.dt_s = float(dt_s)
        self.batched = bool(batched)
        self._se3 = [] if batched else [SE3Controller(vehicle, dt_s=dt_s, feedforward=True) for _ in range(self.n)]
        self._batch = BatchSE3(vehicle, dt_s=dt_s, feedforward=True) if batched else None
        self._dither = np.stack(dithers)  # (B, T, 4)
        self._lo, self._hi = vehicle.u_min, vehicle.u_max
        self._k = 0

    def reset(self) -> None:
        self._k = 0

    def compute(
        self, measurements: Sequence[Measurement], refs: np.ndarray, obstacles: ObstacleWindow | None
    ) -> FleetStep:
        t0 = time.perf_counter()
        if self._batch is not None:
            x = np.stack([m.x for m in measurements])
            if self.n == 1:  # two identical rows: OpenBLAS rounds a single row otherwise (sim.batch_fleet)
                u = self._batch.compute(np.concatenate([x, x]), np.concatenate([refs, refs]))[:1]
            else:
                u = self._batch.compute(x, refs)
        else:
            u = np.stack([c.compute(m.x, r).u for c, m, r in zip(self._se3, measurements, refs)])
        u = np.clip(u + self._dither[:, min(self._k, self._dither.shape[1] - 1)], self._lo, self._hi)
        per = (time.perf_counter() - t0) / self.n
        return FleetStep(u, [Status.OK] * self.n, np.full(self.n, per), [None] * self.n)

    def commit(self, u: np.ndarray) -> None:
        self._k += 1


class PathReference(Reference):
    """An excitation path as a reference whose windows are slices: the rows :meth:`Reference.window`
    gathers, without its index arithmetic (the closed loop asks every vehicle for one every step)."""

    def window(self, k: int, horizon: int) -> np.ndarray:
        if k >= 0 and k + horizon < self.n_samples:
            return self._states[k : k + horizon + 1].copy()
        return super().window(k, horizon)


def _fly(
    draws: Sequence[FlightDraw], vehicle: Vehicle, s: DataSettings, arena: Arena, batched: bool
) -> list[ClosedLoopResult]:
    """Fly a batch of drawn flights together: one batched plant and controller, or one of each per flight."""
    plants: FleetPlant
    if batched:
        plants = BatchPlantFleet(vehicle, len(draws), s.dt_s, aero=s.aero, winds=[d.wind() for d in draws], arena=arena)
    else:
        plants = PlantList(
            [RotorPyPlant(vehicle, dt_s=s.dt_s, aero=s.aero, wind=d.wind(), integrator=s.integrator) for d in draws]
        )
    refs = [PathReference(d.reference, s.dt_s, f"excitation:{d.episode}") for d in draws]
    x0 = np.zeros((len(draws), 12))
    for i, d in enumerate(draws):
        x0[i, 0:3], x0[i, 5] = d.reference[0, 0:3], d.reference[0, 5]
    ctrl = DitheredSE3(vehicle, s.dt_s, [d.dither for d in draws], batched=batched)
    return run_fleet(plants, ctrl, refs, x0, duration_s=s.duration_s, arena=arena)


def _fly_batch(
    job: tuple[list[tuple[int, int]], int, Vehicle, DataSettings, Arena, bool],
) -> list[tuple[FlightDraw, ClosedLoopResult]]:
    """Worker: draw and fly ``[(index, attempt), ...]`` (one BLAS thread: the products are small)."""
    keys, seed, vehicle, s, arena, batched = job
    draws = [draw_flight(seed, i, a, vehicle, s) for i, a in keys]
    with threadpool_limits(1):
        return list(zip(draws, _fly(draws, vehicle, s, arena, batched)))


def _flight(d: FlightDraw, res: ClosedLoopResult, seed: int, s: DataSettings) -> Flight:
    n = res.n_steps
    meta = {
        "name": f"sim{d.index:04d}",
        "source": "rotorpy",
        "seed": int(seed),
        "flight": d.index,
        "redraw": d.attempt,
        "episode": d.episode,
        "aero": s.aero,
        "wind_mean_m_s": d.wind_mean_m_s.tolist(),
        "wind_gust_m_s": d.gust_amp_m_s.tolist(),
        "wind_gust_hz": d.gust_hz,
        "dither_frac": d.dither_frac,
        "time_scale": d.time_scale,
        "integrator": s.integrator,
    }
    return Flight(s.dt_s * np.arange(n), res.x[:n], res.u[:n], res.rotor_speeds[:n], meta)


def simulate_flights(
    n_flights: int,
    duration_s: float,
    seed: int,
    *,
    vehicle: Vehicle = PELICAN,
    aero: bool = True,
    wind_max_m_s: float = 0.0,
    dither: tuple[float, float] = (0.02, 0.06),
    max_speed_m_s: float = 3.0,
    max_tilt_deg: float = 30.0,
    dt_s: float = 0.01,
    integrator: str = "rk4",
    progress: bool = True,
    workers: int | None = None,
    batch_flights: int | None = None,
    arena: Arena | None = None,
    batched: bool = True,
) -> FlightSet:
    """Fly the plant on random excitation paths and log exactly ``n_flights`` flights.

    Args:
        n_flights: flights written (crashed ones are redrawn).
        duration_s: length of each flight [s].
        seed: master seed (module docstring).
        vehicle: the vehicle flown (default the Pelican).
        aero: RotorPy aerodynamics on.
        wind_max_m_s: per-flight mean wind magnitude drawn in ``[0, wind_max]``
            (random direction, +-20 % sinusoidal gust); 0 = calm.
        dither: ``(lo, hi)`` range of the per-flight dither std as a fraction of
            the hover speed (5 Hz low-pass noise on each rotor command).
        max_speed_m_s: speed cap of the reference paths [m/s].
        max_tilt_deg: the reference acceleration is capped at ``g tan(max_tilt)``.
        dt_s: sample and control period [s].
        integrator: plant integrator, ``"rk4"`` (RotorPy's dynamics, fixed-step
            RK4 with 2 sub-steps: measured closer to a tight DOP853 solution
            than RotorPy's default RK45 and faster) or ``"RK45"``.
        progress: report progress on stderr (a bar on a terminal).
        workers: processes (default ``min(2, cpu_count)``); 1 runs inline.
        batch_flights: the most flights flown together per batch (default :data:`BATCH_FLIGHTS_BATCHED`,
            :data:`BATCH_FLIGHTS` with ``batched=False``); the flights are split evenly over the workers.
        arena: the crash rule (default :class:`~dkmpc.sim.closed_loop.Arena`, the experiments').
        batched: fly each batch as one :class:`~dkmpc.sim.batch_fleet.BatchPlantFleet` and one
            :class:`~dkmpc.control.classic.se3_batch.BatchSE3` (``"rk4"`` only; equal to the sequential path to
            round-off, and bit for bit independent of workers and batch size) rather than one
            ``RotorPyPlant`` and ``SE3Controller`` per flight (the reference).

    Returns:
        The flights: ``x (T,12)``, ``u (T,4)`` the clipped commands applied,
        ``rotor_speeds (T,4)`` measured; ``meta['redrawn']`` lists the flights
        drawn again and why, ``meta['vehicle']`` the vehicle.

    Raises:
        ConfigError: bad settings (``batched`` with ``"RK45"``), or a flight that crashed
            :data:`MAX_REDRAWS` times.
    """
    if int(n_flights) != n_flights or n_flights < 1:
        raise ConfigError(f"n_flights = {n_flights}; expected an integer >= 1")
    if len(dither) != 2:
        raise ConfigError(f"dither = {dither}; expected (lo, hi)")
    dlo, dhi = dither
    s = DataSettings(duration_s, dt_s, aero, wind_max_m_s, (dlo, dhi), max_speed_m_s, max_tilt_deg, integrator)
    if batched and integrator != "rk4":
        raise ConfigError(f"integrator {integrator!r}: the batched plant integrates with 'rk4'; pass batched=False")
    workers = min(2, os.cpu_count() or 1) if workers is None else int(workers)
    if batch_flights is None:
        batch_flights = BATCH_FLIGHTS_BATCHED if batched else BATCH_FLIGHTS
    if workers < 1 or batch_flights < 1:
        raise ConfigError(f"workers = {workers}, batch_flights = {batch_flights}; expected >= 1")
    t0 = time.perf_counter()
    done: dict[int, Flight] = {}
    redrawn: list[dict] = []
    pending = [(i, 0) for i in range(int(n_flights))]
    arena = arena or Arena()
    bar = progress_bar(int(n_flights), "simulate", unit="flight", enabled=progress)
    with _pool(workers) as pool:
        while pending:
            size = max(1, min(batch_flights, math.ceil(len(pending) / workers)))
            jobs = [
                (pending[j : j + size], int(seed), vehicle, s, arena, bool(batched))
                for j in range(0, len(pending), size)
            ]
            pending = []
            futures = [pool.submit(_fly_batch, job) for job in jobs]
            for fut in as_completed(futures):
                for d, res in fut.result():
                    if res.crashed:
                        redrawn.append(
                            {
                                "flight": d.index,
                                "attempt": d.attempt,
                                "episode": d.episode,
                                "reason": res.crash_reason,
                                "t_s": round(res.n_steps * s.dt_s, 3),
                            }
                        )
                        if d.attempt + 1 > MAX_REDRAWS:
                            raise ConfigError(f"flight {d.index} crashed {MAX_REDRAWS + 1} times; check the settings")
                        pending.append((d.index, d.attempt + 1))
                    else:
                        done[d.index] = _flight(d, res, seed, s)
                        bar.update()
            pending.sort()
    bar.close()
    redrawn.sort(key=lambda r: (r["flight"], r["attempt"]))
    meta = {
        "source": "rotorpy",
        "seed": int(seed),
        "n_requested": int(n_flights),
        "n_redrawn": len(redrawn),
        "redrawn": redrawn,
        "duration_s": float(duration_s),
        "dt_s": float(dt_s),
        "aero": bool(aero),
        "wind_max_m_s": float(wind_max_m_s),
        "dither": list(dither),
        "max_speed_m_s": float(max_speed_m_s),
        "max_tilt_deg": float(max_tilt_deg),
        "integrator": integrator,
        "batched": bool(batched),
        "vehicle": vehicle.to_dict(),
        "wall_time_s": round(time.perf_counter() - t0, 2),
    }
    return FlightSet([done[i] for i in range(int(n_flights))], meta)


def _pool(workers: int):
    """A process pool (fork where there is one: workers need no ``__main__`` guard), or inline for 1."""
    if workers == 1:
        return _Inline()
    import multiprocessing as mp

    method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
    ctx = mp.get_context(method)
    return ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=die_with, initargs=(os.getpid(),))


class _Inline:
    """A stand-in for a process pool that runs each job when it is submitted (``workers=1``)."""

    def __enter__(self) -> _Inline:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def submit(self, fn, *args):
        from concurrent.futures import Future

        fut: Future = Future()
        fut.set_result(fn(*args))
        return fut
