"""Flight CSVs of any layout, read through a small mapping file instead of hand code.

A mapping (a TOML file, :meth:`CsvMapping.from_toml`) says where each quantity is and how it is
written; a value is either a list of scalar columns (``["x", "y", "z"]``) or one column whose
cells are lists (``"p"``, cells like ``"[0.1, 0.2, 1.5]"``; a matrix cell is read row by row)::

    name = "my logger"
    time = "t"                      # the time column
    time_unit = "s"                 # s | ms | us | ns
    position = ["x", "y", "z"]      # [m]; leave it out to integrate the velocity (said so by data info)
    velocity = ["vx", "vy", "vz"]   # [m/s]
    quaternion = "q"                # or rotation = "R" (body to world), or euler = [...]
    quaternion_order = "xyzw"       # or "wxyz"
    rates = ["p", "q", "r"]         # body angular velocity
    rates_unit = "rad/s"            # or "deg/s"
    inputs = ["m1", "m2", "m3", "m4"]
    inputs_kind = "command"         # rotor_speed (rad/s) | rpm | command (a vehicle's command map)
    inputs_measured = false         # true: the inputs are measured rotor speeds, not commands
    command_unit = "PWM us"         # the command map a vehicle needs for them
    command_full_scale = 2000.0     # without a vehicle: commands / full scale, normalised 0..1
    world_frame = "ENU"             # or "NED"
    body_frame = "FLU"              # or "FRD"

The streams then go through the shared clean-up (:func:`~dkmpc.data.cleanup.clean_log`):
resampled to 100 Hz between the logged samples, split at gaps, ground cut. Neural-Fly's published
files are one such mapping (:data:`dkmpc.data.neural_fly.NEURAL_FLY`).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dkmpc.data.cleanup import build_flight_set, clean_log
from dkmpc.data.flight import FlightSet
from dkmpc.data.rawlog import CleanupOptions, RawLog, Stream
from dkmpc.data.ulog import FRD_TO_FLU, NED_TO_ENU, PWM_US_UNIT
from dkmpc.errors import ConfigError, DataFormatError
from dkmpc.fileio import read_input_text
from dkmpc.plant.profiles import vehicle_profile
from dkmpc.plant.vehicle import RPM_TO_RAD_S, Vehicle
from dkmpc.state import NU, euler_to_rotmat, rotmat_to_euler

Columns = tuple[str, ...] | str
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
INPUT_KINDS = ("rotor_speed", "rpm", "command")


@dataclass(frozen=True)
class CsvMapping:
    """Where a CSV keeps each quantity (module docstring); one of ``quaternion``, ``rotation``, ``euler``."""

    name: str
    time: str
    velocity: Columns
    rates: Columns
    inputs: Columns
    position: Columns | None = None
    quaternion: Columns | None = None
    rotation: Columns | None = None
    euler: Columns | None = None
    time_unit: str = "s"
    quaternion_order: str = "xyzw"
    euler_unit: str = "rad"
    rates_unit: str = "rad/s"
    inputs_kind: str = "rotor_speed"
    command_unit: str = PWM_US_UNIT
    command_full_scale: float = 1.0
    world_frame: str = "ENU"
    body_frame: str = "FLU"
    inputs_measured: bool = False

    def __post_init__(self) -> None:
        attitude = [k for k in ("quaternion", "rotation", "euler") if getattr(self, k) is not None]
        if len(attitude) != 1:
            raise ConfigError(f"mapping {self.name!r}: give one of quaternion, rotation, euler; found {attitude}")
        checks = {
            "time_unit": (self.time_unit, tuple(TIME_UNITS)),
            "quaternion_order": (self.quaternion_order, ("xyzw", "wxyz")),
            "euler_unit": (self.euler_unit, ("rad", "deg")),
            "rates_unit": (self.rates_unit, ("rad/s", "deg/s")),
            "inputs_kind": (self.inputs_kind, INPUT_KINDS),
            "world_frame": (self.world_frame, ("ENU", "NED")),
            "body_frame": (self.body_frame, ("FLU", "FRD")),
        }
        for key, (value, allowed) in checks.items():
            if value not in allowed:
                raise ConfigError(f"mapping {self.name!r}: {key} = {value!r}; expected one of {list(allowed)}")
        if not (isinstance(self.command_full_scale, (int, float)) and self.command_full_scale > 0):
            raise ConfigError(f"mapping {self.name!r}: command_full_scale = {self.command_full_scale!r}; expected > 0")
        for key in ("velocity", "rates", "inputs", *attitude, *(("position",) if self.position is not None else ())):
            value = getattr(self, key)
            if isinstance(value, list):
                object.__setattr__(self, key, tuple(value))
            value = getattr(self, key)
            if not (isinstance(value, str) or (isinstance(value, tuple) and all(isinstance(c, str) for c in value))):
                raise ConfigError(f"mapping {self.name!r}: {key} = {value!r}; expected a column or a list of columns")

    @classmethod
    def from_dict(cls, d: Any, where: str = "mapping") -> CsvMapping:
        """From a dict of the fields; unknown keys are refused."""
        if not isinstance(d, dict):
            raise ConfigError(f"{where}: a mapping must be a table; found {type(d).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        d = {"name": where, **d}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ConfigError(f"{where}: unknown mapping keys {unknown}; expected some of {sorted(names)}")
        try:
            return cls(**d)
        except TypeError as exc:
            raise ConfigError(f"{where}: {exc}") from None

    @classmethod
    def from_toml(cls, path: str | os.PathLike) -> CsvMapping:
        """Read a mapping file (module docstring)."""
        path = Path(path)
        try:
            data = tomllib.loads(read_input_text(path, "mapping file"))
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: not a readable mapping file ({exc})") from None
        return cls.from_dict(data, where=str(path))

    def columns(self) -> set[str]:
        """Every column the mapping reads."""
        out = {self.time}
        for key in ("position", "velocity", "rates", "inputs", "quaternion", "rotation", "euler"):
            value = getattr(self, key)
            if value is not None:
                out |= {value} if isinstance(value, str) else set(value)
        return out


def header_of(path: str | os.PathLike) -> list[str]:
    """The column names of a CSV's first line (``[]`` where it cannot be read)."""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            return [c.strip() for c in next(csv.reader([fh.readline()]), [])]
    except (OSError, UnicodeDecodeError):
        return []


class _Table:
    """A CSV's rows by column name, each value read as numbers (a scalar column, or list cells)."""

    def __init__(self, path: Path) -> None:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = [r for r in csv.reader(fh) if r]
        if len(rows) < 3:
            raise DataFormatError(f"{path}: {max(0, len(rows) - 1)} samples; expected at least 2")
        self.path, self.header, self.rows = path, [c.strip() for c in rows[0]], rows[1:]

    def _cells(self, name: str) -> list[str]:
        if name not in self.header:
            raise DataFormatError(f"{self.path}: no column {name!r}; found {', '.join(c for c in self.header if c)}")
        i = self.header.index(name)
        return [r[i] if i < len(r) else "" for r in self.rows]

    def read(self, spec: Columns, width: int, what: str) -> np.ndarray:
        """``(n, width)`` numbers of ``spec`` (one list column, or ``width`` scalar columns)."""
        if isinstance(spec, str):
            out = np.empty((len(self.rows), width))
            for k, cell in enumerate(self._cells(spec)):
                try:
                    v = np.asarray(json.loads(cell), dtype=float).reshape(-1)
                except (ValueError, TypeError):
                    v = np.empty(0)
                if v.size != width or not np.all(np.isfinite(v)):
                    raise DataFormatError(
                        f"{self.path}, line {k + 2}, column {spec}: {v.size} values; expected {width} finite ones"
                    )
                out[k] = v
            return out
        if len(spec) != width:
            raise DataFormatError(f"{self.path}: {what} names {len(spec)} columns; expected {width}")
        cols = []
        for name in spec:
            try:
                col = np.array([float(c) for c in self._cells(name)])
            except ValueError:
                raise DataFormatError(f"{self.path}, column {name}: a cell that is not a number") from None
            if not np.all(np.isfinite(col)):
                raise DataFormatError(f"{self.path}, column {name}: NaN or inf")
            cols.append(col)
        return np.stack(cols, axis=1)


def _rotation_matrices(table: _Table, m: CsvMapping) -> np.ndarray:
    """``(n, 3, 3)`` body-to-world rotations in the mapping's own frames."""
    from scipy.spatial.transform import Rotation

    if m.rotation is not None:
        r = table.read(m.rotation, 9, "rotation").reshape(-1, 3, 3)
        det = np.linalg.det(r)
        if np.any(np.abs(det - 1.0) > 0.05):
            k = int(np.argmax(np.abs(det - 1.0) > 0.05))
            raise DataFormatError(f"{table.path}, line {k + 2}: not a rotation matrix (det {det[k]:.3g})")
        return r
    if m.quaternion is not None:
        q = table.read(m.quaternion, 4, "quaternion")
        q = q if m.quaternion_order == "xyzw" else q[:, [1, 2, 3, 0]]
        norm = np.linalg.norm(q, axis=1)
        if np.any(np.abs(norm - 1.0) > 0.05):
            k = int(np.argmax(np.abs(norm - 1.0) > 0.05))
            raise DataFormatError(f"{table.path}, line {k + 2}: not a unit quaternion (norm {norm[k]:.3g})")
        return Rotation.from_quat(q).as_matrix()
    e = table.read(m.euler, 3, "euler")  # pyright: ignore[reportArgumentType] (one of the three is set)
    return euler_to_rotmat(np.deg2rad(e) if m.euler_unit == "deg" else e)


def integrate(t_s: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``(n, 3)`` positions [m] from velocities ``v (n, 3)`` [m/s] at times ``t_s`` (trapezoids, from 0).

    What a log without a position gives: it drifts with every velocity error, so it is marked as such.
    """
    steps = 0.5 * (v[1:] + v[:-1]) * np.diff(t_s)[:, None]
    return np.vstack([np.zeros((1, 3)), np.cumsum(steps, axis=0)])


def mapped_raw_log(path: str | os.PathLike, mapping: CsvMapping, vehicle: Vehicle | None) -> RawLog:
    """One CSV read through ``mapping`` into dkmpc's streams (world ENU, body FLU, SI units).

    Raises:
        DataFormatError: a missing column, a cell of the wrong size, times that do not increase, commands
            that no map of ``vehicle`` turns into rotor speeds.
    """
    path = Path(path)
    table = _Table(path)
    m = mapping
    t = table.read((m.time,), 1, "time")[:, 0] * TIME_UNITS[m.time_unit]
    if np.any(np.diff(t) <= 0):
        raise DataFormatError(f"{path}: column {m.time} is not strictly increasing")
    vel = table.read(m.velocity, 3, "velocity")
    pos = table.read(m.position, 3, "position") if m.position is not None else integrate(t, vel)
    rot = _rotation_matrices(table, m)
    rates = table.read(m.rates, 3, "rates")
    rates = np.deg2rad(rates) if m.rates_unit == "deg/s" else rates
    if m.world_frame == "NED":
        pos, vel, rot = pos @ NED_TO_ENU.T, vel @ NED_TO_ENU.T, NED_TO_ENU @ rot
    if m.body_frame == "FRD":
        rot, rates = rot @ FRD_TO_FLU, rates @ FRD_TO_FLU.T
    raw_u = table.read(m.inputs, NU, "inputs")
    meta: dict[str, Any] = {"reader": f"csv mapping {m.name}", "rotor_speeds": None}
    measured = bool(m.inputs_measured)
    if m.inputs_kind == "rotor_speed":
        u, meta["inputs"] = raw_u, "rotor speeds [rad/s] as logged"
    elif m.inputs_kind == "rpm":
        u, meta["inputs"] = raw_u * RPM_TO_RAD_S, "rotor speeds [rpm] as logged, to rad/s"
    else:
        cm = None if vehicle is None else vehicle.command_map
        if vehicle is not None and cm is not None and cm.unit.startswith(m.command_unit):
            u = cm.to_speed(np.clip(raw_u, cm.lo, cm.hi))
            meta["inputs"] = f"commanded: through {vehicle.name}'s map ({cm.unit})"
        elif vehicle is None:
            u = np.clip(raw_u / m.command_full_scale, 0.0, 1.0)
            meta["inputs"] = f"commanded: / {m.command_full_scale:g} (no vehicle given: normalised 0..1)"
        else:
            raise DataFormatError(
                f"{path}: the vehicle {vehicle.name!r} has no {m.command_unit!r} command map for these commands; "
                "give a vehicle TOML with one, or no vehicle to inspect the log"
            )
    streams = {
        "position": Stream(t, pos),
        "velocity": Stream(t, vel),
        "euler": Stream(t, rotmat_to_euler(rot), unwrap_cols=(2,)),
        "rates": Stream(t, rates),
        "inputs": Stream(t, u),
    }
    meta["frames"] = f"world {m.world_frame} -> ENU, body {m.body_frame} -> FLU"
    return RawLog(str(path), streams, meta, inputs_measured=measured)


def read_mapped_csv(
    path: str | os.PathLike,
    mapping: CsvMapping,
    *,
    vehicle: str | Path | Vehicle | None = None,
    options: CleanupOptions | None = None,
    allow_empty: bool = False,
    fmt: str = "csv-mapped",
) -> FlightSet:
    """A CSV, or a folder of them (those with the mapping's columns), as cleaned 100 Hz flights.

    Raises:
        DataFormatError: a malformed file, no matching file in a folder, or nothing airborne left.
    """
    path = Path(path)
    need = mapping.columns()
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() == ".csv" and need <= set(header_of(p)))
        if not files:
            raise DataFormatError(f"{path}: no CSV with the columns of mapping {mapping.name!r} ({sorted(need)})")
    else:
        files = [path]
    veh = None if vehicle is None else vehicle_profile(vehicle)
    opts = options or CleanupOptions()
    results = [clean_log(mapped_raw_log(f, mapping, veh), veh, opts) for f in files]
    normalised = veh is None and mapping.inputs_kind == "command"
    fs = build_flight_set(
        results,
        fmt=fmt,
        source=str(path),
        vehicle=veh,
        options=opts,
        allow_empty=allow_empty,
        inputs_normalised=normalised,
    )
    fs.meta["mapping"] = dataclasses.asdict(mapping)
    if mapping.position is None:
        fs.meta["position_source"] = "integrated from the velocity (the log has no position; it drifts)"
    return fs
