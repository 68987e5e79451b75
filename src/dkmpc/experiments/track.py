"""Trajectory tracking: smooth paths (circle, figure-eight, helix, Lissajous) or any Reference."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from dkmpc.errors import ConfigError
from dkmpc.experiments.common import (
    ControllerFactory,
    PlantFactory,
    fly_all,
    per_controller_metrics,
    prepare_out,
    save_figure,
    start_on,
    write_metrics,
)
from dkmpc.plots.closed_loop_plots import plot_path_3d, plot_tracking
from dkmpc.sim.closed_loop import Arena
from dkmpc.sim.references import Reference, circle, figure_eight, helix, lissajous

#: The built-in paths and their default size [m]: the circle's and the helix's radius, the
#: figure-eight's half-width, the Lissajous' x and y amplitude (its z amplitude stays 0.4 m).
PATH_SIZES_M: dict[str, float] = {"circle": 1.0, "figure_eight": 1.5, "helix": 1.0, "lissajous": 1.2}
DEFAULT_PATHS = ("circle", "figure_eight", "helix")
#: The speed the built-in paths are flown at by default [m/s].
DEFAULT_SPEED_M_S = 1.0


def build_path(
    name: str, duration_s: float, dt_s: float, speed_m_s: float = DEFAULT_SPEED_M_S, size_m: float | None = None
) -> Reference:
    """A built-in path at ``speed_m_s`` [m/s] (mean speed; every path starts at rest and ramps up over 1 s).

    Args:
        name: one of :data:`PATH_SIZES_M`.
        duration_s: length [s].
        dt_s: sample time [s].
        speed_m_s: speed along the path [m/s].
        size_m: the path's size (:data:`PATH_SIZES_M`; default there).

    Raises:
        ConfigError: an unknown path, a speed or size <= 0.
    """
    if name not in PATH_SIZES_M:
        raise ConfigError(f"unknown path {name!r}; expected one of {sorted(PATH_SIZES_M)}")
    size = PATH_SIZES_M[name] if size_m is None else float(size_m)
    if not (math.isfinite(speed_m_s) and speed_m_s > 0 and math.isfinite(size) and size > 0):
        raise ConfigError(f"path {name!r}: speed_m_s = {speed_m_s}, size {size} m; expected both finite and > 0")
    kw = {"duration_s": duration_s, "dt_s": dt_s}
    if name == "circle":
        return circle(size, speed_m_s, (0.0, 0.0, 1.5), **kw)
    if name == "figure_eight":
        return figure_eight(size, speed_m_s, (0.0, 0.0, 1.5), **kw)
    if name == "helix":
        return helix(size, speed_m_s, 0.15 * speed_m_s, (0.0, 0.0, 1.0), **kw)
    return lissajous((size, size, 0.4), (1.0, 2.0, 3.0), (0.0, 0.0, 0.0), speed_m_s, (0.0, 0.0, 1.5), **kw)


#: name -> ``(duration_s, dt_s) -> Reference`` at the default speed and size.
PATHS: dict[str, Callable[[float, float], Reference]] = {
    n: (lambda d, dt, n=n: build_path(n, d, dt)) for n in PATH_SIZES_M
}


def build_paths(
    names: Sequence[str],
    duration_s: float,
    dt_s: float,
    speed_m_s: float = DEFAULT_SPEED_M_S,
    size_m: float | None = None,
) -> dict[str, Reference]:
    """Named built-in paths (:func:`build_path`)."""
    unknown = [n for n in names if n not in PATH_SIZES_M]
    if unknown:
        raise ConfigError(f"unknown path(s) {unknown}; expected some of {sorted(PATH_SIZES_M)}")
    return {n: build_path(n, duration_s, dt_s, speed_m_s, size_m) for n in names}


def fly_references(
    controllers: Mapping[str, ControllerFactory],
    plant_factory: PlantFactory,
    references: Mapping[str, Reference],
    out: Path,
    *,
    horizon: int,
    seed: int,
    progress: bool = False,
    title: str = "Trajectory tracking",
    prefix: str = "track",
    arena: Arena | None = None,
) -> tuple[dict[str, dict], list[str]]:
    """Fly every controller along each reference from its start (:func:`start_on`: at rest for a reference
    that starts at rest, on the move for one that starts moving), for its whole duration.

    Writes ``{prefix}_<name>.png`` (x, y, z, roll vs time) and ``{prefix}_<name>_3d.png`` per reference
    into ``out``; returns ``({name: {controller: metrics}}, figure files)``.
    """
    per_path, figures = {}, []
    for name, ref in references.items():
        results = fly_all(
            controllers,
            plant_factory,
            ref,
            start_on(ref),
            horizon=horizon,
            duration_s=ref.duration_s,
            seed=seed,
            arena=arena,
            progress=progress,
        )
        per_path[name] = per_controller_metrics(results)
        figures.append(save_figure(plot_tracking(results, f"{title}: {name}"), out, f"{prefix}_{name}"))
        figures.append(save_figure(plot_path_3d(results, f"{title}: {name}"), out, f"{prefix}_{name}_3d"))
    return per_path, figures


def track(
    controllers: Mapping[str, ControllerFactory],
    plant_factory: PlantFactory,
    out_dir: str | Path,
    *,
    horizon: int = 10,
    paths: Sequence[str] = DEFAULT_PATHS,
    references: Mapping[str, Reference] | None = None,
    duration_s: float = 12.0,
    speed_m_s: float = DEFAULT_SPEED_M_S,
    size_m: float | None = None,
    seed: int = 0,
    progress: bool = False,
) -> dict:
    """Fly every controller along each path, from its start (:func:`~dkmpc.experiments.common.start_on`).

    Writes ``metrics.json`` and per path ``track_<path>.png`` (x, y, z, roll vs
    time) and ``track_<path>_3d.png``.

    Args:
        controllers: name -> factory ``f(horizon) -> Controller``.
        plant_factory: ``() -> Plant``.
        out_dir: output folder (created).
        horizon: MPC horizon [steps].
        paths: names from :data:`PATHS` (ignored when ``references`` is given).
        references: name -> Reference (for example ``from_csv``), flown for its whole duration.
        duration_s: length of each named path [s].
        speed_m_s: speed of the named paths [m/s].
        size_m: size of the named paths (:data:`PATH_SIZES_M`; default there) [m].
        seed: plant seed.

    Returns:
        ``{"task", "horizon", "paths": {path: {name: metrics}}, "demand": {path: Reference.demand()}, "figures"}``.
    """
    out = prepare_out(out_dir)
    dt_s = plant_factory().dt_s
    refs = dict(references) if references is not None else build_paths(paths, duration_s, dt_s, speed_m_s, size_m)
    per_path, figures = fly_references(
        controllers, plant_factory, refs, out, horizon=horizon, seed=seed, progress=progress
    )
    named = {} if references is not None else {"speed_m_s": speed_m_s, "size_m": size_m}
    demand = {pname: ref.demand() for pname, ref in refs.items()}
    return write_metrics(
        out,
        {"task": "track", "horizon": horizon, **named, "paths": per_path, "demand": demand, "figures": figures},
        world=plant_factory,
    )
