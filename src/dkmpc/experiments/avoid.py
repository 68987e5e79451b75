"""Reach a goal while moving spheres cross the path; zero collisions is the goal.

Obstacle futures are known to obstacle-aware controllers (``set_obstacles``),
as the paper assumes (``prediction="known"``); ``"constant_velocity"`` gives
them only the current centre and a one-step velocity estimate. Controllers
without ``set_obstacles`` fly the reference blind (the baseline that shows the
obstacles really are in the way). Clearances include the vehicle radius
(default: the plant vehicle's radius, arm length + rotor radius).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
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
from dkmpc.plots.closed_loop_plots import plot_clearance, plot_path_3d, plot_states_vs_time
from dkmpc.sim.obstacles import ObstacleSet
from dkmpc.sim.references import Reference
from dkmpc.sim.scenarios import AVOID_GOAL, AVOID_SCENARIOS, AVOID_START, avoid_scenario

START, GOAL = AVOID_START, AVOID_GOAL
GOAL_TOL_M = 0.1
SCENARIOS = AVOID_SCENARIOS
#: The scenario builder (sim.scenarios: the C export replays the same scenarios).
build_scenario = avoid_scenario


def default_vehicle_radius(plant_factory: PlantFactory) -> float:
    """The plant's vehicle radius, arm length + rotor radius [m]."""
    return plant_factory().vehicle.radius_m


def avoid(
    controllers: Mapping[str, ControllerFactory],
    plant_factory: PlantFactory,
    out_dir: str | Path,
    *,
    horizon: int = 10,
    scenarios: Sequence[str] = tuple(SCENARIOS),
    duration_s: float = 10.0,
    prediction: str = "known",
    vehicle_radius_m: float | None = None,
    seed: int = 0,
    progress: bool = False,
    build: Callable[..., tuple[Reference, ObstacleSet]] = build_scenario,
) -> dict:
    """Fly each scenario with every controller; report clearance, collisions and goal reach.

    Writes ``metrics.json`` and per scenario ``avoid_<name>_3d.png``,
    ``avoid_<name>_clearance.png`` and ``avoid_<name>.png`` (x, y, z vs time).

    Returns:
        ``{"task", "horizon", "scenarios": {name: {controller: metrics + goal_error_m,
        reached_goal}}, "figures"}``.
    """
    out = prepare_out(out_dir)
    dt_s = plant_factory().dt_s
    radius = default_vehicle_radius(plant_factory) if vehicle_radius_m is None else float(vehicle_radius_m)
    per, figures = {}, []
    for sname in scenarios:
        ref, obstacles = build(sname, duration_s, dt_s, prediction)
        results = fly_all(
            controllers,
            plant_factory,
            ref,
            hover_at(ref),
            horizon=horizon,
            duration_s=ref.duration_s,
            seed=seed,
            obstacles=obstacles,
            vehicle_radius_m=radius,
            progress=progress,
        )
        metrics = per_controller_metrics(results)
        for cname, res in results.items():
            err = float(np.linalg.norm(res.x[-1, :3] - np.asarray(GOAL)))
            metrics[cname]["goal_error_m"] = err
            metrics[cname]["reached_goal"] = bool(err < GOAL_TOL_M and not res.crashed)
        per[sname] = metrics
        figures.append(save_figure(plot_path_3d(results, f"Obstacle avoidance: {sname}"), out, f"avoid_{sname}_3d"))
        figures.append(
            save_figure(plot_clearance(results, f"Obstacle clearance: {sname}"), out, f"avoid_{sname}_clearance")
        )
        figures.append(
            save_figure(
                plot_states_vs_time(results, ("px", "py", "pz"), f"Obstacle avoidance: {sname}"), out, f"avoid_{sname}"
            )
        )
    return write_metrics(
        out,
        {
            "task": "avoid",
            "horizon": horizon,
            "prediction": prediction,
            "vehicle_radius_m": radius,
            "scenarios": per,
            "figures": figures,
        },
        world=plant_factory,
    )
