"""Neural-Fly's flight CSVs as published (O'Connell, Shi et al., Science Robotics 2022): one CSV mapping.

A file has a leading index column and one row per sample at about 50 Hz; vector and matrix cells
are Python lists in quotes. :data:`NEURAL_FLY` reads ``t`` [s], ``p`` (position, world, z up) [m],
``v`` [m/s], ``R`` (rotation matrix, body to world), ``w`` (body angular velocity [rad/s]) and
``pwm`` (the four motor commands as logged) through :mod:`dkmpc.data.csv_mapping`; the other
columns (``p_d``, ``v_d``, ``q``, ``T_sp``, ``q_sp``, ``hover_throttle``, ``fa``) are the
controller's and the authors' and are left out. Nothing is measured of the rotors.

The vehicle is not published with the data: without one the commands are normalised by
:data:`PWM_FULL_SCALE` to 0..1 (enough to inspect and convert, not to train on; ``train`` refuses
such a set); a vehicle whose command map is in ``"PWM us"`` maps them to rotor speeds.
"""

from __future__ import annotations

import os
from pathlib import Path

from dkmpc.data.csv_mapping import CsvMapping, header_of, read_mapped_csv
from dkmpc.data.flight import FlightSet
from dkmpc.data.rawlog import CleanupOptions
from dkmpc.plant.vehicle import Vehicle

#: The commands' full scale without a vehicle: the published files' commands stay below it.
PWM_FULL_SCALE = 2000.0
#: Neural-Fly's layout, as a mapping.
NEURAL_FLY = CsvMapping(
    name="neural-fly",
    time="t",
    position="p",
    velocity="v",
    rotation="R",
    rates="w",
    inputs="pwm",
    inputs_kind="command",
    command_full_scale=PWM_FULL_SCALE,
)


def is_neural_fly_csv(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a CSV whose header has Neural-Fly's columns (read from its first line only)."""
    path = Path(path)
    return path.suffix.lower() == ".csv" and path.is_file() and NEURAL_FLY.columns() <= set(header_of(path))


def read_neural_fly(
    path: str | os.PathLike,
    *,
    vehicle: str | Path | Vehicle | None = None,
    options: CleanupOptions | None = None,
    allow_empty: bool = False,
) -> FlightSet:
    """One Neural-Fly CSV, or a folder of them, as cleaned 100 Hz flights (:func:`read_mapped_csv`)."""
    return read_mapped_csv(
        path, NEURAL_FLY, vehicle=vehicle, options=options, allow_empty=allow_empty, fmt="neural-fly"
    )
