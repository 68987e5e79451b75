"""Evaluate a model file on a flight file: ``metrics.json`` and the figures.

What ``dkmpc evaluate`` and the demo both run. The baselines (DMDc, EDMD) are always fitted on the
model's own training flights, and the nominal model uses the model's vehicle:

* ``--data`` is the model's training data (same fingerprint): its held-out test flights are scored
  and the baselines are fitted on its training split;
* another file: every flight of it is scored; the baselines are fitted on the training split of the
  model's training data file, reloaded from the path the model file records (when it is still
  there with the same fingerprint), or on ``baseline_data`` (its training split, if it is the
  model's training data; else all of it). With neither, evaluation refuses in one line.

Either way the scored flights are compared with the model's training range
(:mod:`dkmpc.koopman.ranges`): channels they leave are listed in ``metrics["range_excess"]`` and
summed up in one line in ``metrics["warnings"]`` (the CLI prints it on stderr).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dkmpc.data.flight import FlightSet
from dkmpc.errors import ConfigError, DkmpcError
from dkmpc.fileio import save_figure, write_text
from dkmpc.koopman.prediction import DEFAULT_HORIZONS


def _training_file(model_path: Path, meta: dict[str, Any]) -> FlightSet | None:
    """The model's training flights file, if the path its file records still holds them (same fingerprint)."""
    from dkmpc.data.loaders import load_flights

    recorded = [meta.get("data_file"), meta.get("data_source")]
    for rec in (r for r in recorded if r):
        for cand in (Path(rec), model_path.parent / rec):
            if not cand.exists():
                continue
            try:
                fs = load_flights(cand)
            except DkmpcError:
                continue
            if fs.fingerprint() == meta.get("data_fingerprint"):
                return fs
    return None


def baseline_flights(
    model_path: str | os.PathLike, meta: dict[str, Any], baseline_data: str | os.PathLike | None
) -> tuple[FlightSet, str]:
    """The flights to fit DMDc and EDMD on when the scored data are not the model's training data.

    Returns:
        ``(flights, note)``: the model's training split (from ``baseline_data`` when it is the
        model's training data, else from the training file the model records), or all of
        ``baseline_data``.

    Raises:
        ConfigError: no ``baseline_data`` and the recorded training file is gone or changed.
    """
    from dkmpc.data.loaders import load_flights

    train_idx = meta.get("split", {}).get("train")
    if baseline_data is not None:
        bfs = load_flights(baseline_data)
        if train_idx and bfs.fingerprint() == meta.get("data_fingerprint"):
            return bfs.subset(train_idx), f"the model's training flights {train_idx} of {baseline_data}"
        return bfs, f"every flight of {baseline_data}"
    fs = _training_file(Path(model_path), meta)
    where = meta.get("data_file") or meta.get("data_source") or "(not recorded)"
    if fs is None or not train_idx:
        raise ConfigError(
            f"the data are not the model's training data, and its training data file {where} is not there with "
            "the fingerprint the model records: give --baseline-data FILE (the flights to fit DMDc and EDMD on)"
        )
    return fs.subset(train_idx), f"the model's training flights {train_idx} of {where}"


def range_check(model, test: FlightSet) -> tuple[list[dict[str, Any]], list[str]]:
    """Channels of ``test`` outside ``model``'s training range, and the warning line (if any)."""
    from dkmpc.koopman.ranges import excess_line, model_training_range, range_excess

    trained = model_training_range(
        model.meta, model.s_center.double().numpy(), model.s_half.double().numpy(), model.cfg.heading_frame
    )
    excess = range_excess(trained, test)
    return excess, ([excess_line(excess)] if excess else [])


def evaluate_model_file(
    model_path: str | os.PathLike,
    data_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    horizons: Sequence[int] = DEFAULT_HORIZONS,
    stride: int = 10,
    baseline_data: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """Score ``model_path`` and the baselines on held-out flights; write metrics and figures.

    Writes ``metrics.json``, ``error_vs_horizon.png``, ``prediction.png`` (one open-loop
    prediction), ``prediction_fan.png`` (predictions from many starts along the scored flight
    with the largest errors of the model) and, when the model file has a training history,
    ``loss_convergence.png`` into ``out_dir``.

    Returns:
        The metrics of :func:`dkmpc.koopman.prediction.evaluate` plus ``test_set`` (which flights
        were scored), ``baseline_set`` (what the baselines were fitted on), ``range_excess`` and
        ``warnings``.

    Raises:
        ConfigError: another data file, no ``baseline_data`` and the model's training file is gone.
    """
    from dkmpc.data.loaders import load_flights
    from dkmpc.koopman.baselines import fit_baselines
    from dkmpc.koopman.io import load_model, read_model_file
    from dkmpc.koopman.prediction import evaluate

    model = load_model(model_path)
    info = read_model_file(model_path).info
    vehicle = model.vehicle.vehicle
    fs = load_flights(data_path, vehicle=vehicle)  # a file of another vehicle is refused
    split = model.meta.get("split", {})
    blocks = model.meta.get("split_blocks") or {}
    same_data = model.meta.get("data_fingerprint") == fs.fingerprint()
    if same_data and blocks.get("test"):
        from dkmpc.data.windows import blocks_subset

        test, train_fs = blocks_subset(fs, blocks["test"]), blocks_subset(fs, blocks["train"])
        note = f"the held-out last blocks in time of the training data file's flights ({len(blocks['test'])})"
        base_note = "the model's training blocks (the first part of each flight)"
    elif same_data and split.get("test"):
        test, train_fs = fs.subset(split["test"]), fs.subset(split["train"])
        note = f"held-out test flights {split['test']} of the training data file"
        base_note = f"the model's training flights {split['train']}"
    else:
        train_fs, base_note = baseline_flights(model_path, model.meta, baseline_data)
        test = fs
        note = "every flight of the data file (not the model's training data)"
    from dkmpc.koopman.rotors import model_rotor_flights

    known = (model.cfg.rotor_states, model.cfg.rotor_source, model.vehicle.motor_tau_s)  # the rotor states it knows
    test, train_fs = model_rotor_flights(test, *known), model_rotor_flights(train_fs, *known)
    excess, warnings = range_check(model, test)
    horizons = [int(h) for h in horizons]
    models: dict[str, Any] = {"deep_koopman": model.to_numpy()}
    models.update(fit_baselines(train_fs, model.dt_s, vehicle=vehicle))
    metrics = evaluate(models, test, horizons, stride=stride)
    metrics.update(test_set=note, baseline_set=base_note, range_excess=excess, warnings=warnings)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "metrics.json", json.dumps(metrics, indent=2))
    write_figures(out, models, test, metrics, info.get("history"), model.dt_s)
    return metrics


def write_figures(out: Path, models: dict[str, Any], test: FlightSet, metrics: dict[str, Any], history, dt_s: float):
    """The evaluation's figures (see :func:`evaluate_model_file`)."""
    from dkmpc.koopman.prediction import example_prediction, prediction_fan_data
    from dkmpc.plots.koopman_plots import error_vs_horizon, loss_convergence, prediction_fan, prediction_plot

    horizons = metrics["horizons"]
    save_figure(error_vs_horizon(metrics, dt_s), out / "error_vs_horizon.png", dpi=120)
    if history:
        save_figure(loss_convergence(history), out / "loss_convergence.png", dpi=120)
    shown = [n for n in ("deep_koopman", "dmdc", "edmd", "nominal") if n in models]
    length = max(horizons)
    t, true, pred = example_prediction(models["deep_koopman"], test, length=length)
    preds = {"deep_koopman": pred}
    for name in shown[1:]:
        preds[name] = example_prediction(models[name], test, length=length)[2]
    save_figure(prediction_plot(t, true, preds), out / "prediction.png", dpi=120)
    fan_h = min(length, 50)
    if any(len(f) > 2 * fan_h for f in test):
        fan = prediction_fan_data({n: models[n] for n in shown}, test, horizon=fan_h)
        save_figure(prediction_fan(*fan, dt_s=dt_s), out / "prediction_fan.png", dpi=120)
