"""The summary of a flight set that ``dkmpc data info`` prints (:func:`summarize`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from dkmpc.data.flight import FlightSet
from dkmpc.errors import DataFormatError
from dkmpc.state import INPUT_NAMES, STATE_NAMES

#: Where a set's inputs come from: the commands sent, or the measured rotor speeds standing in for them.
INPUT_SOURCES = ("commanded", "measured", "mixed")


def _vehicle_name(fs: FlightSet) -> str | None:
    v = fs.meta.get("vehicle")
    if isinstance(v, dict):
        return v.get("name")
    return v if isinstance(v, str) else None


def _channel_range(fs: FlightSet, field: str, reduce: Any) -> list[float] | None:
    """Per-channel min or max of ``x`` or ``u`` over all flights; ``None`` for an empty set."""
    if len(fs) == 0:
        return None
    return reduce(np.concatenate([getattr(f, field) for f in fs]), axis=0).tolist()


def summarize(fs: FlightSet, fmt: str, source: str | None = None) -> dict[str, Any]:
    """The ``data info --json`` object of a flight set (physical units, after conversion).

    Besides the sizes, rate and channel ranges: ``vehicle`` (its name, or ``None``), ``segments``
    (``count`` and ``per_log`` for logs split by :mod:`dkmpc.data.cleanup`, else one per flight),
    ``dropouts`` (per log and motor: the fraction of airborne samples and how they were handled),
    ``gaps`` (count, longest, total) and ``cleanup`` (the per-log decisions in short), from the
    set's meta; empty where the format records none. ``dt_s`` is rounded to 12 significant digits.

    A set that a log reader left empty (a log that never flew: ``meta["empty_reason"]``) is
    summarised too: no flights, no ranges, and the clean-up report saying what was cut.

    Raises:
        DataFormatError: the set holds no flights and no reader said why.
    """
    empty = len(fs) == 0
    if empty and "empty_reason" not in fs.meta:
        raise DataFormatError(f"{source or 'flight set'}: holds no flights")
    lengths = [len(f) for f in fs] or [0]
    meta = fs.meta
    gaps = list(meta.get("gaps", []))
    logs = list(meta.get("logs", []))
    segments = meta.get("segments") or {"count": len(fs), "per_log": {}}
    out: dict[str, Any] = {
        "format": fmt,
        "source": source if source is not None else meta.get("source"),
        "vehicle": _vehicle_name(fs),
        "flights": len(fs),
        "samples": fs.samples,
        "samples_per_flight_min": int(min(lengths)),
        "samples_per_flight_max": int(max(lengths)),
        "dt_s": float(f"{(fs.meta['dt_s'] if empty else fs.dt_s):.12g}"),
        "duration_s": float(sum(f.duration_s for f in fs)),
        "angle_unit_detected": meta.get("angle_unit_detected") if fmt == "pelican-mat" else None,
        "state_names": list(STATE_NAMES),
        "state_min": _channel_range(fs, "x", np.min),
        "state_max": _channel_range(fs, "x", np.max),
        "input_names": list(INPUT_NAMES),
        "input_min": _channel_range(fs, "u", np.min),
        "input_max": _channel_range(fs, "u", np.max),
        "has_rotor_speeds": fs.has_rotor_speeds,
        "flights_with_rotor_speeds": int(sum(f.rotor_speeds is not None for f in fs)),
        "segments": {"count": int(segments.get("count", len(fs))), "per_log": dict(segments.get("per_log", {}))},
        "dropouts": [dict(d) for d in meta.get("dropouts", [])],
        "gaps": {
            "count": len(gaps),
            "longest_s": max((g["duration_s"] for g in gaps), default=0.0),
            "total_s": round(sum(g["duration_s"] for g in gaps), 4),
        },
        "cleanup": [
            {
                "log": r.get("log"),
                "duration_s": r.get("duration_s"),
                "kept_s": r.get("kept_s"),
                "segments": len(r.get("segments", [])),
                "ground_s": r.get("ground_s"),
                "gaps": len(r.get("gaps", [])),
                "pose_gaps": len(r.get("pose_gaps", [])),
                "jumps": len(r.get("jumps", [])),
                "short_dropped": r.get("short_dropped", {}).get("count", 0),
                "inputs": r.get("reader", {}).get("inputs"),
                "upsampled": r.get("upsampled", []),
            }
            for r in logs
        ],
        "fingerprint": fs.fingerprint(),
    }
    if isinstance(meta.get("input_unit"), str):
        out["input_unit"] = meta["input_unit"]
    out["input_source"] = meta.get("input_source") if meta.get("input_source") in INPUT_SOURCES else "commanded"
    if isinstance(meta.get("position_source"), str):
        out["position_source"] = meta["position_source"]
    if isinstance(meta.get("vehicle_check"), list):
        out["vehicle_check"] = [str(v) for v in meta["vehicle_check"]]
    if empty:
        out["empty_reason"] = str(fs.meta["empty_reason"])
    if fs.has_rotor_speeds:
        r = np.concatenate([f.rotor_speeds for f in fs if f.rotor_speeds is not None])
        out["rotor_speed_min"] = r.min(axis=0).tolist()
        out["rotor_speed_max"] = r.max(axis=0).tolist()
    return out
