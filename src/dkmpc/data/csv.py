"""Plain CSV flight logs and references, with a header naming the columns.

A flight CSV has one row per sample and these columns, in any order:

* ``t_s`` [s], strictly increasing;
* the 12 states ``px py pz roll pitch yaw vx vy vz p q r`` (:data:`~dkmpc.state.STATE_NAMES`;
  SI units, angles in radians);
* the 4 commanded rotor speeds ``w1 w2 w3 w4`` [rad/s] (:data:`~dkmpc.state.INPUT_NAMES`);
* optionally the 4 measured rotor speeds ``rotor1 rotor2 rotor3 rotor4`` [rad/s]
  (:data:`ROTOR_NAMES`), all four or none.

Lines starting with ``#`` are comments; :func:`write_flight_csv` writes the
flight's metadata as one ``# meta: {json}`` line, which :func:`read_flight_csv`
reads back. Values are written with 17 significant digits, so a round trip is
exact. A reference CSV has columns ``t_s, px, py, pz`` and optionally ``yaw`` [rad].
"""

from __future__ import annotations

import csv as _csv
import json
import os
from pathlib import Path

import numpy as np

from dkmpc.data.flight import Flight, FlightSet
from dkmpc.errors import DataFormatError
from dkmpc.fileio import atomic_output
from dkmpc.state import INPUT_NAMES, ROTOR_STATE_NAMES, STATE_NAMES

ROTOR_NAMES = ROTOR_STATE_NAMES
FLIGHT_COLUMNS: tuple[str, ...] = ("t_s",) + STATE_NAMES + INPUT_NAMES
REFERENCE_COLUMNS: tuple[str, ...] = ("t_s", "px", "py", "pz")
META_PREFIX = "# meta:"


def _fast_parse(rows: list[tuple[int, str]], ncol: int) -> np.ndarray | None:
    """All rows as ``(T, ncol)`` floats when every cell is a finite number, else ``None``."""
    try:
        data = np.loadtxt([line for _, line in rows], delimiter=",", ndmin=2, dtype=float)
    except ValueError:
        return None
    if data.shape != (len(rows), ncol) or not np.all(np.isfinite(data)):
        return None
    return data


def _checked_parse(path: Path, header: list[str], rows: list[tuple[int, str]]) -> np.ndarray:
    """Cell-by-cell parse that raises on the first bad cell, naming file, line and column."""
    ncol = len(header)
    data = np.empty((len(rows), ncol))
    for r, (lineno, line) in enumerate(rows):
        cells = next(_csv.reader([line]))
        if len(cells) != ncol:
            raise DataFormatError(f"{path}, line {lineno}: {len(cells)} values; expected {ncol} (one per column)")
        for c, cell in enumerate(cells):
            try:
                v = float(cell)
            except ValueError:
                raise DataFormatError(
                    f"{path}, line {lineno}, column {header[c]}: {cell.strip()!r} is not a number"
                ) from None
            if not np.isfinite(v):
                raise DataFormatError(f"{path}, line {lineno}, column {header[c]}: {cell.strip()} (NaN or inf)")
            data[r, c] = v
    return data


def _read_table(path: Path, required: tuple[str, ...], optional: tuple[str, ...]) -> tuple[dict[str, np.ndarray], dict]:
    """Parse a CSV into ``{column: (T,) array}``, checking names and every cell.

    Returns the columns and the metadata found in a ``# meta:`` line (or ``{}``).
    """
    if not path.is_file():
        what = (
            "not a regular file (a FIFO, device or socket)" if path.exists() and not path.is_dir() else "no such file"
        )
        raise DataFormatError(f"{path}: {what}")
    try:
        text = path.read_text(encoding="utf-8")
    except (UnicodeDecodeError, OSError) as exc:
        raise DataFormatError(f"{path}: not a readable text file ({exc})") from None
    meta: dict = {}
    header: list[str] | None = None
    header_line = 0
    rows: list[tuple[int, str]] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            if stripped.startswith(META_PREFIX) and header is None:
                try:
                    meta = json.loads(stripped[len(META_PREFIX) :])
                except json.JSONDecodeError as exc:
                    raise DataFormatError(f"{path}, line {lineno}: metadata is not JSON ({exc})") from None
            continue
        if header is None:
            header, header_line = [c.strip() for c in next(_csv.reader([line]))], lineno
        else:
            rows.append((lineno, line))
    if header is None:
        raise DataFormatError(f"{path}: empty file; expected a header line with {', '.join(required)}")
    dup = sorted({c for c in header if header.count(c) > 1})
    if dup:
        raise DataFormatError(f"{path}, line {header_line}: column {', '.join(dup)} appears twice")
    unknown = [c for c in header if c not in required and c not in optional]
    if unknown:
        raise DataFormatError(
            f"{path}, line {header_line}: unknown column {', '.join(unknown)}; "
            f"expected {', '.join(required)}" + (f" and optionally {', '.join(optional)}" if optional else "")
        )
    missing = [c for c in required if c not in header]
    if missing:
        raise DataFormatError(f"{path}, line {header_line}: missing column {', '.join(missing)}")
    if not rows:
        raise DataFormatError(f"{path}: no data rows after the header")
    ncol = len(header)
    data = _fast_parse(rows, ncol)
    if data is None:  # something is wrong somewhere: find and name the first bad cell
        data = _checked_parse(path, header, rows)
    t = data[:, header.index("t_s")]
    if t.size > 1 and np.any(np.diff(t) <= 0):
        bad = int(np.argmax(np.diff(t) <= 0)) + 1
        raise DataFormatError(
            f"{path}, line {rows[bad][0]}, column t_s: {float(t[bad])!r} does not increase "
            f"(previous {float(t[bad - 1])!r})"
        )
    return {name: data[:, i] for i, name in enumerate(header)}, meta


def read_flight_csv(path: str | os.PathLike) -> Flight:
    """Read one flight from a CSV (see the module docstring for the columns).

    Raises:
        DataFormatError: naming the file, line and column of a missing or
            unknown column, a non-numeric cell, NaN/inf, or a non-increasing time.
    """
    path = Path(path)
    cols, meta = _read_table(path, FLIGHT_COLUMNS, ROTOR_NAMES)
    present = [c for c in ROTOR_NAMES if c in cols]
    if present and len(present) != len(ROTOR_NAMES):
        lacking = [c for c in ROTOR_NAMES if c not in cols]
        raise DataFormatError(f"{path}: has {', '.join(present)} but not {', '.join(lacking)}; give all four or none")
    rotor = np.stack([cols[c] for c in ROTOR_NAMES], axis=1) if present else None
    meta = dict(meta)
    meta.setdefault("name", path.stem)
    meta["source"] = str(path)
    if cols["t_s"].size < 2:
        raise DataFormatError(f"{path}: 1 data row; expected at least 2")
    try:
        return Flight(
            cols["t_s"],
            np.stack([cols[c] for c in STATE_NAMES], axis=1),
            np.stack([cols[c] for c in INPUT_NAMES], axis=1),
            rotor,
            meta,
        )
    except DataFormatError as exc:
        raise DataFormatError(f"{path}: {exc}") from None


def write_flight_csv(flight: Flight, path: str | os.PathLike) -> Path:
    """Write one flight as CSV (lossless: 17 significant digits, metadata as a comment line)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(FLIGHT_COLUMNS)
    blocks = [flight.t_s[:, None], flight.x, flight.u]
    if flight.rotor_speeds is not None:
        names += ROTOR_NAMES
        blocks.append(flight.rotor_speeds)
    table = np.concatenate(blocks, axis=1)
    meta = {k: v for k, v in flight.meta.items() if k != "source"}
    header = f"{META_PREFIX} {json.dumps(meta)}\n" + ",".join(names)
    with atomic_output(path) as tmp:
        np.savetxt(tmp, table, delimiter=",", fmt="%.17g", header=header, comments="")
    return path


def read_flight_csv_dir(folder: str | os.PathLike) -> FlightSet:
    """Read every ``*.csv`` in ``folder`` (sorted by name), one flight each."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DataFormatError(f"{folder}: not a folder")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() == ".csv" and p.is_file())
    if not files:
        raise DataFormatError(f"{folder}: no .csv files; expected one flight log per .csv file")
    flights = [read_flight_csv(p) for p in files]
    return FlightSet(flights, {"format": "csv-folder", "source": str(folder)})


def write_flight_csv_dir(flights: FlightSet, folder: str | os.PathLike) -> list[Path]:
    """Write each flight to ``folder/flight_001.csv`` ... (1-based, zero-padded)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    width = max(3, len(str(len(flights))))
    return [write_flight_csv(f, folder / f"flight_{i + 1:0{width}d}.csv") for i, f in enumerate(flights)]


def read_reference_csv(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Read a reference path: columns ``t_s, px, py, pz`` and optionally ``yaw``.

    Returns:
        ``t_s (T,)`` [s], ``pos (T, 3)`` [m], ``yaw (T,)`` [rad] or ``None``.

    Raises:
        DataFormatError: naming the file, line and column of what is wrong.
    """
    path = Path(path)
    cols, _ = _read_table(path, REFERENCE_COLUMNS, ("yaw",))
    pos = np.stack([cols["px"], cols["py"], cols["pz"]], axis=1)
    return cols["t_s"], pos, cols.get("yaw")
