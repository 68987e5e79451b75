"""Differential flatness of the quadrotor: flat outputs -> full 12-state reference.

The flat outputs are position ``p(t)`` and yaw ``psi(t)``. With the thrust
direction ``z_b = (a + g e3) / |a + g e3|`` and ZYX Euler angles
(``R = Rz(yaw) Ry(pitch) Rx(roll)``), rotating ``z_b`` into the yaw frame gives
``w = Rz(yaw)^T z_b = [sin(pitch) cos(roll), -sin(roll), cos(pitch) cos(roll)]``,
so ``roll = asin(-w_y)`` and ``pitch = atan2(w_x, w_z)``. Their rates follow from
``dz_b/dt = (j - (z_b . j) z_b) / |a + g e3|`` (``j`` the jerk), and the body rates
from the ZYX kinematics ``p = droll - sin(pitch) dyaw``,
``q = cos(roll) dpitch + sin(roll) cos(pitch) dyaw``,
``r = -sin(roll) dpitch + cos(roll) cos(pitch) dyaw``.
"""

from __future__ import annotations

import numpy as np

from dkmpc.state import NX

#: Gravity used for the reference [m/s^2] (RotorPy's value).
G_M_S2 = 9.81


def flat_to_states(
    pos: np.ndarray,
    vel: np.ndarray,
    acc: np.ndarray,
    jerk: np.ndarray,
    yaw: np.ndarray,
    yaw_rate: np.ndarray,
    g_m_s2: float = G_M_S2,
) -> np.ndarray:
    """Full reference states from flat outputs and their derivatives.

    Args:
        pos: ``(T, 3)`` position [m].
        vel: ``(T, 3)`` velocity [m/s].
        acc: ``(T, 3)`` acceleration [m/s^2].
        jerk: ``(T, 3)`` jerk [m/s^3].
        yaw: ``(T,)`` yaw [rad] (unwrapped).
        yaw_rate: ``(T,)`` yaw rate [rad/s].
        g_m_s2: gravity [m/s^2].

    Returns:
        ``(T, 12)`` states ``px py pz roll pitch yaw vx vy vz p q r``.
    """
    pos, vel, acc, jerk = (np.asarray(a, dtype=float).reshape(-1, 3) for a in (pos, vel, acc, jerk))
    yaw = np.asarray(yaw, dtype=float).reshape(-1)
    dyaw = np.asarray(yaw_rate, dtype=float).reshape(-1)
    thrust = acc + np.array([0.0, 0.0, g_m_s2])
    norm = np.linalg.norm(thrust, axis=1, keepdims=True)
    norm = np.maximum(norm, 1e-9)  # free fall: attitude undefined, keep it finite
    zb = thrust / norm
    zb_dot = (jerk - np.sum(zb * jerk, axis=1, keepdims=True) * zb) / norm
    c, s = np.cos(yaw), np.sin(yaw)
    zx, zy, zz = zb[:, 0], zb[:, 1], zb[:, 2]
    dx, dy, dz = zb_dot[:, 0], zb_dot[:, 1], zb_dot[:, 2]
    wx = c * zx + s * zy
    wy = -s * zx + c * zy
    wz = zz
    dwx = c * dx + s * dy + dyaw * (-s * zx + c * zy)
    dwy = -s * dx + c * dy + dyaw * (-c * zx - s * zy)
    dwz = dz
    roll = np.arcsin(np.clip(-wy, -1.0, 1.0))
    pitch = np.arctan2(wx, wz)
    droll = -dwy / np.maximum(np.cos(roll), 1e-9)
    dpitch = (wz * dwx - wx * dwz) / np.maximum(wx * wx + wz * wz, 1e-18)
    sr, cr = np.sin(roll), np.cos(roll)
    sp, cp = np.sin(pitch), np.cos(pitch)
    out = np.empty((pos.shape[0], NX))
    out[:, 0:3] = pos
    out[:, 3] = roll
    out[:, 4] = pitch
    out[:, 5] = yaw
    out[:, 6:9] = vel
    out[:, 9] = droll - sp * dyaw
    out[:, 10] = cr * dpitch + sr * cp * dyaw
    out[:, 11] = -sr * dpitch + cr * cp * dyaw
    return out


def smooth_blend(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Septic smoothstep ``35u^4 - 84u^5 + 70u^6 - 20u^7`` on [0, 1] and its derivatives in u.

    Its first three derivatives vanish at both ends, so a move along it has
    continuous velocity, acceleration and jerk: continuous flat attitude and
    body rates.

    Args:
        u: ``(T,)`` normalised time (clipped to [0, 1]).

    Returns:
        ``(s, ds/du, d2s/du2, d3s/du3)``, each ``(T,)``; zero derivatives outside (0, 1).
    """
    u = np.asarray(u, dtype=float)
    inside = (u > 0.0) & (u < 1.0)
    v = np.clip(u, 0.0, 1.0)
    s = 35 * v**4 - 84 * v**5 + 70 * v**6 - 20 * v**7
    d1 = np.where(inside, 140 * v**3 - 420 * v**4 + 420 * v**5 - 140 * v**6, 0.0)
    d2 = np.where(inside, 420 * v**2 - 1680 * v**3 + 2100 * v**4 - 840 * v**5, 0.0)
    d3 = np.where(inside, 840 * v - 5040 * v**2 + 8400 * v**3 - 4200 * v**4, 0.0)
    return s, d1, d2, d3


def smooth_blend_integral(u: np.ndarray) -> np.ndarray:
    """``integral_0^u smooth_blend``; equals ``0.5 + (u - 1)`` for u >= 1 and 0 for u <= 0."""
    u = np.asarray(u, dtype=float)
    v = np.clip(u, 0.0, 1.0)
    inner = 7 * v**5 - 14 * v**6 + 10 * v**7 - 2.5 * v**8
    return np.where(u < 1.0, inner, 0.5 + (u - 1.0))
