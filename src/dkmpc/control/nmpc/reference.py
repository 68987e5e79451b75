"""The tilt a reference needs on a vehicle with drag (``NMPCConfig.reference_tilt = "aero"``).

The paths the experiments fly (:mod:`dkmpc.sim.references`) are the flat states of a rigid body
without drag: a row's roll and pitch point the thrust along ``a + g e3``. A vehicle with drag needs
the thrust along ``a + g e3 - F_aero / m`` instead, so an
NMPC whose model has the drag (``model="full"``) can follow such a reference only by trading its
attitude cost against a steady position lag (2.6 cm on a 2 m/s circle of the Pelican with three times
its drag and twice its motor lag, with the true vehicle in the model). :func:`aero_tilt` adds to
every row's roll and pitch the difference between the two thrust directions, with:

* ``a``: the acceleration of the window's velocities (central differences, one-sided at its ends);
* ``F_aero`` [N]: the model's rotor drag, induced drag, translational lift and parasitic drag
  (:mod:`dkmpc.control.nmpc.model`) at the row's velocity (no wind) and attitude, all rotors at the
  speed that carries ``m |a + g e3|``, the body rates' share left out; the attitude it is taken at
  is the row's, then the corrected one (``iterations`` passes).

The yaw, the body rates and every other column stay as given; a row at rest is unchanged. The
disturbance an observer sets on NMPC is left out of the tilt: with it, NMPC told the nominal vehicle
tracked worse (1.4 against 1.1 cm on that circle, a heavier and weaker vehicle with the integral action
and the observer on), and it is there to take what the model gets wrong, not a path to plan for.
"""

from __future__ import annotations

import math

import numpy as np

from dkmpc.control.jit import njit
from dkmpc.plant.vehicle import Vehicle
from dkmpc.state import NU, euler_to_rotmat

#: Fixed-point passes of :func:`aero_tilt` (the drag depends on the attitude it corrects; a second pass
#: moved the tilt by under 1e-4 rad on a 3 m/s circle).
ITERATIONS = 2


def _tilt(thrust: np.ndarray, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch [rad] of the ZYX attitude whose body z axis points along ``thrust`` ``(N, 3)`` at ``yaw``
    (as :func:`dkmpc.sim.flatness.flat_to_states`)."""
    z = thrust / np.maximum(np.linalg.norm(thrust, axis=1, keepdims=True), 1e-9)
    c, s = np.cos(yaw), np.sin(yaw)
    wx = c * z[:, 0] + s * z[:, 1]
    wy = -s * z[:, 0] + c * z[:, 1]
    return np.arcsin(np.clip(-wy, -1.0, 1.0)), np.arctan2(wx, z[:, 2])


def aero_tilt(
    ref: np.ndarray,
    vehicle: Vehicle,
    dt_s: float,
    iterations: int = ITERATIONS,
    compiled: bool = True,
) -> np.ndarray:
    """``ref`` ``(N, >= 12)`` with every row's roll and pitch corrected for the drag (module docstring), a copy.

    Args:
        ref: reference rows, one per step of ``dt_s`` [s].
        vehicle: the vehicle whose aerodynamic coefficients count.
        iterations: fixed-point passes.
        compiled: one compiled loop (:func:`_tilt_rows`) where numba is at hand (``False``: the NumPy
            reference below; the two agree to round-off).
    """
    if compiled and _tilt_compiled is not None:
        out = np.array(ref, dtype=float)
        _tilt_compiled(out, tilt_constants(vehicle), float(dt_s), int(iterations))
        return out
    p = vehicle
    out = np.array(ref, dtype=float)
    vel = out[:, 6:9]
    acc = np.gradient(vel, dt_s, axis=0) if out.shape[0] > 1 else np.zeros_like(vel)
    specific = acc + np.array([0.0, 0.0, p.g_m_s2])  # the thrust per mass the drag-free reference takes
    yaw = out[:, 5]
    roll0, pitch0 = _tilt(specific, yaw)  # the flat reference's own tilt
    rotor_sum = NU * np.sqrt(p.mass_kg * np.linalg.norm(specific, axis=1) / (NU * p.k_thrust))
    k_rotor = np.array([p.rotor_drag_kd, p.rotor_drag_kd, p.induced_drag_kz])
    cd = np.array([p.drag_cdx, p.drag_cdy, p.drag_cdz])
    euler = out[:, 3:6].copy()
    for _ in range(iterations):
        rot = euler_to_rotmat(euler)
        va = np.einsum("nij,ni->nj", rot, vel)  # R^T v
        force = -rotor_sum[:, None] * k_rotor * va - np.linalg.norm(va, axis=1, keepdims=True) * cd * va
        force[:, 2] += NU * p.translational_lift_kh * (va[:, 0] ** 2 + va[:, 1] ** 2)
        thrust = specific - np.einsum("nij,nj->ni", rot, force) / p.mass_kg
        roll, pitch = _tilt(thrust, yaw)
        euler[:, 0] = out[:, 3] + (roll - roll0)
        euler[:, 1] = out[:, 4] + (pitch - pitch0)
    out[:, 3:5] = euler[:, :2]
    return out


def tilt_constants(vehicle: Vehicle) -> np.ndarray:
    """``[m, g, k_thrust, kd, kz, kh, cdx, cdy, cdz]`` of ``vehicle``: what :func:`_tilt_rows` reads."""
    p = vehicle
    return np.array([p.mass_kg, p.g_m_s2, p.k_thrust, p.rotor_drag_kd, p.induced_drag_kz,
                     p.translational_lift_kh, p.drag_cdx, p.drag_cdy, p.drag_cdz])  # fmt: skip


def _tilt_rows(out, c, dt_s, iterations):
    """:func:`aero_tilt` in one loop (the same formulas), in place on the rows ``out`` ``(N, >= 12)``."""
    m, g, kt, kd, kz, kh, cdx, cdy, cdz = c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8]
    n = out.shape[0]
    acc = np.zeros((n, 3))
    for i in range(n):
        for j in range(3):
            if n == 1:
                acc[i, j] = 0.0
            elif i == 0:
                acc[i, j] = (out[1, 6 + j] - out[0, 6 + j]) / dt_s
            elif i == n - 1:
                acc[i, j] = (out[n - 1, 6 + j] - out[n - 2, 6 + j]) / dt_s
            else:
                acc[i, j] = (out[i + 1, 6 + j] - out[i - 1, 6 + j]) / (2.0 * dt_s)
    for i in range(n):
        sx, sy, sz = acc[i, 0], acc[i, 1], acc[i, 2] + g
        vx, vy, vz = out[i, 6], out[i, 7], out[i, 8]
        yaw = out[i, 5]
        cy, sy_ = math.cos(yaw), math.sin(yaw)
        nrm = max(math.sqrt(sx * sx + sy * sy + sz * sz), 1e-9)
        wx0 = (cy * sx + sy_ * sy) / nrm
        wy0 = (-sy_ * sx + cy * sy) / nrm
        roll0 = math.asin(min(1.0, max(-1.0, -wy0)))
        pitch0 = math.atan2(wx0, sz / nrm)
        rotor_sum = 4.0 * math.sqrt(m * nrm / (4.0 * kt))
        roll, pitch = out[i, 3], out[i, 4]
        given_roll, given_pitch = out[i, 3], out[i, 4]
        for _ in range(iterations):
            cr, sr = math.cos(roll), math.sin(roll)
            cp, sp = math.cos(pitch), math.sin(pitch)
            r00, r01, r02 = cy * cp, cy * sp * sr - sy_ * cr, cy * sp * cr + sy_ * sr
            r10, r11, r12 = sy_ * cp, sy_ * sp * sr + cy * cr, sy_ * sp * cr - cy * sr
            r20, r21, r22 = -sp, cp * sr, cp * cr
            ax = r00 * vx + r10 * vy + r20 * vz  # R^T v
            ay = r01 * vx + r11 * vy + r21 * vz
            az = r02 * vx + r12 * vy + r22 * vz
            speed = math.sqrt(ax * ax + ay * ay + az * az)
            fx = -rotor_sum * kd * ax - speed * cdx * ax
            fy = -rotor_sum * kd * ay - speed * cdy * ay
            fz = -rotor_sum * kz * az - speed * cdz * az + 4.0 * kh * (ax * ax + ay * ay)
            tx = sx - (r00 * fx + r01 * fy + r02 * fz) / m
            ty = sy - (r10 * fx + r11 * fy + r12 * fz) / m
            tz = sz - (r20 * fx + r21 * fy + r22 * fz) / m
            tn = max(math.sqrt(tx * tx + ty * ty + tz * tz), 1e-9)
            wx = (cy * tx + sy_ * ty) / tn
            wy = (-sy_ * tx + cy * ty) / tn
            roll = given_roll + (math.asin(min(1.0, max(-1.0, -wy))) - roll0)
            pitch = given_pitch + (math.atan2(wx, tz / tn) - pitch0)
        out[i, 3], out[i, 4] = roll, pitch


_tilt_compiled = njit(_tilt_rows)
