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

The exported C step holds the same feed-forward (:mod:`dkmpc.export.c_export`: ``feedforward``); the
two NumPy functions are its reference.
"""

from __future__ import annotations

import numpy as np

from dkmpc.control.base import ControllerWrapper, ControlResult, ObstacleWindow
from dkmpc.control.dkmpc.latent_mpc import LatentMPC
from dkmpc.control.dkmpc.shaping import cap_tilt, collective_feedforward
from dkmpc.errors import ConfigError
from dkmpc.state import NU, NX


class ReferenceFeedForward(ControllerWrapper):
    """DK-MPC on a rotor-state model, fed 16-column reference rows (module docstring).

    Implements :class:`~dkmpc.control.base.Controller` on 12-column windows.

    Args:
        inner: DK-MPC on a rotor-state model (16 model states, the quadrotor's 12 first).
        tilt_rad: the largest reference tilt [rad] (the envelope's soft tilt limit).
        g_m_s2: gravity [m/s^2].

    Raises:
        ConfigError: a model without rotor states, or a tilt outside (0, pi/2).
    """

    inner: LatentMPC

    def __init__(self, inner: LatentMPC, tilt_rad: float, g_m_s2: float) -> None:
        if inner.state_dim != NX + NU:
            raise ConfigError(
                f"the rotor feed-forward needs a rotor-state model ({NX + NU} states); this one has {inner.state_dim}"
            )
        if not 0.0 < tilt_rad < np.pi / 2:
            raise ConfigError(f"feed-forward tilt_rad = {tilt_rad!r}; expected a value in (0, pi/2)")
        self.inner = inner
        self.tilt_rad = float(tilt_rad)
        self.g_m_s2 = float(g_m_s2)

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
        r = cap_tilt(np.asarray(ref, dtype=float), self.tilt_rad)
        w = collective_feedforward(r, mpc.dt_s, mpc.u_hover, mpc.u_min, mpc.u_max, self.g_m_s2)
        return np.hstack([r, w])

    def compute(self, x: np.ndarray, ref: np.ndarray, obstacles: ObstacleWindow | None = None) -> ControlResult:
        """One step of the inner DK-MPC on the completed window (a ``(H+1, 16)`` window passes as it is)."""
        ref = np.asarray(ref, dtype=float)
        if ref.ndim == 2 and ref.shape[1] == NX:
            ref = self.window(x, ref)
        return self.inner.compute(x, ref, obstacles)
