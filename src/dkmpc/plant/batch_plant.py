"""B RotorPy quadrotors of one vehicle stepped together: RotorPy's dynamics, vectorised over the batch.

:class:`BatchRotorPyPlant` is :class:`~dkmpc.plant.rotorpy_plant.RotorPyPlant`
with ``integrator="rk4"`` for ``n`` vehicles at once. Its derivative is RotorPy
3.0.0's ``Multirotor._s_dot_fn`` (rigid body, first-order motor lag and, with
``aero``, parasitic drag, rotor drag, induced drag, translational lift and blade
flapping; ground contact off) written over a batch in NumPy, on RotorPy's packed
state ``[x (3), v (3), q (4, [x, y, z, w]), w (3), wind (3), rotor_speeds (4)]``
per row. It is integrated exactly as ``RotorPyPlant._rk4`` does: classical
fixed-step RK4 with ``rk4_substeps`` sub-steps per ``dt_s``, the command held,
then the quaternion renormalised and the rotor speeds clipped to their bounds.
Its constants (mass, inertia, rotor geometry, aerodynamic matrices, gravity) are
read from a RotorPy ``Multirotor`` built from ``vehicle.to_rotorpy_dict()``, so
both plants fly by the same numbers.

Wind enters only through the aerodynamic terms (as in RotorPy); each vehicle has
its own world wind ``(3,)`` [m/s], held until it is set again (set it before
every step to follow a wind profile, as ``RotorPyPlant`` does). Rotor noise is
not modelled here (``RotorPyPlant``'s ``motor_noise_std_rad_s = 0``).

RotorPy's own batched model (``rotorpy.vehicles.multirotor.BatchedMultirotor``,
torch) is not used: it needs ``roma`` and ``torchdiffeq`` (not dependencies of
dkmpc), its quaternion derivative carries a norm penalty that ``Multirotor``'s
does not, its derivative comes back in float32 (about 1e-7 relative to
``Multirotor``'s in our check, against the 1e-10 asked of this class), its
``"rk4"`` is torchdiffeq's 3/8-rule variant, and on the CPU it was an order of
magnitude slower than this class at B = 2 to 100
(``benchmarks/batch_plant_step.py --torch`` times the two).
"""

from __future__ import annotations

import numpy as np
from rotorpy.vehicles.multirotor import Multirotor

from dkmpc.errors import PlantError
from dkmpc.plant.profiles import PELICAN
from dkmpc.plant.rowwise import RowwiseMatrix, matvec_rows, norm_rows, vecmat_rows
from dkmpc.plant.vehicle import Vehicle
from dkmpc.state import NU, NX, euler_to_quat, quat_to_euler, wrap_angle

#: Width of RotorPy's packed state: x, v, q, w, wind, rotor speeds.
NS = 20
_X, _V, _Q, _W, _WIND, _ROT = slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13), slice(13, 16), slice(16, 20)


def _hat_rows(r: np.ndarray) -> np.ndarray:
    """``(K, 3, 3)`` skew matrices of ``(K, 3)`` vectors: ``hat(r) @ a = r x a``."""
    h = np.zeros((r.shape[0], 3, 3))
    h[:, 0, 1], h[:, 0, 2] = -r[:, 2], r[:, 1]
    h[:, 1, 0], h[:, 1, 2] = r[:, 2], -r[:, 0]
    h[:, 2, 0], h[:, 2, 1] = -r[:, 1], r[:, 0]
    return h


def _bilinear(n_a: int, n_b: int, terms: list[dict[tuple[int, int], float]]) -> np.ndarray:
    """``(n_a * n_b, len(terms))`` matrix taking the flattened outer product ``a_i b_j`` to ``sum c_ij a_i b_j``."""
    m = np.zeros((n_a, n_b, len(terms)))
    for k, t in enumerate(terms):
        for (i, j), c in t.items():
            m[i, j, k] = c
    return m.reshape(n_a * n_b, len(terms))


#: q q^T (q = [x, y, z, w]) -> |q|^2 R(q / |q|) row-major (SciPy's ``as_matrix`` formula), then |q|^2.
_QQ_TO_R = RowwiseMatrix(
    _bilinear(
        4,
        4,
        [
            {(0, 0): 1, (1, 1): -1, (2, 2): -1, (3, 3): 1},  # R00 = x2 - y2 - z2 + w2
            {(0, 1): 2, (2, 3): -2},  # R01 = 2 (xy - zw)
            {(0, 2): 2, (1, 3): 2},  # R02 = 2 (xz + yw)
            {(0, 1): 2, (2, 3): 2},  # R10 = 2 (xy + zw)
            {(0, 0): -1, (1, 1): 1, (2, 2): -1, (3, 3): 1},  # R11 = -x2 + y2 - z2 + w2
            {(1, 2): 2, (0, 3): -2},  # R12 = 2 (yz - xw)
            {(0, 2): 2, (1, 3): -2},  # R20 = 2 (xz - yw)
            {(1, 2): 2, (0, 3): 2},  # R21 = 2 (yz + xw)
            {(0, 0): -1, (1, 1): -1, (2, 2): 1, (3, 3): 1},  # R22 = -x2 - y2 + z2 + w2
            {(0, 0): 1, (1, 1): 1, (2, 2): 1, (3, 3): 1},  # |q|^2
        ],
    )
)
#: q w^T -> 0.5 G(q)^T w, RotorPy's ``quat_dot`` (G = [[q3, q2, -q1, -q0], [-q2, q3, q0, -q1], [q1, -q0, q3, -q2]]).
_QW_TO_QDOT = RowwiseMatrix(
    _bilinear(
        4,
        3,
        [
            {(3, 0): 0.5, (2, 1): -0.5, (1, 2): 0.5},
            {(2, 0): 0.5, (3, 1): 0.5, (0, 2): -0.5},
            {(1, 0): -0.5, (0, 1): 0.5, (3, 2): 0.5},
            {(0, 0): -0.5, (1, 1): -0.5, (2, 2): -0.5},
        ],
    )
)
#: a b^T -> a x b.
_CROSS = _bilinear(3, 3, [{(1, 2): 1, (2, 1): -1}, {(2, 0): 1, (0, 2): -1}, {(0, 1): 1, (1, 0): -1}])


def quat_to_rotmat_batch(q: np.ndarray) -> np.ndarray:
    """Body-to-world rotation matrices of quaternions, normalised first (as SciPy's ``Rotation.from_quat``).

    Args:
        q: ``(B, 4)`` quaternions ``[x, y, z, w]``, any non-zero norm.

    Returns:
        ``(B, 3, 3)`` rotation matrices.
    """
    rn = _QQ_TO_R((q[:, :, None] * q[:, None, :]).reshape(-1, 16))
    return (rn[:, :9] / rn[:, 9:]).reshape(-1, 3, 3)


class BatchRotorPyPlant:
    """``n`` RotorPy quadrotors of one vehicle, stepped together at a fixed rate with rotor-speed commands.

    Args:
        vehicle: the vehicle's constants (all ``n`` vehicles are this one).
        n: batch size B (>= 1).
        dt_s: step length [s].
        aero: enable RotorPy's aerodynamic wrench (drag, lift, flapping).
        rk4_substeps: RK4 sub-steps per ``dt_s``.

    Attributes:
        n: batch size B.
        t_s: simulated time since reset [s].
        last_command: ``(B, 4)`` the clipped commands applied in the last step [rad/s].
    """

    def __init__(
        self,
        vehicle: Vehicle = PELICAN,
        n: int = 1,
        dt_s: float = 0.01,
        aero: bool = True,
        rk4_substeps: int = 2,
    ) -> None:
        if not isinstance(vehicle, Vehicle):
            raise PlantError(f"vehicle is a {type(vehicle).__name__}; expected a dkmpc Vehicle")
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise PlantError(f"n = {n!r}; expected an integer batch size >= 1")
        if not dt_s > 0:
            raise PlantError(f"dt_s = {dt_s}; expected > 0")
        if isinstance(rk4_substeps, bool) or not isinstance(rk4_substeps, (int, np.integer)) or rk4_substeps < 1:
            raise PlantError(f"rk4_substeps = {rk4_substeps!r}; expected an integer >= 1")
        self.vehicle = vehicle
        self.n = int(n)
        self.dt_s = float(dt_s)
        self.aero = bool(aero)
        self.rk4_substeps = int(rk4_substeps)
        self._u_min = vehicle.u_min
        self._u_max = vehicle.u_max
        self._hover = vehicle.hover_input
        self._init_constants(Multirotor(vehicle.to_rotorpy_dict(), aero=self.aero, enable_ground=False))
        self._s: np.ndarray | None = None
        self._x = np.zeros((self.n, NX))
        self._wind = np.zeros((self.n, 3))
        self.t_s = 0.0
        self.last_command = np.tile(self._hover, (self.n, 1))

    def _init_constants(self, mr: Multirotor) -> None:
        """Take RotorPy's constants and fold the rotor geometry into constant matrices.

        The body wrench is linear in ``z = [w_k l_k (12), T_k (4), w_k^2 (4)]`` (rotor speed times hub
        airspeed, rotor thrust with translational lift, squared rotor speed; k = rotor): rotor drag
        ``H_k = -diag(kd, kd, kz) w_k l_k`` and its moment ``r_k x H_k``, flapping ``-k_flap w_k (l_k x e3)``,
        thrust ``T_k e3`` and its moment ``r_k x T_k e3``, yaw drag ``dir_k k_m w_k^2 e3``.
        ``self._wrench`` is that map, ``(20, 6)`` to ``[F_body, M_body]`` (parasitic drag added apart).
        """
        geom = np.asarray(mr.rotor_geometry, dtype=float)  # (4, 3) hub positions, motor order
        if geom.shape != (NU, 3):
            raise PlantError(f"RotorPy rotor geometry has shape {geom.shape}; expected ({NU}, 3)")
        hats = _hat_rows(geom)  # hat(r_k) a = r_k x a
        # hub airspeed l_k = va + w x r_k; as rows (w x r)^T = w^T hat(r): w (B, 3) @ (3, 12) -> (B, 4 * 3)
        self._w_to_local = RowwiseMatrix(np.concatenate(list(hats), axis=1))
        kdiag = np.diag(np.asarray(mr.rotor_drag_matrix, dtype=float))  # (kd, kd, kz)
        wrench = np.zeros((5 * NU, 6))
        for k in range(NU):
            blk = slice(3 * k, 3 * k + 3)
            wrench[blk, 0:3] = np.diag(-kdiag)  # H_k
            wrench[blk, 3:6] = (hats[k] @ np.diag(-kdiag)).T  # r_k x H_k
            wrench[3 * k + 1, 3] += -float(mr.k_flap)  # flapping: -k_flap w_k (l_y, -l_x, 0)
            wrench[3 * k + 0, 4] += float(mr.k_flap)
            wrench[3 * NU + k, 2] = 1.0  # T_k e3
            wrench[3 * NU + k, 3:6] = hats[k][:, 2]  # r_k x T_k e3
            wrench[4 * NU + k, 5] = float(mr.rotor_dir[k]) * float(mr.k_m)  # yaw drag torque
        self._wrench = RowwiseMatrix(wrench)
        self._wrench_calm = RowwiseMatrix(wrench[3 * NU :])  # without aero: thrust and yaw drag only
        inertia = np.asarray(mr.inertia, dtype=float)
        inv_inertia_t = np.asarray(mr.inv_inertia, dtype=float).T
        self._inertia_t = RowwiseMatrix(inertia.T)
        self._inv_inertia_t = RowwiseMatrix(inv_inertia_t)
        self._cross_inv_inertia = RowwiseMatrix(_CROSS @ inv_inertia_t)  # w (I w)^T -> I^-1 (w x I w)
        self._inv_mass = 1.0 / float(mr.mass)
        self._g = float(mr.g)
        self._inv_tau = 1.0 / float(mr.tau_m)
        self._k_eta = float(mr.k_eta)
        self._k_h = float(mr.k_h)
        self._cd = np.diag(np.asarray(mr.drag_matrix, dtype=float)).copy()  # (cDx, cDy, cDz)
        self._rotor_min = float(mr.rotor_speed_min)
        self._rotor_max = float(mr.rotor_speed_max)

    # ------------------------------------------------------------------ API
    def reset(self, x0: np.ndarray, wind_m_s: np.ndarray | None = None) -> np.ndarray:
        """Start every vehicle from its row of ``x0`` with all rotors at the hover speed.

        Args:
            x0: ``(B, 12)`` initial states.
            wind_m_s: ``(B, 3)`` world winds [m/s] (default calm).

        Returns:
            ``(B, 12)`` the states (``x0`` up to quaternion round-off).
        """
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (self.n, NX) or not np.all(np.isfinite(x0)):
            raise PlantError(f"x0 has shape {x0.shape} or non-finite values; expected finite ({self.n}, {NX})")
        self._wind = np.zeros((self.n, 3)) if wind_m_s is None else self._check_wind(wind_m_s)
        s = np.empty((self.n, NS))
        s[:, _X] = x0[:, 0:3]
        s[:, _V] = x0[:, 6:9]
        s[:, _Q] = euler_to_quat(x0[:, 3:6])
        s[:, _W] = x0[:, 9:12]
        s[:, _WIND] = self._wind
        s[:, _ROT] = self._hover
        self._s = s
        self.t_s = 0.0
        self.last_command = np.tile(self._hover, (self.n, 1))
        self._x = self._to_x(s, x0[:, 5])
        return self._x.copy()

    def step(self, u: np.ndarray, wind_m_s: np.ndarray | None = None, active: np.ndarray | None = None) -> np.ndarray:
        """Hold commands ``u`` (clipped to the rotor bounds) for ``dt_s``.

        Args:
            u: ``(B, 4)`` rotor-speed commands [rad/s].
            wind_m_s: ``(B, 3)`` world winds [m/s] from this step on (default: the winds held).
            active: ``(B,)`` bools; vehicles marked False are frozen (state kept, ``u`` ignored,
                may be non-finite). Default: all step.

        Returns:
            ``(B, 12)`` the new states.
        """
        if self._s is None:
            raise PlantError("step() called before reset()")
        u = np.asarray(u, dtype=float)
        if u.shape != (self.n, NU):
            raise PlantError(f"u has shape {u.shape}; expected ({self.n}, {NU}) rad/s")
        if active is not None:
            active = np.asarray(active)
            if active.shape != (self.n,) or active.dtype != bool:
                raise PlantError(f"active has shape {active.shape} and dtype {active.dtype}; expected ({self.n},) bool")
            u = np.where(active[:, None], u, self._hover)
        if not np.all(np.isfinite(u)):
            bad = np.flatnonzero(~np.all(np.isfinite(u), axis=1)).tolist()
            raise PlantError(f"u has non-finite values for vehicles {bad}; expected finite rad/s")
        if wind_m_s is not None:
            self._wind = self._check_wind(wind_m_s)
        cmd = np.clip(u, self._u_min, self._u_max)
        s = self._s.copy()
        s[:, _WIND] = self._wind
        new = self._rk4(s, cmd)
        if active is None:
            self.last_command = cmd
        else:
            new = np.where(active[:, None], new, self._s)
            self.last_command = np.where(active[:, None], cmd, self.last_command)
        self._s = new
        self.t_s += self.dt_s
        x = self._to_x(new, self._x[:, 5])
        if active is not None:
            x = np.where(active[:, None], x, self._x)
        self._x = x
        return x.copy()

    # ------------------------------------------------------------ accessors
    @property
    def x(self) -> np.ndarray:
        """``(B, 12)`` current states in dkmpc's convention (yaw unwrapped per vehicle)."""
        if self._s is None:
            raise PlantError("the plant has not been reset")
        return self._x.copy()

    @property
    def rotor_speeds(self) -> np.ndarray:
        """``(B, 4)`` actual rotor speeds [rad/s] (lagging the commands; hover before the first reset)."""
        if self._s is None:
            return np.tile(self._hover, (self.n, 1))
        return self._s[:, _ROT].copy()

    @property
    def wind_m_s(self) -> np.ndarray:
        """``(B, 3)`` world winds [m/s] the next step flies in; settable."""
        return self._wind.copy()

    @wind_m_s.setter
    def wind_m_s(self, value: np.ndarray) -> None:
        self._wind = self._check_wind(value)

    @property
    def packed_state(self) -> np.ndarray:
        """``(B, 20)`` a copy of RotorPy's packed state per vehicle (``Multirotor._pack_state`` order)."""
        if self._s is None:
            raise PlantError("the plant has not been reset")
        return self._s.copy()

    # ------------------------------------------------------------- dynamics
    def derivative(self, s: np.ndarray, cmd: np.ndarray) -> np.ndarray:
        """RotorPy's ``Multirotor._s_dot_fn`` for a batch (ground contact off).

        Args:
            s: ``(B, 20)`` packed states (the quaternion need not be unit: the rotation is built
                from it normalised, its derivative from it as is, as in RotorPy).
            cmd: ``(B, 4)`` rotor-speed commands [rad/s] (not clipped here).

        Returns:
            ``(B, 20)`` the time derivative of ``s`` (zero for the wind).
        """
        b = s.shape[0]
        v, q, w, om = s[:, _V], s[:, _Q], s[:, _W], s[:, _ROT]
        rot = quat_to_rotmat_batch(q)  # (B, 3, 3) body to world
        om2 = om * om
        if self.aero:
            va = vecmat_rows(v - s[:, _WIND], rot)  # body airspeed R^T (v - wind)
            local = va[:, None, :] + self._w_to_local(w).reshape(b, NU, 3)  # airspeed at each hub
            thrust = self._k_eta * om2 + self._k_h * (local[:, :, 0] ** 2 + local[:, :, 1] ** 2)
            z = np.concatenate([(om[:, :, None] * local).reshape(b, 3 * NU), thrust, om2], axis=1)
            fm = self._wrench(z)
            fm[:, 0:3] -= norm_rows(va)[:, None] * (self._cd * va)  # parasitic drag
        else:
            fm = self._wrench_calm(np.concatenate([self._k_eta * om2, om2], axis=1))
        accel = matvec_rows(rot, fm[:, 0:3]) * self._inv_mass
        accel[:, 2] -= self._g  # (weight + R F_body) / m, weight = (0, 0, -m g)
        q_dot = _QW_TO_QDOT((q[:, :, None] * w[:, None, :]).reshape(b, 12))
        gyro = self._cross_inv_inertia((w[:, :, None] * self._inertia_t(w)[:, None, :]).reshape(b, 9))
        w_dot = self._inv_inertia_t(fm[:, 3:6]) - gyro  # I^-1 (M - w x I w)
        return np.concatenate([v, accel, q_dot, w_dot, np.zeros((b, 3)), self._inv_tau * (cmd - om)], axis=1)

    # ------------------------------------------------------------- internals
    def _rk4(self, s: np.ndarray, cmd: np.ndarray) -> np.ndarray:
        """``RotorPyPlant._rk4`` for the batch: RK4 sub-steps, then renormalise ``q`` and clip the rotors."""
        h = self.dt_s / self.rk4_substeps
        f = self.derivative
        for _ in range(self.rk4_substeps):
            k1 = f(s, cmd)
            k2 = f(s + 0.5 * h * k1, cmd)
            k3 = f(s + 0.5 * h * k2, cmd)
            k4 = f(s + h * k3, cmd)
            s = s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        s[:, _Q] /= norm_rows(s[:, _Q])[:, None]
        s[:, _ROT] = np.clip(s[:, _ROT], self._rotor_min, self._rotor_max)
        return s

    def _to_x(self, s: np.ndarray, yaw_prev: np.ndarray) -> np.ndarray:
        """``(B, 12)`` dkmpc states of packed states, yaw unwrapped against ``yaw_prev`` (as ``RotorPyPlant.x``)."""
        e = quat_to_euler(s[:, _Q])
        e[:, 2] = yaw_prev + wrap_angle(e[:, 2] - yaw_prev)
        return np.concatenate([s[:, _X], e, s[:, _V], s[:, _W]], axis=1)

    def _check_wind(self, wind_m_s: np.ndarray) -> np.ndarray:
        w = np.asarray(wind_m_s, dtype=float)
        if w.shape != (self.n, 3) or not np.all(np.isfinite(w)):
            raise PlantError(f"wind_m_s has shape {w.shape} or non-finite values; expected finite ({self.n}, 3) m/s")
        return w.copy()
