"""From raw, multi-rate log streams to clean fixed-rate flights: the clean-up the log readers share.

A reader (:mod:`dkmpc.data.crazyflie_usd`, :mod:`dkmpc.data.ulog`) converts its channels to dkmpc's
units and frames and hands them over as a :class:`RawLog` of :class:`Stream` objects, each on its own
clock: ``position`` (3), ``euler`` (3, roll pitch yaw), ``velocity`` (3), ``rates`` (3) and ``inputs``
(4, commanded rotor speeds [rad/s]) are required; ``rotor_speeds`` (4, measured [rad/s]) and
``pose_source`` (the update times of an external position source such as motion capture; no
columns needed) are optional. :func:`clean_log` then, in this order:

1. **Real updates.** A stream marked ``held`` repeats its last value between updates (the Crazyflie
   estimator does in about half its 500 Hz samples); a sample equal to the one before it is not an
   update and is dropped. Columns in ``unwrap_cols`` (yaw) are unwrapped on the real updates.
2. **One clock.** Every stream is interpolated linearly, between real updates only, onto
   ``t = t0 + k dt_s`` over the span all required streams cover (yaw unwrapped).
3. **Gaps.** Where two real updates of a stream are further apart than
   ``max(max_gap_s, gap_factor * its median update interval)``, nothing is interpolated: the flight
   is split there (the factor keeps a 10 Hz topic's normal spacing from counting as gaps).
4. **External pose dropouts and jumps.** Where ``pose_source`` has a gap longer than
   ``max_pose_gap_s``, the estimate is dead-reckoned and is cut out. Where the position moves
   between two real updates by more than ``max_jump_m`` beyond what the velocity explains (a
   jump when the external pose comes back), the flight is split.
5. **Ground.** The floor is the lowest height the log reaches. A sample is on the ground when it
   is less than ``ground_height_m`` above the floor *and* the median rotor speed (measured when
   the log has it, else commanded) is below ``idle_fraction`` of the vehicle's hover speed: both
   must hold, so a log that starts in the air (whose lowest point is a hover) keeps its hover.
   Ground samples are cut out (``drop_ground``).
6. **Rotor-speed dropouts.** While airborne, a rotor whose measured speed is below
   ``dropout_ratio`` times the median of the other three *and* below ``dropout_ratio`` times its
   own commanded speed is a sensor dropout (the motor is spinning: the vehicle flies); a reading
   of exactly 0 is one case. The second test keeps a rotor that is commanded down in a hard
   manoeuvre from counting (when ``u`` is itself measured, only the first applies).
   ``dropout_policy`` says what happens: ``"split"`` cuts those samples out (with
   ``dropout_margin_s`` on each side) and keeps the clean pieces; ``"strip"`` keeps every sample
   but drops the measured rotor speeds of each segment that has a dropout (``rotor_speeds=None``;
   ``u`` is unaffected, unless it is measured: then the segment is dropped); ``"drop"`` drops each
   segment that has one.
7. **Segments.** Each remaining run of samples at least ``min_segment_s`` long becomes a
   :class:`~dkmpc.data.flight.Flight`; its meta names the source log, the segment index and its
   start time. Shorter pieces are dropped and counted.

Every decision goes into the log's report (:attr:`CleanLog.report`), and :func:`build_flight_set`
gathers the reports into the set's meta (``logs``, ``segments``, ``gaps``, ``dropouts``,
``vehicle``, ``cleanup``), which :func:`dkmpc.data.summary.summarize` reports.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dkmpc.data.flight import Flight, FlightSet
from dkmpc.data.rawlog import (
    OPTIONAL_STREAMS,
    REQUIRED_STREAMS,
    CleanLog,
    CleanupOptions,
    RawLog,
    Stream,
    check_stream,
)
from dkmpc.errors import DataFormatError
from dkmpc.plant.vehicle import Vehicle
from dkmpc.state import NU


def _updates(s: Stream) -> tuple[np.ndarray, np.ndarray, float]:
    """Real updates ``(t (m,), values (m, c))`` of a stream and the fraction of repeated samples."""
    t = np.asarray(s.t_s, dtype=float)
    v = np.array(s.values, dtype=float)
    if s.held:
        key = np.asarray(s.held_key if s.held_key is not None else v)
        new = np.r_[True, np.any(key[1:] != key[:-1], axis=1)] if key.shape[1] else np.ones(t.size, bool)
        t, v = t[new], v[new]
        repeated = 1.0 - float(new.mean())
    else:
        repeated = 0.0
    for c in s.unwrap_cols:
        v[:, c] = np.unwrap(v[:, c])
    return t, v, repeated


def _cut(mask: np.ndarray, grid: np.ndarray, ta: float, tb: float) -> int:
    """Mark grid points in ``(ta, tb)`` invalid (at least the first one at or after ``tb``); return how many."""
    lo = int(np.searchsorted(grid, ta, side="right"))
    hi = int(np.searchsorted(grid, tb, side="left"))
    if hi <= lo:
        hi = lo + 1 if lo < grid.size else lo
    mask[lo:hi] = False
    return hi - lo


def _interp(grid: np.ndarray, t: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(grid, t, v[:, c]) for c in range(v.shape[1])], axis=1)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` of the runs of True in ``mask``."""
    d = np.diff(np.r_[0, mask.astype(np.int8), 0])
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def _merge(intervals: list[tuple[float, float, str]], t0: float) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    for ta, tb, name in sorted(intervals):
        if out and ta <= out[-1]["_tb"]:
            out[-1]["_tb"] = max(out[-1]["_tb"], tb)
            if name not in out[-1]["streams"]:
                out[-1]["streams"].append(name)
        else:
            out.append({"_ta": ta, "_tb": tb, "streams": [name]})
    return [
        {"start_s": round(g["_ta"] - t0, 4), "duration_s": round(g["_tb"] - g["_ta"], 4), "streams": g["streams"]}
        for g in out
    ]


#: The hover command assumed for the ground rule when a log's commands are normalised to 0..1 (no vehicle).
NORMALISED_HOVER = 0.5
#: ``meta["input_unit"]`` of a set whose inputs are such normalised commands (no vehicle given).
NORMALISED_UNIT = "normalised 0..1"


def clean_log(raw: RawLog, vehicle: Vehicle | None, options: CleanupOptions | None = None) -> CleanLog:
    """Clean one log's streams into fixed-rate airborne segments (module docstring, steps 1-7).

    Args:
        raw: the reader's streams.
        vehicle: the vehicle flown (its hover speed defines "rotors near idle"), or ``None`` for a log
            whose commands are normalised to 0..1 (hover taken as :data:`NORMALISED_HOVER`).
        options: settings (defaults: :class:`CleanupOptions`).

    Returns:
        The segments as flights (``t_s`` on the log's clock, from the log's first sample; ``x`` (T, 12),
        ``u`` (T, 4) [rad/s], ``rotor_speeds`` (T, 4) [rad/s] or ``None``) and the log's report.

    Raises:
        DataFormatError: a required stream is missing, malformed, or the streams do not overlap.
    """
    o = options or CleanupOptions()
    src = raw.source
    missing = [n for n in REQUIRED_STREAMS if n not in raw.streams]
    if missing:
        raise DataFormatError(f"{src}: no {', '.join(missing)} channels; expected {', '.join(REQUIRED_STREAMS)}")
    unknown = sorted(set(raw.streams) - set(REQUIRED_STREAMS) - set(OPTIONAL_STREAMS))
    if unknown:
        raise DataFormatError(f"{src}: unknown streams {unknown}")
    for name, s in raw.streams.items():
        check_stream(name, s, src, {**REQUIRED_STREAMS, **OPTIONAL_STREAMS}[name])
    upd = {name: _updates(s) for name, s in raw.streams.items()}
    t_log0 = min(float(s.t_s[0]) for s in raw.streams.values())
    t_log1 = max(float(s.t_s[-1]) for s in raw.streams.values())
    stream_info: dict[str, dict[str, Any]] = {}
    bounds: dict[str, float] = {}
    for name, (t, _, rep) in upd.items():
        med = float(np.median(np.diff(t))) if t.size > 1 else float("inf")
        if name in REQUIRED_STREAMS and not med * o.min_rate_hz <= 1.0:
            found = f"{1 / med:.3g} Hz ({med:.3g} s between updates)" if t.size > 1 else "a single update"
            raise DataFormatError(
                f"{src}: the {name} channel updates at {found}; resampling to {1 / o.dt_s:.4g} Hz needs at "
                f"least {o.min_rate_hz:.3g} Hz"
            )
        bounds[name] = max(o.max_gap_s, o.gap_factor * med)
        stream_info[name] = {
            "samples": int(raw.streams[name].t_s.size),
            "updates": int(t.size),
            "rate_hz": round(1.0 / med, 2) if t.size > 1 and med > 0 else None,
            "mean_rate_hz": round(float((t.size - 1) / (t[-1] - t[0])), 2),
            "repeated_fraction": round(rep, 4),
            "gap_bound_s": round(bounds[name], 4),
        }
    t_start = max(float(upd[n][0][0]) for n in REQUIRED_STREAMS)
    t_end = min(float(upd[n][0][-1]) for n in REQUIRED_STREAMS)
    report: dict[str, Any] = {
        "source": src,
        "log": Path(src).stem,
        "duration_s": round(t_log1 - t_log0, 4),
        "streams": stream_info,
        "upsampled": sorted(n for n, i in stream_info.items() if i["rate_hz"] and i["rate_hz"] < 0.9 / o.dt_s),
        "reader": dict(raw.meta),
        "inputs_measured": bool(raw.inputs_measured),
    }
    k0 = int(np.ceil((t_start - t_log0) / o.dt_s - 1e-9))
    k1 = int(np.floor((t_end - t_log0) / o.dt_s + 1e-9))
    n_grid = k1 - k0 + 1
    if n_grid < 2:
        raise DataFormatError(
            f"{src}: the required channels overlap for {max(t_end - t_start, 0.0):.3f} s; nothing to resample"
        )
    rel = np.arange(k0, k1 + 1) * o.dt_s  # the flights' t_s: multiples of dt_s from the log's first sample
    grid = t_log0 + rel
    valid = np.ones(n_grid, dtype=bool)

    # 3. gaps between real updates
    gap_iv: list[tuple[float, float, str]] = []
    for name, (t, _, _) in upd.items():
        if name == "pose_source":
            continue
        d = np.diff(t)
        for k in np.flatnonzero(d > bounds[name]):
            gap_iv.append((float(t[k]), float(t[k + 1]), name))
            _cut(valid, grid, float(t[k]), float(t[k + 1]))
    report["gaps"] = _merge(gap_iv, t_log0)
    report["gap_samples_cut"] = int(n_grid - valid.sum())

    # 4. external pose dropouts and position jumps
    pose_gaps: list[tuple[float, float, str]] = []
    if "pose_source" in upd:
        t = upd["pose_source"][0]
        d = np.diff(t)
        for k in np.flatnonzero(d > o.max_pose_gap_s):
            pose_gaps.append((float(t[k]), float(t[k + 1]), "pose_source"))
            _cut(valid, grid, float(t[k]), float(t[k + 1]))
        # no pose at the start or end of the log: dead reckoning there too
        if t[0] - t_start > o.max_pose_gap_s:
            pose_gaps.append((t_start, float(t[0]), "pose_source"))
            _cut(valid, grid, t_start - o.dt_s, float(t[0]))
        if t_end - t[-1] > o.max_pose_gap_s:
            pose_gaps.append((float(t[-1]), t_end, "pose_source"))
            _cut(valid, grid, float(t[-1]), t_end + o.dt_s)
    report["pose_gaps"] = _merge(pose_gaps, t_log0)
    tp, vp, _ = upd["position"]
    tv, vv, _ = upd["velocity"]
    vel_at = _interp(tp, tv, vv)
    dt_p = np.diff(tp)
    miss = np.linalg.norm(np.diff(vp, axis=0) - 0.5 * (vel_at[1:] + vel_at[:-1]) * dt_p[:, None], axis=1)
    jumps = []
    for k in np.flatnonzero((miss > o.max_jump_m) & (dt_p <= bounds["position"])):
        _cut(valid, grid, float(tp[k]), float(tp[k + 1]))
        jumps.append({"start_s": round(float(tp[k]) - t_log0, 4), "jump_m": round(float(miss[k]), 4)})
    report["jumps"] = jumps

    # 2. one clock
    def on_grid(name: str) -> np.ndarray:
        t, v, _ = upd[name]
        return _interp(grid, t, v)

    x = np.concatenate([on_grid(n) for n in ("position", "euler", "velocity", "rates")], axis=1)
    u = on_grid("inputs")
    rs = None
    if "rotor_speeds" in upd:
        rs = on_grid("rotor_speeds")
        tr = upd["rotor_speeds"][0]
        valid &= (grid >= tr[0]) & (grid <= tr[-1])

    # 5. ground
    hover = vehicle.hover_speed_rad_s if vehicle is not None else NORMALISED_HOVER
    floor = float(np.min(x[valid, 2])) if valid.any() else float(np.min(x[:, 2]))
    spin = np.median(rs if rs is not None else u, axis=1)
    ground = (x[:, 2] - floor < o.ground_height_m) & (spin < o.idle_fraction * hover)
    airborne = valid & ~ground
    if o.drop_ground:
        valid &= ~ground
    report["floor_m"] = round(floor, 4)
    report["ground_s"] = round(float(ground.sum() * o.dt_s), 3)
    report["airborne_s"] = round(float(airborne.sum() * o.dt_s), 3)
    report["ground_rule"] = (
        f"height < floor + {o.ground_height_m} m and median rotor speed "
        f"({'measured' if rs is not None else 'commanded'}) < {o.idle_fraction} x hover ({hover:.4g})"
    )

    # 6. rotor-speed dropouts
    dropouts: list[dict[str, Any]] = []
    bad_any = np.zeros(n_grid, dtype=bool)
    if rs is not None:
        n_air = int(airborne.sum())
        for m in range(NU):
            others = np.median(np.delete(rs, m, axis=1), axis=1)
            bad = airborne & (rs[:, m] < o.dropout_ratio * others)
            if not raw.inputs_measured:  # a rotor commanded that low really turns slowly
                bad &= rs[:, m] < o.dropout_ratio * u[:, m]
            if bad.any():
                zero = airborne & (rs[:, m] == 0.0)
                dropouts.append(
                    {
                        "motor": m + 1,
                        "samples": int(bad.sum()),
                        "fraction": round(float(bad.sum()) / max(n_air, 1), 4),
                        "zero_fraction": round(float(zero.sum()) / max(n_air, 1), 4),
                        "handled": o.dropout_policy,
                    }
                )
                bad_any |= bad
        if o.dropout_policy == "split" and bad_any.any():
            margin = round(o.dropout_margin_s / o.dt_s)
            cut = np.convolve(bad_any, np.ones(2 * margin + 1), mode="same") > 0 if margin else bad_any
            report["dropout_samples_cut"] = int((valid & cut).sum())
            valid &= ~cut
    report["dropout_rule"] = f"airborne and below {o.dropout_ratio} x the median of the other rotors" + (
        "" if raw.inputs_measured else f" and below {o.dropout_ratio} x its own commanded speed"
    )
    report["dropouts"] = dropouts

    # 7. segments
    min_n = int(np.ceil(o.min_segment_s / o.dt_s - 1e-9)) + 1
    flights: list[Flight] = []
    segments: list[dict[str, Any]] = []
    short_n = short_samples = 0
    dropped_for_dropouts = stripped = 0
    stem = Path(src).stem
    for a, b in _runs(valid):
        if b - a < min_n:
            short_n += 1
            short_samples += b - a
            continue
        seg_bad = bool(bad_any[a:b].any())
        if seg_bad and (o.dropout_policy == "drop" or (o.dropout_policy == "strip" and raw.inputs_measured)):
            dropped_for_dropouts += 1
            continue
        seg_rs = rs[a:b] if rs is not None else None
        rs_note = "measured" if rs is not None else None
        if seg_bad and o.dropout_policy == "strip":
            seg_rs, rs_note = None, "stripped (rotor-speed dropout)"
            stripped += 1
        i = len(flights)
        seg = {
            "segment": i,
            "start_s": round(float(rel[a]), 4),
            "duration_s": round(float(rel[b - 1] - rel[a]), 4),
            "samples": int(b - a),
            "rotor_speeds": rs_note,
        }
        meta = {
            "name": f"{stem} [{i}]",
            "source": src,
            "log": stem,
            **seg,
            "inputs": raw.meta.get("inputs"),
            "dt_s": o.dt_s,
        }
        if seg_bad:
            meta["dropouts"] = [{"motor": d["motor"], "handled": o.dropout_policy} for d in dropouts]
        flights.append(Flight(rel[a:b], x[a:b], u[a:b], seg_rs, meta))
        segments.append(seg)
    report["segments"] = segments
    report["short_dropped"] = {"count": short_n, "duration_s": round(short_samples * o.dt_s, 3)}
    report["segments_dropped_for_dropouts"] = dropped_for_dropouts
    report["segments_stripped"] = stripped
    report["kept_s"] = round(float(sum(f.duration_s for f in flights)), 3)
    return CleanLog(flights, report)


def build_flight_set(
    results: list[CleanLog],
    *,
    fmt: str,
    source: str,
    vehicle: Vehicle | None,
    options: CleanupOptions,
    allow_empty: bool = False,
    inputs_normalised: bool | None = None,
) -> FlightSet:
    """Join cleaned logs into one set whose meta records the vehicle, segments, gaps and dropouts.

    Args:
        allow_empty: return an empty set (its meta saying why in ``empty_reason``) instead of raising
            when no segment is left: what ``data info`` reports of a log that never flew.
        inputs_normalised: the inputs are commands normalised 0..1, not rotor speeds (default: when no
            vehicle maps them, as in a ULog or a Crazyflie log read without one).

    Raises:
        DataFormatError: no segment is left in any log (the message says why), unless ``allow_empty``.
    """
    flights = [f for r in results for f in r.flights]
    logs = [r.report for r in results]
    why = ""
    if not flights:
        why = "; ".join(
            f"{r['log']}: {r['duration_s']:.1f} s, {r['ground_s']:.1f} s on the ground, "
            f"{len(r['gaps'])} gaps, dropouts on motors {[d['motor'] for d in r['dropouts']] or 'none'}, "
            f"{r['short_dropped']['count']} pieces shorter than {options.min_segment_s} s"
            for r in logs
        )
        if not allow_empty:
            raise DataFormatError(f"{source}: no clean airborne segment of at least {options.min_segment_s} s ({why})")
    meta = {
        "format": fmt,
        "source": source,
        "dt_s": options.dt_s,
        "vehicle": None if vehicle is None else vehicle.to_dict(),
        "cleanup": options.to_dict(),
        "logs": logs,
        "segments": {"count": len(flights), "per_log": {r["log"]: len(r["segments"]) for r in logs}},
        "gaps": [{"log": r["log"], **g} for r in logs for g in r["gaps"]],
        "dropouts": [{"log": r["log"], **d} for r in logs for d in r["dropouts"]],
    }
    if (vehicle is None) if inputs_normalised is None else inputs_normalised:
        meta["input_unit"] = f"{NORMALISED_UNIT} (no vehicle given)"
    measured = {bool(r.get("inputs_measured")) for r in logs}
    meta["input_source"] = "mixed" if len(measured) > 1 else "measured" if measured == {True} else "commanded"
    if not flights:
        meta["empty_reason"] = f"no clean airborne segment of at least {options.min_segment_s} s ({why})"
    return FlightSet(flights, meta)
