"""Physical plausibility of flight data, checked on every load (:func:`dkmpc.data.loaders.load_flights`).

A value outside a generous physical range (:data:`BOUNDS`) is almost always a unit or parsing
mistake (degrees read as radians, a sentinel like 1e30, rpm read as rad/s): the load is refused
with a message naming the file, the flight, the sample and the channel. The sample time must be
the same in every flight of a set and steady within each flight (:func:`check_set`), and it must be
the project's 100 Hz (:data:`SAMPLE_TIME_S`; :func:`check_rate`) unless a caller asks for another.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from dkmpc.data.flight import Flight, FlightSet
from dkmpc.errors import DataFormatError
from dkmpc.plant.vehicle import Vehicle
from dkmpc.state import INPUT_NAMES, STATE_NAMES

#: The project's sample time [s]: every reader delivers 100 Hz, and a load refuses another rate unless told
#: otherwise (:func:`dkmpc.data.loaders.load_flights`).
SAMPLE_TIME_S = 0.01
#: Allowed ``[lo, hi]`` per channel, inclusive (SI units; yaw is unwrapped, so it may exceed pi).
BOUNDS: dict[str, tuple[float, float]] = {
    **dict.fromkeys(("px", "py", "pz"), (-1000.0, 1000.0)),  # [m]: within 1 km of the origin
    "roll": (-math.pi - 1e-6, math.pi + 1e-6),
    "pitch": (-math.pi / 2 - 1e-6, math.pi / 2 + 1e-6),  # ZYX pitch lies in [-pi/2, pi/2]
    "yaw": (-1000.0, 1000.0),  # [rad], unwrapped: about 160 turns either way
    **dict.fromkeys(("vx", "vy", "vz"), (-100.0, 100.0)),  # [m/s]
    **dict.fromkeys(("p", "q", "r"), (-100.0, 100.0)),  # [rad/s]
    **dict.fromkeys(INPUT_NAMES, (0.0, 20000.0)),  # [rad/s], commanded rotor speeds
}
ROTOR_BOUNDS: tuple[float, float] = (0.0, 20000.0)
#: The fastest the position may move from one sample to the next [m/s] (the velocity bound), and the slack on
#: top of it [m]: a 100 m jump in 10 ms is a glitch or a unit mistake, not a flight.
MAX_STEP_SPEED_M_S = 100.0
JUMP_SLACK_M = 1.0
#: Relative spread of the sample intervals allowed within one flight, and between flights.
RATE_RTOL = 0.05


def _where(source: str | None, flight: Flight, index: int) -> str:
    """``"{source}, flight {i} ({name}) from {file}"``: the file only when the flight has one of its own."""
    name = flight.meta.get("name")
    label = f"flight {index + 1}" + (f" ({name})" if name and name != f"flight {index + 1}" else "")
    own = flight.meta.get("source")
    if isinstance(own, str) and own and own != source:
        label += f" from {Path(own).name}"
    return f"{source}, {label}" if source else label


def check_flight(flight: Flight, *, source: str | None = None, index: int = 0) -> None:
    """Refuse values outside :data:`BOUNDS` and an unsteady sample time.

    Args:
        flight: the flight.
        source: the file, for the message.
        index: the flight's 0-based position in its set (the message counts from 1).

    Raises:
        DataFormatError: ``"{file}, flight {i}, sample {k}, channel {name}: {value} outside [lo, hi] {unit}"``.
    """
    where = _where(source, flight, index)
    blocks = [(flight.x, STATE_NAMES), (flight.u, INPUT_NAMES)]
    if flight.rotor_speeds is not None:
        blocks.append((flight.rotor_speeds, tuple(f"rotor{i + 1}" for i in range(4))))
    for arr, names in blocks:
        lo = np.array([BOUNDS.get(n, ROTOR_BOUNDS)[0] for n in names])
        hi = np.array([BOUNDS.get(n, ROTOR_BOUNDS)[1] for n in names])
        bad = (arr < lo) | (arr > hi)
        if np.any(bad):
            k, c = (int(v) for v in np.argwhere(bad)[0])
            raise DataFormatError(
                f"{where}, sample {k}, channel {names[c]}: {arr[k, c]:.6g} outside the plausible range "
                f"[{lo[c]:.6g}, {hi[c]:.6g}]{_unit(names[c])}"
            )
    dt = np.diff(flight.t_s)
    step_m = np.sqrt((np.diff(flight.x[:, 0:3], axis=0) ** 2).sum(axis=1))
    jump = step_m > MAX_STEP_SPEED_M_S * dt + JUMP_SLACK_M
    if np.any(jump):
        k = int(np.argmax(jump))
        raise DataFormatError(
            f"{where}, sample {k + 1}: the position jumps {step_m[k]:.6g} m in {dt[k]:.6g} s; expected at most "
            f"{MAX_STEP_SPEED_M_S:g} m/s x dt + {JUMP_SLACK_M:g} m (a glitch or a unit mistake: split the flight there)"
        )
    med = float(np.median(dt))
    off = np.abs(dt - med) > RATE_RTOL * med
    if np.any(off):
        k = int(np.argmax(off))
        raise DataFormatError(
            f"{where}, sample {k + 1}: sample interval {dt[k]:.6g} s where the flight's is {med:.6g} s; "
            "expected a fixed sample time (resample the log first)"
        )


def _unit(name: str) -> str:
    if name in STATE_NAMES:
        from dkmpc.state import STATE_UNITS

        return " " + STATE_UNITS[STATE_NAMES.index(name)]
    return " rad/s"


def check_set(fs: FlightSet, *, source: str | None = None, expected_dt_s: float | None = None) -> None:
    """Check every flight (:func:`check_flight`), one sample time for the set, and ``expected_dt_s``.

    Raises:
        DataFormatError: an implausible value, mixed sample rates (naming two flights and their
            rates), or a rate other than the expected one (:func:`check_rate`).
    """
    for i, f in enumerate(fs):
        check_flight(f, source=source, index=i)
    if len(fs) == 0:
        return
    dts = np.array([f.dt_s for f in fs])
    ref = float(np.median(dts))
    off = np.abs(dts - ref) > RATE_RTOL * ref
    if np.any(off):
        i = int(np.argmax(off))
        j = int(np.argmin(np.abs(dts - ref)))
        raise DataFormatError(
            f"{source or 'flight set'}: mixed sample rates: {_where(None, fs[i], i)} at {1 / dts[i]:.4g} Hz "
            f"(dt {dts[i]:.6g} s), {_where(None, fs[j], j)} at {1 / dts[j]:.4g} Hz (dt {dts[j]:.6g} s); "
            "expected one sample time in a set"
        )
    if expected_dt_s is not None:
        check_rate(ref, expected_dt_s, source=source)


def check_rate(found_dt_s: float | FlightSet, dt_s: float, *, source: str | None = None) -> None:
    """Refuse data whose sample time is not the one a caller needs.

    Args:
        found_dt_s: the data's sample time [s], or a flight set (its :attr:`FlightSet.dt_s`).
        dt_s: the sample time needed [s] (e.g. a model's).
        source: the file, for the message.

    Raises:
        DataFormatError: ``"{file}: sampled at 5 Hz (dt 0.2 s); this needs 100 Hz (dt 0.01 s) ..."``.
    """
    found = found_dt_s.dt_s if isinstance(found_dt_s, FlightSet) else float(found_dt_s)
    if not (dt_s > 0 and math.isfinite(dt_s)):
        raise DataFormatError(f"needed sample time dt_s = {dt_s!r}; expected a finite number > 0")
    if abs(found - dt_s) > RATE_RTOL * dt_s:
        raise DataFormatError(
            f"{source or 'flight data'}: sampled at {1 / found:.4g} Hz (dt {found:.6g} s); this needs "
            f"{1 / dt_s:.4g} Hz (dt {dt_s:.6g} s): resample the data or use a model of that rate"
        )


#: How far the data's inputs may reach beyond the vehicle's rotor-speed range, as a fraction of it, and how
#: far their median may sit from its hover speed, before the data are said not to be that vehicle's.
RANGE_SLACK = 0.10
HOVER_RTOL = 0.25


def vehicle_mismatch(fs: FlightSet, vehicle: Vehicle, *, source: str | None = None) -> list[str]:
    """What in ``fs``'s inputs (rotor speeds [rad/s]) says it was not flown by ``vehicle``: one line each.

    Checked: inputs beyond the vehicle's rotor-speed range by more than :data:`RANGE_SLACK` of it, and a
    median input (over every sample: mostly near hover) more than :data:`HOVER_RTOL` from its hover speed.
    Empty when nothing differs, or when the inputs are not rotor speeds.
    """
    if not len(fs) or str(fs.meta.get("input_unit", "")).startswith("normalised"):
        return []
    u = np.concatenate([f.u for f in fs])
    lo, hi = vehicle.rotor_speed_min_rad_s, vehicle.rotor_speed_max_rad_s
    slack = RANGE_SLACK * (hi - lo)
    where = f"{source}: " if source else ""
    out = []
    if u.max() > hi + slack or u.min() < lo - slack:
        out.append(
            f"{where}inputs reach {u.min():.6g}..{u.max():.6g} rad/s, beyond {vehicle.name}'s rotor range "
            f"[{lo:g}, {hi:g}] rad/s by more than {100 * RANGE_SLACK:.0f} % of it: another vehicle's data, or a "
            "command map that does not fit"
        )
    med, hover = float(np.median(u)), vehicle.hover_speed_rad_s
    if abs(med - hover) > HOVER_RTOL * hover:
        out.append(
            f"{where}the median input is {med:.6g} rad/s, {100 * (med / hover - 1):+.0f} % from {vehicle.name}'s "
            f"hover speed {hover:.6g} rad/s (more than {100 * HOVER_RTOL:.0f} %): check the vehicle (mass, thrust "
            "coefficient, brushed or brushless) or its command map"
        )
    if fs.has_rotor_speeds and fs.meta.get("input_source", "commanded") == "commanded":
        w = np.concatenate([f.rotor_speeds for f in fs if f.rotor_speeds is not None])
        ratio = float(np.median(w[u > 0] / u[u > 0])) if np.any(u > 0) else 1.0
        if abs(ratio - 1.0) > HOVER_RTOL:
            out.append(
                f"{where}the measured rotor speeds are {100 * (ratio - 1):+.0f} % from the commanded ones (median "
                f"ratio {ratio:.3g}; more than {100 * HOVER_RTOL:.0f} %): {vehicle.name}'s command map does not fit "
                "these logs (brushed or brushless?)"
            )
    return out
