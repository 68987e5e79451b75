"""Reference shaping before a plan: the reference governor, the obstacle deflection, the feed-forward.

Each takes the state, the reference window and the obstacles as arguments and
returns a (possibly) changed window; none keeps state between steps. The
feed-forward helpers (:func:`cap_tilt`, :func:`collective_feedforward`) are
what :class:`~dkmpc.control.dkmpc.feedforward.ReferenceFeedForward` applies before
DK-MPC sees a window (docs/CONTROL.md, 2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ReferenceGovernor:
    """Pull every reference row inside a funnel around the vehicle.

    Row ``k``'s position is moved along the line to the vehicle until it lies
    within ``distance_m + k dt speed_m_s`` of the vehicle's position, its yaw to
    within ``yaw_rad + k dt yaw_rate_rad_s`` of the vehicle's yaw; rows already
    inside are untouched (a smooth path flown closely is never changed, a raw
    step becomes a bounded "carrot" that moves with the vehicle).

    Attributes:
        distance_m: funnel radius at the current step [m].
        speed_m_s: how fast the funnel widens along the window [m/s].
        yaw_rad, yaw_rate_rad_s: the same for yaw [rad, rad/s].
    """

    distance_m: float
    speed_m_s: float
    yaw_rad: float
    yaw_rate_rad_s: float

    def limits(self, horizon: int, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """``(H+1,)`` position [m] and yaw [rad] funnel widths."""
        t = np.arange(horizon + 1) * dt_s
        return self.distance_m + self.speed_m_s * t, self.yaw_rad + self.yaw_rate_rad_s * t


def govern_reference(x: np.ndarray, ref: np.ndarray, limits: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """The reference window with every row pulled inside the governor's funnel.

    Args:
        x: ``(>=12,)`` current state.
        ref: ``(H+1, >=12)`` reference window.
        limits: from :meth:`ReferenceGovernor.limits`.

    Returns:
        ``ref`` itself when nothing is outside the funnel, else a governed copy.
    """
    lim_p, lim_y = limits
    d = ref[:, :3] - x[:3]
    n = np.sqrt(np.einsum("ki,ki->k", d, d))
    dy = ref[:, 5] - x[5]
    over, yover = n > lim_p, np.abs(dy) > lim_y
    if not (over.any() or yover.any()):
        return ref
    r = ref.copy()
    if over.any():
        r[over, :3] = x[:3] + d[over] * (lim_p[over] / n[over])[:, None]
    if yover.any():
        r[yover, 5] = x[5] + np.clip(dy[yover], -lim_y[yover], lim_y[yover])
    return r


def deflect_reference(ref: np.ndarray, centers: np.ndarray, radii: np.ndarray, keep_m: float) -> np.ndarray:
    """The reference window with every row pushed radially out of each keep-out ball.

    Row ``k``'s position inside ``radii[m] + keep_m`` of ``centers[k, m]`` is
    moved along the ray from that centre to the surface (straight up when it
    sits on the centre); the balls are taken one after another.

    Args:
        ref: ``(H+1, >=12)`` reference window.
        centers: ``(H+1, M, 3)`` obstacle centres [m]. radii: ``(M,)`` [m].
        keep_m: extra distance kept [m].

    Returns:
        ``ref`` itself when no row is inside a ball, else a deflected copy.
    """
    r = ref
    for m in range(centers.shape[1]):
        d = r[:, :3] - centers[:, m]
        n = np.sqrt(np.einsum("ki,ki->k", d, d))
        reach = radii[m] + keep_m
        inside = n < reach
        if not inside.any():
            continue
        if r is ref:
            r = ref.copy()
        safe = np.where(n[inside, None] > 1e-9, d[inside] / np.maximum(n[inside, None], 1e-12), [0.0, 0.0, 1.0])
        r[inside, :3] = centers[inside, m] + reach * safe
    return r


def cap_tilt(ref: np.ndarray, tilt_rad: float) -> np.ndarray:
    """The reference window with every row's tilt capped at ``tilt_rad``.

    A row whose thrust direction (from its roll and pitch, ZYX) leans more than
    ``tilt_rad`` from vertical is leant back to ``tilt_rad`` in the same
    direction (its vertical thrust component kept); rows within are untouched.

    Args:
        ref: ``(H+1, >=12)`` reference window.
        tilt_rad: the largest tilt [rad], in (0, pi/2).

    Returns:
        ``ref`` itself when no row leans further, else a capped copy.
    """
    roll, pitch = ref[:, 3], ref[:, 4]
    wz = np.cos(pitch) * np.cos(roll)
    over = wz < np.cos(tilt_rad)
    if not over.any():
        return ref
    r = ref.copy()
    cr, sr, sp = np.cos(roll[over]), np.sin(roll[over]), np.sin(pitch[over])
    wx, wy, wzo = sp * cr, -sr, wz[over]
    h = np.maximum(np.hypot(wx, wy), 1e-12)
    k = np.tan(tilt_rad) * np.maximum(wzo, 1e-12) / h  # horizontal part scaled to tan(tilt) of the vertical
    wx, wy = wx * k, wy * k
    n = np.sqrt(wx * wx + wy * wy + wzo * wzo)
    r[over, 3] = np.arcsin(np.clip(-wy / n, -1.0, 1.0))
    r[over, 4] = np.arctan2(wx / n, wzo / n)
    return r


def collective_feedforward(
    ref: np.ndarray,
    dt_s: float,
    hover_rad_s: np.ndarray,
    u_min_rad_s: np.ndarray,
    u_max_rad_s: np.ndarray,
    g_m_s2: float,
) -> np.ndarray:
    """``(H+1, 4)`` rotor speeds that carry each reference row's collective thrust [rad/s].

    A row's thrust over weight is ``(1 + a_z / g) / (cos(roll) cos(pitch))`` (the
    thrust direction of a flat reference state is its attitude's body z axis, and
    its vertical component carries gravity and the vertical acceleration ``a_z``,
    taken from the window's ``vz`` by central differences, one-sided at its ends);
    thrust grows with the square of the rotor speed, so each rotor turns at
    ``hover sqrt(thrust / weight)``, clipped to the bounds. A level row at rest
    gives the hover speeds.

    Args:
        ref: ``(H+1, >=12)`` reference window, sampled every ``dt_s`` [s].
        hover_rad_s, u_min_rad_s, u_max_rad_s: ``(4,)`` hover speeds and bounds [rad/s].
        g_m_s2: gravity [m/s^2].
    """
    vz = ref[:, 8]
    ratio = np.zeros(len(vz))  # a_z: np.gradient's differences (central inside, one-sided at the ends)
    if len(vz) > 1:
        ratio[1:-1] = (vz[2:] - vz[:-2]) * (0.5 / dt_s)
        ratio[0], ratio[-1] = (vz[1] - vz[0]) / dt_s, (vz[-1] - vz[-2]) / dt_s
    ratio *= 1.0 / g_m_s2
    ratio += 1.0
    ratio /= np.maximum(np.cos(ref[:, 3]) * np.cos(ref[:, 4]), 1e-6)
    np.sqrt(np.maximum(ratio, 0.0, out=ratio), out=ratio)
    w = np.multiply.outer(ratio, np.asarray(hover_rad_s, dtype=float))
    return np.minimum(np.maximum(w, u_min_rad_s, out=w), u_max_rad_s, out=w)
