"""RotorPy's geometric SE(3) controller for a batch of vehicles: :class:`~dkmpc.control.classic.se3.SE3Controller`
vectorised.

:class:`BatchSE3` computes, for B states and B references at once, the rotor
speeds :class:`~dkmpc.control.classic.se3.SE3Controller` computes for each: RotorPy
3.0.0's ``SE3Control.update`` (Lee et al.'s geometric tracking law) with the
reference read the same way (position, velocity and yaw from the first row;
with ``feedforward``, acceleration and yaw rate from finite differences of the
first two rows), RotorPy's rotor allocation ``TM_to_f`` and signed square root,
a hover fallback for a non-finite command, and the clip to the rotor bounds.
The gains and the allocation are read from a RotorPy ``SE3Control`` built from
the vehicle, so both controllers fly by the same numbers.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from rotorpy.controllers.quadrotor_control import SE3Control

from dkmpc.errors import ConfigError
from dkmpc.plant.batch_plant import quat_to_rotmat_batch
from dkmpc.plant.profiles import PELICAN
from dkmpc.plant.rowwise import RowwiseMatrix, cross_rows, dot_rows, matmul_rows, norm_rows
from dkmpc.plant.vehicle import Vehicle
from dkmpc.state import NX, euler_to_quat


class BatchSE3:
    """Geometric SE(3) tracking controller (RotorPy's) for B vehicles of one kind, rotor-speed output.

    Args:
        vehicle: vehicle constants the controller assumes.
        dt_s: control period [s]; also the spacing of the reference rows.
        feedforward: use the reference acceleration (finite difference of the first two
            reference velocities) and yaw rate as feed-forward.
        kp_pos, kd_pos: ``(3,)`` position/velocity gains [1/s^2, 1/s] (default RotorPy's).
        kp_att, kd_att: attitude gains [1/s^2, 1/s] (default RotorPy's).

    Attributes:
        fallback: ``(B,)`` bools of the last :meth:`compute`: True where RotorPy's law gave a
            non-finite command and the hover command was used instead.
    """

    def __init__(
        self,
        vehicle: Vehicle = PELICAN,
        dt_s: float = 0.01,
        feedforward: bool = True,
        kp_pos: ArrayLike | None = None,
        kd_pos: ArrayLike | None = None,
        kp_att: float | None = None,
        kd_att: float | None = None,
    ) -> None:
        if not isinstance(vehicle, Vehicle):
            raise ConfigError(f"vehicle is a {type(vehicle).__name__}; expected a dkmpc Vehicle")
        if not dt_s > 0:
            raise ConfigError(f"dt_s = {dt_s}; expected > 0")
        self.vehicle = vehicle
        self.dt_s = float(dt_s)
        self.feedforward = bool(feedforward)
        ctrl = SE3Control(vehicle.to_rotorpy_dict())
        self.kp_pos = self._gain3(ctrl.kp_pos if kp_pos is None else kp_pos, "kp_pos")
        self.kd_pos = self._gain3(ctrl.kd_pos if kd_pos is None else kd_pos, "kd_pos")
        self.kp_att = float(ctrl.kp_att if kp_att is None else kp_att)
        self.kd_att = float(ctrl.kd_att if kd_att is None else kd_att)
        self._mass = float(ctrl.mass)
        self._g = float(ctrl.g)
        self._inertia_t = RowwiseMatrix(np.asarray(ctrl.inertia, dtype=float).T)
        self._tm_to_f_t = RowwiseMatrix(np.asarray(ctrl.TM_to_f, dtype=float).T)
        self._k_eta = float(ctrl.k_eta)
        self._u_min = vehicle.u_min
        self._u_max = vehicle.u_max
        self._hover = vehicle.hover_input
        self.fallback = np.zeros(0, dtype=bool)

    @staticmethod
    def _gain3(g: ArrayLike, name: str) -> np.ndarray:
        g = np.asarray(g, dtype=float)
        if g.size != 3 or not np.all(np.isfinite(g)):
            raise ConfigError(f"{name} has {g.size} values or non-finite ones; expected 3 finite gains")
        return g.reshape(3).copy()

    def reset(self) -> None:
        """The controller is stateless; nothing to forget."""

    def compute(self, x: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """One control step for the whole batch.

        Args:
            x: ``(B, 12)`` current states.
            ref: ``(B, H+1, 12)`` reference states from now on, ``dt_s`` apart (H >= 0; only the
                first two rows are read).

        Returns:
            ``(B, 4)`` rotor-speed commands [rad/s], clipped to the vehicle's bounds.
        """
        x = np.asarray(x, dtype=float)
        ref = np.asarray(ref, dtype=float)
        if x.ndim != 2 or x.shape[1] != NX:
            raise ConfigError(f"x has shape {x.shape}; expected (B, {NX})")
        b = x.shape[0]
        if ref.ndim != 3 or ref.shape[0] != b or ref.shape[2] != NX or ref.shape[1] < 1:
            raise ConfigError(f"ref has shape {ref.shape}; expected ({b}, H+1, {NX}) with H >= 0")
        r0 = ref[:, 0]
        yaw_des = r0[:, 5]
        if self.feedforward and ref.shape[1] >= 2:
            acc = (ref[:, 1, 6:9] - r0[:, 6:9]) / self.dt_s
            yaw_dot = (ref[:, 1, 5] - yaw_des) / self.dt_s
        else:
            acc = np.zeros((b, 3))
            yaw_dot = np.zeros(b)
        w = x[:, 9:12]
        f_des = self._mass * (
            -self.kp_pos * (x[:, 0:3] - r0[:, 0:3]) - self.kd_pos * (x[:, 6:9] - r0[:, 6:9]) + acc + [0.0, 0.0, self._g]
        )
        rot = quat_to_rotmat_batch(euler_to_quat(x[:, 3:6]))
        u1 = dot_rows(f_des, rot[:, :, 2])  # thrust: F_des projected on b3
        with np.errstate(invalid="ignore", divide="ignore"):
            b3_des = f_des / norm_rows(f_des)[:, None]
            c1_des = np.stack([np.cos(yaw_des), np.sin(yaw_des), np.zeros(b)], axis=1)
            b2_des = cross_rows(b3_des, c1_des)
            b2_des /= norm_rows(b2_des)[:, None]
            b1_des = cross_rows(b2_des, b3_des)
            r_des = np.stack([b1_des, b2_des, b3_des], axis=2)
            s_err = 0.5 * (matmul_rows(r_des.transpose(0, 2, 1), rot) - matmul_rows(rot.transpose(0, 2, 1), r_des))
            att_err = np.stack([-s_err[:, 1, 2], s_err[:, 0, 2], -s_err[:, 0, 1]], axis=1)
            w_err = w.copy()
            w_err[:, 2] -= yaw_dot
            u2 = self._inertia_t(-self.kp_att * att_err - self.kd_att * w_err) + cross_rows(w, self._inertia_t(w))
            thrusts = self._tm_to_f_t(np.concatenate([u1[:, None], u2], axis=1))
            speeds = thrusts / self._k_eta
            u = np.sign(speeds) * np.sqrt(np.abs(speeds))
        bad = ~np.all(np.isfinite(u), axis=1)
        if bad.any():
            u[bad] = self._hover
        self.fallback = bad
        return np.clip(u, self._u_min, self._u_max)
