"""The main job: data -> model -> evaluation -> every task -> report.

``dkmpc demo`` runs a reduced version in minutes on 2 cores; ``dkmpc reproduce``
runs the full size with the ``paper`` and ``default`` presets side by side.
Everything DK-MPC flies is closed-loop on the true plant (RotorPy), never on the
learned model; training and evaluation flights are disjoint whole flights.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from dkmpc.experiments.common import jsonable, prepare_out
from dkmpc.experiments.setup import (
    AVOID_MAX_OBSTACLES,
    ControllerSpec,
    DkmpcFactory,
    PlantSpec,
    dkmpc_factory,
    shipped_model_path,
)

#: Name of DK-MPC on the shipped default model in the demo's results.
SHIPPED_NAME = "dkmpc_shipped"


@dataclass(frozen=True)
class DemoConfig:
    """Sizes of one pipeline run.

    Attributes:
        flights, flight_s: simulated dataset size (flights x seconds each).
        presets: model presets to train; the first one flies the tasks. Empty
            with ``shipped_model``: fly the shipped model.
        shipped_model: use the model shipped in the package instead of training.
        controllers: controllers flown in every task.
        horizon: MPC horizon of the single-horizon tasks [steps].
        sweep_horizons: horizons of the sweep.
        hold_s: time per set-point of the stabilize task [s].
        track_s, target_s, avoid_s, sweep_s: durations of the track (per path),
            moving-target, avoid (per scenario) and sweep (per run) tasks [s].
        eval_horizons: open-loop prediction horizons [steps].
    """

    flights: int = 24
    flight_s: float = 30.0
    presets: tuple[str, ...] = ("fast",)
    shipped_model: bool = False
    controllers: tuple[str, ...] = ("dkmpc", "nmpc_fast", "se3")
    horizon: int = 10
    sweep_horizons: tuple[int, ...] = (5, 15, 25)
    hold_s: float = 3.5
    track_s: float = 10.0
    target_s: float = 10.0
    avoid_s: float = 10.0
    sweep_s: float = 7.0
    eval_horizons: tuple[int, ...] = (1, 10, 25, 50, 100)
    tasks: tuple[str, ...] = ("stabilize", "track", "moving_target", "avoid", "sweep")

    @classmethod
    def demo(cls, shipped_model: bool = False) -> DemoConfig:
        """The reduced run behind ``make demo``."""
        cfg = cls()
        return replace(cfg, shipped_model=True, presets=()) if shipped_model else cfg

    @classmethod
    def reproduce(cls) -> DemoConfig:
        """The full-size run: more data, paper and default presets, all controllers, every horizon."""
        return cls(
            flights=80,
            flight_s=40.0,
            presets=("default", "paper"),
            controllers=("dkmpc", "nmpc_fast", "nmpc_ipopt", "se3"),
            horizon=10,
            sweep_horizons=(5, 10, 15, 20, 25),
            hold_s=5.0,
            track_s=14.0,
            target_s=15.0,
            sweep_s=10.0,
        )


def _stage(name: str) -> float:
    print(f"[dkmpc demo] {name} ...", file=sys.stderr, flush=True)
    return time.perf_counter()


def _train_models(cfg: DemoConfig, data_path: Path, out: Path, seed: int) -> dict[str, Path]:
    from dkmpc.data.loaders import load_flights
    from dkmpc.koopman.config import preset
    from dkmpc.koopman.fit import fit_from_flights
    from dkmpc.koopman.io import save_model

    if cfg.shipped_model:
        return {"shipped": shipped_model_path()}
    fs = load_flights(data_path)
    models = {}
    for name in cfg.presets:
        t0 = _stage(f"training the '{name}' preset")
        kcfg = preset(name).replace(seed=seed)
        fit = fit_from_flights(fs, kcfg, progress=True)
        models[name] = save_model(
            out / "models" / f"{name}.safetensors",
            fit.model,
            training=kcfg.train,
            history=fit.result.history,
            extra_meta={"preset": name, "data_file": str(data_path)},
        )
        print(
            f"  {name}: {fit.result.train_time_s:.0f} s, best epoch {fit.result.best_epoch}"
            f" ({time.perf_counter() - t0:.0f} s with set-up)",
            file=sys.stderr,
        )
    return models


def run_demo(out_dir: str | Path, cfg: DemoConfig, *, seed: int = 0) -> dict[str, Any]:
    """Run the whole pipeline into ``out_dir`` and write ``report.md``/``report.html``.

    Returns:
        The summary written to ``out_dir/summary.json``.
    """
    from dkmpc.data.loaders import save_flights
    from dkmpc.experiments import avoid, moving_target, stabilize, sweep, track
    from dkmpc.experiments.evaluation import evaluate_model_file
    from dkmpc.experiments.report import write_report
    from dkmpc.fileio import save_figure, write_text
    from dkmpc.machine import machine_facts
    from dkmpc.plots.data_plots import data_figures
    from dkmpc.sim.datagen import simulate_flights

    out = prepare_out(out_dir)
    t_start = time.perf_counter()
    # the machine first: its load average is the one the run started under (docs/RESULTS.md prints it)
    summary: dict[str, Any] = {"machine": machine_facts(), "config": jsonable(cfg.__dict__), "seed": seed}
    summary["timings_s"] = {}

    t0 = _stage(f"simulating {cfg.flights} flights x {cfg.flight_s:.0f} s on RotorPy")
    fs = simulate_flights(cfg.flights, cfg.flight_s, seed, progress=True)
    data_path = save_flights(fs, out / "data" / "flights.npz")
    for name, fig in data_figures(fs).items():
        save_figure(fig, out / "data" / f"{name}.png")
    summary["data"] = {
        "file": str(data_path),
        "flights": len(fs),
        "samples": fs.samples,
        "minutes": fs.samples * fs.dt_s / 60.0,
        "redrawn": fs.meta.get("redrawn", []),
    }
    summary["timings_s"]["simulate"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    models = _train_models(cfg, data_path, out, seed)
    summary["timings_s"]["train"] = time.perf_counter() - t0

    t0 = _stage("evaluating open-loop prediction on held-out flights")
    summary["evaluation"] = {}
    for name, path in models.items():
        m = evaluate_model_file(path, data_path, out / "evaluate" / name, horizons=cfg.eval_horizons)
        summary["evaluation"][name] = m
    summary["timings_s"]["evaluate"] = time.perf_counter() - t0

    flown = next(iter(models.values()))
    summary["flown_model"] = str(flown)
    spec = ControllerSpec(names=cfg.controllers, model_path=str(flown))
    ctrl = spec.factories()
    avoid_ctrl = spec.factories(max_obstacles=AVOID_MAX_OBSTACLES)
    if not cfg.shipped_model and "dkmpc" in cfg.controllers:
        # fly the shipped default model beside the one just trained, so the report shows both
        ctrl[SHIPPED_NAME] = dkmpc_factory(None)
        avoid_ctrl[SHIPPED_NAME] = dkmpc_factory(None, obstacles=True)
    if "dkmpc" in cfg.controllers:
        # every other model trained here flies beside: with DK-MPC's settings, and the paper's model also
        # with the paper's own cost (Eq. 12: the 'paper' DK-MPC preset)
        for name, path in list(models.items())[1:]:
            ctrl[f"dkmpc_{name}"] = DkmpcFactory(path)
            if name == "paper":
                ctrl["dkmpc_paper_eq12"] = DkmpcFactory(path, preset="paper")
    plant = PlantSpec().factory()
    tasks_out = out / "tasks"
    summary["tasks"] = {}
    runners = {
        "stabilize": lambda: stabilize.stabilize(
            ctrl, plant, tasks_out / "stabilize", horizon=cfg.horizon, hold_s=cfg.hold_s, seed=seed, progress=True
        ),
        "track": lambda: track.track(
            ctrl, plant, tasks_out / "track", horizon=cfg.horizon, duration_s=cfg.track_s, seed=seed, progress=True
        ),
        "moving_target": lambda: moving_target.moving_target(
            ctrl,
            plant,
            tasks_out / "moving_target",
            horizon=cfg.horizon,
            duration_s=cfg.target_s,
            seed=seed,
            progress=True,
        ),
        "avoid": lambda: avoid.avoid(
            avoid_ctrl,
            plant,
            tasks_out / "avoid",
            horizon=cfg.horizon,
            duration_s=cfg.avoid_s,
            seed=seed,
            progress=True,
        ),
        "sweep": lambda: sweep.sweep(
            ctrl,
            plant,
            tasks_out / "sweep",
            horizons=cfg.sweep_horizons,
            duration_s=cfg.sweep_s,
            seed=seed,
            progress=True,
        ),
    }
    for task in cfg.tasks:
        t0 = _stage(f"flying task '{task}' ({', '.join(avoid_ctrl if task == 'avoid' else ctrl)})")
        summary["tasks"][task] = runners[task]()
        summary["timings_s"][task] = time.perf_counter() - t0

    summary["timings_s"]["total"] = time.perf_counter() - t_start
    write_text(out / "summary.json", json.dumps(jsonable(summary), indent=2))
    write_report(out, summary)
    print(f"[dkmpc demo] done in {summary['timings_s']['total']:.0f} s", file=sys.stderr)
    return summary
