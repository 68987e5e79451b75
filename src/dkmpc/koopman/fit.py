"""From flights to a trained model: the scaler, the vehicle, the split, the windows (:func:`fit_from_flights`)."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dkmpc.data.cleanup import NORMALISED_UNIT
from dkmpc.data.flight import FlightSet
from dkmpc.data.scaling import fit_flights
from dkmpc.data.windows import make_windows, model_states, split_flights
from dkmpc.errors import ConfigError
from dkmpc.koopman.config import KoopmanConfig
from dkmpc.koopman.model import DeepKoopman
from dkmpc.koopman.ranges import training_range
from dkmpc.koopman.rotors import model_rotor_flights
from dkmpc.koopman.spec import VehicleFacts
from dkmpc.koopman.train import TrainResult, train
from dkmpc.plant.vehicle import Vehicle


def heading_frame_scaling(center: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(center, half)`` of a heading-frame model's state scaler from the world-frame
    min-max ones: horizontal position centred at 0 with the larger of the two
    half-ranges, horizontal velocity centred at 0 with the largest speed either axis
    reaches (a turn mixes the axes), yaw centred at 0 with half-range pi."""
    c, h = np.array(center, float), np.array(half, float)
    h[0:2] = max(h[0], h[1])
    h[6:8] = max(abs(c[6]) + h[6], abs(c[7]) + h[7])
    c[[0, 1, 6, 7]] = 0.0
    c[5], h[5] = 0.0, math.pi
    return c, h


def data_vehicle(fs: FlightSet, vehicle: Vehicle | None = None) -> Vehicle:
    """The vehicle flights were flown by: the one the data file names, else ``vehicle``.

    Raises:
        ConfigError: the file names none and none is given, or names another than ``vehicle``, or
            its inputs are normalised commands (a log read without a vehicle), not rotor speeds.
    """
    unit = fs.meta.get("input_unit")
    if isinstance(unit, str) and unit.startswith(NORMALISED_UNIT):
        raise ConfigError(
            f"the flights' inputs are {unit}, not rotor speeds: read the log again with its vehicle (--vehicle NAME)"
        )
    stored = fs.meta.get("vehicle")
    if stored is None:
        if vehicle is None:
            raise ConfigError(
                "the flights do not say which vehicle flew them; name it (--vehicle NAME or a .toml file)"
            )
        return vehicle
    v = Vehicle.from_dict(stored, where="the data's vehicle")
    if vehicle is not None and vehicle != v:
        raise ConfigError(f"the flights were flown by {v.name!r}, not by {vehicle.name!r}")
    return v


def hover_speeds(cfg: KoopmanConfig, train_fs: FlightSet) -> tuple[np.ndarray, np.ndarray]:
    """The hover a model's latent origin stands for: ``(inputs (4,), rotor states (4,))`` [rad/s].

    ``cfg.train.hover_input_rad_s`` for both if set; else, with ``hover_per_motor``, the median
    command of each motor and the median measured speed of each (the commands where the
    flights measure none); else the median command of all motors, for both.
    """
    tc = cfg.train
    u_all = np.concatenate([f.u for f in train_fs])
    if tc.hover_input_rad_s is not None:
        return np.full(4, float(tc.hover_input_rad_s)), np.full(4, float(tc.hover_input_rad_s))
    if not tc.hover_per_motor:
        h = np.full(4, float(np.median(u_all)))
        return h, h.copy()
    hover_u = np.median(u_all, axis=0)
    measured = [f.rotor_speeds for f in train_fs if f.rotor_speeds is not None]
    hover_w = np.median(np.concatenate(measured), axis=0) if measured else hover_u.copy()
    return hover_u, hover_w


def build_model(
    cfg: KoopmanConfig,
    train_fs: FlightSet,
    vehicle: Vehicle,
    *,
    dt_s: float | None = None,
    meta: dict[str, Any] | None = None,
) -> DeepKoopman:
    """A fresh :class:`DeepKoopman` whose scaler is fitted on ``train_fs`` only.

    States are min-max scaled (:func:`dkmpc.data.scaling.fit_flights`). With
    ``hover_origin`` the inputs are centred at the hover rotor speed
    (``cfg.train.hover_input_rad_s``, else the median command of ``train_fs``)
    with the half-range the largest deviation from it, and the hover state is:
    the centre of the training positions, level, yaw 0, at rest, rotors at
    hover. Otherwise the inputs are min-max scaled too. With ``heading_frame``
    the state scaler is :func:`heading_frame_scaling` of the min-max one (and
    the hover state's horizontal position 0). The model's vehicle facts are
    ``vehicle``'s with that hover.
    """
    mc = cfg.model
    s_scaler, u_scaler = fit_flights(train_fs, mc.rotor_states)
    s_center, s_half = s_scaler.center, s_scaler.half
    if mc.heading_frame:  # frame states: horizontal position and yaw start at 0, velocity turns
        s_center, s_half = heading_frame_scaling(s_center, s_half)
    u_center, u_half = u_scaler.center, u_scaler.half
    hover_state = np.zeros(mc.state_dim)
    hover_u, hover_w = hover_speeds(cfg, train_fs)
    if mc.hover_origin:
        u_all = np.concatenate([f.u for f in train_fs])
        u_center = hover_u
        u_half = np.maximum(np.abs(u_all - hover_u).max(axis=0), 1.0)
        hover_state[:3] = s_center[:3]
        if mc.rotor_states:
            hover_state[12:] = hover_w
    return DeepKoopman(
        mc,
        s_center=s_center,
        s_half=s_half,
        u_center=u_center,
        u_half=u_half,
        hover_state=hover_state,
        dt_s=round(dt_s or train_fs.dt_s, 9),
        vehicle=VehicleFacts.of(vehicle, hover_u),
        seed=cfg.train.seed,
        meta=meta,
    )


@dataclass
class FitResult:
    """What :func:`fit_from_flights` returns: the trained model, its training
    record, and the three flight splits (each split's meta names its flights)."""

    model: DeepKoopman
    result: TrainResult
    train: FlightSet
    val: FlightSet
    test: FlightSet


def fit_from_flights(
    fs: FlightSet,
    cfg: KoopmanConfig,
    *,
    vehicle: Vehicle | None = None,
    checkpoint: str | os.PathLike | None = None,
    resume: bool = False,
    progress: bool = True,
    threads: int | None = None,
    device: str = "cpu",
) -> FitResult:
    """Split by whole flight, fit the scaler on the training flights, window, train.

    Args:
        fs: every flight (``val_fraction``/``test_fraction`` of the logs are held out by
            ``split_rule``, with the training seed; :func:`dkmpc.data.windows.split_flights`).
        cfg: model and training configuration.
        vehicle: the vehicle that flew them, where the data file does not say (:func:`data_vehicle`).
        checkpoint, resume, progress, threads, device: as in :func:`train` (``device``: ``"cpu"``,
            ``"cuda"`` or ``"auto"``; the model comes back on the CPU whatever it trained on).
    """
    tc, mc = cfg.train, cfg.model
    vehicle = data_vehicle(fs, vehicle)
    fingerprint = fs.fingerprint()
    fs = model_rotor_flights(fs, mc.rotor_states, mc.rotor_source, vehicle.motor_tau_s)
    train_fs, val_fs, test_fs = split_flights(fs, tc.split_rule, tc.val_fraction, tc.test_fraction, tc.seed)
    for f in train_fs:
        model_states(f, mc.rotor_states)  # DataFormatError early if rotor speeds are missing
    meta = {
        "data_fingerprint": fingerprint,
        "data_source": fs.meta.get("source", ""),
        "data_flights": len(fs),
        "split": {
            k: v.meta.get("flight_indices", []) for k, v in (("train", train_fs), ("val", val_fs), ("test", test_fs))
        },
        "split_rule": tc.split_rule,
        "training_range": training_range(train_fs),
    }
    if tc.split_rule == "time":  # the held-out blocks of each flight (windows.blocks_subset rebuilds them)
        meta["split_blocks"] = {
            k: v.meta["split_blocks"] for k, v in (("train", train_fs), ("val", val_fs), ("test", test_fs))
        }
    w_tr = make_windows(train_fs, tc.multistep_len, rotor_states=mc.rotor_states, stride=tc.window_stride)
    w_val = (
        make_windows(val_fs, tc.multistep_len, rotor_states=mc.rotor_states, stride=tc.window_stride)
        if len(val_fs)
        else None
    )
    if tc.select_kinematics and w_val is None:
        raise ConfigError("select_kinematics needs validation flights; this split holds none out (val_fraction)")
    candidates = {"trapezoid": cfg}
    if tc.select_kinematics:
        candidates["fitted"] = cfg.replace(kinematics_fitted=True, select_kinematics=False)
    fits = {}
    for i, (name, c) in enumerate(candidates.items()):
        ckpt = checkpoint if checkpoint is None or i == 0 else Path(f"{checkpoint}.{name}")
        model = build_model(c, train_fs, vehicle, dt_s=fs.dt_s, meta=dict(meta))
        again = resume and (i == 0 or (ckpt is not None and Path(ckpt).exists()))
        result = train(
            model, w_tr, w_val, tc, checkpoint=ckpt, resume=again, progress=progress, threads=threads, device=device
        )
        fits[name] = (model, result)
    chosen = min(fits, key=lambda n: fits[n][1].best_val)
    model, result = fits[chosen]
    if tc.select_kinematics:  # what the validation flights chose between
        model.meta["kinematics_selection"] = {
            "chosen": chosen,
            "best_val": {n: r.best_val for n, (_, r) in fits.items()},
            "train_time_s": {n: r.train_time_s for n, (_, r) in fits.items()},
        }
    model.meta["train_time_s"] = result.train_time_s
    model.meta["best_epoch"] = result.best_epoch
    if result.polish:
        model.meta["polish"] = result.polish
    return FitResult(model, result, train_fs, val_fs, test_fs)
