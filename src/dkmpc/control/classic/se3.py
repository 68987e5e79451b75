"""RotorPy's geometric SE(3) controller behind the :class:`~dkmpc.control.base.Controller` protocol.

The baseline many users fly: Lee et al.'s geometric tracking controller as
RotorPy 3.0.0 implements it (``rotorpy.controllers.quadrotor_control.SE3Control``),
given the Pelican's parameters. It reads position, velocity and yaw from the
reference (and, with ``feedforward``, the acceleration and yaw rate from finite
differences of the reference), and returns rotor speeds. RotorPy's controller
does not saturate; the command is clipped to the rotor-speed bounds here. With a tilt
limit, the force RotorPy's position loop asks for is kept in the cone of that tilt before
RotorPy turns it into an attitude (:meth:`SE3Controller.capped_flat_output`), so a comparison
can fly SE3 in the same envelope as the MPCs.
"""

from __future__ import annotations

import math
import time

import numpy as np
from rotorpy.controllers.quadrotor_control import SE3Control

from dkmpc.control.base import ControlResult, ObstacleWindow, Status
from dkmpc.errors import ConfigError
from dkmpc.plant.profiles import PELICAN
from dkmpc.plant.vehicle import Vehicle
from dkmpc.state import NX, euler_to_quat


class SE3Controller:
    """Geometric SE(3) tracking controller (RotorPy's), rotor-speed output.

    Args:
        vehicle: vehicle constants the controller assumes.
        dt_s: control period [s]; also the spacing of the reference rows.
        feedforward: use the reference acceleration (finite differences of the
            reference velocities) and yaw rate as feed-forward.
        kp_pos, kd_pos: ``(3,)`` position/velocity gains [1/s^2, 1/s]
            (default RotorPy's ``[6.5, 6.5, 15]``, ``[4, 4, 9]``).
        kp_att, kd_att: attitude gains [1/s^2, 1/s] (default RotorPy's 310, 57).
        tilt_max_rad: the largest tilt of the commanded thrust [rad] (``None``: RotorPy's, unlimited).
    """

    def __init__(
        self,
        vehicle: Vehicle = PELICAN,
        dt_s: float = 0.01,
        feedforward: bool = True,
        kp_pos: np.ndarray | None = None,
        kd_pos: np.ndarray | None = None,
        kp_att: float | None = None,
        kd_att: float | None = None,
        tilt_max_rad: float | None = None,
    ) -> None:
        if not dt_s > 0:
            raise ConfigError(f"dt_s = {dt_s}; expected > 0")
        if tilt_max_rad is not None and not 0.0 < tilt_max_rad < math.pi / 2:
            raise ConfigError(f"tilt_max_rad = {tilt_max_rad!r}; expected a tilt in (0, pi/2) rad")
        self.tilt_max_rad = None if tilt_max_rad is None else float(tilt_max_rad)
        self.vehicle = vehicle
        self.dt_s = float(dt_s)
        self.horizon: int | None = None  # feedback with feed-forward: no prediction horizon
        self.state_dim = NX
        self.feedforward = bool(feedforward)
        self._ctrl = SE3Control(self.vehicle.to_rotorpy_dict())
        if kp_pos is not None:
            self._ctrl.kp_pos = np.asarray(kp_pos, dtype=float).reshape(3)
        if kd_pos is not None:
            self._ctrl.kd_pos = np.asarray(kd_pos, dtype=float).reshape(3)
        if kp_att is not None:
            self._ctrl.kp_att = float(kp_att)
        if kd_att is not None:
            self._ctrl.kd_att = float(kd_att)
        self._u_min = self.vehicle.u_min
        self._u_max = self.vehicle.u_max
        self._hover = self.vehicle.hover_input

    def reset(self) -> None:
        """The controller is stateless; nothing to forget."""

    def flat_output(self, ref: np.ndarray) -> dict:
        """RotorPy's ``flat_output`` dict from our reference rows.

        Args:
            ref: ``(H+1, 12)`` reference states, ``dt_s`` apart.
        """
        r0 = ref[0]
        acc = np.zeros(3)
        yaw_dot = 0.0
        if self.feedforward and ref.shape[0] >= 2:
            acc = (ref[1, 6:9] - ref[0, 6:9]) / self.dt_s
            yaw_dot = float(ref[1, 5] - ref[0, 5]) / self.dt_s
        return {
            "x": r0[0:3].copy(),
            "x_dot": r0[6:9].copy(),
            "x_ddot": acc,
            "x_dddot": np.zeros(3),
            "x_ddddot": np.zeros(3),
            "yaw": float(r0[5]),
            "yaw_dot": yaw_dot,
        }

    def capped_flat_output(self, x: np.ndarray, flat: dict) -> dict:
        """``flat`` with its acceleration changed so that the force RotorPy's position loop computes from it,
        ``m (-kp e_p - kd e_v + x_ddot + g e_z)``, tilts at most :attr:`tilt_max_rad` from the vertical;
        ``flat`` itself where it already does (or without a limit)."""
        if self.tilt_max_rad is None:
            return flat
        c = self._ctrl
        feedback = -c.kp_pos * (x[0:3] - flat["x"]) - c.kd_pos * (x[6:9] - flat["x_dot"])
        accel = feedback + flat["x_ddot"] + np.array([0.0, 0.0, c.g])
        up = max(float(accel[2]), 1e-3 * c.g)  # a force pointing down: no tilt can make it, keep it upright
        room = up * math.tan(self.tilt_max_rad)
        horizontal = float(np.hypot(accel[0], accel[1]))
        if accel[2] >= up and horizontal <= room:
            return flat
        scale = room / horizontal if horizontal > room else 1.0
        capped = np.array([scale * accel[0], scale * accel[1], up])
        return {**flat, "x_ddot": capped - feedback - np.array([0.0, 0.0, c.g])}

    def compute(self, x: np.ndarray, ref: np.ndarray, obstacles: ObstacleWindow | None = None) -> ControlResult:
        """One control step.

        Args:
            x: ``(12,)`` current state.
            ref: ``(H+1, 12)`` reference states from now on (H >= 0).
            obstacles: ignored (RotorPy's SE3 controller flies blind).

        Returns:
            ControlResult with ``u`` (4,) [rad/s] clipped to the bounds; status
            ``Status.OK``, or ``Status.FALLBACK_HOVER`` if RotorPy returned a
            non-finite command (never expected for finite inputs).
        """
        t0 = time.perf_counter()
        x = np.asarray(x, dtype=float)
        ref = np.asarray(ref, dtype=float)
        if x.shape != (NX,):
            raise ConfigError(f"x has shape {x.shape}; expected ({NX},)")
        if ref.ndim != 2 or ref.shape[1] != NX or ref.shape[0] < 1:
            raise ConfigError(f"ref has shape {ref.shape}; expected (H+1, {NX})")
        state = {
            "x": x[0:3],
            "v": x[6:9],
            "q": euler_to_quat(x[3:6]),
            "w": x[9:12],
        }
        out = self._ctrl.update(0.0, state, self.capped_flat_output(x, self.flat_output(ref)))
        u = np.asarray(out["cmd_motor_speeds"], dtype=float)
        status = Status.OK
        if not np.all(np.isfinite(u)):
            u = self._hover.copy()
            status = Status.FALLBACK_HOVER
        u = np.clip(u, self._u_min, self._u_max)
        return ControlResult(u=u, status=status, solve_time_s=time.perf_counter() - t0, predicted_x=None)
