"""B RotorPy quadrotors of one vehicle stepped together: RotorPy's dynamics, vectorised over the batch.

:class:`BatchRotorPyPlant` is :class:`~dkmpc.plant.rotorpy_plant.RotorPyPlant`
with ``integrator="rk4"`` for ``n`` vehicles at once. Its derivative is RotorPy
3.0.0's ``Multirotor._s_dot_fn`` (rigid body, first-order motor lag and, with
``aero``, parasitic drag, rotor drag, induced drag, translational lift and blade
flapping; ground contact off), one vehicle per row
(:func:`~dkmpc.plant.batch_dynamics.derivative_rows`, compiled: a row's bits do not depend on the
batch), on RotorPy's packed state ``[x (3), v (3), q (4, [x, y, z, w]), w (3), wind (3),
rotor_speeds (4)]`` per row. It is integrated exactly as ``RotorPyPlant._rk4`` does: classical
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
from dkmpc.plant.batch_dynamics import derivative_rows
from dkmpc.plant.profiles import PELICAN
from dkmpc.plant.rowwise import RowwiseMatrix, norm_rows
from dkmpc.plant.vehicle import Vehicle
from dkmpc.state import NU, NX, euler_to_quat, quat_to_euler, wrap_angle

#: Width of RotorPy's packed state: x, v, q, w, wind, rotor speeds.
NS = 20
_X, _V, _Q, _W, _WIND, _ROT = slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13), slice(13, 16), slice(16, 20)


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
        """Take RotorPy's constants, in the arrays :func:`~dkmpc.plant.batch_dynamics.derivative_rows` reads."""
        geom = np.asarray(mr.rotor_geometry, dtype=float)  # (4, 3) hub positions, motor order
        if geom.shape != (NU, 3):
            raise PlantError(f"RotorPy rotor geometry has shape {geom.shape}; expected ({NU}, 3)")
        self._geom = np.ascontiguousarray(geom)
        self._rotor_dir = np.asarray(mr.rotor_dir, dtype=float).copy()
        kdiag = np.diag(np.asarray(mr.rotor_drag_matrix, dtype=float))  # (kd, kd, kz)
        cd = np.diag(np.asarray(mr.drag_matrix, dtype=float))  # (cDx, cDy, cDz)
        scalars = [1.0 / float(mr.mass), float(mr.g), 1.0 / float(mr.tau_m), float(mr.k_eta), float(mr.k_h)]
        scalars += [float(mr.k_m), float(mr.k_flap)]
        self._consts = np.array([*scalars, *kdiag, *cd], dtype=float)  # derivative_rows' order
        self._inertia = np.ascontiguousarray(np.asarray(mr.inertia, dtype=float))
        self._inv_inertia = np.ascontiguousarray(np.asarray(mr.inv_inertia, dtype=float))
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
        s = np.ascontiguousarray(s, dtype=float)
        out = np.empty_like(s)
        derivative_rows(
            s,
            np.ascontiguousarray(cmd, dtype=float),
            self.aero,
            self._geom,
            self._rotor_dir,
            self._consts,
            self._inertia,
            self._inv_inertia,
            out,
        )
        return out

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
