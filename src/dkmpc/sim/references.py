"""Reference trajectories: step sequences, smooth paths, CSV references, moving targets.

Every reference is sampled at the control rate and holds a full ``(T, 12)``
reference state derived from the flat outputs (position, yaw) by differential
flatness (:mod:`dkmpc.sim.flatness`): velocity from the path derivative,
roll/pitch from the acceleration, body rates from the jerk. Raw steps are the
exception: they are what they say (piecewise-constant position and yaw, every
derivative zero).

A controller sees ``window(k, horizon)``: ``(H+1, 12)`` states from step ``k`` on,
the last state held past the end. ``states(T)`` is what the vehicle is scored
against. For a :class:`MovingTarget` the two differ: the window is extrapolated
from the target's current position and velocity, the truth is the hidden path.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.interpolate import make_interp_spline

from dkmpc.errors import ConfigError, DataFormatError
from dkmpc.sim.flatness import flat_to_states, smooth_blend, smooth_blend_integral
from dkmpc.state import NX, POS, VEL, YAW, unwrap_yaw

DT_S = 0.01


@dataclass(frozen=True)
class StepSegment:
    """One hold of a step sequence: target ``[px, py, pz, yaw]`` from step ``start_k``.

    Attributes:
        start_k: first step of the hold (the step happens here).
        end_k: one past the last step of the hold.
        target: ``(4,)`` px, py, pz [m], yaw [rad] held in this segment.
        previous: ``(4,)`` the target of the segment before.
    """

    start_k: int
    end_k: int
    target: np.ndarray
    previous: np.ndarray


class Reference:
    """A sampled reference trajectory.

    Args:
        states: ``(T, 12)`` reference states at ``t = k * dt_s``.
        dt_s: sample period [s].
        kind: short label (``"steps"``, ``"circle"``, ``"csv"``, ...).
        segments: step segments when the reference is a step sequence.
    """

    def __init__(self, states: np.ndarray, dt_s: float, kind: str, segments: tuple[StepSegment, ...] = ()) -> None:
        states = np.asarray(states, dtype=float)
        if states.ndim != 2 or states.shape[1] != NX or states.shape[0] < 1:
            raise ConfigError(f"reference states must have shape (T>=1, 12); found {states.shape}")
        if not np.all(np.isfinite(states)):
            raise ConfigError("reference states contain NaN or inf")
        self._states = states
        self.dt_s = float(dt_s)
        self.kind = kind
        self.segments = tuple(segments)

    @property
    def n_samples(self) -> int:
        """Number of samples T."""
        return self._states.shape[0]

    @property
    def duration_s(self) -> float:
        """Time of the last sample [s]."""
        return (self.n_samples - 1) * self.dt_s

    def _rows(self, idx: np.ndarray) -> np.ndarray:
        return self._states[np.clip(idx, 0, self.n_samples - 1)]

    def window(self, k: int, horizon: int) -> np.ndarray:
        """``(horizon+1, 12)`` reference states for steps ``k .. k+horizon`` (held at the end)."""
        return self._rows(k + np.arange(horizon + 1)).copy()

    def states(self, n: int) -> np.ndarray:
        """``(n, 12)`` reference states for steps ``0 .. n-1`` (held at the end)."""
        return self._rows(np.arange(n)).copy()

    def demand(self) -> dict[str, float]:
        """What flying the reference asks of a vehicle: its peak speed [m/s], acceleration [m/s^2]
        (central differences of the velocity) and tilt [rad] (the angle of its attitudes' body z axis
        from vertical)."""
        s = self._states
        acc = np.gradient(s[:, 6:9], self.dt_s, axis=0) if self.n_samples > 1 else np.zeros((1, 3))
        tilt = np.arccos(np.clip(np.cos(s[:, 3]) * np.cos(s[:, 4]), -1.0, 1.0))
        return {
            "peak_speed_m_s": float(np.max(np.linalg.norm(s[:, 6:9], axis=1))),
            "peak_accel_m_s2": float(np.max(np.linalg.norm(acc, axis=1))),
            "peak_tilt_rad": float(np.max(tilt)),
        }


class MovingTarget(Reference):
    """A target on a path the controller does not know in advance.

    ``states`` is the target's true path (for scoring); ``window`` gives the
    controller only what it could measure now: the target's current position
    and velocity, extrapolated at constant velocity over the horizon (level
    attitude, the target's current yaw, zero body rates).

    Args:
        path: the hidden true path.
    """

    def __init__(self, path: Reference) -> None:
        super().__init__(path.states(path.n_samples), path.dt_s, f"moving_target:{path.kind}")

    def window(self, k: int, horizon: int) -> np.ndarray:
        now = self._rows(np.array([k]))[0]
        out = np.zeros((horizon + 1, NX))
        steps = np.arange(horizon + 1)[:, None] * self.dt_s
        out[:, POS] = now[POS] + steps * now[VEL]
        out[:, VEL] = now[VEL]
        out[:, YAW] = now[YAW]
        return out


def step_sequence(targets: np.ndarray, hold_s: float, dt_s: float = DT_S, smooth_s: float = 0.0) -> Reference:
    """Steps in position and yaw.

    The first row of ``targets`` is held for ``hold_s`` from t = 0, then each
    following row for ``hold_s``. Raw steps (``smooth_s = 0``) jump; smoothed
    steps move along a septic smoothstep (:func:`~dkmpc.sim.flatness.smooth_blend`) of ``smooth_s`` seconds
    starting at the step time, with the full flat reference state.

    Args:
        targets: ``(N, 4)`` px, py, pz [m], yaw [rad].
        hold_s: time per target [s].
        dt_s: sample period [s].
        smooth_s: blend duration [s]; 0 for raw steps.
    """
    targets = np.asarray(targets, dtype=float)
    if targets.ndim != 2 or targets.shape[1] != 4 or len(targets) < 1:
        raise ConfigError(f"step targets must have shape (N, 4) [px, py, pz, yaw]; found {targets.shape}")
    hold = round(hold_s / dt_s)
    if hold < 1 or smooth_s < 0 or smooth_s > hold_s:
        raise ConfigError(
            f"need hold_s >= dt_s and 0 <= smooth_s <= hold_s; found hold_s={hold_s}, smooth_s={smooth_s}"
        )
    n = hold * len(targets) + 1
    flat = np.repeat(targets, hold, axis=0)
    flat = np.vstack([flat, targets[-1:]])
    segments = tuple(
        StepSegment(
            i * hold, (i + 1) * hold if i < len(targets) - 1 else n, targets[i].copy(), targets[max(i - 1, 0)].copy()
        )
        for i in range(len(targets))
    )
    if smooth_s == 0.0:
        states = np.zeros((n, NX))
        states[:, POS] = flat[:, :3]
        states[:, YAW] = flat[:, 3]
        return Reference(states, dt_s, "steps", segments)
    t = np.arange(n) * dt_s
    val = np.tile(targets[0], (n, 1))
    d1, d2, d3 = (np.zeros((n, 4)) for _ in range(3))
    for i in range(1, len(targets)):
        u = (t - i * hold * dt_s) / smooth_s
        s, s1, s2, s3 = smooth_blend(u)
        delta = targets[i] - targets[i - 1]
        val += s[:, None] * delta
        d1 += (s1 / smooth_s)[:, None] * delta
        d2 += (s2 / smooth_s**2)[:, None] * delta
        d3 += (s3 / smooth_s**3)[:, None] * delta
    states = flat_to_states(val[:, :3], d1[:, :3], d2[:, :3], d3[:, :3], val[:, 3], d1[:, 3])
    return Reference(states, dt_s, "smooth_steps", segments)


@dataclass(frozen=True)
class _Sinusoids:
    """``p(theta) = center + amp * sin(mult * theta + phase) + climb * s`` per axis."""

    center: np.ndarray
    amp: np.ndarray
    mult: np.ndarray
    phase: np.ndarray
    climb_m_s: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def mean_rate(self) -> float:
        """Mean of ``|dp/dtheta|`` (the periodic part) over one period."""
        th = np.linspace(0.0, 2 * np.pi, 4096, endpoint=False)
        d = self.amp * self.mult * np.cos(self.mult * th[:, None] + self.phase)
        return float(np.mean(np.linalg.norm(d, axis=1)))

    def derivatives(self, s: np.ndarray, w: float) -> tuple[np.ndarray, ...]:
        """Position and its first three derivatives in ``s`` [s], with ``theta = w s``."""
        arg = self.mult * w * s[:, None] + self.phase
        k = self.mult * w
        p = self.center + self.amp * np.sin(arg) + self.climb_m_s * s[:, None]
        p1 = self.amp * k * np.cos(arg) + self.climb_m_s
        p2 = -self.amp * k**2 * np.sin(arg)
        p3 = -self.amp * k**3 * np.cos(arg)
        return p, p1, p2, p3


def _sample_path(
    path: _Sinusoids, speed_m_s: float, duration_s: float, dt_s: float, ramp_s: float, yaw: float, kind: str
) -> Reference:
    """Sample a periodic path at ``speed_m_s`` (mean), ramping up from rest over ``ramp_s``.

    The path runs at ``s(t)`` with ``ds/dt`` rising from 0 to 1 along the septic
    smoothstep, so velocity, acceleration and jerk stay continuous.
    """
    if duration_s <= 0 or dt_s <= 0 or ramp_s < 0:
        raise ConfigError(f"need duration_s > 0, dt_s > 0, ramp_s >= 0; found {duration_s}, {dt_s}, {ramp_s}")
    rate = path.mean_rate()
    climb = float(np.linalg.norm(path.climb_m_s))
    if speed_m_s <= climb or rate <= 0:
        raise ConfigError(f"speed_m_s must exceed the climb rate {climb} m/s; found {speed_m_s}")
    w = np.sqrt(speed_m_s**2 - climb**2) / rate
    n = round(duration_s / dt_s) + 1
    t = np.arange(n) * dt_s
    if ramp_s > 0:  # time warp s(t): ds/dt rises from 0 to 1 along the septic smoothstep
        u = t / ramp_s
        sd, sdd, sddd, _ = smooth_blend(u)
        s = ramp_s * smooth_blend_integral(u)
        sdd = sdd / ramp_s
        sddd = sddd / ramp_s**2
    else:
        s, sd, sdd, sddd = t, np.ones(n), np.zeros(n), np.zeros(n)
    p, p1, p2, p3 = path.derivatives(s, w)
    a1, a2, a3 = sd[:, None], sdd[:, None], sddd[:, None]
    vel = p1 * a1
    acc = p2 * a1**2 + p1 * a2
    jerk = p3 * a1**3 + 3 * p2 * a1 * a2 + p1 * a3
    states = flat_to_states(p, vel, acc, jerk, np.full(n, yaw), np.zeros(n))
    return Reference(states, dt_s, kind)


def circle(
    radius_m: float = 1.0,
    speed_m_s: float = 1.0,
    center: tuple = (0.0, 0.0, 1.0),
    *,
    duration_s: float = 10.0,
    dt_s: float = DT_S,
    ramp_s: float = 1.0,
    yaw: float = 0.0,
) -> Reference:
    """Horizontal circle, counter-clockwise, starting at ``center + (radius, 0, 0)``."""
    if radius_m <= 0:
        raise ConfigError(f"radius_m must be > 0; found {radius_m}")
    path = _Sinusoids(
        np.asarray(center, float), np.array([radius_m, radius_m, 0.0]), np.ones(3), np.array([np.pi / 2, 0.0, 0.0])
    )
    return _sample_path(path, speed_m_s, duration_s, dt_s, ramp_s, yaw, "circle")


def figure_eight(
    size_m: float = 1.5,
    speed_m_s: float = 1.0,
    center: tuple = (0.0, 0.0, 1.0),
    *,
    duration_s: float = 12.0,
    dt_s: float = DT_S,
    ramp_s: float = 1.0,
    yaw: float = 0.0,
) -> Reference:
    """Horizontal figure-eight ``x = a sin(th)``, ``y = a/2 sin(2 th)`` at mean speed ``speed_m_s``."""
    path = _Sinusoids(
        np.asarray(center, float), np.array([size_m, size_m / 2, 0.0]), np.array([1.0, 2.0, 1.0]), np.zeros(3)
    )
    return _sample_path(path, speed_m_s, duration_s, dt_s, ramp_s, yaw, "figure_eight")


def helix(
    radius_m: float = 1.0,
    speed_m_s: float = 1.0,
    climb_m_s: float = 0.2,
    center: tuple = (0.0, 0.0, 1.0),
    *,
    duration_s: float = 10.0,
    dt_s: float = DT_S,
    ramp_s: float = 1.0,
    yaw: float = 0.0,
) -> Reference:
    """Circle in x-y while climbing at ``climb_m_s``; ``speed_m_s`` is the total speed."""
    path = _Sinusoids(
        np.asarray(center, float),
        np.array([radius_m, radius_m, 0.0]),
        np.ones(3),
        np.array([np.pi / 2, 0.0, 0.0]),
        np.array([0.0, 0.0, climb_m_s]),
    )
    return _sample_path(path, speed_m_s, duration_s, dt_s, ramp_s, yaw, "helix")


def lissajous(
    amplitude_m: tuple = (1.0, 1.0, 0.3),
    multipliers: tuple = (1.0, 2.0, 3.0),
    phases_rad: tuple = (0.0, 0.0, 0.0),
    speed_m_s: float = 1.0,
    center: tuple = (0.0, 0.0, 1.5),
    *,
    duration_s: float = 12.0,
    dt_s: float = DT_S,
    ramp_s: float = 1.0,
    yaw: float = 0.0,
) -> Reference:
    """3-D Lissajous ``center + A sin(m th + phase)`` per axis at mean speed ``speed_m_s``."""
    path = _Sinusoids(
        np.asarray(center, float),
        np.asarray(amplitude_m, float),
        np.asarray(multipliers, float),
        np.asarray(phases_rad, float),
    )
    return _sample_path(path, speed_m_s, duration_s, dt_s, ramp_s, yaw, "lissajous")


#: The longest sampled reference taken [s] (360 000 steps at 100 Hz), and the box its positions stay in [m]:
#: within 1 km of the origin (the flight data's bound) and not below the floor (z = 0).
MAX_REFERENCE_S = 3600.0
REFERENCE_BOX_M = ((-1000.0, -1000.0, 0.0), (1000.0, 1000.0, 1000.0))


def _check_samples(t_s: np.ndarray, pos: np.ndarray, yaw: np.ndarray | None) -> None:
    """Refuse a sampled path no vehicle should be asked to fly, before anything is allocated for it."""
    span = float(t_s[-1] - t_s[0])
    if span > MAX_REFERENCE_S:
        raise DataFormatError(f"reference spans {span:.6g} s; expected at most {MAX_REFERENCE_S:g} s")
    lo, hi = (np.array(b) for b in REFERENCE_BOX_M)
    bad = (pos < lo) | (pos > hi)
    if np.any(bad):
        k, c = (int(v) for v in np.argwhere(bad)[0])
        axis = "xyz"[c]
        below = " (below the floor)" if c == 2 and pos[k, c] < 0 else ""
        raise DataFormatError(
            f"reference sample {k + 1}: p{axis} = {pos[k, c]:.6g} m{below}; expected [{lo[c]:g}, {hi[c]:g}] m"
        )
    if yaw is not None and yaw.size:
        if not np.all(np.isfinite(yaw)):
            raise DataFormatError("reference yaw contains NaN or inf")
        # radians: wrapped (steps of 2 pi at a wrap, values within one turn) or unwrapped (no step beyond pi);
        # a start beyond one turn, or a big step among values beyond one turn, is a column of degrees
        turn = 2 * np.pi + 1e-6
        steps = np.abs(np.diff(yaw))
        jumpy = bool(steps.size) and steps.max() > np.pi and np.abs(yaw).max() > turn
        if abs(yaw[0]) > turn or jumpy:
            k = 0 if abs(yaw[0]) > turn else int(np.argmax(steps)) + 1
            raise DataFormatError(
                f"reference sample {k + 1}: yaw {yaw[k]:.6g} rad looks like degrees (a start beyond one turn, or "
                "a jump beyond pi rad); the yaw column is in radians"
            )


def from_samples(
    t_s: np.ndarray, pos: np.ndarray, yaw: np.ndarray | None = None, dt_s: float = DT_S, kind: str = "samples"
) -> Reference:
    """Resample a sampled path to the control rate with an interpolating spline.

    A quintic spline (cubic below 6 samples) passes exactly through every
    sample; velocity, acceleration and jerk are its derivatives, and the rest of
    the state follows by flatness. Times are shifted so the reference starts at 0.

    Args:
        t_s: ``(T,)`` strictly increasing times [s].
        pos: ``(T, 3)`` positions [m].
        yaw: ``(T,)`` yaw [rad] or ``None`` (yaw 0).
        dt_s: control period [s].
    """
    t_s = np.asarray(t_s, dtype=float).reshape(-1)
    pos = np.asarray(pos, dtype=float)
    if pos.shape != (t_s.size, 3):
        raise DataFormatError(f"reference positions have shape {pos.shape}; expected ({t_s.size}, 3)")
    if t_s.size < 2 or np.any(np.diff(t_s) <= 0):
        raise DataFormatError("reference t_s must hold at least 2 strictly increasing times")
    if not (np.all(np.isfinite(t_s)) and np.all(np.isfinite(pos))):
        raise DataFormatError("reference contains NaN or inf")
    raw_yaw = None if yaw is None else np.asarray(yaw, dtype=float).reshape(-1)
    _check_samples(t_s, pos, raw_yaw)
    yaw = np.zeros(t_s.size) if raw_yaw is None else unwrap_yaw(raw_yaw)
    if yaw.shape != t_s.shape:
        raise DataFormatError(f"reference yaw has {yaw.size} samples; expected {t_s.size}")
    k = 5 if t_s.size >= 6 else (3 if t_s.size >= 4 else 1)
    rel = t_s - t_s[0]
    spl = make_interp_spline(rel, np.column_stack([pos, yaw]), k=k)
    n = int(np.floor(rel[-1] / dt_s + 1e-9)) + 1
    t = np.arange(n) * dt_s
    d = [spl(t, nu) if nu <= k else np.zeros((n, 4)) for nu in range(4)]
    states = flat_to_states(d[0][:, :3], d[1][:, :3], d[2][:, :3], d[3][:, :3], d[0][:, 3], d[1][:, 3])
    return Reference(states, dt_s, kind)


def from_csv(path: str | Path, dt_s: float = DT_S) -> Reference:
    """Read a CSV reference (``t_s,px,py,pz[,yaw]``) and resample it (see :func:`from_samples`)."""
    from dkmpc.data.csv import read_reference_csv

    t_s, pos, yaw = read_reference_csv(path)
    return from_samples(t_s, pos, yaw, dt_s, kind="csv")


def linear_move(
    start: tuple,
    goal: tuple,
    move_s: float,
    duration_s: float,
    *,
    start_s: float = 0.0,
    dt_s: float = DT_S,
    yaw: float = 0.0,
) -> Reference:
    """Smooth (septic smoothstep) straight move from ``start`` to ``goal`` (3,) [m] beginning at ``start_s``."""
    if move_s <= 0 or duration_s < start_s + move_s:
        raise ConfigError(f"need move_s > 0 and duration_s >= start_s + move_s; found {move_s}, {duration_s}")
    n = round(duration_s / dt_s) + 1
    t = np.arange(n) * dt_s
    s, s1, s2, s3 = smooth_blend((t - start_s) / move_s)
    a, b = np.asarray(start, float), np.asarray(goal, float)
    d = b - a
    states = flat_to_states(
        a + s[:, None] * d,
        (s1 / move_s)[:, None] * d,
        (s2 / move_s**2)[:, None] * d,
        (s3 / move_s**3)[:, None] * d,
        np.full(n, yaw),
        np.zeros(n),
    )
    return Reference(states, dt_s, "linear_move")
