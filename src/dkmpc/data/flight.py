"""Flight logs: :class:`Flight` (one log) and :class:`FlightSet`; ``.npz`` I/O.

Every loader in :mod:`dkmpc.data` returns a :class:`FlightSet`. The ``.npz``
file holds, per flight ``i`` (0-based inside the file), ``f{i}_t_s``,
``f{i}_x``, ``f{i}_u`` and optionally ``f{i}_rotor_speeds``, plus one JSON
string ``meta`` with the format version, the set's metadata and every flight's
metadata. It loads with ``allow_pickle=False``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dkmpc.errors import DataFormatError
from dkmpc.fileio import atomic_output
from dkmpc.state import NU, NX

FORMAT_NAME = "dkmpc-flightset"
FORMAT_VERSION = 1


def _real_array(value: Any, key: str, name: str) -> np.ndarray:
    """``value`` as a float array; complex, text or object values are refused (not cut to their real part)."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "biuf":
        raise DataFormatError(f"{key} of {name} holds {arr.dtype} values; expected real numbers")
    return arr.astype(float, copy=False)


@dataclass
class Flight:
    """One flight log at a fixed sample time.

    Attributes:
        t_s: ``(T,)`` sample times [s], strictly increasing.
        x: ``(T, 12)`` states in the order of :mod:`dkmpc.state`.
        u: ``(T, 4)`` commanded rotor speeds [rad/s]; ``u[k]`` is applied from
            ``t_s[k]`` to ``t_s[k+1]``.
        rotor_speeds: ``(T, 4)`` measured rotor speeds [rad/s], or ``None``.
        meta: JSON-serialisable metadata (source, name, units detected, ...).
    """

    t_s: np.ndarray
    x: np.ndarray
    u: np.ndarray
    rotor_speeds: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.meta, dict):
            raise DataFormatError(f"a flight's meta is a {type(self.meta).__name__}; expected a JSON object")
        name = self.meta.get("name", "flight")
        self.t_s = _real_array(self.t_s, "t_s", name)
        self.x = _real_array(self.x, "x", name)
        self.u = _real_array(self.u, "u", name)
        n = self.t_s.shape[0] if self.t_s.ndim == 1 else -1
        if self.t_s.ndim != 1 or n < 2:
            raise DataFormatError(f"t_s of {name} has shape {self.t_s.shape}; expected (T,) with T >= 2")
        if self.x.shape != (n, NX):
            raise DataFormatError(f"x of {name} has shape {self.x.shape}; expected ({n}, {NX})")
        if self.u.shape != (n, NU):
            raise DataFormatError(f"u of {name} has shape {self.u.shape}; expected ({n}, {NU})")
        if self.rotor_speeds is not None:
            self.rotor_speeds = _real_array(self.rotor_speeds, "rotor_speeds", name)
            if self.rotor_speeds.shape != (n, NU):
                raise DataFormatError(
                    f"rotor_speeds of {name} has shape {self.rotor_speeds.shape}; expected ({n}, {NU})"
                )
        for key in ("t_s", "x", "u", "rotor_speeds"):
            arr = getattr(self, key)
            if arr is not None and not np.all(np.isfinite(arr)):
                bad = int(np.argmax(~np.isfinite(arr).reshape(n, -1).all(axis=1)))
                raise DataFormatError(f"{key} of {name} has a NaN or inf value at sample {bad}")
        if np.any(np.diff(self.t_s) <= 0):
            raise DataFormatError(f"t_s of {name} is not strictly increasing")

    def __len__(self) -> int:
        return self.t_s.shape[0]

    @property
    def dt_s(self) -> float:
        """Median sample time [s]."""
        return float(np.median(np.diff(self.t_s)))

    @property
    def duration_s(self) -> float:
        """Duration [s]."""
        return float(self.t_s[-1] - self.t_s[0])


@dataclass
class FlightSet:
    """An ordered collection of flights with shared metadata."""

    flights: list[Flight]
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.flights)

    def __iter__(self) -> Iterator[Flight]:
        return iter(self.flights)

    def __getitem__(self, i: int) -> Flight:
        return self.flights[i]

    @property
    def samples(self) -> int:
        """Total number of samples over all flights."""
        return int(sum(len(f) for f in self.flights))

    @property
    def dt_s(self) -> float:
        """Median sample time [s] over all flights."""
        if not self.flights:
            raise DataFormatError("the flight set holds no flights; it has no sample time")
        return float(np.median(np.concatenate([np.diff(f.t_s) for f in self.flights])))

    @property
    def has_rotor_speeds(self) -> bool:
        """True when every flight carries measured rotor speeds."""
        return bool(self.flights) and all(f.rotor_speeds is not None for f in self.flights)

    def subset(self, indices: list[int] | np.ndarray) -> FlightSet:
        """A new set holding the flights at ``indices`` (metadata shared)."""
        return FlightSet([self.flights[int(i)] for i in indices], dict(self.meta))

    def fingerprint(self) -> str:
        """A short SHA-256 of every array, identifying this data exactly."""
        import hashlib

        h = hashlib.sha256()
        for f in self.flights:
            for arr in (f.t_s, f.x, f.u, f.rotor_speeds):
                if arr is not None:
                    h.update(np.ascontiguousarray(arr, dtype=np.float64).tobytes())
        return h.hexdigest()[:16]

    def save(self, path: str | os.PathLike) -> Path:
        """Write the set to ``path`` (``.npz``), atomically."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays: dict[str, np.ndarray] = {}
        for i, f in enumerate(self.flights):
            arrays[f"f{i}_t_s"] = f.t_s
            arrays[f"f{i}_x"] = f.x
            arrays[f"f{i}_u"] = f.u
            if f.rotor_speeds is not None:
                arrays[f"f{i}_rotor_speeds"] = f.rotor_speeds
        meta = {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "set": self.meta,
            "flights": [f.meta for f in self.flights],
        }
        arrays["meta"] = np.array(json.dumps(meta))
        with atomic_output(path, suffix=".npz") as tmp:
            np.savez_compressed(tmp, **arrays)  # pyright: ignore[reportArgumentType] (arrays by name)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> FlightSet:
        """Read a set written by :meth:`save`.

        Raises:
            DataFormatError: the file is missing, not a dkmpc flight set, or of
                a newer format version.
        """
        path = Path(path)
        if not path.is_file():
            raise DataFormatError(f"{path}: no such file")
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except Exception as exc:  # zipfile/ValueError/OSError: all mean "not ours"
            raise DataFormatError(f"{path}: not a readable .npz file ({exc})") from None
        if "meta" not in data:
            raise DataFormatError(f"{path}: no 'meta' entry; expected a dkmpc flight set")
        meta = _read_meta(path, data["meta"])
        flights = []
        for i, fmeta in enumerate(meta["flights"]):
            try:
                flights.append(
                    Flight(
                        data[f"f{i}_t_s"],
                        data[f"f{i}_x"],
                        data[f"f{i}_u"],
                        data.get(f"f{i}_rotor_speeds"),
                        fmeta,
                    )
                )
            except KeyError as exc:
                raise DataFormatError(f"{path}: flight {i + 1} lacks array {exc}") from None
        return cls(flights, meta.get("set", {}))


def _read_meta(path: Path, entry: np.ndarray) -> dict[str, Any]:
    """The checked ``meta`` entry of a flight-set file: a JSON object of this format and version."""
    if entry.dtype.kind != "U" or entry.ndim != 0:
        raise DataFormatError(f"{path}: 'meta' is a {entry.dtype} array of shape {entry.shape}; expected a JSON text")
    try:
        meta = json.loads(str(entry))
    except json.JSONDecodeError as exc:
        raise DataFormatError(f"{path}: 'meta' is not JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise DataFormatError(f"{path}: 'meta' is a JSON {type(meta).__name__}; expected an object")
    if meta.get("format") != FORMAT_NAME:
        raise DataFormatError(f"{path}: format {meta.get('format')!r}; expected {FORMAT_NAME!r}")
    version = meta.get("format_version", 0)
    if isinstance(version, bool) or not isinstance(version, int) or version < 0:
        raise DataFormatError(f"{path}: format version {version!r}; expected an integer")
    if version > FORMAT_VERSION:
        raise DataFormatError(f"{path}: format version {version}; this dkmpc reads up to {FORMAT_VERSION}")
    flights, set_meta = meta.get("flights"), meta.get("set", {})
    if not isinstance(flights, list) or not all(isinstance(f, dict) for f in flights):
        raise DataFormatError(f"{path}: 'meta' has no list of flight objects under 'flights'")
    if not isinstance(set_meta, dict):
        raise DataFormatError(f"{path}: 'meta' has a {type(set_meta).__name__} under 'set'; expected an object")
    return meta
