"""Follow a target whose path the controller does not know in advance."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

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
from dkmpc.plots.closed_loop_plots import plot_path_3d, plot_tracking
from dkmpc.sim.references import MovingTarget, Reference
from dkmpc.sim.scenarios import TARGET_START_OFFSET_M, target_path


def moving_target(
    controllers: Mapping[str, ControllerFactory],
    plant_factory: PlantFactory,
    out_dir: str | Path,
    *,
    horizon: int = 10,
    duration_s: float = 15.0,
    path: Reference | None = None,
    start_offset_m: tuple = TARGET_START_OFFSET_M,
    seed: int = 0,
    progress: bool = False,
) -> dict:
    """Chase a target: the controller sees only its current position and velocity.

    The window each step is the target's current state extrapolated at constant
    velocity (:class:`~dkmpc.sim.references.MovingTarget`); the run is scored
    against where the target really went. Writes ``metrics.json``,
    ``moving_target.png`` and ``moving_target_3d.png``.

    Args:
        controllers: name -> factory ``f(horizon) -> Controller``.
        plant_factory: ``() -> Plant``.
        out_dir: output folder (created).
        horizon: MPC horizon [steps].
        duration_s: run length [s] (the default path's length too).
        path: the target's hidden path (default :func:`~dkmpc.sim.scenarios.target_path`).
        start_offset_m: vehicle start relative to the target's start [m].
        seed: plant seed.

    Returns:
        ``{"task", "horizon", "controllers": {name: metrics}, "figures"}``.
    """
    out = prepare_out(out_dir)
    dt_s = plant_factory().dt_s
    target = MovingTarget(path if path is not None else target_path(duration_s, dt_s))
    results = fly_all(
        controllers,
        plant_factory,
        target,
        hover_at(target, start_offset_m),
        horizon=horizon,
        duration_s=min(duration_s, target.duration_s),
        seed=seed,
        progress=progress,
    )
    figures = [
        save_figure(plot_tracking(results, "Moving target (reference = true target)"), out, "moving_target"),
        save_figure(plot_path_3d(results, "Moving target: flight path"), out, "moving_target_3d"),
    ]
    return write_metrics(
        out,
        {
            "task": "moving_target",
            "horizon": horizon,
            "reference": target.kind,
            "controllers": per_controller_metrics(results),
            "figures": figures,
        },
        world=plant_factory,
    )
