"""Reader for the WAVELab AscTec Pelican flight dataset (``.mat``, MATLAB v5).

Nesting (see ``docs/DESIGN.md``): ``scipy.io.loadmat(path)["flights"]`` is a
``(1, N)`` cell array; flight ``i`` is ``d["flights"][0, i]``, a struct whose
fields are read as ``f["Pos"][0, 0]``. Fields: ``len`` (1x1), ``Pos``,
``Euler``, ``Vel``, ``pqr`` (x 3) and ``Motors``, ``Motors_CMD`` (x 4, AscTec
units). Any other field (e.g. ``Euler_Rates``) is ignored and listed in the
flight's metadata.

Decisions, each recorded in the metadata:

* **Orientation.** Each array may be ``(n, c)`` or ``(c, n)``; it is matched
  against ``len`` (``n`` = ``len`` or, for ``Vel``/``pqr``, ``len - 1``).
* **Alignment of ``Vel``/``pqr`` of length ``len - 1``.** In the dataset these
  are forward differences (``Vel[k] = (Pos[k+1] - Pos[k]) / dt``), so sample
  ``k`` of every array describes the same instant only for ``k < len - 1``.
  The default ``align="truncate"`` drops the last sample of the longer arrays
  (``T = len - 1``; no value is invented). ``align="pad"`` keeps ``T = len``
  and repeats the last ``Vel``/``pqr`` row instead.
* **Angle units.** See :func:`~dkmpc.data.pelican_units.detect_angle_units`. The decision is made per
  file: flights whose evidence is inconclusive take the unit the conclusive
  flights agree on (radians when none is conclusive).
* **Motors.** Commanded ``rpm = (25 + 0.875 C) * 43``, measured
  ``rpm = 64 M``, then ``rad/s = rpm * 2 pi / 60``. ``Flight.u`` holds the
  commanded speeds and ``Flight.rotor_speeds`` the measured ones (with
  ``motors="measured"``, ``u`` holds the measured speeds too). The raw AscTec
  values are recovered exactly by :func:`rad_s_to_asctec_cmd` /
  :func:`rad_s_to_asctec_measured`, or read unconverted with
  :func:`read_pelican_raw`. Dataset motor columns 1..4 are taken as
  ``w1..w4`` of :mod:`dkmpc.state` unless ``motor_order`` says otherwise.
* **Time.** ``t_s = k * dt_s`` with ``dt_s = 0.01``; yaw is unwrapped after
  conversion to radians.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dkmpc.data.flight import Flight, FlightSet
from dkmpc.data.pelican_units import (  # noqa: F401  (re-exported: the reader's public API)
    AngleDetection,
    asctec_cmd_to_rad_s,
    asctec_measured_to_rad_s,
    detect_angle_units,
    rad_s_to_asctec_cmd,
    rad_s_to_asctec_measured,
)
from dkmpc.errors import DataFormatError
from dkmpc.state import unwrap_yaw

REQUIRED_FIELDS: tuple[str, ...] = ("len", "Pos", "Euler", "Motors", "Motors_CMD", "Vel", "pqr")
#: Number of columns of each array field.
FIELD_COLUMNS: dict[str, int] = {"Pos": 3, "Euler": 3, "Vel": 3, "pqr": 3, "Motors": 4, "Motors_CMD": 4}
#: Fields that may hold ``len - 1`` samples instead of ``len``.
SHORT_FIELDS: frozenset[str] = frozenset({"Vel", "pqr"})


@dataclass
class PelicanRawFlight:
    """One flight as stored in the file, oriented ``(n, c)``, unconverted.

    Attributes:
        number: 1-based flight number (as MATLAB numbers it).
        length: the flight's ``len`` field.
        fields: ``Pos, Euler, Vel, pqr, Motors, Motors_CMD`` arrays, ``(n, c)``.
        extra_fields: names of the fields the reader ignores.
    """

    number: int
    length: int
    fields: dict[str, np.ndarray]
    extra_fields: tuple[str, ...]


def _load_cells(path: Path) -> np.ndarray:
    import scipy.io

    if not path.is_file():
        raise DataFormatError(f"{path}: no such file")
    try:
        names = [v[0] for v in scipy.io.whosmat(str(path))]
    except NotImplementedError:
        raise DataFormatError(f"{path}: MATLAB v7.3 (HDF5) file; re-save it with save(..., '-v7')") from None
    except Exception as exc:  # scipy raises ValueError/MatReadError/TypeError on foreign bytes
        raise DataFormatError(f"{path}: not a MATLAB .mat file ({exc})") from None
    if "flights" not in names:
        raise DataFormatError(f"{path}: no 'flights' variable (found {names}); expected a Pelican dataset file")
    try:
        cells = scipy.io.loadmat(str(path), variable_names=["flights"])["flights"]
    except Exception as exc:
        raise DataFormatError(f"{path}: cannot read 'flights' ({exc})") from None
    if not isinstance(cells, np.ndarray) or cells.ndim != 2 or 1 not in cells.shape or cells.size == 0:
        shape = getattr(cells, "shape", None)
        raise DataFormatError(f"{path}: 'flights' has shape {shape}; expected a (1, N) cell array")
    return cells.reshape(-1)


def _struct_fields(cell: Any, number: int) -> dict[str, Any]:
    """Field name -> value of one flight struct (cell of 1x1 struct, or struct-array element)."""
    s = cell
    if isinstance(s, np.ndarray) and s.dtype == object and s.size == 1:
        s = s.reshape(-1)[0]
    names = getattr(getattr(s, "dtype", None), "names", None)
    if not names:
        raise DataFormatError(
            f"flight {number} is not a struct (found {type(s).__name__}); expected fields {', '.join(REQUIRED_FIELDS)}"
        )
    if isinstance(s, np.ndarray):
        if s.size != 1:
            raise DataFormatError(f"flight {number} is a {s.shape} struct array; expected a 1x1 struct")
        s = s.reshape(-1)[0]
    return {n: s[n] for n in names}


def _numeric(value: Any, field: str, number: int) -> np.ndarray:
    a = value
    while isinstance(a, np.ndarray) and a.dtype == object and a.size == 1:
        a = a.reshape(-1)[0]
    a = np.asarray(a)
    if a.dtype.kind not in "biuf":
        raise DataFormatError(f"{field} in flight {number} is not numeric (dtype {a.dtype})")
    a = a.astype(float)
    if not np.all(np.isfinite(a)):
        flat = ~np.isfinite(a.reshape(a.shape[0], -1)).all(axis=1) if a.ndim else np.array([True])
        raise DataFormatError(
            f"{field} in flight {number} has NaN or inf values (first in row {int(np.argmax(flat)) + 1})"
        )
    return a


def _orient(a: np.ndarray, field: str, number: int, length: int) -> np.ndarray:
    cols = FIELD_COLUMNS[field]
    ok = (length, length - 1) if field in SHORT_FIELDS else (length,)
    if a.ndim == 2:
        if a.shape[1] == cols and a.shape[0] in ok:
            return a
        if a.shape[0] == cols and a.shape[1] in ok:
            return a.T.copy()
    want = "(len or len-1, {c}) or ({c}, len or len-1)" if field in SHORT_FIELDS else "(len, {c}) or ({c}, len)"
    raise DataFormatError(
        f"{field} in flight {number} has shape {a.shape}; expected {want.format(c=cols)} with len = {length}"
    )


def read_pelican_raw(path: str | os.PathLike) -> list[PelicanRawFlight]:
    """Read every flight of a Pelican ``.mat`` file, validated and oriented, unconverted.

    Raises:
        DataFormatError: not a MATLAB file, no ``flights``, a missing field, a
            wrong shape, or NaN/inf values (naming the 1-based flight and field).
    """
    path = Path(path)
    cells = _load_cells(path)
    out = []
    for i, cell in enumerate(cells):
        number = i + 1
        fields = _struct_fields(cell, number)
        missing = [f for f in REQUIRED_FIELDS if f not in fields]
        if missing:
            raise DataFormatError(
                f"flight {number} lacks field {', '.join(missing)}; found {', '.join(fields) or 'none'}"
            )
        length_arr = _numeric(fields["len"], "len", number)
        if (
            length_arr.size != 1
            or length_arr.reshape(-1)[0] != round(length_arr.reshape(-1)[0])
            or length_arr.reshape(-1)[0] < 2
        ):
            raise DataFormatError(
                f"len in flight {number} is {length_arr.reshape(-1)[:3].tolist()} (shape {length_arr.shape}); "
                "expected one integer >= 2"
            )
        length = int(length_arr.reshape(-1)[0])
        arrays = {f: _orient(_numeric(fields[f], f, number), f, number, length) for f in FIELD_COLUMNS}
        extra = tuple(f for f in fields if f not in REQUIRED_FIELDS)
        out.append(PelicanRawFlight(number, length, arrays, extra))
    return out


def _resolve(values: list[str | None], default: str) -> tuple[list[str], str]:
    """Fill inconclusive per-flight units from the conclusive ones; return them and the file's verdict."""
    decided = [v for v in values if v is not None]
    kinds = sorted(set(decided))
    if not kinds:
        return [default] * len(values), default
    if len(kinds) == 1:
        return [kinds[0]] * len(values), kinds[0]
    majority = max(kinds, key=decided.count)
    return [v if v is not None else majority for v in values], "mixed"


def read_pelican_mat(
    path: str | os.PathLike,
    *,
    angle_unit: str = "auto",
    rate_unit: str = "auto",
    motors: str = "cmd",
    align: str = "truncate",
    motor_order: tuple[int, int, int, int] = (0, 1, 2, 3),
    dt_s: float = 0.01,
) -> FlightSet:
    """Read a WAVELab AscTec Pelican ``.mat`` file into a :class:`FlightSet`.

    Args:
        path: the ``.mat`` file.
        angle_unit: unit of ``Euler``: ``"auto"`` (detected), ``"rad"`` or ``"deg"``.
        rate_unit: unit of ``pqr``: ``"auto"``, ``"rad"`` (rad/s) or ``"deg"`` (deg/s).
            With ``"auto"`` and no rate evidence it follows the angle unit.
        motors: ``"cmd"`` (``u`` = commanded speeds from ``Motors_CMD``) or
            ``"measured"`` (``u`` = measured speeds from ``Motors``). Measured
            speeds always go to ``rotor_speeds``.
        align: ``"truncate"`` (``T = len - 1`` when ``Vel``/``pqr`` are short)
            or ``"pad"`` (``T = len``, last short row repeated).
        motor_order: dataset motor column feeding ``w1..w4``.
        dt_s: sample time [s].

    Returns:
        Flights named ``"flight N"`` (1-based); ``x`` (T, 12) in SI units with
        unwrapped yaw, ``u`` (T, 4) [rad/s], ``rotor_speeds`` (T, 4) [rad/s].
        Set meta: ``format``, ``source``, ``angle_unit_detected``
        (``rad|deg|mixed``), ``rate_unit_detected``, ``motors``, ``align``.

    Raises:
        DataFormatError: see :func:`read_pelican_raw`; also bad options.
    """
    for name, value, allowed in (
        ("angle_unit", angle_unit, ("auto", "rad", "deg")),
        ("rate_unit", rate_unit, ("auto", "rad", "deg")),
        ("motors", motors, ("cmd", "measured")),
        ("align", align, ("truncate", "pad")),
    ):
        if value not in allowed:
            raise DataFormatError(f"{name} = {value!r}; expected one of {', '.join(allowed)}")
    if sorted(motor_order) != [0, 1, 2, 3]:
        raise DataFormatError(f"motor_order = {motor_order}; expected a permutation of 0, 1, 2, 3")
    path = Path(path)
    raw = read_pelican_raw(path)
    detections = [detect_angle_units(r.fields["Euler"], r.fields["pqr"], dt_s) for r in raw]
    euler_units, euler_verdict = _resolve([d.euler_unit for d in detections], "rad")
    detected_units = list(euler_units)
    if angle_unit != "auto":
        euler_units = [angle_unit] * len(raw)
    # pqr: explicit evidence first, "same" follows the flight's angles, the rest follow the file
    rate_guess = [
        d.rate_unit if d.rate_unit in ("rad", "deg") else (eu if d.rate_unit == "same" else None)
        for d, eu in zip(detections, euler_units)
    ]
    rate_units, rate_verdict = _resolve(rate_guess, "")
    if rate_verdict == "":  # no rate evidence anywhere: pqr follows the angles
        rate_units = list(euler_units)
        rate_verdict = euler_verdict if angle_unit == "auto" else angle_unit
    if rate_unit != "auto":
        rate_units = [rate_unit] * len(raw)
    order = list(motor_order)
    flights = []
    for r, det, eu, eu_det, ru in zip(raw, detections, euler_units, detected_units, rate_units):
        f = r.fields
        lengths = {k: a.shape[0] for k, a in f.items()}
        t_len = min(lengths.values()) if align == "truncate" else r.length
        arr = {}
        for k, a in f.items():
            if a.shape[0] < t_len:
                a = np.concatenate([a, np.repeat(a[-1:], t_len - a.shape[0], axis=0)])
            arr[k] = a[:t_len]
        euler = np.deg2rad(arr["Euler"]) if eu == "deg" else arr["Euler"].copy()
        euler[:, 2] = unwrap_yaw(euler[:, 2])
        pqr = np.deg2rad(arr["pqr"]) if ru == "deg" else arr["pqr"]
        x = np.concatenate([arr["Pos"], euler, arr["Vel"], pqr], axis=1)
        measured = asctec_measured_to_rad_s(arr["Motors"][:, order])
        u = asctec_cmd_to_rad_s(arr["Motors_CMD"][:, order]) if motors == "cmd" else measured.copy()
        meta = {
            "name": f"flight {r.number}",
            "number": r.number,
            "source": str(path),
            "len": r.length,
            "samples": t_len,
            "angle_unit": eu,
            "angle_unit_detected": eu_det,
            "rate_unit": ru,
            "angle_evidence": det.as_meta(),
            "extra_fields": list(r.extra_fields),
            "field_lengths": lengths,
            "alignment": {
                "mode": align,
                "samples_dropped": r.length - t_len if t_len < r.length else 0,
                "samples_padded": {k: t_len - n for k, n in lengths.items() if n < t_len},
            },
            "motors": motors,
            "raw_range": {k: [float(f[k].min()), float(f[k].max())] for k in ("Motors", "Motors_CMD")},
        }
        flights.append(Flight(np.arange(t_len) * dt_s, x, u, measured, meta))
    set_meta = {
        "format": "pelican-mat",
        "source": str(path),
        "angle_unit_detected": euler_verdict,
        "angle_unit": angle_unit if angle_unit != "auto" else euler_verdict,
        "rate_unit_detected": rate_verdict,
        "motors": motors,
        "input_source": "measured" if motors == "measured" else "commanded",
        "align": align,
        "motor_order": order,
        "dt_s": dt_s,
        "conversion": "u: (25 + 0.875 C) * 43 rpm; rotor_speeds: 64 M rpm; rpm * 2 pi / 60 = rad/s",
    }
    return FlightSet(flights, set_meta)
