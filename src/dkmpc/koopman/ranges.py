"""The range a model was trained on, and how far other flights leave it.

A learned model is only checked where its training data went. :func:`training_range` records, per
channel, the interval the training flights cover (stored in the model file's meta as
``"training_range"``); :func:`range_excess` says which channels of other flights leave it and by how
much, and :func:`excess_line` puts that into one line for a warning.

Channels (:data:`RANGE_CHANNELS`): roll, pitch [rad]; ``speed`` (``|v|``) and ``vz`` [m/s]; body
rates ``p, q, r`` [rad/s]; measured rotor speeds ``rotor1..4`` and commanded ``u1..4`` [rad/s].
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from dkmpc.data.flight import FlightSet
from dkmpc.state import STATE_NAMES

#: Channel name -> (unit, what it is drawn from).
RANGE_CHANNELS: dict[str, str] = {
    "roll": "rad",
    "pitch": "rad",
    "speed": "m/s",
    "vz": "m/s",
    "p": "rad/s",
    "q": "rad/s",
    "r": "rad/s",
    **{f"rotor{i}": "rad/s" for i in range(1, 5)},
    **{f"u{i}": "rad/s" for i in range(1, 5)},
}


def flight_columns(x: np.ndarray, u: np.ndarray, rotor_speeds: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The range channels of states ``x (N, 12+)``, commands ``u (M, 4)`` and rotor speeds ``(K, 4)`` (or ``None``)."""
    x, u = np.asarray(x, float), np.asarray(u, float)
    cols = {name: x[:, STATE_NAMES.index(name)] for name in ("roll", "pitch", "vz", "p", "q", "r")}
    cols["speed"] = np.linalg.norm(x[:, 6:9], axis=1)
    for i in range(4):
        cols[f"u{i + 1}"] = u[:, i]
    if rotor_speeds is not None:
        rs = np.asarray(rotor_speeds, float)
        for i in range(4):
            cols[f"rotor{i + 1}"] = rs[:, i]
    return cols


def _columns(fs: FlightSet) -> dict[str, np.ndarray]:
    measured = [f.rotor_speeds for f in fs if f.rotor_speeds is not None]
    return flight_columns(
        np.concatenate([f.x for f in fs]),
        np.concatenate([f.u for f in fs]),
        np.concatenate(measured) if measured else None,
    )


def training_range(fs: FlightSet) -> dict[str, list[float]]:
    """``{channel: [min, max]}`` over the flights (rotor channels only where rotor speeds are measured)."""
    return {k: [float(v.min()), float(v.max())] for k, v in _columns(fs).items()}


def range_from_scaler(s_center: np.ndarray, s_half: np.ndarray, heading_frame: bool) -> dict[str, list[float]]:
    """The training range a model file without ``"training_range"`` implies: its min-max state scaler
    (roll, pitch, ``vz``, rates and rotor speeds are the exact training extremes; the heading-frame
    scaler's horizontal velocity and yaw are not, and ``speed`` is unknown)."""
    c, h = np.asarray(s_center, float), np.asarray(s_half, float)
    names = list(STATE_NAMES) + [f"rotor{i}" for i in range(1, 5)]
    out = {}
    for i, name in enumerate(names[: c.size]):
        if name in RANGE_CHANNELS and not (heading_frame and name in ("vx", "vy")):
            out[name] = [float(c[i] - h[i]), float(c[i] + h[i])]
    return out


def model_training_range(
    meta: Mapping[str, Any], s_center: np.ndarray, s_half: np.ndarray, heading_frame: bool
) -> dict[str, list[float]]:
    """A model's training range: the one its file recorded (``meta["training_range"]``), else its scaler's."""
    recorded = meta.get("training_range")
    return dict(recorded) if recorded else range_from_scaler(s_center, s_half, heading_frame)


def range_excess(
    trained: Mapping[str, Any], fs: FlightSet | Mapping[str, np.ndarray], tol: float = 0.05
) -> list[dict[str, Any]]:
    """The channels of ``fs`` (flights, or :func:`flight_columns`) that leave the ``trained`` range by more
    than ``tol`` of its width.

    Returns:
        One entry per such channel, largest relative excess first: ``channel``, ``unit``,
        ``trained`` and ``data`` ``[min, max]``, ``beyond`` (how far the data go past the nearer
        end, in the channel's unit), ``beyond_fraction`` (that over the trained width) and
        ``samples_outside`` (fraction of samples outside the trained range).
    """
    out = []
    cols = _columns(fs) if isinstance(fs, FlightSet) else fs
    for name, col in cols.items():
        if name not in trained:
            continue
        lo, hi = (float(v) for v in trained[name])
        width = max(hi - lo, 1e-9)
        beyond = max(lo - float(col.min()), float(col.max()) - hi, 0.0)
        if beyond <= tol * width:
            continue
        out.append(
            {
                "channel": name,
                "unit": RANGE_CHANNELS[name],
                "trained": [lo, hi],
                "data": [float(col.min()), float(col.max())],
                "beyond": beyond,
                "beyond_fraction": beyond / width,
                "samples_outside": float(np.mean((col < lo) | (col > hi))),
            }
        )
    return sorted(out, key=lambda e: -e["beyond_fraction"])


def excess_line(excess: list[dict[str, Any]], subject: str = "the evaluation data") -> str:
    """One line for a warning: ``subject`` and each channel with its data and trained ranges and the share outside."""
    if not excess:
        return ""
    parts = [
        f"{e['channel']} {e['data'][0]:.3g}..{e['data'][1]:.3g} {e['unit']} (trained {e['trained'][0]:.3g}.."
        f"{e['trained'][1]:.3g}, {e['beyond']:.3g} beyond = {100 * e['beyond_fraction']:.0f} % of its width, "
        f"{100 * e['samples_outside']:.1f} % of samples outside)"
        for e in excess
    ]
    return f"{subject} leave the model's training range: " + "; ".join(parts)
