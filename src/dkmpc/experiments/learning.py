"""Does learning pay on a vehicle unlike its profile? DK-MPC against the NMPC a user would pick instead.

``dkmpc learning`` draws vehicles unlike their profile (:class:`VehicleRanges`: mass, thrust
coefficient, motor lag, drag and inertia scaled within stated ranges, one draw per seed), simulates
each one's own flights (the longest data size; the smaller sizes are its first flights), trains on
``minutes`` of them DK-MPC (``train --preset default``) and NMPC's learned acceleration residual
(:mod:`dkmpc.control.nmpc.residual`), and flies on that vehicle's true plant, every controller in
the same tilt envelope (the tightest one: :class:`~dkmpc.experiments.setup.ControllerSpec`):

* ``dkmpc``: DK-MPC on the model learned from ``minutes`` of the vehicle's flights;
* ``nmpc_residual``: NMPC-RTI on the profile's model plus the residual learned from the same flights;
* ``nmpc_fast``: NMPC-RTI on the profile's model (what a user has without learning);
* ``nmpc_oracle``: NMPC-RTI told the true vehicle (its full model, drag and motor lag included).

The paths (circle, figure-eight, a Lissajous, sized by :data:`PATH_SIZES_M`) are flown at peak
speeds (the path's mean speed set so that its largest speed is the one named) in each condition
(:mod:`dkmpc.experiments.conditions`) at each horizon. Every flight is one job on the runner
(:mod:`dkmpc.experiments.runner`: local processes or Ray), training too.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dkmpc.errors import ConfigError
from dkmpc.experiments.common import fly_pilot, jsonable, prepare_out, save_figure, start_on, write_metrics
from dkmpc.experiments.conditions import Condition, parse_conditions
from dkmpc.experiments.runner import run_jobs
from dkmpc.experiments.setup import ControllerSpec, PlantSpec
from dkmpc.experiments.track import build_path
from dkmpc.fileio import adopt_new_files, write_text
from dkmpc.plant.profiles import PELICAN
from dkmpc.plant.vehicle import Vehicle

DEFAULT_MINUTES = (3.0, 5.0, 15.0, 40.0)
DEFAULT_SPEEDS_M_S = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0)
DEFAULT_PATHS = ("circle", "figure_eight", "lissajous")
DEFAULT_CONDITIONS = ("calm", "wind3+gusts1+noise")
DEFAULT_HORIZONS = (10, 25)
#: The size of each path [m]: the circle's radius, the figure-eight's half-width, the Lissajous' x/y amplitude.
PATH_SIZES_M = {"circle": 3.0, "figure_eight": 3.0, "lissajous": 2.0}
#: The controllers compared (module docstring); the learned ones fly once per data size.
CONTROLLERS = ("dkmpc", "nmpc_residual", "nmpc_fast", "nmpc_oracle")
LEARNED = ("dkmpc", "nmpc_residual")
#: The default length of each simulated training flight [s] and of each closed-loop run [s].
FLIGHT_S = 40.0
RUN_S = 12.0
ROW_KEYS = ("rmse_position_m", "max_error_m", "r2_position", "crashed", "solver_failures", "tilt_limit_rad")


@dataclass(frozen=True)
class VehicleRanges:
    """The ranges the vehicles are drawn from, each a ``(low, high)`` scale of the profile's value
    (uniform; the drag, the parasitic and the rotor drag alike, :class:`PlantSpec`)."""

    mass_scale: tuple[float, float] = (0.8, 1.3)
    thrust_scale: tuple[float, float] = (0.85, 1.1)
    motor_tau_scale: tuple[float, float] = (1.0, 3.0)
    drag_scale: tuple[float, float] = (1.0, 4.0)
    inertia_scale: tuple[float, float] = (0.8, 1.3)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            lo, hi = getattr(self, f.name)
            if not 0 < lo <= hi:
                raise ConfigError(f"{f.name} = {(lo, hi)}; expected 0 < low <= high")


def draw_worlds(profile: Vehicle, seeds: Sequence[int], ranges: VehicleRanges = VehicleRanges()) -> list[PlantSpec]:
    """One drawn vehicle per seed: the profile with scales drawn from ``ranges`` (redrawn until it hovers
    with some thrust to spare, thrust-to-weight >= 1.15)."""
    worlds = []
    for seed in seeds:
        rng = np.random.default_rng([int(seed), 7])
        while True:
            scales: dict[str, Any] = {
                f.name: float(rng.uniform(*getattr(ranges, f.name))) for f in dataclasses.fields(ranges)
            }
            spec = PlantSpec(vehicle=profile, **scales)
            if spec.true_vehicle().thrust_to_weight >= 1.15:
                break
        worlds.append(spec)
    return worlds


def true_vehicle(world: PlantSpec, seed: int) -> Vehicle:
    """The drawn vehicle, named apart from its profile."""
    return world.true_vehicle().replace(name=f"{world.vehicle.name}-drawn-{seed}")


@dataclass(frozen=True)
class DataJob:
    """Simulate ``n_flights`` flights of ``flight_s`` on the drawn vehicle of ``world`` into ``path``."""

    seed: int
    world: PlantSpec
    n_flights: int
    path: str
    flight_s: float = FLIGHT_S


def simulate_job(job: DataJob) -> str:
    """Run a :class:`DataJob`; returns the file written."""
    from dkmpc.sim.datagen import simulate_flights

    fs = simulate_flights(
        job.n_flights, job.flight_s, job.seed, vehicle=true_vehicle(job.world, job.seed), progress=False, workers=1
    )
    fs.save(job.path)
    return job.path


@dataclass(frozen=True)
class TrainJob:
    """Train ``kind`` (``dkmpc`` or ``nmpc_residual``) on the first ``n_flights`` of ``data`` into ``out``."""

    kind: str
    data: str
    n_flights: int
    out: str
    believed: Vehicle
    settings: tuple[tuple[str, Any], ...] = ()


def train_job(job: TrainJob) -> dict:
    """Run a :class:`TrainJob`; returns what training measured."""
    from dkmpc.data.loaders import load_flights

    fs = load_flights(job.data)
    fs = fs.subset(list(range(min(job.n_flights, len(fs)))))
    if job.kind == "nmpc_residual":
        from dkmpc.control.nmpc.residual import ResidualConfig, fit_residual, save_residual

        model = fit_residual(fs, job.believed, ResidualConfig().replace(**dict(job.settings)))
        save_residual(job.out, model)
        return {"kind": job.kind, "file": job.out, **model.report}
    from dkmpc.koopman.config import preset
    from dkmpc.koopman.fit import fit_from_flights
    from dkmpc.koopman.io import save_model

    cfg = preset("default").replace(**dict(job.settings)) if job.settings else preset("default")
    fit = fit_from_flights(fs, cfg, progress=False, threads=1)
    save_model(job.out, fit.model, training=cfg.train, history=fit.result.history)
    return {"kind": job.kind, "file": job.out, "train_time_s": fit.result.train_time_s, "best_val": fit.result.best_val}


@dataclass(frozen=True)
class FlyJob:
    """One closed-loop run of the experiment (picklable; :func:`fly_job`)."""

    seed: int
    world: PlantSpec
    controller: str
    minutes: float | None
    model: str | None
    path: str
    peak_speed_m_s: float
    condition: str
    horizon: int
    tilt_rad: float
    run_s: float = RUN_S


def pilots(job: FlyJob) -> ControllerSpec:
    """The :class:`ControllerSpec` of a job's controller (module docstring), in the comparison's envelope."""
    true = true_vehicle(job.world, job.seed)
    profile = job.world.vehicle
    common: dict[str, Any] = {"tilt_rad": job.tilt_rad}
    if job.controller == "dkmpc":
        return ControllerSpec(names=("dkmpc",), model_path=job.model, vehicle=profile, plant=true, **common)
    if job.controller == "nmpc_residual":
        return ControllerSpec(names=("nmpc_residual",), residual_model=job.model, vehicle=profile, **common)
    return ControllerSpec(names=("nmpc_fast",), vehicle=true if job.controller == "nmpc_oracle" else profile, **common)


def peak_to_mean(path: str, dt_s: float, run_s: float = RUN_S) -> float:
    """A path's mean speed over its peak speed (the built-in paths are built by their mean speed)."""
    ref = build_path(path, run_s, dt_s, 1.0, PATH_SIZES_M[path])
    return 1.0 / float(ref.demand()["peak_speed_m_s"])


def fly_job(job: FlyJob) -> dict:
    """Fly one :class:`FlyJob` on its vehicle's true plant; returns its row."""
    from dkmpc.sim.metrics import metrics_dict

    world = Condition.parse(job.condition).apply(job.world)
    (factory,) = pilots(job).factories().values()
    speed = job.peak_speed_m_s * peak_to_mean(job.path, world.dt_s, job.run_s)
    ref = build_path(job.path, job.run_s, world.dt_s, speed, PATH_SIZES_M[job.path])
    res = fly_pilot(factory(job.horizon), world.factory(), ref, start_on(ref), seed=job.seed, name=job.controller)
    m = metrics_dict(res)
    row = {
        "seed": job.seed,
        "controller": job.controller,
        "minutes": job.minutes,
        "path": job.path,
        "peak_speed_m_s": job.peak_speed_m_s,
        "condition": job.condition,
        "horizon": job.horizon,
    }
    row.update({k: m[k] for k in ROW_KEYS})
    row["step_time_us"] = m["step_time_us"]["median"]
    return row


@dataclass(frozen=True)
class LearningPlan:
    """What ``dkmpc learning`` flies (module docstring); the defaults are the full experiment."""

    profile: Vehicle = PELICAN
    seeds: tuple[int, ...] = (0, 1, 2)
    minutes: tuple[float, ...] = DEFAULT_MINUTES
    speeds_m_s: tuple[float, ...] = DEFAULT_SPEEDS_M_S
    paths: tuple[str, ...] = DEFAULT_PATHS
    conditions: tuple[str, ...] = DEFAULT_CONDITIONS
    horizons: tuple[int, ...] = DEFAULT_HORIZONS
    ranges: VehicleRanges = field(default_factory=VehicleRanges)
    dkmpc_settings: tuple[tuple[str, Any], ...] = ()
    residual_settings: tuple[tuple[str, Any], ...] = ()
    flight_s: float = FLIGHT_S
    run_s: float = RUN_S

    def __post_init__(self) -> None:
        bad = [p for p in self.paths if p not in PATH_SIZES_M]
        if bad or not self.paths:
            raise ConfigError(f"paths {list(self.paths)}: expected some of {list(PATH_SIZES_M)}")
        if not self.seeds or not self.minutes or not self.speeds_m_s or not self.horizons:
            raise ConfigError("learning needs at least one seed, data size, speed and horizon")
        if any(not 0 < m <= 600 for m in self.minutes):
            raise ConfigError(f"minutes {list(self.minutes)}: expected data sizes in (0, 600] min")
        if any(not 0 < s <= 10 for s in self.speeds_m_s):
            raise ConfigError(f"speeds {list(self.speeds_m_s)}: expected peak speeds in (0, 10] m/s")
        parse_conditions(list(self.conditions))
        if not (2.0 <= self.flight_s <= 600.0 and 1.0 <= self.run_s <= 600.0):
            raise ConfigError(f"flight_s {self.flight_s}, run_s {self.run_s}: expected [2, 600] s and [1, 600] s")

    def flights_for(self, minutes: float) -> int:
        """Training flights of ``flight_s`` in ``minutes`` of data (at least 3: some are held out)."""
        return max(3, math.ceil(60.0 * minutes / self.flight_s))


def learning(
    out_dir: str | Path,
    plan: LearningPlan = LearningPlan(),
    *,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    progress: bool = False,
) -> dict:
    """Run the experiment; write ``metrics.json``, ``report.md``, the figures, ``data/`` and ``models/``.

    Returns:
        ``{"task", "plan", "vehicles", "training", "rows", "summary", "figures"}``.
    """
    from dkmpc.control.presets import tilt_limit_rad
    from dkmpc.experiments.learning_report import learning_figures, learning_markdown, summarize
    from dkmpc.machine import machine_facts

    machine = machine_facts()  # first: its load average is the one the run started under
    started_s = time.time()
    out = prepare_out(out_dir)
    # the run's first write: an earlier run's files (--force) go now, before the workers write theirs
    plan_facts = _plan_dict(plan)
    write_text(out / "plan.json", json.dumps(jsonable(plan_facts), indent=2) + "\n")
    run = {"backend": backend, "workers": workers, "address": address, "progress": progress}
    worlds = draw_worlds(plan.profile, plan.seeds, plan.ranges)
    (out / "data").mkdir(exist_ok=True)
    (out / "models").mkdir(exist_ok=True)
    most = plan.flights_for(max(plan.minutes))
    data = [
        DataJob(s, w, most, str(out / "data" / f"vehicle-{s}.npz"), plan.flight_s) for s, w in zip(plan.seeds, worlds)
    ]
    run_jobs(simulate_job, data, desc="vehicles simulated", unit="vehicle", **run)
    train = {
        (d.seed, m, kind): TrainJob(
            kind,
            d.path,
            plan.flights_for(m),
            str(out / "models" / f"vehicle-{d.seed}-{m:g}min-{kind}.safetensors"),
            plan.profile,
            plan.dkmpc_settings if kind == "dkmpc" else plan.residual_settings,
        )
        for d in data
        for m in plan.minutes
        for kind in LEARNED
    }
    trained = run_jobs(train_job, list(train.values()), desc="models trained", unit="model", **run)
    adopt_new_files(out, started_s)  # the data and models the workers wrote are this run's files
    fly = []
    for d, world in zip(data, worlds):
        tilt = min(tilt_limit_rad(true_vehicle(world, d.seed)), tilt_limit_rad(plan.profile))
        cases = itertools.product(plan.paths, plan.speeds_m_s, plan.conditions, plan.horizons)
        for path, speed, cond, h in cases:
            base = {
                "seed": d.seed,
                "world": world,
                "path": path,
                "peak_speed_m_s": speed,
                "condition": cond,
                "horizon": h,
                "tilt_rad": tilt,
                "run_s": plan.run_s,
            }
            fly += [FlyJob(controller=name, minutes=None, model=None, **base) for name in ("nmpc_fast", "nmpc_oracle")]
            fly += [
                FlyJob(controller=kind, minutes=m, model=train[d.seed, m, kind].out, **base)
                for m in plan.minutes
                for kind in LEARNED
            ]
    rows = run_jobs(fly_job, fly, desc="flights", **run)
    summary = summarize(rows)
    figures = [save_figure(fig, out, name) for name, fig in learning_figures(rows, summary, plan)]
    vehicles = [
        {
            "seed": d.seed,
            "scales": {f.name: getattr(w, f.name) for f in dataclasses.fields(plan.ranges)},
            "thrust_to_weight": true_vehicle(w, d.seed).thrust_to_weight,
            "data": d.path,
        }
        for d, w in zip(data, worlds)
    ]
    metrics = write_metrics(
        out,
        {
            "machine": machine,
            "task": "learning",
            "plan": plan_facts,
            "vehicles": vehicles,
            "training": trained,
            "rows": rows,
            "summary": summary,
            "figures": figures,
        },
    )
    write_text(out / "report.md", learning_markdown(metrics))
    return metrics


def _plan_dict(plan: LearningPlan) -> dict:
    d = {f.name: getattr(plan, f.name) for f in dataclasses.fields(plan) if f.name != "profile"}
    d["profile"] = plan.profile.name
    d["ranges"] = dataclasses.asdict(plan.ranges)
    d["path_sizes_m"] = dict(PATH_SIZES_M)
    return d
