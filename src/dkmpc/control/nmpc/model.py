"""NMPC's prediction models: the rigid body alone, or with RotorPy's motor lag and aerodynamic wrench.

``"rigid"`` is the nominal model (:mod:`dkmpc.plant.nominal`): the 12-state, the command taken as the
rotor speed at once, thrust ``k_thrust u^2``, no aerodynamics.

``"full"`` adds what RotorPy (:class:`~dkmpc.plant.rotorpy_plant.RotorPyPlant`, written out in
:mod:`dkmpc.plant.batch_dynamics`) simulates, with the vehicle's own coefficients. The state is the
12-state and the four rotor speeds ``w`` [rad/s] (16); the input ``u`` is the commanded speed, which
the rotors follow with the first-order lag ``w_dot = (u - w) / motor_tau_s``. Per rotor ``k`` at hub
``r_k`` (body frame), with the body airspeed ``va = R^T v`` (the wind is unknown to the controller, so
the airspeed is the vehicle's velocity) and the hub airspeed ``l_k = va + omega x r_k``:

* thrust ``T_k = k_thrust w_k^2 + translational_lift_kh (l_kx^2 + l_ky^2)`` along body z;
* rotor drag (H-force) ``H_k = -w_k diag(rotor_drag_kd, rotor_drag_kd, induced_drag_kz) l_k`` at the hub,
  with its moment ``r_k x H_k``;
* blade flapping ``-flap_kflap w_k (l_ky, -l_kx, 0)``; thrust moment ``r_k x T_k e3``; yaw drag
  ``dir_k k_torque w_k^2 e3``;
* parasitic drag ``-|va| diag(drag_cdx, drag_cdy, drag_cdz) va`` at the centre of mass (``|va|``
  smoothed to ``sqrt(|va|^2 + eps^2)``, :data:`SPEED_EPS_M_S`, so that its derivative exists at rest).

Then ``v_dot = R F / m - g e3`` and ``omega_dot = J^-1 (M - omega x J omega)`` in the 12-state's
ZYX Euler coordinates. A term whose coefficients are all zero is left out of the expression.
``"motors"`` is ``"full"`` without the aerodynamic terms (a world with ``aero`` off).

The step (:func:`casadi_step`) holds the command for ``dt_s``: the rotor speeds follow their exact
solution ``w(t) = u + (w_0 - u) exp(-t / tau)``, and the body takes one classical RK4 step with the
rotor speeds of that solution at each stage's time (0, dt/2, dt). The aerodynamic terms, small and
slow against thrust and gravity, are evaluated at the step's midpoint (reached by an Euler half-step
of the whole derivative) and held over the four stages: two evaluations instead of four, for a
second-order error (5e-6 m over 0.2 s of a 2 m/s flight of the Pelican with three times its drag,
against 3e-8 m with four), which cut the ``"fast"`` step time by a third in our measurements.
"""

from __future__ import annotations

import math

import numpy as np

from dkmpc.errors import ConfigError
from dkmpc.plant.nominal import casadi_rk4, casadi_xdot
from dkmpc.plant.vehicle import Vehicle
from dkmpc.state import NU, NX

#: The prediction models :class:`~dkmpc.control.nmpc.NMPCConfig` ``model`` names.
MODELS = ("full", "motors", "rigid")
#: The speed below which the parasitic drag's ``|va|`` is smoothed [m/s] (its error is at most this).
SPEED_EPS_M_S = 1e-3


def state_size(model: str) -> int:
    """The length of a model's state: 12 (``"rigid"``) or 16 (the 12-state and the rotor speeds)."""
    _check(model)
    return NX if model == "rigid" else NX + NU


def _check(model: str) -> None:
    if model not in MODELS:
        raise ConfigError(f"NMPC model {model!r}; expected one of {list(MODELS)}")


def has_aero(vehicle: Vehicle) -> bool:
    """Whether the vehicle has any aerodynamic coefficient RotorPy uses."""
    v = vehicle
    coeffs = (v.rotor_drag_kd, v.induced_drag_kz, v.translational_lift_kh, v.flap_kflap,
              v.drag_cdx, v.drag_cdy, v.drag_cdz)  # fmt: skip
    return any(c != 0.0 for c in coeffs)


def _rotation(x) -> list:
    """Body-to-world rotation ``R = Rz Ry Rx`` of the 12-state's Euler angles (:func:`dkmpc.state.euler_to_rotmat`),
    as rows of CasADi expressions."""
    import casadi as ca

    cr, sr = ca.cos(x[3]), ca.sin(x[3])
    cp, sp = ca.cos(x[4]), ca.sin(x[4])
    cy, sy = ca.cos(x[5]), ca.sin(x[5])
    return [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]


def _cross(a, b) -> list:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _hat(r: np.ndarray) -> np.ndarray:
    x, y, z = (float(c) for c in r)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _aero_wrench(p: Vehicle, x, w, rot: list) -> tuple[list, list]:
    """RotorPy's aerodynamic force and moment on the body (body frame) [N], [N m] (module docstring), summed over
    the rotors in closed form where the terms are linear in the rotor speeds."""
    import casadi as ca

    pos, om = p.rotor_positions, (x[9], x[10], x[11])
    kd, kz, kh, kflap = p.rotor_drag_kd, p.induced_drag_kz, p.translational_lift_kh, p.flap_kflap
    cd = (p.drag_cdx, p.drag_cdy, p.drag_cdz)
    kdiag = (kd, kd, kz)
    va = [sum(rot[i][j] * x[6 + i] for i in range(3)) for j in range(3)]  # R^T v: no wind
    force: list = [0, 0, 0]
    moment: list = [0, 0, 0]
    if kd or kz or kflap:
        # sum_k w_k l_k = W va + omega x S with W = sum_k w_k and S = sum_k w_k r_k
        big_w = sum(w[k] for k in range(NU))
        sv = [sum(float(pos[k, i]) * w[k] for k in range(NU)) for i in range(3)]
        oxs = _cross(om, sv)
        wl = [big_w * va[i] + oxs[i] for i in range(3)]
    if kd or kz:
        # H_k = -w_k K l_k: force -K sum_k w_k l_k; moment sum_k r_k x H_k = -S x (K va) - sum_k w_k C_k omega,
        # C_k = -[r_k]x K [r_k]x (constant)
        force = [-kdiag[i] * wl[i] for i in range(3)]
        sxk = _cross(sv, [kdiag[i] * va[i] for i in range(3)])
        kmat = np.diag(kdiag)
        for k in range(NU):
            rx = _hat(pos[k])
            ck = -rx @ kmat @ rx
            for i in range(3):
                c_om = sum(float(ck[i, j]) * om[j] for j in range(3) if ck[i, j] != 0.0)
                moment[i] = moment[i] - w[k] * c_om
        moment = [moment[i] - sxk[i] for i in range(3)]
    if kflap:  # flapping -k_flap w_k (l_ky, -l_kx, 0), summed
        moment[0], moment[1] = moment[0] - kflap * wl[1], moment[1] + kflap * wl[0]
    if kh:  # translational lift k_h (l_kx^2 + l_ky^2) along body z at each hub, and its moment
        for k in range(NU):
            px, py, pz = (float(c) for c in pos[k])
            lx = va[0] + (om[1] * pz - om[2] * py)
            ly = va[1] + (om[2] * px - om[0] * pz)
            lift = kh * (lx * lx + ly * ly)
            force[2], moment[0], moment[1] = force[2] + lift, moment[0] + py * lift, moment[1] - px * lift
    if any(cd):
        speed = ca.sqrt(va[0] * va[0] + va[1] * va[1] + va[2] * va[2] + SPEED_EPS_M_S**2)
        force = [force[i] - speed * cd[i] * va[i] for i in range(3)]
    return force, moment


def _aero_xdot(p: Vehicle, x, w):
    """What the aerodynamic wrench adds to the 12-state's derivative (only the velocity and rate rows)."""
    import casadi as ca

    rot = _rotation(x)
    f, m = _aero_wrench(p, x, w, rot)
    inv_m = 1.0 / p.mass_kg
    acc = [(rot[i][0] * f[0] + rot[i][1] * f[1] + rot[i][2] * f[2]) * inv_m for i in range(3)]
    ang = [m[0] / p.ixx_kg_m2, m[1] / p.iyy_kg_m2, m[2] / p.izz_kg_m2]
    return ca.vertcat(0, 0, 0, 0, 0, 0, *acc, *ang)


def casadi_body_xdot(vehicle: Vehicle, aero: bool = True):
    """The 12-state's derivative driven by the actual rotor speeds, with RotorPy's aerodynamic wrench
    (module docstring; ``aero=False``, or a vehicle without coefficients: thrust, its moments and yaw drag
    only, the nominal model's :func:`~dkmpc.plant.nominal.casadi_xdot`).

    Returns:
        ``casadi.Function('f', [x (12), w (4)], [xdot (12)])`` (SX graph), ``w`` the rotor speeds [rad/s].
    """
    import casadi as ca

    x = ca.SX.sym("x", NX)
    w = ca.SX.sym("w", NU)
    xd = casadi_xdot(vehicle)(x, w)
    if aero and has_aero(vehicle):
        xd = xd + _aero_xdot(vehicle, x, w)
    return ca.Function("f", [x, w], [xd], ["x", "w"], ["xdot"])


def _residual_xdot(residual, x, w):
    """What a learned residual adds to the 12-state's derivative: ``R r_b(x, w)`` in the velocity rows
    (``residual``: ``casadi.Function`` ``(x, w) -> r_b``, :meth:`~dkmpc.control.nmpc.residual.ResidualModel.casadi`)."""
    import casadi as ca

    rot = _rotation(x)
    r_b = residual(x, w)
    acc = [rot[i][0] * r_b[0] + rot[i][1] * r_b[1] + rot[i][2] * r_b[2] for i in range(3)]
    return ca.vertcat(0, 0, 0, 0, 0, 0, *acc, 0, 0, 0)


def casadi_step(vehicle: Vehicle, dt_s: float, model: str = "full", residual=None):
    """One step of ``model`` with the command held for ``dt_s`` (module docstring); with ``residual`` (a
    learned acceleration residual as a ``casadi.Function`` ``(x, w) -> r_b``) its world-frame acceleration
    is added, evaluated at the step's midpoint and held, as the aerodynamic terms are.

    Returns:
        ``casadi.Function('F', [s (n), u (4)], [s_next (n)])``, ``n`` :func:`state_size`: for ``"full"`` and
        ``"motors"`` ``s = [x (12), w (4)]`` and ``u`` the commanded rotor speeds; for ``"rigid"`` ``s = x`` and
        ``u`` the rotor speeds (:func:`dkmpc.plant.nominal.casadi_rk4`).
    """
    import casadi as ca

    _check(model)
    if model == "rigid" and residual is None:
        return casadi_rk4(vehicle, dt_s)
    f = casadi_xdot(vehicle)  # the rigid body driven by the rotor speeds
    if model == "rigid":  # the command is the rotor speed at once; the residual held at the midpoint
        xs, us = ca.SX.sym("x", NX), ca.SX.sym("u", NU)
        held = _residual_xdot(residual, xs + 0.5 * dt_s * f(xs, us), us)
        k1 = f(xs, us) + held
        k2 = f(xs + 0.5 * dt_s * k1, us) + held
        k3 = f(xs + 0.5 * dt_s * k2, us) + held
        k4 = f(xs + dt_s * k3, us) + held
        xn = xs + (dt_s / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        return ca.Function("F", [xs, us], [xn], ["s", "u"], ["s_next"])
    s = ca.SX.sym("s", NX + NU)
    u = ca.SX.sym("u", NU)
    x, w0 = s[:NX], s[NX:]
    tau = float(vehicle.motor_tau_s)
    half, full = math.exp(-0.5 * dt_s / tau), math.exp(-dt_s / tau)
    w_half = u + (w0 - u) * half
    w_end = u + (w0 - u) * full
    r1 = f(x, w0)
    aero = 0
    if model == "full" and has_aero(vehicle):  # the aerodynamic terms at the step's midpoint, held
        a0 = _aero_xdot(vehicle, x, w0)
        aero = _aero_xdot(vehicle, x + 0.5 * dt_s * (r1 + a0), w_half)
    if residual is not None:
        aero = aero + _residual_xdot(residual, x + 0.5 * dt_s * (r1 + aero), w_half)
    k1 = r1 + aero
    k2 = f(x + 0.5 * dt_s * k1, w_half) + aero
    k3 = f(x + 0.5 * dt_s * k2, w_half) + aero
    k4 = f(x + dt_s * k3, w_end) + aero
    xn = x + (dt_s / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("F", [s, u], [ca.vertcat(xn, w_end)], ["s", "u"], ["s_next"])


def rotor_step(w: np.ndarray, u: np.ndarray, dt_s: float, motor_tau_s: float) -> np.ndarray:
    """The rotor speeds ``w`` (4,) [rad/s] after ``dt_s`` of the command ``u`` (4,): the lag's exact solution."""
    a = math.exp(-dt_s / motor_tau_s)
    return np.asarray(u, float) + (np.asarray(w, float) - np.asarray(u, float)) * a
