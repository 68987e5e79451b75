"""Robustness: a Monte Carlo sweep over conditions x scenarios x controllers x horizons x seeds.

Every job flies one controller at one horizon on one scenario in one condition
(:mod:`dkmpc.experiments.conditions`: wind, gusts, plant mismatch, sensor noise,
delays) with one seed, closed-loop on the true plant; it is a pure function of
its :class:`RobustnessJob` (it builds its own plant and controller), so the
results are the same on any backend (:mod:`dkmpc.experiments.runner`). The
scenarios:

* ``hover``: hold (0, 0, 1.5) m for the whole run: the steady offset a constant
  disturbance leaves (its default, 10 s, leaves 9 s to settle);
* ``steps``: the raw set-point steps of :mod:`dkmpc.experiments.stabilize`
  (1 m in x, y and z, then 45 deg of yaw), the run split evenly over them
  (default 20 s: 4 s holds): where delays and noise crash a controller;
* ``circle``: the 1 m/s circle of :mod:`dkmpc.experiments.track` (default 12 s).

Seeds ``seed .. seed + seeds - 1`` draw the gusts and the sensor noise (every
controller meets the same ones for a seed). A condition with nothing random is
flown once, with the first seed: every seed would fly the same run. A
controller without a horizon (SE3) flies once per condition, scenario and seed.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dkmpc.errors import ConfigError
from dkmpc.experiments.common import fly_pilot, hover_at, prepare_out, save_figure, write_metrics
from dkmpc.experiments.conditions import Condition, parse_conditions
from dkmpc.experiments.runner import run_jobs
from dkmpc.experiments.setup import ControllerSpec, PlantSpec
from dkmpc.experiments.stabilize import DEFAULT_TARGETS
from dkmpc.experiments.track import build_path
from dkmpc.fileio import write_text
from dkmpc.plots.robustness_plots import plot_crash_rate, plot_run_metric
from dkmpc.sim.metrics import metrics_dict
from dkmpc.sim.references import Reference, step_sequence

SCENARIOS = ("hover", "steps", "circle")
#: Each scenario's run length unless ``duration_s`` is given [s].
DEFAULT_DURATION_S = {"hover": 10.0, "steps": 20.0, "circle": 12.0}
DEFAULT_CONDITIONS = (
    "calm",
    "wind3",
    "wind6",
    "gusts",
    "mass+20",
    "mass-20",
    "thrust+20",
    "thrust-20",
    "inertia+20",
    "inertia-20",
    "noise",
    "delay2",
    "delay3",
)
DEFAULT_SCENARIOS = ("hover", "steps")
DEFAULT_HORIZONS = (10, 25)
HOVER_POINT = (0.0, 0.0, 1.5, 0.0)
ROW_KEYS = ("rmse_position_m", "max_error_m", "steady_offset_m", "r2_position", "solver_failures",
            "controller_bugs", "saturated_fraction", "crashed", "crash_reason", "exit", "duration_s",
            "tilt_limit_rad")  # fmt: skip


def scenario_reference(name: str, duration_s: float, dt_s: float) -> Reference:
    """The reference of scenario ``name`` (module docstring) lasting ``duration_s``."""
    if name == "hover":
        return step_sequence(np.array([HOVER_POINT]), duration_s, dt_s)
    if name == "steps":
        return step_sequence(np.asarray(DEFAULT_TARGETS, float), duration_s / len(DEFAULT_TARGETS), dt_s)
    if name == "circle":
        return build_path("circle", duration_s, dt_s)
    raise ConfigError(f"unknown scenario {name!r}; expected one of {list(SCENARIOS)}")


@dataclass(frozen=True)
class RobustnessJob:
    """One flight of the sweep (picklable; :func:`fly_job` flies it).

    Attributes:
        condition: condition name. scenario: one of :data:`SCENARIOS`.
        controller: a controller name of :class:`ControllerSpec`. horizon: H, or ``None`` (SE3).
        seed: the run's seed. duration_s: run length [s].
        base: the world the condition changes.
        pilots: how the controllers fly (:class:`ControllerSpec`: the model file, integral action,
            observer, settings, what NMPC and SE3 believe); its names are replaced by ``controller``.
    """

    condition: str
    scenario: str
    controller: str
    horizon: int | None
    seed: int
    duration_s: float
    base: PlantSpec = field(default_factory=PlantSpec)
    pilots: ControllerSpec = field(default_factory=ControllerSpec)


def fly_job(job: RobustnessJob) -> dict:
    """Fly one job; returns its row: the job's keys and the run's metrics (:data:`ROW_KEYS`, step time)."""
    world = Condition.parse(job.condition).apply(job.base)
    spec = dataclasses.replace(job.pilots, names=(job.controller,))
    factory = spec.factories()[job.controller]
    ref = scenario_reference(job.scenario, job.duration_s, world.dt_s)
    res = fly_pilot(factory(job.horizon or 1), world.factory(), ref, hover_at(ref), seed=job.seed, name=job.controller)
    m = metrics_dict(res)
    row = {"condition": job.condition, "scenario": job.scenario, "controller": job.controller,
           "horizon": job.horizon, "seed": job.seed}  # fmt: skip
    row.update({k: m[k] for k in ROW_KEYS})
    row["step_time_us"] = m["step_time_us"]["median"]
    if "settling_time_s" in m:
        row["settling_abs_max_s"] = m["settling_time_s"]["band_abs_max"]
        row["overshoot_pct_max"] = m["overshoot_pct_max"]
    return row


def build_jobs(
    conditions: Sequence[Condition],
    scenarios: Sequence[str],
    controllers: Sequence[str],
    horizons: Sequence[int],
    seeds: Sequence[int],
    durations_s: dict[str, float],
    base: PlantSpec,
    pilots: ControllerSpec | None = None,
) -> list[RobustnessJob]:
    """Every job of the sweep, in a fixed order (module docstring for what is flown once)."""
    pilots = pilots or ControllerSpec(vehicle=base.vehicle)
    jobs = []
    for cond in conditions:
        run_seeds = list(seeds) if cond.random else list(seeds)[:1]
        for scen in scenarios:
            for ctrl in controllers:
                hs: list[int | None] = [None] if ctrl == "se3" else list(horizons)
                for h in hs:
                    for s in run_seeds:
                        jobs.append(RobustnessJob(cond.name, scen, ctrl, h, int(s), durations_s[scen], base, pilots))
    return jobs


def _stats(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"median": None, "min": None, "max": None}
    return {"median": float(np.median(values)), "min": float(np.min(values)), "max": float(np.max(values))}


def summarize(rows: Sequence[dict]) -> list[dict]:
    """Per (condition, scenario, controller, horizon): runs, crashes, crash rate, and over the runs that did
    not crash the RMSE, steady offset and max error (median, min, max), on steps the largest settling time
    (5 cm band) and overshoot of a run (median, min, max; ``unsettled``: runs with a step that never
    settled), and the median step time."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["condition"], r["scenario"], r["controller"], r["horizon"]), []).append(r)
    out = []
    for (cond, scen, ctrl, h), rs in groups.items():
        ok = [r for r in rs if not r["crashed"]]
        crashes = len(rs) - len(ok)
        times = [r["step_time_us"] for r in rs if r["step_time_us"] is not None]
        out.append(
            {
                "condition": cond,
                "scenario": scen,
                "controller": ctrl,
                "horizon": h,
                "runs": len(rs),
                "crashes": crashes,
                "crash_rate": crashes / len(rs),
                "rmse_position_m": _stats([r["rmse_position_m"] for r in ok]),
                "steady_offset_m": _stats([r["steady_offset_m"] for r in ok]),
                "max_error_m": _stats([r["max_error_m"] for r in ok]),
                "step_time_us": float(np.median(times)) if times else None,
                "settling_abs_max_s": _stats(
                    [r["settling_abs_max_s"] for r in ok if r.get("settling_abs_max_s") is not None]
                ),
                "overshoot_pct_max": _stats([r["overshoot_pct_max"] for r in ok if "overshoot_pct_max" in r]),
                "unsettled": sum(1 for r in ok if "settling_abs_max_s" in r and r["settling_abs_max_s"] is None),
                "crash_reasons": sorted({r["crash_reason"] for r in rs if r["crashed"]}),
            }
        )
    return out


def robustness(
    out_dir: str | Path,
    *,
    conditions: Sequence[str] = DEFAULT_CONDITIONS,
    scenarios: Sequence[str] = DEFAULT_SCENARIOS,
    controllers: Sequence[str] = ("dkmpc", "nmpc_fast", "se3"),
    horizons: Sequence[int] = DEFAULT_HORIZONS,
    seeds: int = 3,
    seed: int = 0,
    duration_s: float | None = None,
    base: PlantSpec | None = None,
    pilots: ControllerSpec | None = None,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    progress: bool = False,
) -> dict:
    """Run the sweep; write ``metrics.json``, ``report.md`` and the figures into ``out_dir``.

    Args:
        out_dir: output folder (created).
        conditions: condition names (:mod:`dkmpc.experiments.conditions`).
        scenarios: some of :data:`SCENARIOS`.
        controllers: controller names (:data:`~dkmpc.experiments.setup.CONTROLLER_NAMES`).
        horizons: MPC horizons [steps].
        seeds: seeds per random condition (``seed .. seed + seeds - 1``).
        seed: the first seed.
        duration_s: every scenario's length [s] (default :data:`DEFAULT_DURATION_S`).
        base: the world every condition starts from (default the nominal :class:`PlantSpec`).
        pilots: how the controllers fly (:class:`ControllerSpec`: DK-MPC's model file, integral action,
            observer, settings, the vehicle NMPC and SE3 believe; its names are ``controllers``). Default:
            the shipped model, both on, believing ``base.vehicle``.
        backend, workers, address: where the jobs run (:func:`~dkmpc.experiments.runner.run_jobs`).
        progress: report finished flights on stderr.

    Returns:
        ``{"task", "conditions", "scenarios", "controllers", "horizons", "seeds", "durations_s", "rows",
        "summary", "figures"}``: one row per flight, one summary entry per group.
    """
    from dkmpc.experiments.report import robustness_markdown

    conds = parse_conditions(list(conditions))
    bad = [s for s in scenarios if s not in SCENARIOS]
    if bad or not scenarios:
        raise ConfigError(f"scenarios {list(scenarios)}: expected a non-empty subset of {list(SCENARIOS)}")
    if seeds < 1 or not horizons or any(h < 1 for h in horizons):
        raise ConfigError(f"need seeds >= 1 and horizons >= 1; found {seeds}, {list(horizons)}")
    if duration_s is not None and not duration_s > 0:
        raise ConfigError(f"duration_s = {duration_s}; expected > 0")
    durations = {s: float(duration_s or DEFAULT_DURATION_S[s]) for s in scenarios}
    base = base or PlantSpec()
    pilots = dataclasses.replace(pilots or ControllerSpec(vehicle=base.vehicle), names=tuple(controllers))
    jobs = build_jobs(conds, scenarios, controllers, horizons, range(seed, seed + seeds), durations, base, pilots)
    out = prepare_out(out_dir)
    rows = run_jobs(fly_job, jobs, backend=backend, workers=workers, address=address, progress=progress)
    summary = summarize(rows)
    figures = [save_figure(plot_crash_rate(summary, "Crash rate"), out, "robustness_crash_rate")]
    figures.append(
        save_figure(plot_run_metric(rows, "rmse_position_m", "position RMSE [cm]", "RMSE"), out, "robustness_rmse")
    )
    figures.append(
        save_figure(
            plot_run_metric(rows, "steady_offset_m", "steady offset [cm]", "Steady offset (last second)"),
            out,
            "robustness_offset",
        )
    )
    metrics = write_metrics(
        out,
        {
            "task": "robustness",
            "conditions": [c.name for c in conds],
            "scenarios": list(scenarios),
            "controllers": list(controllers),
            "horizons": list(horizons),
            "seeds": list(range(seed, seed + seeds)),
            "durations_s": durations,
            "base": base.to_dict(),
            "model": pilots.model_path,
            "pilots": {
                "integral": pilots.integral,
                "observer": pilots.observer,
                "dkmpc": dict(pilots.dkmpc),
                "nmpc": dict(pilots.nmpc),
                "believed": pilots.vehicle.name,
            },
            "backend": backend,
            "rows": rows,
            "summary": summary,
            "figures": figures,
        },
    )
    write_text(out / "report.md", robustness_markdown(metrics))
    return metrics
