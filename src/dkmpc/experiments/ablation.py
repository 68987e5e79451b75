"""The paper's recipe explained: from ``paper`` (Table 1) to ``default``, one change at a time.

``dkmpc ablation`` simulates one set of Pelican flights to train on and another (other seed) to judge
on, trains one model per step of :data:`LADDER` (each step's configuration is the previous one with the
step's fields changed; the first is the ``paper`` preset exactly, the last the ``default`` preset), and
for each model measures

* the autoencoder's floor: the position error of ``decode(encode(s))`` on the judged flights' states
  (what a model cannot beat at any horizon);
* open-loop prediction: position and attitude error exactly 1, 10 and 25 steps ahead under the logged
  commands (:func:`dkmpc.koopman.prediction.evaluate`), beside DMDc, EDMD and the nominal model fitted
  on the same training flights;
* closed loop: DK-MPC on that model flies the path (``track --path helix`` by default) on the true
  plant at each horizon: R^2, RMSE, largest error, crash.

Every step trains with the same data, seed and split (``test_fraction`` 0: the judged flights are
their own file); :attr:`AblationPlan.overrides` sets fields on every step alike (a quick run's
``epochs``). Training and flying are jobs on the runner (:mod:`dkmpc.experiments.runner`).
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dkmpc.errors import ConfigError
from dkmpc.experiments.common import fly_pilot, jsonable, prepare_out, save_figure, start_on, write_metrics
from dkmpc.experiments.runner import run_jobs
from dkmpc.experiments.setup import ControllerSpec, PlantSpec
from dkmpc.experiments.track import PATH_SIZES_M, build_path
from dkmpc.fileio import adopt_new_files, write_text
from dkmpc.koopman.config import DEFAULT_PREDICTION_WEIGHTS, KoopmanConfig, preset
from dkmpc.plant.profiles import PELICAN


@dataclass(frozen=True)
class Step:
    """One step of the ladder: ``settings`` (config fields) set on top of the step before."""

    key: str
    change: str
    settings: tuple[tuple[str, Any], ...]


#: From ``paper`` to ``default``. The optimiser comes first so that every later step trains in
#: minutes; the structural steps come last because each needs the ones before it.
LADDER: tuple[Step, ...] = (
    Step("paper", "the paper's Table 1 (`paper` preset)", ()),
    Step(
        "optimiser",
        "Adam lr 1e-3 with a cosine schedule, batch 256, 10 epochs, gradient clip 1",
        (("lr", 1e-3), ("lr_schedule", "cosine"), ("batch_size", 256), ("epochs", 10), ("grad_clip", 1.0)),
    ),
    Step("latent", "latent size 8 -> 48", (("latent_dim", 48),)),
    Step(
        "weights",
        "loss weights: linear 50 -> 1, weight decay 1e-4 -> 1e-6",
        (("linear_weight", 1.0), ("weight_decay", 1e-6)),
    ),
    Step(
        "state_loss",
        "the one-step loss also on the decoded state (prediction weight 0 -> 1)",
        (("prediction_weight", 1.0),),
    ),
    Step(
        "multistep",
        "the prediction loss over 25 steps (windows every 2 samples)",
        (("multistep_len", 25), ("window_stride", 2)),
    ),
    Step(
        "scaling",
        "prediction channels weighed by physical errors (position 0.31 m, velocity 1.72 m/s) instead of min-max units",
        (
            ("prediction_channel_weights", DEFAULT_PREDICTION_WEIGHTS[:12]),
            ("position_error_m", 0.3131),
            ("velocity_error_m_s", 1.7205),
        ),
    ),
    Step(
        "lift",
        "a lift that contains the state (linear decoder), sin/cos of the angles in, rotor states from the commands",
        (
            ("state_inclusive", True),
            ("trig_inputs", True),
            ("rotor_states", True),
            ("rotor_source", "commands"),
            ("prediction_channel_weights", DEFAULT_PREDICTION_WEIGHTS),
        ),
    ),
    Step("lstsq", "A, B started from least squares instead of random", (("init", "lstsq"),)),
    Step(
        "hover",
        "state and inputs centred at hover (per-motor hover speeds)",
        (("hover_origin", True), ("hover_per_motor", True)),
    ),
    Step("thrust", "the thrust observables in the lift", (("thrust_features", True),)),
    Step(
        "kinematics",
        "position and attitude rows integrated from the velocity and the body rates",
        (("kinematic_rows", True), ("kinematic_attitude", True)),
    ),
    Step("rates", "the body-rate rows driven by the rotor inputs only", (("rate_rows", "rotors"),)),
    Step(
        "heading",
        "the heading frame (horizontal position and yaw left out) with frame jitter (= `default`)",
        (("heading_frame", True), ("frame_jitter_rad", 1.0), ("frame_jitter_m", 1.0)),
    ),
)
STEP_KEYS = tuple(s.key for s in LADDER)
#: Open-loop horizons judged [steps].
PREDICTION_HORIZONS = (1, 10, 25)
#: What every step trains with: the judged flights are their own file, so none is held out of training.
COMMON_SETTINGS: tuple[tuple[str, Any], ...] = (("test_fraction", 0.0),)


def ladder() -> dict[str, KoopmanConfig]:
    """Each step's configuration, cumulative from ``paper`` (the first is ``paper``, the last ``default``)."""
    cfg, out = preset("paper"), {}
    for step in LADDER:
        cfg = cfg.replace(**dict(step.settings))
        out[step.key] = cfg
    return out


def ladder_configs(overrides: tuple[tuple[str, Any], ...] = ()) -> dict[str, KoopmanConfig]:
    """:func:`ladder` as trained: :data:`COMMON_SETTINGS`, then ``overrides``, set on every step."""
    return {k: cfg.replace(**dict(COMMON_SETTINGS)).replace(**dict(overrides)) for k, cfg in ladder().items()}


@dataclass(frozen=True)
class AblationPlan:
    """What ``dkmpc ablation`` trains and flies (module docstring)."""

    flights: int = 20
    test_flights: int = 6
    flight_s: float = 40.0
    seed: int = 0
    steps: tuple[str, ...] = STEP_KEYS
    horizons: tuple[int, ...] = (10, 25)
    path: str = "helix"
    speed_m_s: float = 1.0
    run_s: float = 12.0
    overrides: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        bad = [s for s in self.steps if s not in STEP_KEYS]
        if bad or not self.steps:
            raise ConfigError(f"steps {list(self.steps)}: expected some of {list(STEP_KEYS)}")
        if self.path not in PATH_SIZES_M:
            raise ConfigError(f"path {self.path!r}: expected one of {sorted(PATH_SIZES_M)}")
        if self.flights < 3 or self.test_flights < 1:
            raise ConfigError(f"flights {self.flights}, test flights {self.test_flights}: expected >= 3 and >= 1")
        if not self.horizons or min(self.horizons) < 1:
            raise ConfigError(f"horizons {list(self.horizons)}: expected positive step counts")
        if not (2.0 <= self.flight_s <= 600.0 and 1.0 <= self.run_s <= 600.0 and 0 < self.speed_m_s <= 10):
            raise ConfigError(
                f"flight_s {self.flight_s}, run_s {self.run_s}, speed {self.speed_m_s}: expected [2, 600] s, "
                "[1, 600] s and (0, 10] m/s"
            )
        ladder_configs(self.overrides)  # a bad override is refused before anything runs


@dataclass(frozen=True)
class DataJob:
    """Simulate ``n_flights`` Pelican flights of ``flight_s`` with ``seed`` into ``path``."""

    n_flights: int
    flight_s: float
    seed: int
    path: str


def simulate_job(job: DataJob) -> str:
    """Run a :class:`DataJob`; returns the file written."""
    from dkmpc.sim.datagen import simulate_flights

    simulate_flights(job.n_flights, job.flight_s, job.seed, vehicle=PELICAN, progress=False, workers=1).save(job.path)
    return job.path


@dataclass(frozen=True)
class TrainJob:
    """Train ``cfg`` on ``data`` into ``out`` and judge it open loop on ``test``."""

    key: str
    cfg: KoopmanConfig
    data: str
    test: str
    out: str


def autoencoder_floor_m(model, fs) -> float:
    """RMS 3-D position error [m] of ``decode(encode(s))`` over the states of ``fs`` (every 10th sample)."""
    import torch

    from dkmpc.data.windows import make_windows

    w = make_windows(fs, 1, rotor_states=model.cfg.rotor_states, stride=10)
    s = torch.as_tensor(w.s[:, 0], dtype=torch.float32)
    with torch.no_grad():
        back = model.decode(model.encode(s)).double().numpy()
    return float(np.sqrt(np.mean(np.sum((back[:, :3] - w.s[:, 0, :3]) ** 2, axis=1))))


def _at_horizons(metrics: dict) -> dict[str, list[float | None]]:
    return {k: list(metrics[k]) for k in ("position_rmse_m", "attitude_rmse_rad")}


def train_job(job: TrainJob) -> dict:
    """Run a :class:`TrainJob`; returns the step's training and open-loop facts."""
    from dkmpc.data.loaders import load_flights
    from dkmpc.koopman.fit import fit_from_flights
    from dkmpc.koopman.io import save_model
    from dkmpc.koopman.prediction import evaluate
    from dkmpc.koopman.rotors import model_rotor_flights

    fit = fit_from_flights(load_flights(job.data), job.cfg, progress=False, threads=1)
    save_model(job.out, fit.model, training=job.cfg.train, history=fit.result.history)
    m = fit.model
    test = model_rotor_flights(load_flights(job.test), m.cfg.rotor_states, m.cfg.rotor_source, m.vehicle.motor_tau_s)
    ev = evaluate({"deep": fit.model.to_numpy()}, test, PREDICTION_HORIZONS, koopman_key="deep")
    return {
        "step": job.key,
        "file": job.out,
        "train_time_s": fit.result.train_time_s,
        "best_epoch": fit.result.best_epoch,
        "epochs": job.cfg.train.epochs,
        "spectral_radius": ev.get("spectral_radius"),
        "autoencoder_floor_m": autoencoder_floor_m(fit.model, test),
        **_at_horizons(ev["models"]["deep"]),
    }


def baselines_job(job: TrainJob) -> dict[str, dict]:
    """DMDc, EDMD and the nominal model fitted on ``job.cfg``'s training flights of ``job.data``, judged on
    ``job.test`` like the steps."""
    from dkmpc.data.loaders import load_flights
    from dkmpc.data.windows import split_flights
    from dkmpc.koopman.baselines import fit_baselines
    from dkmpc.koopman.prediction import evaluate

    tc = job.cfg.train
    fs = load_flights(job.data)
    train_fs = split_flights(fs, tc.split_rule, tc.val_fraction, tc.test_fraction, tc.seed)[0]
    models = fit_baselines(train_fs, fs.dt_s, vehicle=PELICAN)
    ev = evaluate(models, load_flights(job.test), PREDICTION_HORIZONS, koopman_key="")
    return {name: _at_horizons(m) for name, m in ev["models"].items()}


@dataclass(frozen=True)
class FlyJob:
    """DK-MPC on ``model`` along the plan's path at ``horizon``, on the Pelican's true plant."""

    key: str
    model: str
    horizon: int
    path: str
    speed_m_s: float
    run_s: float
    seed: int


def fly_job(job: FlyJob) -> dict:
    """Run a :class:`FlyJob`; returns its row."""
    from dkmpc.sim.metrics import metrics_dict

    world = PlantSpec(vehicle=PELICAN)
    (factory,) = ControllerSpec(names=("dkmpc",), model_path=job.model, vehicle=PELICAN).factories().values()
    ref = build_path(job.path, job.run_s, world.dt_s, job.speed_m_s)
    res = fly_pilot(factory(job.horizon), world.factory(), ref, start_on(ref), seed=job.seed, name="dkmpc")
    m = metrics_dict(res)
    keys = ("r2_position", "rmse_position_m", "max_error_m", "crashed", "crash_reason", "duration_s")
    return {"step": job.key, "horizon": job.horizon, **{k: m[k] for k in keys}}


def ablation(
    out_dir: str | Path,
    plan: AblationPlan = AblationPlan(),
    *,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    progress: bool = False,
) -> dict:
    """Run the ladder; write ``metrics.json``, ``report.md``, ``ablation.png``, ``data/`` and ``models/``.

    Returns:
        ``{"task", "plan", "steps", "baselines", "flights", "figures", ...}``; ``steps`` in ladder order,
        each with its change, settings, training and open-loop facts.
    """
    from dkmpc.experiments.ablation_report import ablation_markdown
    from dkmpc.machine import machine_facts
    from dkmpc.plots.ablation_plots import ablation_figure

    machine = machine_facts()
    started_s = time.time()
    out = prepare_out(out_dir)
    plan_facts = jsonable({**dataclasses.asdict(plan), "overrides": dict(plan.overrides)})
    write_text(out / "plan.json", json.dumps(plan_facts, indent=2) + "\n")
    run = {"backend": backend, "workers": workers, "address": address, "progress": progress}
    (out / "data").mkdir(exist_ok=True)
    (out / "models").mkdir(exist_ok=True)
    data = [
        DataJob(plan.flights, plan.flight_s, plan.seed, str(out / "data" / "train.npz")),
        DataJob(plan.test_flights, plan.flight_s, plan.seed + 1, str(out / "data" / "test.npz")),
    ]
    run_jobs(simulate_job, data, desc="flight sets simulated", unit="set", **run)
    configs = ladder_configs(plan.overrides)
    jobs = [
        TrainJob(
            k, configs[k].replace(seed=plan.seed), data[0].path, data[1].path, str(out / "models" / f"{k}.safetensors")
        )
        for k in STEP_KEYS
        if k in plan.steps
    ]
    trained = run_jobs(train_job, jobs, desc="models trained", unit="model", **run)
    baselines = baselines_job(jobs[-1])
    adopt_new_files(out, started_s)
    fly = [
        FlyJob(j.key, j.out, h, plan.path, plan.speed_m_s, plan.run_s, plan.seed) for j in jobs for h in plan.horizons
    ]
    flights = run_jobs(fly_job, fly, desc="flights", **run)
    by_key = {s.key: s for s in LADDER}
    steps = [{"change": by_key[t["step"]].change, "settings": dict(by_key[t["step"]].settings), **t} for t in trained]
    result = {
        "machine": machine,
        "task": "ablation",
        "plan": plan_facts,
        "prediction_horizons": list(PREDICTION_HORIZONS),
        "steps": steps,
        "baselines": baselines,
        "flights": flights,
    }
    result["figures"] = [save_figure(ablation_figure(result), out, "ablation")]
    metrics = write_metrics(out, result)
    write_text(out / "report.md", ablation_markdown(metrics))
    return metrics
