"""The real-time figure: tracking R2 and time per step vs prediction horizon.

Each (controller, horizon) run is a job of :func:`dkmpc.experiments.runner.run_jobs`,
the runner of the robustness sweep: one after the other in this process by
default (``workers=1``: step times measured alone), or on local processes or a
Ray cluster (then the step times compete for the cores).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from dkmpc.experiments.common import (
    ControllerFactory,
    PlantFactory,
    fly_pilot,
    hover_at,
    prepare_out,
    save_figure,
    write_metrics,
)
from dkmpc.experiments.runner import run_jobs
from dkmpc.experiments.track import DEFAULT_SPEED_M_S, build_paths
from dkmpc.plots.closed_loop_plots import plot_horizon_sweep
from dkmpc.sim.metrics import metrics_dict
from dkmpc.sim.references import Reference

DEFAULT_HORIZONS = (5, 10, 15, 20, 25)
ROW_KEYS = (
    "controller",
    "horizon",
    "tilt_limit_rad",
    "r2_position",
    "rmse_position_m",
    "max_error_m",
    "steady_offset_m",
    "step_time_us",
    "solver_failures",
    "crashed",
    "saturated_fraction",
)


@dataclass(frozen=True)
class SweepJob:
    """One run of the sweep: controller ``name`` built by ``factory`` at ``horizon`` on ``plant_factory``."""

    name: str
    factory: ControllerFactory
    horizon: int
    plant_factory: PlantFactory
    reference: Reference
    seed: int
    progress: bool = False


def fly_sweep_job(job: SweepJob) -> dict:
    """Fly one sweep run; returns its row (:data:`ROW_KEYS`)."""
    ref = job.reference
    res = fly_pilot(
        job.factory(job.horizon),
        job.plant_factory,
        ref,
        hover_at(ref),
        seed=job.seed,
        name=job.name,
        progress=job.progress,
    )
    m = metrics_dict(res)
    return {k: m[k] for k in ROW_KEYS}


def _uses_horizon(factory: ControllerFactory, horizon: int) -> bool:
    known = getattr(factory, "uses_horizon", None)
    return bool(known) if known is not None else factory(horizon).controller.horizon is not None


def sweep(
    controllers: Mapping[str, ControllerFactory],
    plant_factory: PlantFactory,
    out_dir: str | Path,
    *,
    horizons: Sequence[int] = DEFAULT_HORIZONS,
    path: str = "circle",
    duration_s: float = 10.0,
    speed_m_s: float = DEFAULT_SPEED_M_S,
    seed: int = 0,
    progress: bool = False,
    backend: str = "local",
    workers: int = 1,
    address: str | None = None,
) -> dict:
    """Fly one path at every horizon with every controller.

    A controller without a horizon (its factory ignores it; SE3) flies once and
    is drawn as a horizontal line. Writes ``metrics.json`` and ``sweep.png``.

    Args:
        backend, workers, address: where the runs go (:func:`~dkmpc.experiments.runner.run_jobs`; the
            factories must pickle for ``workers > 1`` or Ray, as those of :mod:`dkmpc.experiments.setup` do).

    Returns:
        ``{"task", "path", "horizons", "rows": [{controller, horizon, r2_position,
        rmse_position_m, max_error_m, steady_offset_m, step_time_us, solver_failures, crashed,
        saturated_fraction}], "figures"}``.
    """
    out = prepare_out(out_dir)
    ref = build_paths([path], duration_s, plant_factory().dt_s, speed_m_s)[path]
    serial = workers == 1 and backend == "local"
    jobs = []
    for name, factory in controllers.items():
        hs = list(horizons) if _uses_horizon(factory, horizons[0]) else list(horizons[:1])
        jobs += [SweepJob(name, factory, h, plant_factory, ref, seed, progress and serial) for h in hs]
    pool_progress = progress and not serial
    rows = run_jobs(fly_sweep_job, jobs, backend=backend, workers=workers, address=address, progress=pool_progress)
    figures = [save_figure(plot_horizon_sweep(rows, f"Horizon sweep on the {path} path", horizons), out, "sweep")]
    return write_metrics(
        out,
        {
            "task": "sweep",
            "path": path,
            "duration_s": duration_s,
            "speed_m_s": speed_m_s,
            "horizons": list(horizons),
            "rows": rows,
            "figures": figures,
        },
        world=plant_factory,
    )
