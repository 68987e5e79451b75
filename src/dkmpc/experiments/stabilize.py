"""Point stabilization: raw (or smoothed) steps of target position and yaw."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from dkmpc.experiments.common import (
    ControllerFactory,
    PlantFactory,
    fly_all,
    hover_at,
    per_controller_metrics,
    prepare_out,
    save_figure,
    write_metrics,
)
from dkmpc.plots.closed_loop_plots import plot_path_3d, plot_stabilization
from dkmpc.sim.references import step_sequence
from dkmpc.sim.scenarios import STEP_TARGETS

#: Start, then 1 m steps in x, y, z, then a 45 deg yaw step: ``[px, py, pz, yaw]``.
DEFAULT_TARGETS = STEP_TARGETS  # the set-points (sim.scenarios: the C export replays them too)


def stabilize(
    controllers: Mapping[str, ControllerFactory],
    plant_factory: PlantFactory,
    out_dir: str | Path,
    *,
    horizon: int = 10,
    hold_s: float = 4.0,
    targets=DEFAULT_TARGETS,
    smooth_s: float = 0.0,
    seed: int = 0,
    progress: bool = False,
) -> dict:
    """Fly every controller through a sequence of set-point steps.

    Writes ``metrics.json``, ``stabilize.png`` (x, y, z, roll, yaw vs time) and
    ``stabilize_path.png`` into ``out_dir``.

    Args:
        controllers: name -> factory ``f(horizon) -> Controller``.
        plant_factory: ``() -> Plant``.
        out_dir: output folder (created).
        horizon: MPC horizon [steps].
        hold_s: time per set-point [s]; the run lasts ``len(targets) * hold_s``.
        targets: ``(N, 4)`` set-points ``[px, py, pz, yaw]``; the first is the start.
        smooth_s: 0 for raw steps, else the septic blend time [s].
        seed: plant seed.

    Returns:
        ``{"task", "horizon", "reference", "controllers": {name: metrics}, "figures"}``.
    """
    out = prepare_out(out_dir)
    ref = step_sequence(np.asarray(targets, float), hold_s, plant_factory().dt_s, smooth_s)
    results = fly_all(
        controllers,
        plant_factory,
        ref,
        hover_at(ref),
        horizon=horizon,
        duration_s=ref.duration_s,
        seed=seed,
        progress=progress,
    )
    figures = [
        save_figure(
            plot_stabilization(results, f"Point stabilization ({'raw' if smooth_s == 0 else 'smoothed'} steps)"),
            out,
            "stabilize",
        ),
        save_figure(plot_path_3d(results, "Point stabilization: flight path"), out, "stabilize_path"),
    ]
    return write_metrics(
        out,
        {
            "task": "stabilize",
            "horizon": horizon,
            "reference": ref.kind,
            "hold_s": hold_s,
            "smooth_s": smooth_s,
            "targets": np.asarray(targets, float),
            "controllers": per_controller_metrics(results),
            "figures": figures,
        },
        world=plant_factory,
    )
