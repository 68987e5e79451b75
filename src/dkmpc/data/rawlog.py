"""The hand-over between a log reader and the clean-up: raw streams on their own clocks, and the result.

A reader puts its converted channels into a :class:`RawLog` of :class:`Stream` objects;
:func:`dkmpc.data.cleanup.clean_log` turns it into a :class:`CleanLog` under
:class:`CleanupOptions` (the module docstring of :mod:`dkmpc.data.cleanup` has the rules).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dkmpc.data.flight import Flight
from dkmpc.errors import ConfigError, DataFormatError
from dkmpc.state import NU

REQUIRED_STREAMS: dict[str, int] = {"position": 3, "euler": 3, "velocity": 3, "rates": 3, "inputs": NU}
OPTIONAL_STREAMS: dict[str, int] = {"rotor_speeds": NU, "pose_source": -1}
DROPOUT_POLICIES = ("split", "strip", "drop")


@dataclass(frozen=True, eq=False)
class Stream:
    """One group of channels on its own clock.

    Attributes:
        t_s: ``(n,)`` sample times [s], strictly increasing.
        values: ``(n, c)`` values in dkmpc's units and frames.
        held: the logger repeats the last value between updates (repeats are not updates).
        unwrap_cols: columns unwrapped (2 pi jumps removed) on the real updates, e.g. yaw.
        held_key: ``(n, k)`` values compared to find the updates of a held stream (default
            ``values``), e.g. the logged quaternion behind Euler angles.
    """

    t_s: np.ndarray
    values: np.ndarray
    held: bool = False
    unwrap_cols: tuple[int, ...] = ()
    held_key: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class RawLog:
    """One log's streams before clean-up.

    Attributes:
        source: the log file.
        streams: name -> :class:`Stream` (module docstring for the names).
        meta: the reader's notes (topics chosen, input source, ...), copied into the report.
        inputs_measured: ``inputs`` are the measured rotor speeds (no command was logged or mapped):
            a dropout then corrupts ``u`` too, so ``"strip"`` drops such segments instead.
    """

    source: str
    streams: dict[str, Stream]
    meta: dict[str, Any] = field(default_factory=dict)
    inputs_measured: bool = False


@dataclass(frozen=True)
class CleanupOptions:
    """Settings of :func:`clean_log` (module docstring for what each does).

    Attributes:
        dt_s: output sample time [s].
        max_gap_s: shortest gap between real updates that splits a flight [s].
        gap_factor: a stream's gap bound is at least this many of its median update intervals.
        min_segment_s: shortest segment kept [s].
        drop_ground: cut out ground samples.
        ground_height_m: "on the ground" means less than this above the log's floor [m].
        idle_fraction: ... and the median rotor speed below this fraction of the hover speed.
        dropout_ratio: a rotor below this fraction of the median of the others is a dropout.
        dropout_policy: ``"split"``, ``"strip"`` or ``"drop"``.
        dropout_margin_s: samples cut on each side of a dropout with ``"split"`` [s].
        max_pose_gap_s: longest external-pose gap kept [s].
        max_jump_m: largest position change between updates beyond what the velocity explains [m].
        min_rate_hz: slowest median update rate of a required stream [Hz]: a slower one is refused,
            not interpolated to ``dt_s`` (8 Hz, 125 ms between updates, keeps PX4's 10 Hz local
            position and refuses a 5 Hz log).
    """

    dt_s: float = 0.01
    max_gap_s: float = 0.05
    gap_factor: float = 3.0
    min_segment_s: float = 1.0
    drop_ground: bool = True
    ground_height_m: float = 0.10
    idle_fraction: float = 0.6
    dropout_ratio: float = 0.6
    dropout_policy: str = "split"
    dropout_margin_s: float = 0.02
    max_pose_gap_s: float = 0.3
    max_jump_m: float = 0.05
    min_rate_hz: float = 8.0

    def __post_init__(self) -> None:
        positive = ("dt_s", "max_gap_s", "gap_factor", "min_segment_s", "ground_height_m", "idle_fraction",
                    "dropout_ratio", "max_pose_gap_s", "max_jump_m", "min_rate_hz")  # fmt: skip
        for name in positive:
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
                raise ConfigError(f"cleanup {name} = {v!r}; expected a finite number > 0")
        if not (isinstance(self.dropout_margin_s, (int, float)) and 0 <= self.dropout_margin_s < 1):
            raise ConfigError(f"cleanup dropout_margin_s = {self.dropout_margin_s!r}; expected 0 <= margin < 1 s")
        if self.dropout_policy not in DROPOUT_POLICIES:
            raise ConfigError(
                f"cleanup dropout_policy = {self.dropout_policy!r}; expected one of {', '.join(DROPOUT_POLICIES)}"
            )
        if self.max_gap_s < 2 * self.dt_s:
            raise ConfigError(f"cleanup max_gap_s = {self.max_gap_s} s; expected at least two samples (2 dt_s)")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True, eq=False)
class CleanLog:
    """What :func:`clean_log` made of one log.

    Attributes:
        flights: the kept segments, one :class:`Flight` each.
        report: JSON-able record of every decision (module docstring).
    """

    flights: list[Flight]
    report: dict[str, Any]


def check_stream(name: str, s: Stream, source: str, cols: int) -> None:
    t = np.asarray(s.t_s)
    v = np.asarray(s.values)
    if t.ndim != 1 or v.ndim != 2 or v.shape[0] != t.shape[0] or (cols >= 0 and v.shape[1] != cols):
        want = f"(n, {cols})" if cols >= 0 else "(n, c)"
        raise DataFormatError(f"{source}: stream {name} has times {t.shape} and values {v.shape}; expected {want}")
    if t.size < 2:
        raise DataFormatError(f"{source}: stream {name} has {t.size} sample(s); expected at least 2")
    bad = ~np.isfinite(t)
    if v.size:
        bad |= ~np.isfinite(v).all(axis=1)
    if np.any(bad):
        raise DataFormatError(f"{source}, sample {int(np.argmax(bad))}, stream {name}: NaN or inf")
    if np.any(np.diff(t) <= 0):
        k = int(np.argmax(np.diff(t) <= 0)) + 1
        raise DataFormatError(
            f"{source}, sample {k}, stream {name}: time {t[k]!r} does not increase (previous {t[k - 1]!r})"
        )
