"""The few names a script needs, in one place (re-exported by ``dkmpc``).

A controller is a :class:`~dkmpc.control.base.Pilot` (the controller and the estimator that feeds it),
made by :func:`pilot` by its name as on the command line; the plant is RotorPy's
(:class:`~dkmpc.plant.rotorpy_plant.RotorPyPlant`); a reference is a built-in path or a CSV;
:func:`simulate` flies one on the other in the closed loop and :func:`metrics` scores the flight.
"""

from __future__ import annotations

import os

import numpy as np

from dkmpc.control.base import Pilot
from dkmpc.data.loaders import load_flights
from dkmpc.errors import ConfigError, DkmpcError
from dkmpc.experiments.setup import CONTROLLER_NAMES, ControllerSpec, DkmpcFactory, PlantSpec, shipped_model_path
from dkmpc.koopman.io import load_numpy_model
from dkmpc.plant.profiles import vehicle_profile
from dkmpc.plant.rotorpy_plant import RotorPyPlant
from dkmpc.plant.vehicle import Vehicle
from dkmpc.sim.closed_loop import ClosedLoopResult, run_closed_loop
from dkmpc.sim.metrics import metrics_dict as metrics
from dkmpc.sim.references import Reference, circle, figure_eight, from_csv, helix, lissajous, step_sequence
from dkmpc.sim.scenarios import hover_at

__all__ = [
    "CONTROLLER_NAMES",
    "ClosedLoopResult",
    "ConfigError",
    "DkmpcError",
    "Pilot",
    "PlantSpec",
    "Reference",
    "RotorPyPlant",
    "Vehicle",
    "circle",
    "figure_eight",
    "from_csv",
    "helix",
    "lissajous",
    "load_flights",
    "load_numpy_model",
    "metrics",
    "pilot",
    "shipped_model_path",
    "simulate",
    "step_sequence",
    "vehicle",
]

#: A vehicle by profile name or TOML file (:func:`~dkmpc.plant.profiles.vehicle_profile`).
vehicle = vehicle_profile


def pilot(
    name: str,
    horizon: int = 10,
    *,
    model: str | os.PathLike | None = None,
    vehicle: Vehicle | str | None = None,
    integral: bool = True,
    observer: bool = True,
) -> Pilot:
    """A controller by its command-line name (:data:`CONTROLLER_NAMES`), set up as the experiments fly it.

    Args:
        name: ``"dkmpc"``, ``"nmpc_fast"`` (NMPC, real-time iteration), ``"nmpc_ipopt"``, ``"nmpc_residual"``
            (NMPC-RTI with a learned acceleration residual) or ``"se3"``.
        horizon: the MPC horizon [steps] (SE3 has none).
        model: DK-MPC's model file (default: the shipped model); for ``nmpc_residual`` the residual's
            (``dkmpc train --preset nmpc-residual``).
        vehicle: what the controller believes (a profile name, a TOML file or a :class:`Vehicle`; default:
            DK-MPC's model's own vehicle, else the Pelican). A DK-MPC model of another vehicle is refused.
        integral, observer: DK-MPC's and NMPC's integral action and disturbance observer (on by default).

    Raises:
        ConfigError: an unknown name, a horizon out of range, a model of another vehicle.
    """
    if name not in CONTROLLER_NAMES:
        raise ConfigError(f"controller {name!r}: expected one of {list(CONTROLLER_NAMES)}")
    model_path = None if model is None else str(model)
    if name == "dkmpc":  # the factory loads the model once and, without a vehicle, flies it by its own
        believed = None if vehicle is None else vehicle_profile(vehicle)
        return DkmpcFactory(model_path, integral=integral, vehicle=believed, observer=observer)(int(horizon))
    spec = ControllerSpec(
        names=(name,),
        model_path=model_path if name != "nmpc_residual" else None,
        residual_model=model_path if name == "nmpc_residual" else None,
        integral=integral,
        observer=observer,
        vehicle=vehicle_profile(vehicle or "pelican"),
    )
    return spec.factories()[name](int(horizon))


def simulate(
    plant,
    pilot: Pilot,
    reference: Reference,
    *,
    duration_s: float | None = None,
    x0: np.ndarray | None = None,
    seed: int = 0,
    progress: bool = False,
) -> ClosedLoopResult:
    """Fly ``pilot`` on ``plant`` along ``reference`` in the closed loop (the experiments' one loop).

    Args:
        plant: the true plant (:class:`RotorPyPlant`, or any :class:`~dkmpc.plant.base.Plant`).
        pilot: the controller and its estimator (:func:`pilot`).
        reference: what to follow (its ``dt_s`` must be the plant's).
        duration_s: flight time [s] (default: the reference's).
        x0: ``(12,)`` initial state (default: hovering at the reference's start).
        seed: seeds the run's Generator (sensor noise, gusts of a world that has them).
        progress: a progress bar on stderr.

    Returns:
        The flight (states, commands, statuses, times); :func:`metrics` scores it.
    """
    res = run_closed_loop(
        plant,
        pilot.controller,
        reference,
        hover_at(reference) if x0 is None else np.asarray(x0, dtype=float),
        estimator=pilot.estimator,
        duration_s=reference.duration_s if duration_s is None else float(duration_s),
        rng=np.random.default_rng(seed),
        name=type(pilot.controller).__name__,
        progress=progress,
    )
    res.tilt_limit_rad = pilot.tilt_limit_rad
    return res
