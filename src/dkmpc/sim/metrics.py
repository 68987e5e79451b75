"""Closed-loop metrics: tracking accuracy, step response, timing, saturation, clearance.

Definitions (reference as truth, over every flown sample, a crashed run scored
on what it flew):

- **R2** per channel: ``sklearn.metrics.r2_score(ref[:, i], x[:, i])``; yaw is
  compared modulo 2 pi. Over position: ``multioutput="variance_weighted"``: each
  channel weighs by its reference variance, so a channel whose reference is
  constant (z on a flat circle) does not count at all; RMSE and max error do. A channel whose
  reference is constant scores 1.0 when tracked exactly and 0.0 otherwise
  (sklearn's ``force_finite``).
- **RMSE / max error**: of the Euclidean position error ``|p - p_ref|`` [m].
- **Steady offset**: the norm of the mean position error ``p - p_ref`` over the
  last second flown (:data:`STEADY_WINDOW_S`; the whole run when shorter) [m]:
  the offset a constant disturbance leaves, not the error's spread.
- **Steps** (step-sequence references only), per stepped channel (px, py, pz,
  yaw) per segment: *overshoot* = largest excursion past the new target in the
  step's direction, in % of the step size; *settling time* = time from the step
  until the channel stays inside a band around the target for the rest of the
  segment, with two bands: 2 % of the step size (``settling_2pct_s``) and an
  absolute band of 5 cm (yaw: 0.05 rad) (``settling_abs_s``). ``None`` when the
  channel never settles inside its segment.
- **Step time**: the controller's ``solve_time_s`` per step, median / p99 / max [us].
- **Solver failures**: steps whose status is not ``"ok"``; ``solver_failure_share`` is their share of the
  steps flown, and ``solver_failed`` says whether it is above :data:`MAX_SOLVER_FAILURE_SHARE` (the CLI then
  warns and a task command exits 3: a controller that flew on fallbacks is not a result).
- **Saturated fraction**: fraction of steps with any rotor command within
  0.1 % of the range of a bound.
- **Clearance**: vehicle-to-obstacle-surface distance [m]; a *collision* is an
  entry into negative clearance (counted per obstacle per entry).
"""

from __future__ import annotations

import numpy as np
from sklearn.metrics import r2_score

from dkmpc.control.base import Status
from dkmpc.sim.closed_loop import ClosedLoopResult
from dkmpc.sim.references import StepSegment
from dkmpc.state import STATE_NAMES, YAW, wrap_angle

STEP_CHANNELS = {"px": 0, "py": 1, "pz": 2, "yaw": YAW}
ABS_BAND = {"px": 0.05, "py": 0.05, "pz": 0.05, "yaw": 0.05}
REL_BAND = 0.02
SATURATION_TOL = 1e-3
#: The steady offset's window: the last second flown [s].
STEADY_WINDOW_S = 1.0


def _aligned(x: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``x`` with yaw moved to within pi of the reference yaw."""
    x = np.array(x, dtype=float)
    x[:, YAW] = ref[:, YAW] + wrap_angle(x[:, YAW] - ref[:, YAW])
    return x


def r2_channels(x: np.ndarray, ref: np.ndarray) -> dict[str, float]:
    """R2 per state channel (reference as truth). ``x``, ``ref``: ``(T, 12)``."""
    x = _aligned(x, ref)
    return {name: float(r2_score(ref[:, i], x[:, i])) for i, name in enumerate(STATE_NAMES)}


def r2_position(x: np.ndarray, ref: np.ndarray) -> float:
    """Variance-weighted R2 over px, py, pz. ``x``, ``ref``: ``(T, >=3)``."""
    return float(r2_score(ref[:, :3], x[:, :3], multioutput="variance_weighted"))


def position_error(x: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``(T,)`` Euclidean position error [m]."""
    return np.linalg.norm(np.asarray(x)[:, :3] - np.asarray(ref)[:, :3], axis=1)


def steady_offset(x: np.ndarray, ref: np.ndarray, dt_s: float, window_s: float = STEADY_WINDOW_S) -> np.ndarray:
    """``(3,)`` mean position error ``p - p_ref`` over the last ``window_s`` of ``x``, ``ref`` (T, >=3) [m]."""
    n = min(len(x), max(1, round(window_s / dt_s)))
    return np.mean(np.asarray(x)[-n:, :3] - np.asarray(ref)[-n:, :3], axis=0)


def settling_time(t_s: np.ndarray, y: np.ndarray, target: float, band: float) -> float | None:
    """Time from ``t_s[0]`` until ``y`` stays within ``band`` of ``target`` [s]; ``None`` if it never does.

    Args:
        t_s: ``(T,)`` times, the step at ``t_s[0]``.
        y: ``(T,)`` response.
        target: final value.
        band: half-width of the band.
    """
    outside = np.abs(np.asarray(y) - target) > band
    if outside[-1]:
        return None
    if not outside.any():
        return 0.0
    last = int(np.nonzero(outside)[0][-1])
    return float(t_s[last + 1] - t_s[0])


def overshoot_pct(y: np.ndarray, target: float, previous: float) -> float:
    """Largest excursion of ``y`` beyond ``target`` in the step's direction, in % of the step (>= 0)."""
    size = target - previous
    if size == 0:
        return 0.0
    past = (np.asarray(y) - target) * np.sign(size)
    return float(max(0.0, past.max()) / abs(size) * 100.0)


def step_metrics(t_s: np.ndarray, x: np.ndarray, segments: tuple[StepSegment, ...]) -> list[dict]:
    """Overshoot and settling per stepped channel per segment (see module doc)."""
    out = []
    n = x.shape[0]
    for seg in segments:
        if seg.start_k >= n:
            break
        sl = slice(seg.start_k, min(seg.end_k + 1, n))
        for j, (name, idx) in enumerate(STEP_CHANNELS.items()):
            size = float(seg.target[j] - seg.previous[j])
            if abs(size) < 1e-9:
                continue
            y = x[sl, idx]
            out.append(
                {
                    "channel": name,
                    "t_step_s": float(t_s[seg.start_k]),
                    "size": size,
                    "overshoot_pct": overshoot_pct(y, seg.target[j], seg.previous[j]),
                    "settling_2pct_s": settling_time(t_s[sl], y, seg.target[j], REL_BAND * abs(size)),
                    "settling_abs_s": settling_time(t_s[sl], y, seg.target[j], ABS_BAND[name]),
                }
            )
    return out


def step_time_us(solve_time_s: np.ndarray) -> dict[str, float | None]:
    """``{median, p99, max}`` of the per-step controller time [us]."""
    t = np.asarray(solve_time_s, dtype=float) * 1e6
    if t.size == 0:
        return {"median": None, "p99": None, "max": None}
    return {"median": float(np.median(t)), "p99": float(np.percentile(t, 99)), "max": float(t.max())}


def saturated_fraction(
    u: np.ndarray, u_min: np.ndarray | None, u_max: np.ndarray | None, tol: float = SATURATION_TOL
) -> float | None:
    """Fraction of steps with any rotor within ``tol`` of the range from a bound; ``None`` without bounds."""
    if u_min is None or u_max is None:
        return None
    if len(u) == 0:
        return 0.0
    margin = tol * (u_max - u_min)
    at = (u <= u_min + margin) | (u >= u_max - margin)
    return float(np.mean(at.any(axis=1)))


def collisions(clearance_m: np.ndarray) -> int:
    """Entries into negative clearance, summed over obstacles. ``clearance_m``: ``(T, M)``."""
    inside = np.asarray(clearance_m) < 0
    if inside.shape[0] == 0:
        return 0
    starts = np.vstack([inside[:1], inside[1:] & ~inside[:-1]])
    return int(starts.sum())


#: The largest share of a run's steps whose solve may fail (a fallback command flown) before the run counts
#: as failed by its solver.
MAX_SOLVER_FAILURE_SHARE = 0.05


def _finite(v):
    return None if v is None or not np.isfinite(v) else float(v)


def metrics_dict(result: ClosedLoopResult) -> dict:
    """Every metric of one run as a JSON-ready dict (see module doc for definitions)."""
    x, ref = result.x, result.ref
    err = position_error(x, ref)
    failures = sum(1 for s in result.status if s != Status.OK)
    offset = steady_offset(x, ref, result.dt_s)
    m = {
        "controller": result.controller,
        "horizon": result.horizon,
        "reference": result.reference_kind,
        "duration_s": float(result.n_steps * result.dt_s),
        "completed_fraction": float(result.n_steps / result.n_planned) if result.n_planned else 1.0,
        "r2_position": _finite(r2_position(x, ref)),
        "r2": {k: _finite(v) for k, v in r2_channels(x, ref).items()},
        "rmse_position_m": float(np.sqrt(np.mean(err**2))),
        "max_error_m": float(err.max()),
        "steady_offset_m": float(np.linalg.norm(offset)),
        "steady_offset_xyz_m": [float(v) for v in offset],
        "step_time_us": step_time_us(result.solve_time_s),
        "step_cpu_time_us": step_time_us(result.cpu_time_s if result.cpu_time_s is not None else np.empty(0)),
        "solver_failures": int(failures),
        "solver_failure_share": failures / len(result.status) if result.status else 0.0,
        "solver_failed": bool(result.status) and failures > MAX_SOLVER_FAILURE_SHARE * len(result.status),
        "statuses": {str(s): result.status.count(s) for s in sorted(set(result.status))},
        "controller_bugs": len(result.bugs),
        "crashed": bool(result.crashed),
        "crash_reason": result.crash_reason,
        "exit": str(result.exit),
        "saturated_fraction": saturated_fraction(result.u, result.u_min, result.u_max),
        "range_excess": list(result.range_excess),
        "tilt_limit_rad": result.tilt_limit_rad,
        "backend": result.backend,
    }
    if result.segments:
        steps = step_metrics(result.t_s, x, result.segments)
        s2 = [s["settling_2pct_s"] for s in steps]
        sa = [s["settling_abs_s"] for s in steps]
        m["steps"] = steps
        m["settling_time_s"] = {
            "band_2pct_max": max((v for v in s2 if v is not None), default=None),
            "band_abs_max": max((v for v in sa if v is not None), default=None),
        }
        m["unsettled_steps"] = {"band_2pct": s2.count(None), "band_abs": sa.count(None)}
        m["overshoot_pct_max"] = max((s["overshoot_pct"] for s in steps), default=0.0)
    if result.clearance_m is not None:
        m["min_clearance_m"] = float(result.clearance_m.min())
        m["collisions"] = collisions(result.clearance_m)
        m["vehicle_radius_m"] = result.vehicle_radius_m
    return m
