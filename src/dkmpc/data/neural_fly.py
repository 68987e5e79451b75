"""Neural-Fly's flight CSVs as published (O'Connell, Shi et al., Science Robotics 2022).

A file has a leading index column and one row per sample at about 50 Hz; vector and matrix cells
are Python lists in quotes. The columns read: ``t`` [s], ``p`` (position, world, z up) [m], ``v``
[m/s], ``R`` (rotation matrix, body to world, a row per list), ``w`` (body angular velocity
[rad/s]) and ``pwm`` (the four motor commands as logged); the others (``p_d``, ``v_d``, ``q``,
``T_sp``, ``q_sp``, ``hover_throttle``, ``fa``) are the controller's and the authors' and are left
out. Nothing is measured of the rotors.

The streams go through the shared clean-up (:func:`~dkmpc.data.cleanup.clean_log`): resampled to
100 Hz by linear interpolation between the logged samples (a model learns at 100 Hz; nothing is
extrapolated), gaps split the flight, ground samples are cut. The vehicle is not published with the
data: without one the commands are normalised by :data:`PWM_FULL_SCALE` to 0..1 (enough to inspect
and convert, not to train on; ``train`` refuses such a set); a vehicle whose command map is in
``"PWM us"`` maps them to rotor speeds. Euler angles are the ZYX angles of ``R``.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from dkmpc.data.cleanup import build_flight_set, clean_log
from dkmpc.data.flight import FlightSet
from dkmpc.data.rawlog import CleanupOptions, RawLog, Stream
from dkmpc.errors import DataFormatError
from dkmpc.plant.profiles import vehicle_profile
from dkmpc.plant.vehicle import Vehicle
from dkmpc.state import NU

#: The columns a Neural-Fly file must have (besides its index column).
COLUMNS = ("t", "p", "v", "R", "w", "pwm")
#: The commands' full scale without a vehicle: the published files' commands stay below it.
PWM_FULL_SCALE = 2000.0
#: The unit of a command map that takes these commands (as the ULog reader's).
PWM_US_UNIT = "PWM us"


def is_neural_fly_csv(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a CSV whose header has Neural-Fly's columns (read from its first line only)."""
    path = Path(path)
    if path.suffix.lower() != ".csv" or not path.is_file():
        return False
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            header = next(csv.reader([fh.readline()]), [])
    except (OSError, UnicodeDecodeError):
        return False
    return set(COLUMNS) <= {c.strip() for c in header}


def _column(path: Path, rows: list[list[str]], index: int, name: str, width: int) -> np.ndarray:
    out = np.empty((len(rows), width))
    for k, row in enumerate(rows):
        try:
            v = np.asarray(json.loads(row[index]), dtype=float).reshape(-1)
        except (IndexError, ValueError, TypeError):
            raise DataFormatError(f"{path}, line {k + 2}, column {name}: not a list of {width} numbers") from None
        if v.size != width or not np.all(np.isfinite(v)):
            raise DataFormatError(f"{path}, line {k + 2}, column {name}: {v.size} values; expected {width} finite ones")
        out[k] = v
    return out


def rotation_to_euler(r: np.ndarray) -> np.ndarray:
    """``(n, 3)`` ZYX Euler angles (roll, pitch, yaw) [rad] of ``(n, 3, 3)`` body-to-world rotation matrices."""
    roll = np.arctan2(r[:, 2, 1], r[:, 2, 2])
    pitch = -np.arcsin(np.clip(r[:, 2, 0], -1.0, 1.0))
    yaw = np.arctan2(r[:, 1, 0], r[:, 0, 0])
    return np.stack([roll, pitch, yaw], axis=1)


def neural_fly_to_raw_log(path: str | os.PathLike, vehicle: Vehicle | None) -> RawLog:
    """Read one Neural-Fly CSV into dkmpc's streams (module docstring).

    Raises:
        DataFormatError: a missing column, a cell that is not a list of the expected numbers, or
            times that do not increase.
    """
    path = Path(path)
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise DataFormatError(f"{path}: empty file")
    header = [c.strip() for c in rows[0]]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise DataFormatError(f"{path}: no column {', '.join(missing)}; expected Neural-Fly's {', '.join(COLUMNS)}")
    body = [r for r in rows[1:] if r]
    if len(body) < 2:
        raise DataFormatError(f"{path}: {len(body)} samples; expected at least 2")
    col = {name: header.index(name) for name in COLUMNS}
    try:
        t = np.array([float(r[col["t"]]) for r in body])
    except (IndexError, ValueError):
        raise DataFormatError(f"{path}: column t holds something that is not a number") from None
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise DataFormatError(f"{path}: column t is not strictly increasing finite times")
    rot = _column(path, body, col["R"], "R", 9).reshape(-1, 3, 3)
    if np.any(np.abs(np.linalg.det(rot) - 1.0) > 0.05):
        k = int(np.argmax(np.abs(np.linalg.det(rot) - 1.0) > 0.05))
        raise DataFormatError(
            f"{path}, line {k + 2}, column R: not a rotation matrix (det {np.linalg.det(rot[k]):.3g})"
        )
    pwm = _column(path, body, col["pwm"], "pwm", NU)
    cm = None if vehicle is None else vehicle.command_map
    meta: dict[str, Any] = {"reader": "neural-fly", "rotor_speeds": None}
    if vehicle is not None and cm is not None and cm.unit.startswith(PWM_US_UNIT):
        inputs = cm.to_speed(np.clip(pwm, cm.lo, cm.hi))
        meta["inputs"] = f"commanded: pwm through {vehicle.name}'s map ({cm.unit})"
    elif vehicle is None:
        inputs = np.clip(pwm / PWM_FULL_SCALE, 0.0, 1.0)
        meta["inputs"] = f"commanded: pwm / {PWM_FULL_SCALE:g} (no vehicle given: normalised 0..1)"
    else:
        raise DataFormatError(
            f"{path}: the vehicle {vehicle.name!r} has no {PWM_US_UNIT!r} command map for Neural-Fly's pwm commands; "
            "give a vehicle TOML with one, or no vehicle to inspect the log"
        )
    streams = {
        "position": Stream(t, _column(path, body, col["p"], "p", 3)),
        "velocity": Stream(t, _column(path, body, col["v"], "v", 3)),
        "euler": Stream(t, rotation_to_euler(rot), unwrap_cols=(2,)),
        "rates": Stream(t, _column(path, body, col["w"], "w", 3)),
        "inputs": Stream(t, inputs),
    }
    meta["attitude"] = "R (body to world) -> ZYX Euler"
    meta["motor_order"] = "pwm 0..3 = rotors 1..4 (as logged; the airframe's order is not published)"
    return RawLog(str(path), streams, meta)


def read_neural_fly(
    path: str | os.PathLike,
    *,
    vehicle: str | Path | Vehicle | None = None,
    options: CleanupOptions | None = None,
    allow_empty: bool = False,
) -> FlightSet:
    """Read one Neural-Fly CSV, or a folder of them, as cleaned 100 Hz flights (module docstring).

    Raises:
        DataFormatError: a malformed file, or nothing airborne left.
    """
    path = Path(path)
    files = sorted(p for p in path.iterdir() if is_neural_fly_csv(p)) if path.is_dir() else [path]
    if not files:
        raise DataFormatError(f"{path}: no Neural-Fly CSV (columns {', '.join(COLUMNS)})")
    veh = None if vehicle is None else vehicle_profile(vehicle)
    opts = options or CleanupOptions()
    results = [clean_log(neural_fly_to_raw_log(f, veh), veh, opts) for f in files]
    return build_flight_set(
        results, fmt="neural-fly", source=str(path), vehicle=veh, options=opts, allow_empty=allow_empty
    )
