"""The flat path's feed-forward in DK-MPC's reference rows: a wrapper around a rotor-state DK-MPC.

A reference row built by differential flatness (:mod:`dkmpc.sim.flatness`) holds position,
attitude, velocity and body rates, but a rotor-state model's state also holds the four rotor
speeds, and a 12-column row leaves them at hover. The terminal cost (the latent DARE solution)
weighs the rotor states of the last row, so on a banked turn (where the rotors turn well above
hover) it pulled the plan's thrust towards hover, and a short horizon, where that cost dominates,
lagged behind the path (docs/CONTROL.md, 4.1).
:class:`ReferenceFeedForward` completes every row before DK-MPC sees the window:

1. :func:`~dkmpc.control.dkmpc.shaping.cap_tilt`: no row leans beyond the envelope's tilt limit (a path
   the vehicle cannot fly asks no attitude nor thrust beyond what the soft limits allow);
2. :func:`~dkmpc.control.dkmpc.shaping.collective_feedforward`: the rotor speeds that carry each row's
   collective thrust become its rotor columns (16-column rows).

A path flown inside the envelope only gains the rotor columns; a raw step's rows (at rest, level)
gain the hover speeds, which a 12-column row already meant. It keeps no state. (Rows the reference
governor pulls towards the vehicle keep their motion: scaling it down with the pull was tried and
left a vehicle that started behind a moving reference lagging at the path's speed; docs/CONTROL.md.)
The C export (:mod:`dkmpc.export`) covers DK-MPC without it, as it covers it without the
disturbance observer and the integral action.

With numba both steps run as one compiled loop over the rows (:func:`_window_rows`); the two NumPy
functions stay its reference (``compiled=False``; the tests compare them).
"""

from __future__ import annotations

import math

import numpy as np

from dkmpc.control.base import ControllerWrapper, ControlResult, ObstacleWindow
from dkmpc.control.dkmpc.latent_mpc import LatentMPC
from dkmpc.control.dkmpc.shaping import cap_tilt, collective_feedforward
from dkmpc.control.jit import njit
from dkmpc.errors import ConfigError
from dkmpc.state import NU, NX


def _window_rows(ref, cos_tilt, tan_tilt, dt_s, g_m_s2, hover, u_min, u_max, out):
    """:func:`~dkmpc.control.dkmpc.shaping.cap_tilt` then :func:`~dkmpc.control.dkmpc.shaping.collective_feedforward`
    of the ``(H+1, 12)`` window ``ref`` into ``out`` ``(H+1, 16)``, row by row (the same formulas)."""
    n = ref.shape[0]
    for k in range(n):
        for j in range(12):
            out[k, j] = ref[k, j]
        cr, cp = math.cos(ref[k, 3]), math.cos(ref[k, 4])
        wz = cp * cr
        if wz < cos_tilt:  # leant back to the tilt limit, its vertical thrust component kept
            wx, wy = math.sin(ref[k, 4]) * cr, -math.sin(ref[k, 3])
            f = tan_tilt * max(wz, 1e-12) / max(math.hypot(wx, wy), 1e-12)
            wx, wy = wx * f, wy * f
            r = math.sqrt(wx * wx + wy * wy + wz * wz)
            out[k, 3] = math.asin(min(1.0, max(-1.0, -wy / r)))
            out[k, 4] = math.atan2(wx / r, wz / r)
    for k in range(n):
        a = 0.0  # a_z as np.gradient: central inside, one-sided at the ends
        if n > 1:
            if k == 0:
                a = (ref[1, 8] - ref[0, 8]) / dt_s
            elif k == n - 1:
                a = (ref[k, 8] - ref[k - 1, 8]) / dt_s
            else:
                a = (ref[k + 1, 8] - ref[k - 1, 8]) * (0.5 / dt_s)
        ratio = a * (1.0 / g_m_s2) + 1.0
        ratio /= max(math.cos(out[k, 3]) * math.cos(out[k, 4]), 1e-6)
        s = math.sqrt(max(ratio, 0.0))
        for j in range(4):
            out[k, 12 + j] = min(max(s * hover[j], u_min[j]), u_max[j])


_window_compiled = njit(_window_rows)


class ReferenceFeedForward(ControllerWrapper):
    """DK-MPC on a rotor-state model, fed 16-column reference rows (module docstring).

    Implements :class:`~dkmpc.control.base.Controller` on 12-column windows.

    Args:
        inner: DK-MPC on a rotor-state model (16 model states, the quadrotor's 12 first).
        tilt_rad: the largest reference tilt [rad] (the envelope's soft tilt limit).
        g_m_s2: gravity [m/s^2].
        compiled: complete the rows in one compiled call where numba is at hand (``False``: the NumPy
            reference).

    Raises:
        ConfigError: a model without rotor states, or a tilt outside (0, pi/2).
    """

    inner: LatentMPC

    def __init__(self, inner: LatentMPC, tilt_rad: float, g_m_s2: float, compiled: bool = True) -> None:
        if inner.state_dim != NX + NU:
            raise ConfigError(
                f"the rotor feed-forward needs a rotor-state model ({NX + NU} states); this one has {inner.state_dim}"
            )
        if not 0.0 < tilt_rad < np.pi / 2:
            raise ConfigError(f"feed-forward tilt_rad = {tilt_rad!r}; expected a value in (0, pi/2)")
        self.inner = inner
        self.tilt_rad = float(tilt_rad)
        self.g_m_s2 = float(g_m_s2)
        self._kernel = _window_compiled if compiled else None
        self._cos_tan = math.cos(self.tilt_rad), math.tan(self.tilt_rad)
        if self._kernel is not None and inner.horizon is not None:  # compiled (or loaded) now, not in a flight
            self.window(np.zeros(inner.state_dim), np.zeros((inner.horizon + 1, NX)))

    @property
    def compiled(self) -> bool:
        """Whether a step's bookkeeping runs as one compiled call (else the Python reference)."""
        return self._kernel is not None

    @property
    def u_min(self) -> np.ndarray:
        """``(4,)`` the inner controller's rotor-speed bounds [rad/s]."""
        return self.inner.u_min

    @property
    def u_max(self) -> np.ndarray:
        return self.inner.u_max

    def window(self, x: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """``(H+1, 16)`` the rows DK-MPC is given for the state ``x`` and a ``(H+1, 12)`` window ``ref``."""
        mpc = self.inner
        if self._kernel is not None:
            out = np.empty((len(ref), NX + NU))
            r = np.ascontiguousarray(ref, dtype=float)
            self._kernel(r, *self._cos_tan, mpc.dt_s, self.g_m_s2, mpc.u_hover, mpc.u_min, mpc.u_max, out)
            return out
        r = cap_tilt(np.asarray(ref, dtype=float), self.tilt_rad)
        w = collective_feedforward(r, mpc.dt_s, mpc.u_hover, mpc.u_min, mpc.u_max, self.g_m_s2)
        return np.hstack([r, w])

    def compute(self, x: np.ndarray, ref: np.ndarray, obstacles: ObstacleWindow | None = None) -> ControlResult:
        """One step of the inner DK-MPC on the completed window (a ``(H+1, 16)`` window passes as it is)."""
        ref = np.asarray(ref, dtype=float)
        if ref.ndim == 2 and ref.shape[1] == NX:
            ref = self.window(x, ref)
        return self.inner.compute(x, ref, obstacles)
