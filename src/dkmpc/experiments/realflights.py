"""Fly a model learned from real Crazyflie logs on the simulated Crazyflie (RotorPy), in closed loop.

The model (trained on the brushed Crazyflie's micro-SD logs, docs/REAL_FLIGHTS.md) flies
``RotorPyPlant(CRAZYFLIE)`` with DK-MPC at settings for that vehicle
(:func:`dkmpc.control.presets.dkmpc_config` with ``vehicle=CRAZYFLIE``): a hover, a circle and a
figure-eight scaled to the Crazyflie (radius about 0.5 m, 0.5 m above a floor at 0 m), from hover at
each path's start. RotorPy's SE3 controller with the Crazyflie's constants flies the same paths as a
reference.

What this shows and what it cannot: the controller, the model contract and the model's learned
dynamics work together on a vehicle of the Crazyflie's size and constants. It is not the
vehicle: RotorPy's Crazyflie is a first-principles model with its own thrust and torque
coefficients (its hover speed is about 1,924 rad/s, the logs' vehicle hovered at about 2,070),
perfect state feedback and no motor differences, so the model flies a plant it was not trained on
and the closed loop's feedback absorbs the mismatch.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dkmpc.errors import ConfigError
from dkmpc.experiments.common import (
    ControllerFactory,
    PlantFactory,
    prepare_out,
    write_metrics,
)
from dkmpc.experiments.track import fly_references
from dkmpc.plant.profiles import vehicle_profile
from dkmpc.plant.vehicle import Vehicle
from dkmpc.sim.closed_loop import Arena
from dkmpc.sim.references import Reference, circle, figure_eight
from dkmpc.state import NX, POS

#: Height of the paths above the floor (which is at 0 m) [m].
HEIGHT_M = 0.5
#: Path name -> ``(duration_s, dt_s) -> Reference``: the Crazyflie's paths (radius 0.5 m, 0.5 m/s).
PATHS = {
    "hover": lambda d, dt: hover_reference((0.0, 0.0, HEIGHT_M), d, dt),
    "circle": lambda d, dt: circle(0.5, 0.5, (0.0, 0.0, HEIGHT_M), duration_s=d, dt_s=dt),
    "figure_eight": lambda d, dt: figure_eight(0.5, 0.5, (0.0, 0.0, HEIGHT_M), duration_s=d, dt_s=dt),
}
#: The flight volume: a 4 m x 4 m room, 2 m high, floor at 0 m.
ARENA = Arena(lo_m=(-2.0, -2.0, 0.0), hi_m=(2.0, 2.0, 2.0))


def hover_reference(position_m: Sequence[float], duration_s: float, dt_s: float) -> Reference:
    """Hold ``position_m`` (3,) level, yaw 0, at rest for ``duration_s``."""
    if duration_s <= 0 or dt_s <= 0:
        raise ConfigError(f"hover needs duration_s > 0 and dt_s > 0; found {duration_s}, {dt_s}")
    x = np.zeros(NX)
    x[POS] = np.asarray(position_m, float)
    return Reference(np.tile(x, (round(duration_s / dt_s) + 1, 1)), dt_s, "hover")


def crazyflie_plant_factory(aero: bool = True, vehicle: Vehicle | None = None) -> PlantFactory:
    """The true plant: RotorPy flying ``vehicle`` (default the brushed Crazyflie), a fresh plant per call."""
    from dkmpc.experiments.setup import PlantSpec
    from dkmpc.plant.profiles import CRAZYFLIE

    return PlantSpec(aero=aero, vehicle=vehicle or CRAZYFLIE).factory()


def crazyflie_controllers(
    model_path: str | Path,
    overrides: Mapping[str, Any] | None = None,
    *,
    se3: bool = True,
    vehicle: Vehicle | None = None,
) -> dict[str, ControllerFactory]:
    """``{"dkmpc": ..., "se3": ...}`` factories for ``vehicle`` (default the brushed Crazyflie): DK-MPC on
    the model file as the ``default`` preset flies it on that vehicle (its envelope and integral action,
    ``overrides`` on top), and RotorPy's SE3 with the vehicle's constants."""
    from dkmpc.experiments.setup import ControllerSpec
    from dkmpc.plant.profiles import CRAZYFLIE

    names = ("dkmpc", "se3") if se3 else ("dkmpc",)
    spec = ControllerSpec(
        names=names, model_path=str(model_path), dkmpc=dict(overrides or {}), vehicle=vehicle or CRAZYFLIE
    )
    return spec.factories()


def fly_real_model(
    model_path: str | Path,
    out_dir: str | Path,
    *,
    horizon: int = 10,
    paths: Sequence[str] = tuple(PATHS),
    duration_s: float = 12.0,
    overrides: Mapping[str, Any] | None = None,
    se3: bool = True,
    aero: bool = True,
    seed: int = 0,
    progress: bool = False,
) -> dict:
    """Fly the model on RotorPy's Crazyflie along each path; write ``metrics.json`` and figures.

    Args:
        model_path: a model file trained on Crazyflie flights.
        out_dir: output folder (created): ``metrics.json``, ``realflight_<path>.png`` (x, y, z,
            roll against time) and ``realflight_<path>_3d.png``.
        horizon: DK-MPC horizon [steps].
        paths: names from :data:`PATHS`.
        duration_s: length of each path [s].
        overrides: :class:`~dkmpc.control.dkmpc.latent_config.LatentMPCConfig` fields over the preset.
        se3: fly RotorPy's SE3 controller too.
        aero: RotorPy's aerodynamic wrench on the plant.
        seed: plant seed.

    Returns:
        ``{"task": "realflights", "horizon", "vehicle", "model", "dkmpc_overrides", "paths":
        {path: {controller: metrics}}, "figures"}`` (as written).
    """
    from dkmpc.koopman.io import model_info

    unknown = [p for p in paths if p not in PATHS]
    if unknown:
        raise ConfigError(f"unknown path(s) {unknown}; expected some of {sorted(PATHS)}")
    info = model_info(model_path)
    flown_by = (info.get("vehicle") or {}).get("name")
    if flown_by not in ("crazyflie", "crazyflie-brushless"):
        raise ConfigError(f"{model_path}: a model of {flown_by!r}; this flies a Crazyflie (brushed or brushless)")
    vehicle = vehicle_profile(flown_by)
    out = prepare_out(out_dir)
    plant_factory = crazyflie_plant_factory(aero, vehicle)
    controllers = crazyflie_controllers(model_path, overrides, se3=se3, vehicle=vehicle)
    dt_s = plant_factory().dt_s
    refs = {name: PATHS[name](duration_s, dt_s) for name in paths}
    per_path, figures = fly_references(
        controllers,
        plant_factory,
        refs,
        out,
        horizon=horizon,
        seed=seed,
        progress=progress,
        title="RotorPy Crazyflie, model from real logs",
        prefix="realflight",
        arena=ARENA,
    )
    return write_metrics(
        out,
        {
            "task": "realflights",
            "horizon": horizon,
            "vehicle": f"{vehicle.name} (RotorPy)",
            "model": str(model_path),
            "dkmpc_overrides": dict(overrides or {}),
            "paths": per_path,
            "figures": figures,
        },
    )
