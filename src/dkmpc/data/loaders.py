"""One entry point for every flight-log format, chosen by content: ULog, Crazyflie micro-SD, ``.npz``, Pelican ``.mat``,
``.csv``, and folders of Crazyflie logs or CSVs.

Every load ends with the plausibility checks of :mod:`dkmpc.data.plausibility` (values in physical
ranges, one sample time per set, optionally the sample time a caller needs).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from dkmpc.data.crazyflie_usd import DEFAULT_VEHICLE, is_usd_log, read_crazyflie_usd
from dkmpc.data.csv import read_flight_csv, read_flight_csv_dir, write_flight_csv, write_flight_csv_dir
from dkmpc.data.csv_mapping import CsvMapping, read_mapped_csv
from dkmpc.data.flight import FlightSet
from dkmpc.data.neural_fly import is_neural_fly_csv, read_neural_fly
from dkmpc.data.pelican import read_pelican_mat
from dkmpc.data.plausibility import SAMPLE_TIME_S, check_set, vehicle_mismatch
from dkmpc.data.rawlog import CleanupOptions
from dkmpc.data.ulog import is_ulog, read_ulog
from dkmpc.errors import ConfigError, DataFormatError
from dkmpc.plant.profiles import vehicle_profile
from dkmpc.plant.vehicle import Vehicle, vehicle_differences

FORMATS = {".npz": "npz", ".mat": "pelican-mat", ".csv": "csv", ".ulg": "ulog"}
#: Formats read through :mod:`dkmpc.data.cleanup` (they take ``cleanup=``).
CLEANED_FORMATS = ("ulog", "crazyflie-usd", "crazyflie-usd-folder", "neural-fly", "neural-fly-folder", "csv-mapped")
#: Reader options each format accepts through :func:`load_flights`.
READER_OPTIONS: dict[str, tuple[str, ...]] = {
    "pelican-mat": ("angle_unit", "rate_unit", "motors", "align", "motor_order", "dt_s"),
    "ulog": ("require_valid",),
}
_FORMAT_LABELS = {"pelican-mat": "Pelican .mat", "ulog": "ULog"}
_MAT_MAGIC = b"MATLAB"
_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
_ZIP_MAGIC = b"PK\x03\x04"


def _by_content(path: Path) -> str | None:
    if is_ulog(path):
        return "ulog"
    if is_usd_log(path):
        return "crazyflie-usd"
    try:
        with open(path, "rb") as fh:
            head = fh.read(8)
    except OSError:
        return None
    if head.startswith((_MAT_MAGIC, _HDF5_MAGIC)):
        return "pelican-mat"
    if head.startswith(_ZIP_MAGIC) and path.suffix.lower() == ".npz":
        return "npz"
    if is_neural_fly_csv(path):
        return "neural-fly"
    return None


def flight_format(path: str | os.PathLike) -> str:
    """The format of ``path``: by content first (magic bytes), then by extension.

    ``"ulog"`` (``ULog`` magic), ``"crazyflie-usd"`` (first byte 0xBC, version 1 or 2),
    ``"pelican-mat"`` (MATLAB header), ``"npz"``, ``"csv"``; a folder is
    ``"neural-fly"`` (a CSV with Neural-Fly's columns, :mod:`dkmpc.data.neural_fly`); a folder is
    ``"crazyflie-usd-folder"`` when it holds Crazyflie logs (other files such as ``config.txt``
    are skipped), ``"neural-fly-folder"`` when it holds Neural-Fly CSVs, else ``"csv-folder"``.

    Raises:
        DataFormatError: the path does not exist, or neither its content nor its extension is known.
    """
    path = Path(path)
    if path.is_dir():
        if any(p.is_file() and is_usd_log(p) for p in path.iterdir()):
            return "crazyflie-usd-folder"
        if any(is_neural_fly_csv(p) for p in path.iterdir()):
            return "neural-fly-folder"
        return "csv-folder"
    if not path.exists():
        raise DataFormatError(f"{path}: no such file or folder")
    if not path.is_file():  # a FIFO would block the read of its first bytes
        raise DataFormatError(f"{path}: not a regular file or folder (a FIFO, device or socket); give a file")
    fmt = _by_content(path) or FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise DataFormatError(
            f"{path}: unknown extension {path.suffix!r} and content; expected a ULog, a Crazyflie micro-SD log, "
            ".npz, .mat, .csv or a folder of Crazyflie logs or .csv files"
        )
    return fmt


def load_flights(
    path: str | os.PathLike,
    *,
    vehicle: str | Path | Vehicle | None = None,
    expected_dt_s: float | None = SAMPLE_TIME_S,
    cleanup: CleanupOptions | None = None,
    allow_empty: bool = False,
    mapping: CsvMapping | str | os.PathLike | None = None,
    **reader_options: Any,
) -> FlightSet:
    """Read flights from ``path``, dispatching on its content, and check them.

    Args:
        path: a ULog (:func:`~dkmpc.data.ulog.read_ulog`), a Crazyflie micro-SD log or a folder of
            them (:func:`~dkmpc.data.crazyflie_usd.read_crazyflie_usd`), ``.npz``
            (:meth:`FlightSet.load`), Pelican ``.mat`` (:func:`read_pelican_mat`), ``.csv`` (one
            flight) or a folder of ``.csv`` files (one flight each).
        vehicle: profile name, TOML file or :class:`Vehicle`. A ULog without one keeps its commands
            normalised to 0..1 (the set then names no vehicle: inspect it, do not train on it); a
            Crazyflie log defaults to ``"crazyflie"``; for the other formats it is only recorded in
            the set's meta (``"vehicle"``) when the file has none.
        expected_dt_s: the sample time the caller needs [s]; another one is refused
            (:func:`~dkmpc.data.plausibility.check_rate`). Default: the project's 100 Hz
            (:data:`~dkmpc.data.plausibility.SAMPLE_TIME_S`); ``None``: any steady rate.
        cleanup: clean-up settings for ULog and Crazyflie logs (:class:`CleanupOptions`).
        allow_empty: a ULog or Crazyflie log with no clean airborne segment gives an empty set whose
            meta says why (``empty_reason``), instead of an error.
        mapping: a CSV (or a folder of them) of another layout, read through this mapping
            (:class:`~dkmpc.data.csv_mapping.CsvMapping`, or its TOML file).
        **reader_options: format options: Pelican ``angle_unit``, ``motors``, ...; ULog ``require_valid``.

    Raises:
        DataFormatError: unknown format, a malformed or damaged file, implausible values, mixed
            sample rates or the wrong sample time.
        ConfigError: an unknown vehicle, or a file that names another vehicle than ``vehicle``.
    """
    fmt = "csv-mapped" if mapping is not None else flight_format(path)
    allowed = READER_OPTIONS.get(fmt, ())
    extra = sorted(set(reader_options) - set(allowed))
    if extra:
        where = [f for f, opts in READER_OPTIONS.items() if set(extra) <= set(opts)]
        apply = f"apply to {', '.join(_FORMAT_LABELS[w] for w in where)} files only" if where else "are unknown"
        raise DataFormatError(f"{path}: options {extra} {apply} (this is {fmt})")
    if cleanup is not None and fmt not in CLEANED_FORMATS:
        raise DataFormatError(
            f"{path}: cleanup options apply to {', '.join(CLEANED_FORMATS)} files only (this is {fmt})"
        )
    if fmt == "ulog":
        fs = read_ulog(path, vehicle=vehicle, options=cleanup, allow_empty=allow_empty, **reader_options)
    elif fmt in ("crazyflie-usd", "crazyflie-usd-folder"):
        fs = read_crazyflie_usd(
            path, vehicle=vehicle if vehicle is not None else DEFAULT_VEHICLE, options=cleanup, allow_empty=allow_empty
        )
    elif fmt == "csv-mapped":
        m = mapping if isinstance(mapping, CsvMapping) else CsvMapping.from_toml(mapping)  # pyright: ignore[reportArgumentType]
        if not Path(path).exists():
            raise DataFormatError(f"{path}: no such file or folder")
        fs = read_mapped_csv(path, m, vehicle=vehicle, options=cleanup, allow_empty=allow_empty)
    elif fmt in ("neural-fly", "neural-fly-folder"):
        fs = read_neural_fly(path, vehicle=vehicle, options=cleanup, allow_empty=allow_empty)
    elif fmt == "npz":
        fs = FlightSet.load(path)
        fs.meta.setdefault("format", "npz")
    elif fmt == "pelican-mat":
        fs = read_pelican_mat(path, **reader_options)
    elif fmt == "csv":
        fs = FlightSet([read_flight_csv(path)], {"format": "csv", "source": str(path)})
    else:
        fs = read_flight_csv_dir(path)
    stored = fs.meta.get("vehicle")
    # the file's own vehicle is checked whether or not one is given (``data info`` reads it as ``train`` does)
    named = None if stored is None else stored_vehicle(stored, path)
    given = None if vehicle is None else vehicle_profile(vehicle)
    if given is not None and fmt not in CLEANED_FORMATS:
        differ = [] if named is None else vehicle_differences(named, given)
        if named is None:
            fs.meta["vehicle"] = given.to_dict()
        elif differ:
            raise ConfigError(
                f"{path}: flown by {named.name!r}, not by {given.name!r} (--vehicle): {'; '.join(differ[:3])}"
            )
    check_set(fs, source=str(path), expected_dt_s=expected_dt_s)
    flown_by = given or named
    if flown_by is not None:
        fs.meta["vehicle_check"] = vehicle_mismatch(fs, flown_by, source=str(path))
    return fs


def stored_vehicle(stored: Any, path: str | os.PathLike) -> Vehicle:
    """The vehicle a file names (a profile name or a vehicle's facts), checked."""
    if isinstance(stored, str):
        return vehicle_profile(stored)
    if not isinstance(stored, dict):
        raise DataFormatError(f"{path}: its vehicle is a {type(stored).__name__}; expected a name or an object")
    return Vehicle.from_dict(stored, where=str(path))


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
