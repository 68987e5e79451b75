"""RotorPy's quadrotor derivative (``Multirotor._s_dot_fn``), one vehicle per row, compiled with numba.

:func:`derivative_rows` writes the time derivative of each row of a batch of
RotorPy packed states ``[x (3), v (3), q (4, [x, y, z, w]), w (3), wind (3),
rotor_speeds (4)]``. Each row is computed by the same scalar code, term by term
in the order written here, from that row alone: a vehicle's derivative is the
same to the last bit alone or in a batch of any size, at any place in it
(numba compiles without ``fastmath``, so no sum is reordered and no multiply
and add are fused). The bits may differ from one CPU to another.

The physics, per rotor ``k`` at body position ``r_k`` with speed ``w_k``:
body airspeed ``va = R^T (v - wind)``, hub airspeed ``l_k = va + w x r_k``;
thrust ``T_k = k_eta w_k^2 + k_h (l_kx^2 + l_ky^2)`` (translational lift) along
body z; rotor drag ``H_k = -diag(kd, kd, kz) w_k l_k`` and its moment
``r_k x H_k``; blade flapping ``-k_flap w_k (l_ky, -l_kx, 0)``; thrust moment
``r_k x T_k e3``; yaw drag ``dir_k k_m w_k^2 e3``; parasitic drag
``-|va| diag(cd) va``. Without ``aero`` only thrust (``k_eta w_k^2``), its
moment and yaw drag act. Then ``a = R F / m - g e3``,
``q_dot = 0.5 G(q)^T w``, ``w_dot = I^-1 (M - w x I w)``, first-order rotors.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def derivative_rows(
    s: np.ndarray,
    cmd: np.ndarray,
    aero: bool,
    geom: np.ndarray,
    rotor_dir: np.ndarray,
    consts: np.ndarray,
    inertia: np.ndarray,
    inv_inertia: np.ndarray,
    out: np.ndarray,
) -> None:
    """Write into ``out (B, 20)`` the derivative of ``s (B, 20)`` under rotor commands ``cmd (B, 4)`` [rad/s].

    Args:
        s: packed states; the quaternion need not be unit (the rotation is built from it normalised,
            its derivative from it as is, as in RotorPy).
        cmd: rotor-speed commands [rad/s] (not clipped here).
        aero: the aerodynamic terms on.
        geom: ``(4, 3)`` rotor hub positions [m]; rotor_dir: ``(4,)`` yaw-reaction signs.
        consts: ``[1/m, g, 1/tau, k_eta, k_h, k_m, k_flap, kd, kd, kz, cdx, cdy, cdz]``.
        inertia, inv_inertia: ``(3, 3)`` body inertia and its inverse.
    """
    inv_m, g, inv_tau, k_eta, k_h, k_m, k_flap = (
        consts[0],
        consts[1],
        consts[2],
        consts[3],
        consts[4],
        consts[5],
        consts[6],
    )
    kdx, kdy, kdz, cdx, cdy, cdz = consts[7], consts[8], consts[9], consts[10], consts[11], consts[12]
    for b in range(s.shape[0]):
        vx, vy, vz = s[b, 3], s[b, 4], s[b, 5]
        qx, qy, qz, qw = s[b, 6], s[b, 7], s[b, 8], s[b, 9]
        wx, wy, wz = s[b, 10], s[b, 11], s[b, 12]
        # body to world rotation of the normalised quaternion (SciPy's formula over |q|^2)
        xx, yy, zz, ww = qx * qx, qy * qy, qz * qz, qw * qw
        n2 = xx + yy + zz + ww
        r00, r11, r22 = (xx - yy - zz + ww) / n2, (-xx + yy - zz + ww) / n2, (-xx - yy + zz + ww) / n2
        r01, r10 = 2.0 * (qx * qy - qz * qw) / n2, 2.0 * (qx * qy + qz * qw) / n2
        r02, r20 = 2.0 * (qx * qz + qy * qw) / n2, 2.0 * (qx * qz - qy * qw) / n2
        r12, r21 = 2.0 * (qy * qz - qx * qw) / n2, 2.0 * (qy * qz + qx * qw) / n2
        fx = fy = fz = mx = my = mz = 0.0
        if aero:
            dx, dy, dz = vx - s[b, 13], vy - s[b, 14], vz - s[b, 15]
            vax = r00 * dx + r10 * dy + r20 * dz  # R^T (v - wind)
            vay = r01 * dx + r11 * dy + r21 * dz
            vaz = r02 * dx + r12 * dy + r22 * dz
        else:
            vax = vay = vaz = 0.0
        for k in range(4):
            om = s[b, 16 + k]
            px, py, pz = geom[k, 0], geom[k, 1], geom[k, 2]
            if aero:
                lx, ly, lz = vax + (wy * pz - wz * py), vay + (wz * px - wx * pz), vaz + (wx * py - wy * px)
                thrust = k_eta * om * om + k_h * (lx * lx + ly * ly)
                hx, hy, hz = -kdx * om * lx, -kdy * om * ly, -kdz * om * lz
                fx += hx
                fy += hy
                fz += hz + thrust
                mx += (py * hz - pz * hy) + py * thrust - k_flap * om * ly
                my += (pz * hx - px * hz) - px * thrust + k_flap * om * lx
                mz += (px * hy - py * hx) + rotor_dir[k] * k_m * om * om
            else:
                thrust = k_eta * om * om
                fz += thrust
                mx += py * thrust
                my += -px * thrust
                mz += rotor_dir[k] * k_m * om * om
        if aero:
            speed = np.sqrt(vax * vax + vay * vay + vaz * vaz)
            fx -= speed * cdx * vax
            fy -= speed * cdy * vay
            fz -= speed * cdz * vaz
        out[b, 0], out[b, 1], out[b, 2] = vx, vy, vz
        out[b, 3] = (r00 * fx + r01 * fy + r02 * fz) * inv_m
        out[b, 4] = (r10 * fx + r11 * fy + r12 * fz) * inv_m
        out[b, 5] = (r20 * fx + r21 * fy + r22 * fz) * inv_m - g
        out[b, 6] = 0.5 * (qw * wx - qz * wy + qy * wz)
        out[b, 7] = 0.5 * (qz * wx + qw * wy - qx * wz)
        out[b, 8] = 0.5 * (-qy * wx + qx * wy + qw * wz)
        out[b, 9] = -0.5 * (qx * wx + qy * wy + qz * wz)
        # w_dot = I^-1 (M - w x I w)
        iwx = inertia[0, 0] * wx + inertia[0, 1] * wy + inertia[0, 2] * wz
        iwy = inertia[1, 0] * wx + inertia[1, 1] * wy + inertia[1, 2] * wz
        iwz = inertia[2, 0] * wx + inertia[2, 1] * wy + inertia[2, 2] * wz
        ex, ey, ez = mx - (wy * iwz - wz * iwy), my - (wz * iwx - wx * iwz), mz - (wx * iwy - wy * iwx)
        out[b, 10] = inv_inertia[0, 0] * ex + inv_inertia[0, 1] * ey + inv_inertia[0, 2] * ez
        out[b, 11] = inv_inertia[1, 0] * ex + inv_inertia[1, 1] * ey + inv_inertia[1, 2] * ez
        out[b, 12] = inv_inertia[2, 0] * ex + inv_inertia[2, 1] * ey + inv_inertia[2, 2] * ez
        out[b, 13] = out[b, 14] = out[b, 15] = 0.0
        for k in range(4):
            out[b, 16 + k] = inv_tau * (cmd[b, k] - s[b, 16 + k])
