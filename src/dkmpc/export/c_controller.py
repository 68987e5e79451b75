"""The exported C controller as a Python :class:`~dkmpc.control.base.Controller` (through ctypes).

The C step runs its own rotor observer, so it takes the 12-state measurement:
fly it as ``Pilot(CController(...))`` (the default :class:`~dkmpc.control.base.StateOnly`
estimator). The library is an export's ``libdkmpc.so`` (``make -C DIR libdkmpc.so``,
or :func:`load`, which builds it). Each ``compute`` is one foreign call on
buffers owned here; the plan's prediction is not in its result (``predicted_x`` is
``None``: the C step computes none), but :meth:`CController.predicted_x` asks the C
side for the last step's (``dkmpc_predict``).
"""

from __future__ import annotations

import ctypes
import time
from pathlib import Path

import numpy as np

from dkmpc.control.base import ControlResult, ObstacleWindow, Status
from dkmpc.errors import ConfigError
from dkmpc.export.daqp_source import ExportError
from dkmpc.export.verify import build
from dkmpc.state import NU, NX

_STATUS = {0: Status.OK, 1: Status.FALLBACK_PLAN, 2: Status.FALLBACK_HOVER}


class CController:
    """DK-MPC's exported C step behind the Controller protocol.

    Args:
        library: an export's ``libdkmpc.so``.
        dt_s: the control period [s] (the model's).

    Raises:
        ExportError: the library cannot be loaded or set up.
    """

    state_dim = NX

    def __init__(self, library: str | Path, dt_s: float) -> None:
        try:
            lib = ctypes.CDLL(str(Path(library).resolve()))
        except OSError as exc:
            raise ExportError(f"cannot load the exported controller {library}: {exc}") from None
        lib.dkmpc_sizeof.restype = ctypes.c_ulong
        for name in ("dkmpc_init", "dkmpc_step"):
            getattr(lib, name).restype = ctypes.c_int
        lib.dkmpc_step.argtypes = [ctypes.c_void_p] * 4
        self._lib = lib
        self._mem = ctypes.create_string_buffer(int(lib.dkmpc_sizeof()))
        self._ptr = ctypes.addressof(self._mem)
        flag = lib.dkmpc_init(ctypes.c_void_p(self._ptr))
        if flag < 0:
            raise ExportError(f"the exported controller's set-up failed (DAQP exit flag {flag})")
        self._h = int(lib.dkmpc_horizon())
        self._dt = float(dt_s)
        self._x = np.zeros(NX)
        self._u = np.zeros(NU)
        self._ref = np.zeros((self._h + 1, NX))
        # the buffers' addresses, taken once (each ndarray.ctypes.data costs about 2 us, a third of a C step)
        self._args = (self._ptr, self._x.ctypes.data, self._ref.ctypes.data, self._u.ctypes.data)
        self._step = lib.dkmpc_step
        lib.dkmpc_predict.argtypes = [ctypes.c_void_p] * 2
        lib.dkmpc_qp_solves.restype = ctypes.c_long
        lib.dkmpc_qp_solves.argtypes = [ctypes.c_void_p]
        self._pred = np.zeros((self._h + 1, NX))
        slots = getattr(lib, "dkmpc_obstacle_slots", None)  # an export from before the keep-out was in C: none
        if slots is not None:
            slots.restype = ctypes.c_int
        #: the keep-out spheres a step takes at most (the export's preset's ``max_obstacles``; 0: none)
        self.obstacle_slots = 0 if slots is None else int(slots())
        if self.obstacle_slots:
            lib.dkmpc_step_obstacles.restype = ctypes.c_int
            vp = ctypes.c_void_p
            lib.dkmpc_step_obstacles.argtypes = [vp, vp, vp, ctypes.c_int, vp, vp, vp]
            self._centers = np.zeros((self._h + 1) * self.obstacle_slots * 3)
            self._radii = np.zeros(self.obstacle_slots)
            self._obs_args = (self._centers.ctypes.data, self._radii.ctypes.data)  # taken once, as _args
            self._step_obs = lib.dkmpc_step_obstacles
        self._steps = 0  # steps taken: a result's prediction is read before the next one (_Prediction)

    @property
    def dt_s(self) -> float:
        return self._dt

    @property
    def horizon(self) -> int:
        return self._h

    @property
    def steps_taken(self) -> int:
        """How many steps this controller has computed (a result's prediction is valid until the next)."""
        return self._steps

    @property
    def solve_counts(self) -> dict[str, int]:
        """``{"unconstrained": steps without DAQP, "qp": steps with it}`` since the controller was loaded (as
        :attr:`~dkmpc.control.dkmpc.latent_mpc.LatentMPC.solve_counts`)."""
        qp = int(self._lib.dkmpc_qp_solves(ctypes.c_void_p(self._ptr)))
        return {"unconstrained": self._steps - qp, "qp": qp}

    def reset(self) -> None:
        """Forget the plan; the observer back at hover."""
        self._lib.dkmpc_reset(ctypes.c_void_p(self._ptr))

    def compute(self, x: np.ndarray, ref: np.ndarray, obstacles: ObstacleWindow | None = None) -> ControlResult:
        """One C step on the 12-state ``x``, the ``(H+1, 12)`` window and the keep-out spheres (at most
        :attr:`obstacle_slots`: those of the export's preset).

        Raises:
            ConfigError: a window or obstacles of other shapes, or more spheres than the export's slots.
        """
        t0 = time.perf_counter()
        if np.shape(ref) != self._ref.shape:
            raise ConfigError(f"compute got ref {np.shape(ref)}; expected ({self._h + 1}, {NX})")
        self._x[:] = x
        self._ref[:] = ref
        m = 0 if obstacles is None else obstacles.count
        if obstacles is not None and m:
            if m > self.obstacle_slots or obstacles.steps != self._h + 1:
                raise ConfigError(
                    f"the exported C controller takes at most {self.obstacle_slots} obstacles over {self._h + 1} "
                    f"rows; got {m} over {obstacles.steps} (export a preset with more slots, or DKMPC_BACKEND=python)"
                )
            self._centers[: (self._h + 1) * m * 3] = obstacles.centers_m.reshape(-1)
            self._radii[:m] = obstacles.radii_m
            p, xa, ra, ua = self._args
            status = self._step_obs(p, xa, ra, m, *self._obs_args, ua)
        else:
            status = self._step(*self._args)
        self._steps += 1
        res = ControlResult(self._u.copy(), _STATUS[int(status)], time.perf_counter() - t0, None, _Prediction(self))
        return res

    def predicted_x(self) -> np.ndarray:
        """The last step's predicted states ``(H+1, 12)`` [physical units, world frame]: the plan it chose (or
        the one it fell back on; hover inputs without one) rolled through the model from that step's state."""
        self._lib.dkmpc_predict(ctypes.c_void_p(self._ptr), self._pred.ctypes.data)
        return self._pred.copy()

    def __del__(self) -> None:
        lib = getattr(self, "_lib", None)
        if lib is not None:
            lib.dkmpc_free(ctypes.c_void_p(self._ptr))


class _Prediction:
    """A C step's prediction, asked of the C side when read (:class:`~dkmpc.control.base.Rollout`); only until
    the controller's next step, whose plan replaces it."""

    def __init__(self, ctrl: CController) -> None:
        self._ctrl, self._step = ctrl, ctrl.steps_taken

    def states(self) -> np.ndarray:
        if self._ctrl.steps_taken != self._step:
            raise ConfigError("a C step's prediction is read before the controller's next step")
        return self._ctrl.predicted_x()

    def state(self, k: int) -> np.ndarray | None:
        return self.states()[k] if 0 <= k <= self._ctrl.horizon else None

    def positions(self) -> np.ndarray:
        return self.states()[:, :3].copy()


def load(export_dir: str | Path, dt_s: float, host_tuned: bool = False) -> CController:
    """Build an export's ``libdkmpc.so`` (if needed; ``host_tuned``: :func:`~dkmpc.export.verify.build`'s)
    and load it as a :class:`CController`."""
    return CController(build(export_dir, "libdkmpc.so", host_tuned=host_tuned), dt_s)
