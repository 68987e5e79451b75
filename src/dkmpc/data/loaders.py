"""One entry point for every flight-log format: ``.npz``, Pelican ``.mat``, ``.csv``, folder of CSVs."""

from __future__ import annotations

import os
from pathlib import Path

from dkmpc.data.csv import read_flight_csv, read_flight_csv_dir, write_flight_csv, write_flight_csv_dir
from dkmpc.data.flight import FlightSet
from dkmpc.data.pelican import read_pelican_mat
from dkmpc.errors import DataFormatError

FORMATS = {".npz": "npz", ".mat": "pelican-mat", ".csv": "csv"}


def flight_format(path: str | os.PathLike) -> str:
    """``"npz"``, ``"pelican-mat"``, ``"csv"`` or ``"csv-folder"``, from the path alone.

    Raises:
        DataFormatError: the path does not exist or has an unknown extension.
    """
    path = Path(path)
    if path.is_dir():
        return "csv-folder"
    if not path.exists():
        raise DataFormatError(f"{path}: no such file or folder")
    fmt = FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise DataFormatError(
            f"{path}: unknown extension {path.suffix!r}; expected .npz, .mat, .csv or a folder of .csv files"
        )
    return fmt


def load_flights(path: str | os.PathLike, **pelican_options) -> FlightSet:
    """Read flights from ``path``, dispatching on its extension.

    Args:
        path: ``.npz`` (:meth:`FlightSet.load`), ``.mat`` (:func:`read_pelican_mat`),
            ``.csv`` (one flight) or a folder of ``.csv`` files (one flight each).
        **pelican_options: passed to :func:`read_pelican_mat` (``angle_unit``, ...).

    Raises:
        DataFormatError: unknown format or a malformed file.
    """
    fmt = flight_format(path)
    if pelican_options and fmt != "pelican-mat":
        raise DataFormatError(f"{path}: options {sorted(pelican_options)} apply to Pelican .mat files only")
    if fmt == "npz":
        fs = FlightSet.load(path)
        fs.meta.setdefault("format", "npz")
        return fs
    if fmt == "pelican-mat":
        return read_pelican_mat(path, **pelican_options)
    if fmt == "csv":
        return FlightSet([read_flight_csv(path)], {"format": "csv", "source": str(path)})
    return read_flight_csv_dir(path)


def save_flights(fs: FlightSet, path: str | os.PathLike) -> Path:
    """Write flights: ``.npz``; ``.csv`` (exactly one flight); anything else is a folder of CSVs.

    Raises:
        DataFormatError: ``.csv`` asked for several flights, or ``.mat`` (not written).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npz":
        return fs.save(path)
    if suffix == ".csv":
        if len(fs) != 1:
            raise DataFormatError(f"{path}: a .csv holds one flight, this set has {len(fs)}; give a folder instead")
        return write_flight_csv(fs[0], path)
    if suffix == ".mat":
        raise DataFormatError(f"{path}: writing .mat is not supported; write .npz or a folder of CSVs")
    if path.exists() and not path.is_dir():
        raise DataFormatError(f"{path}: exists and is not a folder")
    write_flight_csv_dir(fs, path)
    return path
