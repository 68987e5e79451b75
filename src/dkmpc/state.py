"""The state and input vectors: names, order, units, quaternion <-> Euler.

State ``x`` (12,), in this order (the Pelican dataset's ``Pos, Euler, Vel, pqr``):

====  =========  ======  ==========================================
idx   name       unit    meaning
====  =========  ======  ==========================================
0-2   px py pz   m       position, world frame, z up
3-5   roll pitch yaw  rad  ZYX Euler angles (R = Rz(yaw) Ry(pitch) Rx(roll)); yaw unwrapped
6-8   vx vy vz   m/s     velocity, world frame
9-11  p q r      rad/s   body angular rates
====  =========  ======  ==========================================

Input ``u`` (4,): commanded rotor speeds ``w1..w4`` [rad/s], in the vehicle's
motor order (:class:`dkmpc.plant.vehicle.Vehicle` gives each rotor's position
and spin). For the Pelican ('+' frame): ``w1`` front (+x body), ``w2`` left (+y
body), ``w3`` rear (-x body), ``w4`` right (-y body); rotors 1 and 3 spin
counter-clockwise seen from above, 2 and 4 clockwise. Measured rotor speeds, as
model states, are ``rotor1..rotor4`` in the same order.

Quaternions are ``[x, y, z, w]`` (scalar last), as RotorPy and SciPy use them.
"""

from __future__ import annotations

import numpy as np

STATE_NAMES: tuple[str, ...] = (
    "px",
    "py",
    "pz",
    "roll",
    "pitch",
    "yaw",
    "vx",
    "vy",
    "vz",
    "p",
    "q",
    "r",
)
STATE_UNITS: tuple[str, ...] = (
    "m",
    "m",
    "m",
    "rad",
    "rad",
    "rad",
    "m/s",
    "m/s",
    "m/s",
    "rad/s",
    "rad/s",
    "rad/s",
)
INPUT_NAMES: tuple[str, ...] = ("w1", "w2", "w3", "w4")
INPUT_UNITS: tuple[str, ...] = ("rad/s",) * 4

NX = 12
NU = 4

#: Names of the 4 measured rotor speeds [rad/s] as extra model states (and CSV columns), motor order.
ROTOR_STATE_NAMES: tuple[str, ...] = ("rotor1", "rotor2", "rotor3", "rotor4")


def model_state_names(rotor_states: bool) -> tuple[str, ...]:
    """Names of the model state: the 12 states, plus ``rotor1..4`` when ``rotor_states``."""
    return STATE_NAMES + (ROTOR_STATE_NAMES if rotor_states else ())


def model_state_units(rotor_states: bool) -> tuple[str, ...]:
    """Units of :func:`model_state_names`."""
    return STATE_UNITS + (("rad/s",) * NU if rotor_states else ())


POS = slice(0, 3)
EULER = slice(3, 6)
VEL = slice(6, 9)
RATES = slice(9, 12)
YAW = 5


def euler_to_quat(euler: np.ndarray) -> np.ndarray:
    """ZYX Euler angles to quaternions.

    Args:
        euler: ``(..., 3)`` roll, pitch, yaw [rad].

    Returns:
        ``(..., 4)`` unit quaternions ``[x, y, z, w]``.
    """
    e = np.asarray(euler, dtype=float)
    hr, hp, hy = e[..., 0] / 2, e[..., 1] / 2, e[..., 2] / 2
    cr, sr = np.cos(hr), np.sin(hr)
    cp, sp = np.cos(hp), np.sin(hp)
    cy, sy = np.cos(hy), np.sin(hy)
    qw = cr * cp * cy + sr * sp * sy
    qx = sr * cp * cy - cr * sp * sy
    qy = cr * sp * cy + sr * cp * sy
    qz = cr * cp * sy - sr * sp * cy
    return np.stack([qx, qy, qz, qw], axis=-1)


def quat_to_euler(quat: np.ndarray) -> np.ndarray:
    """Quaternions ``[x, y, z, w]`` to ZYX Euler angles.

    Args:
        quat: ``(..., 4)`` quaternions (normalised here).

    Returns:
        ``(..., 3)`` roll, pitch, yaw [rad], yaw wrapped to (-pi, pi].
    """
    q = np.asarray(quat, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


def euler_to_rotmat(euler: np.ndarray) -> np.ndarray:
    """ZYX Euler angles to body-to-world rotation matrices.

    Args:
        euler: ``(..., 3)`` roll, pitch, yaw [rad].

    Returns:
        ``(..., 3, 3)`` rotation matrices ``R = Rz(yaw) Ry(pitch) Rx(roll)``.
    """
    e = np.asarray(euler, dtype=float)
    cr, sr = np.cos(e[..., 0]), np.sin(e[..., 0])
    cp, sp = np.cos(e[..., 1]), np.sin(e[..., 1])
    cy, sy = np.cos(e[..., 2]), np.sin(e[..., 2])
    r = np.empty(e.shape[:-1] + (3, 3))
    r[..., 0, 0] = cy * cp
    r[..., 0, 1] = cy * sp * sr - sy * cr
    r[..., 0, 2] = cy * sp * cr + sy * sr
    r[..., 1, 0] = sy * cp
    r[..., 1, 1] = sy * sp * sr + cy * cr
    r[..., 1, 2] = sy * sp * cr - cy * sr
    r[..., 2, 0] = -sp
    r[..., 2, 1] = cp * sr
    r[..., 2, 2] = cp * cr
    return r


def rotmat_to_euler(r: np.ndarray) -> np.ndarray:
    """Body-to-world rotation matrices to ZYX Euler angles (the inverse of :func:`euler_to_rotmat`).

    Args:
        r: ``(..., 3, 3)`` rotation matrices.

    Returns:
        ``(..., 3)`` roll, pitch, yaw [rad], yaw wrapped to (-pi, pi].
    """
    r = np.asarray(r, dtype=float)
    roll = np.arctan2(r[..., 2, 1], r[..., 2, 2])
    pitch = -np.arcsin(np.clip(r[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(r[..., 1, 0], r[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def unwrap_yaw(yaw: np.ndarray, reference: float | None = None) -> np.ndarray:
    """Unwrap a yaw sequence so it has no 2*pi jumps.

    Args:
        yaw: ``(T,)`` yaw angles [rad], possibly wrapped.
        reference: if given, the first sample is shifted by a multiple of
            2*pi to lie within pi of this angle (continuity with a previous log).

    Returns:
        ``(T,)`` unwrapped yaw [rad].
    """
    out = np.unwrap(np.asarray(yaw, dtype=float))
    if reference is not None and out.size:
        out = out + 2 * np.pi * np.round((reference - out[0]) / (2 * np.pi))
    return out


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles to (-pi, pi]."""
    return -((-np.asarray(a, dtype=float) + np.pi) % (2 * np.pi) - np.pi)
