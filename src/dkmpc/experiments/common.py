"""What every experiment shares: flying several controllers, writing metrics and figures.

An experiment takes ``controllers``: a mapping name -> factory ``f(horizon) ->
Pilot`` (a controller and its estimator; a factory may ignore the horizon, as the
SE3 baseline does) and a
``plant_factory() -> Plant``; every controller flies a fresh plant seeded with the
same ``seed``, so all see the same disturbances (gusts, sensor noise). A
:class:`World` is a plant factory that also carries the signal chain (sensors,
measurement and actuation delay, :class:`~dkmpc.sim.world.SignalChain`) every
controller flies through; a plain factory flies with perfect sensors and no delay.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from dkmpc.control.base import Pilot
from dkmpc.fileio import save_figure as save_figure_file
from dkmpc.fileio import write_text
from dkmpc.koopman.ranges import excess_line, flight_columns, range_excess
from dkmpc.plant.base import Plant
from dkmpc.sim.closed_loop import Arena, ClosedLoopResult, run_closed_loop
from dkmpc.sim.metrics import metrics_dict
from dkmpc.sim.obstacles import ObstacleSet
from dkmpc.sim.references import Reference
from dkmpc.sim.scenarios import hover_at as hover_at
from dkmpc.sim.world import SignalChain
from dkmpc.state import VEL

ControllerFactory = Callable[[int], Pilot]
PlantFactory = Callable[[], Plant]
METRICS_FILE = "metrics.json"


@dataclass(frozen=True)
class World:
    """A plant factory and the signal chain between its plants and every controller.

    Attributes:
        plant_factory: ``() -> Plant``, a fresh plant per call.
        signals: sensors and delays (default: none).
    """

    plant_factory: PlantFactory
    signals: SignalChain = field(default_factory=SignalChain)

    def __call__(self) -> Plant:
        """A fresh plant."""
        return self.plant_factory()


def signals_of(plant_factory: PlantFactory) -> SignalChain:
    """The signal chain of a :class:`World`; none for a plain plant factory."""
    return plant_factory.signals if isinstance(plant_factory, World) else SignalChain()


def start_on(reference: Reference) -> np.ndarray:
    """``(12,)`` level state at the reference's first position, yaw and velocity: a reference that starts
    moving is joined on the move, as a vehicle flying onto it would (one that starts at rest:
    :func:`hover_at`)."""
    x0 = hover_at(reference)
    x0[VEL] = reference.states(1)[0][VEL]
    return x0


def fly_pilot(
    pilot: Pilot,
    plant_factory: PlantFactory,
    reference: Reference,
    x0: np.ndarray,
    *,
    seed: int,
    name: str,
    duration_s: float | None = None,
    progress: bool = False,
    **loop: Any,
) -> ClosedLoopResult:
    """Fly ``pilot`` on a fresh plant of ``plant_factory`` along ``reference`` from ``x0``, through the world's
    signal chain (:func:`signals_of`) with a Generator seeded with ``seed``; the result records the pilot's
    tilt limit and, for a pilot flying by a learned model, where the flight left its training range.
    ``loop``: more of :func:`~dkmpc.sim.closed_loop.run_closed_loop`'s keywords (obstacles, arena, ...)."""
    res = run_closed_loop(
        plant_factory(),
        pilot.controller,
        reference,
        x0,
        estimator=pilot.estimator,
        duration_s=reference.duration_s if duration_s is None else duration_s,
        rng=np.random.default_rng(seed),
        signals=signals_of(plant_factory),
        name=name,
        progress=progress,
        **loop,
    )
    res.tilt_limit_rad = pilot.tilt_limit_rad
    res.backend = pilot.backend
    if pilot.training_range:
        res.range_excess = range_excess(pilot.training_range, flight_columns(res.x, res.u, res.rotor_speeds))
    return res


def fly_all(
    controllers: Mapping[str, ControllerFactory],
    plant_factory: PlantFactory,
    reference: Reference,
    x0: np.ndarray,
    *,
    horizon: int,
    duration_s: float,
    seed: int,
    obstacles: ObstacleSet | None = None,
    vehicle_radius_m: float = 0.0,
    arena: Arena | None = None,
    progress: bool = False,
) -> dict[str, ClosedLoopResult]:
    """Fly every controller (built at ``horizon``) on a fresh plant along ``reference``, each through the
    world's signal chain (:func:`signals_of`) with a Generator seeded with ``seed``; a run whose pilot
    flies by a learned model records where the flight left that model's training range
    (``range_excess``)."""
    out = {}
    for name, factory in controllers.items():
        out[name] = fly_pilot(
            factory(horizon),
            plant_factory,
            reference,
            x0,
            seed=seed,
            name=name,
            duration_s=duration_s,
            progress=progress,
            obstacles=obstacles,
            vehicle_radius_m=vehicle_radius_m,
            arena=arena or Arena(),
        )
    return out


def runs_in(metrics: Mapping) -> list[Mapping]:
    """Every run's metrics in a task's ``metrics``, nested anywhere: the mappings that name a ``controller``."""
    found: list[Mapping] = []

    def walk(node) -> None:
        if isinstance(node, Mapping):
            if "controller" in node:
                found.append(node)
                return
            for v in node.values():
                walk(v)
        elif isinstance(node, (list, tuple)):
            for v in node:
                walk(v)

    walk(metrics)
    return found


def range_warnings(metrics: Mapping) -> list[str]:
    """One warning line per run in a task's ``metrics`` (:func:`runs_in`) whose flight left its model's
    training range (the run's ``range_excess``)."""
    lines = []
    for r in runs_in(metrics):
        if r.get("range_excess"):
            subject = f"{r['controller']} on {r.get('reference', 'its reference')}: the flight's states"
            lines.append(excess_line(list(r["range_excess"]), subject))
    return lines


def solver_warnings(metrics: Mapping) -> list[str]:
    """One line per run in a task's ``metrics`` (:func:`runs_in`) whose solver failed on more than
    :data:`~dkmpc.sim.metrics.MAX_SOLVER_FAILURE_SHARE` of its steps (the run's ``solver_failed``)."""
    from dkmpc.sim.metrics import MAX_SOLVER_FAILURE_SHARE

    return [
        f"{r['controller']} on {r.get('reference', 'its reference')}: the solver failed on "
        f"{r.get('solver_failures', 0)} steps ({100 * r.get('solver_failure_share', 0.0):.0f} % of the run, more "
        f"than {100 * MAX_SOLVER_FAILURE_SHARE:.0f} %): it flew on fallback commands"
        for r in runs_in(metrics)
        if r.get("solver_failed")
    ]


def jsonable(obj):
    """``obj`` with numpy scalars/arrays turned into Python and NaN/inf into ``None``."""
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def world_facts(plant_factory: PlantFactory) -> dict | None:
    """What a task flew in (the :class:`~dkmpc.experiments.setup.PlantSpec` of a :class:`World`: vehicle,
    wind, gusts, scales, sensors, delays, aerodynamics); ``None`` for a plant factory that does not say."""
    spec = plant_factory.plant_factory if isinstance(plant_factory, World) else plant_factory
    describe = getattr(spec, "to_dict", None)
    facts = describe() if callable(describe) else None
    return facts if isinstance(facts, dict) else None


def write_metrics(out_dir: Path, metrics: dict, world: PlantFactory | None = None) -> dict:
    """Write ``metrics.json`` into ``out_dir`` (with ``"world"``: :func:`world_facts` of ``world`` where it
    is given and says); returns the JSON-ready dict written."""
    facts = world_facts(world) if world is not None else None
    if facts is not None:
        metrics = {**metrics, "world": facts}
    clean: dict = jsonable(metrics)  # pyright: ignore[reportAssignmentType] (a dict stays a dict)
    write_text(Path(out_dir) / METRICS_FILE, json.dumps(clean, indent=2, allow_nan=False) + "\n")
    return clean


def save_figure(fig: Figure, out_dir: Path, name: str) -> str:
    """Save ``fig`` as ``out_dir/name.png``; returns the file name."""
    fname = f"{name}.png"
    save_figure_file(fig, Path(out_dir) / fname, dpi=110)
    return fname


def prepare_out(out_dir: str | Path) -> Path:
    """Create the output folder."""
    path = Path(out_dir)
    path.mkdir(parents=True, exist_ok=True)
    return path


def per_controller_metrics(results: Mapping[str, ClosedLoopResult]) -> dict[str, dict]:
    """``name -> metrics_dict(run)``."""
    return {name: metrics_dict(res) for name, res in results.items()}
