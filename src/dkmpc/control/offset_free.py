"""Offset-free tracking: integral action on the position error, as a wrapper around any controller.

A constant disturbance the controller's model does not know (steady wind, a heavier or lighter
vehicle, weaker rotors) leaves a steady offset: at the controller's own equilibrium the tracking
cost balances the disturbance against the input and attitude costs. :class:`IntegralAction`
removes it the classical way, outside the controller: it integrates the position error
``e = p - p_ref`` (world frame, every step) into ``I`` and hands the controller references
shifted by ``-k_i I``. In a steady state ``I`` no longer moves, so ``e = 0`` whatever the
disturbance was, as long as the loop is stable; the controller itself, its model and its QP are
unchanged, so the wrapper serves DK-MPC and NMPC alike.

Anti-windup: the integral only moves while the vehicle is near its reference and moving with it
(every axis' position error below ``error_band_m`` and velocity error below ``speed_band_m_s``:
neither a raw step's transient nor the approach to a new set-point winds it up, a steady offset on
a path or in hover does), while the last command was inside the rotor bounds (saturation would wind
it up), and while the controller reports a normal solve; ``|k_i I|`` is clamped to ``max_shift_m``
per axis.

Turn-rate fade: on a path that turns at ``w`` rad/s the controller's own tracking error turns with
it, and an integrator of a rotating error shifts the references by a vector ``k_i / w`` times the
error, a quarter turn behind: on fast turns (``w`` of the order of ``k_i``) it adds error instead of
removing offset. With ``turn_rate_rad_s = w0`` the integral moves by ``1 / (1 + (w / w0)^2)`` of its
increment, ``w`` the reference's horizontal turn rate now (``|v x a| / |v|^2`` from its first two
rows): a hover or a straight line integrates fully, a 3 m/s turn of 1 m radius at a tenth of it.

Path-turned integral: an offset that a model's error at speed leaves on a turn (too little of the
centripetal acceleration, too much drag) is fixed in the path's frame and turns with it, so a
world-frame integral cannot remove it at all: in its steady state ``I`` stands still, but the shift
it has to give turns. With ``path_share = s`` the shift is ``-k_i ((1 - s) I + s J)``: ``I`` the
world-frame integral, ``J`` a second one that integrates the same error and turns each step by the
angle the reference's horizontal velocity turns from its first row to its second (that angle times
``min(1, |v|^2 / TURN_SPEED_M_S^2)``: where the reference hardly moves its heading means nothing and
``J`` stands still). On a circle ``J`` turns with the offset and removes it; in a hover or on a
straight line ``J`` equals ``I``; a steady wind, fixed in the world, is left to ``I`` (and to the
disturbance observer). Measured in docs/CONTROL.md, 4.3.

The exported C step holds the same integral action (:mod:`dkmpc.export.c_export`: ``integral``); this
Python code is its reference.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dkmpc.control.base import Controller, ControllerWrapper, ControlResult, ObstacleWindow, Status
from dkmpc.errors import ConfigError

#: Below this reference speed [m/s] the path-turned integral turns less (module docstring).
TURN_SPEED_M_S = 0.5


@dataclass(frozen=True)
class IntegralGains:
    """Integral action settings.

    Attributes:
        k_i_per_s: integral gain [1/s]: the reference shift is ``k_i I`` with ``I`` the integrated
            position error [m s]; ``1 / k_i`` is roughly the time constant with which an offset
            decays when the inner loop is fast.
        error_band_m: integrate only while every axis' position error is below this [m] ...
        speed_band_m_s: ... and every axis' velocity error below this [m/s].
        max_shift_m: largest reference shift per axis [m].
        axes: the position axes integrated (``(0, 1, 2)``: x, y, z).
        turn_rate_rad_s: the reference turn rate at which the integral moves at half speed [rad/s]
            (module docstring); ``None``: always at full speed.
        path_share: the share of the shift given by the integral that turns with the path (module
            docstring): 0 (the world-frame integral alone) to 1. Needs the x and y axes.
    """

    k_i_per_s: float = 1.0
    error_band_m: float = 0.25
    speed_band_m_s: float = 0.2
    max_shift_m: float = 0.5
    axes: tuple[int, ...] = (0, 1, 2)
    turn_rate_rad_s: float | None = None
    path_share: float = 0.0

    def __post_init__(self) -> None:
        names = ("k_i_per_s", "error_band_m", "speed_band_m_s", "max_shift_m")
        for name in names + (("turn_rate_rad_s",) if self.turn_rate_rad_s is not None else ()):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"IntegralGains.{name} = {v!r}; expected a finite value > 0")
        if not self.axes or any(a not in (0, 1, 2) for a in self.axes) or len(set(self.axes)) != len(self.axes):
            raise ConfigError(f"IntegralGains.axes = {self.axes!r}; expected distinct axes among 0, 1, 2")
        if not (isinstance(self.path_share, (int, float)) and 0.0 <= self.path_share <= 1.0):
            raise ConfigError(f"IntegralGains.path_share = {self.path_share!r}; expected a share in [0, 1]")
        if self.path_share > 0 and not {0, 1} <= set(self.axes):
            raise ConfigError(
                f"IntegralGains.path_share = {self.path_share} turns x and y together; axes {self.axes!r} lack one"
            )


def path_turn_rad(ref: np.ndarray) -> float:
    """The angle [rad] the path-turned integral turns by on the ``(H+1, >=8)`` window ``ref`` (module
    docstring): the turn of the horizontal velocity from row 0 to row 1, times ``min(1, |v|^2 / TURN_SPEED^2)``
    (0 on a window of one row or at rest)."""
    if len(ref) < 2:
        return 0.0
    (vx, vy), (wx, wy) = ref[0, 6:8].tolist(), ref[1, 6:8].tolist()
    vv = vx * vx + vy * vy
    if vv < 1e-12:
        return 0.0
    return math.atan2(vx * wy - vy * wx, vx * wx + vy * wy) * min(1.0, vv / (TURN_SPEED_M_S * TURN_SPEED_M_S))


def near_reference(
    x: Sequence[float], ref0: Sequence[float], axes: list[int], error_band_m: float, speed_band_m_s: float
) -> bool:
    """Whether the state ``x`` is near the reference row ``ref0`` (their first 9 entries at least; Python
    floats are the cheapest): every axis of ``axes``' position error below ``error_band_m`` and velocity
    error below ``speed_band_m_s`` (a NaN error is not near)."""
    return all(abs(x[a] - ref0[a]) < error_band_m and abs(x[6 + a] - ref0[6 + a]) < speed_band_m_s for a in axes)


class IntegralAction(ControllerWrapper):
    """A controller with integral action on its position error (module docstring).

    Args:
        inner: the controller wrapped (its ``state_dim``, ``horizon`` and ``dt_s`` are this one's).
        gains: the integral settings.
        u_min_rad_s, u_max_rad_s: ``(4,)`` rotor-speed bounds: a command at a bound pauses the integral.
    """

    def __init__(
        self,
        inner: Controller,
        gains: IntegralGains,
        u_min_rad_s: np.ndarray,
        u_max_rad_s: np.ndarray,
    ) -> None:
        self.inner = inner
        self.gains = gains
        self._dt = float(inner.dt_s)
        self._limit = gains.max_shift_m / gains.k_i_per_s  # the largest |I| per axis [m s]
        self._lo = np.asarray(u_min_rad_s, dtype=float)
        self._hi = np.asarray(u_max_rad_s, dtype=float)
        tol = 1e-6 * (self._hi - self._lo)
        self._lo_tol, self._hi_tol = (self._lo + tol).tolist(), (self._hi - tol).tolist()
        self._axes = list(gains.axes)
        self._integral = np.zeros(3)
        self._turned = np.zeros(3)  # J, the path-turned integral (module docstring)
        self._paused = False

    @property
    def saturation_rad_s(self) -> tuple[np.ndarray, np.ndarray]:
        """``(4,)`` twice: a command at or below the first, or at or above the second, pauses the integral [rad/s]
        (the rotor bounds, 1e-6 of their range inside)."""
        return np.array(self._lo_tol), np.array(self._hi_tol)

    @property
    def limit_m_s(self) -> float:
        """The largest ``|I|`` per axis [m s] (``max_shift_m / k_i_per_s``)."""
        return self._limit

    @property
    def shift_m(self) -> np.ndarray:
        """``(3,)`` the reference shift applied now [m] (``-k_i ((1 - s) I + s J)``, ``s`` the path share)."""
        s = self.gains.path_share
        return -self.gains.k_i_per_s * ((1.0 - s) * self._integral + s * self._turned)

    def turn_fade(self, ref: np.ndarray) -> float:
        """The share of its increment the integral moves by on the ``(H+1, 12)`` window ``ref`` (module
        docstring; 1 without ``turn_rate_rad_s`` or on a window of one row)."""
        w0 = self.gains.turn_rate_rad_s
        if w0 is None or len(ref) < 2:
            return 1.0
        (vx, vy), (wx, wy) = ref[0, 6:8].tolist(), ref[1, 6:8].tolist()
        ax, ay = (wx - vx) / self.dt_s, (wy - vy) / self.dt_s
        vv = vx * vx + vy * vy
        w = abs(vx * ay - vy * ax) / vv if vv > 1e-6 else 0.0
        return 1.0 / (1.0 + (w / w0) ** 2)

    def _turn(self, angle_rad: float) -> None:
        """Turn ``J`` by ``angle_rad`` about the vertical, each axis clamped to the limit again."""
        if angle_rad == 0.0:
            return
        c, s, lim = math.cos(angle_rad), math.sin(angle_rad), self._limit
        jx, jy = float(self._turned[0]), float(self._turned[1])
        self._turned[0] = min(lim, max(-lim, c * jx - s * jy))
        self._turned[1] = min(lim, max(-lim, s * jx + c * jy))

    def reset(self) -> None:
        """Forget the integral and reset the inner controller."""
        self._integral[:] = 0.0
        self._turned[:] = 0.0
        self._paused = False
        self.inner.reset()

    def compute(self, x: np.ndarray, ref: np.ndarray, obstacles: ObstacleWindow | None = None) -> ControlResult:
        """Integrate the error of ``x`` against ``ref[0]``, then fly the shifted references."""
        g = self.gains
        x, ref = np.asarray(x, dtype=float), np.asarray(ref, dtype=float)
        xs, r0 = x[:9].tolist(), ref[0, :9].tolist()
        lim = self._limit
        if g.path_share > 0:
            self._turn(path_turn_rad(ref))
        if not self._paused and near_reference(xs, r0, self._axes, g.error_band_m, g.speed_band_m_s):
            k = self._dt * self.turn_fade(ref)
            for store in (self._integral, self._turned) if g.path_share > 0 else (self._integral,):
                integral = store.tolist()
                for a in self._axes:
                    integral[a] = min(lim, max(-lim, integral[a] + k * (xs[a] - r0[a])))
                store[:] = integral
        shifted = np.array(ref, dtype=float)
        shifted[:, :3] += self.shift_m
        res = self.inner.compute(x, shifted, obstacles)
        u = np.asarray(res.u, dtype=float).tolist()
        saturated = any(a <= b for a, b in zip(u, self._lo_tol)) or any(a >= b for a, b in zip(u, self._hi_tol))
        self._paused = res.status != Status.OK or saturated
        return res
