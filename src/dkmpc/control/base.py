"""The contracts of the control layer: controllers, estimators, statuses, obstacles.

A closed loop (:func:`dkmpc.sim.closed_loop.run_closed_loop`) wires them as::

    plant --x--> sensor --Measurement--> Estimator --state--> Controller --u--> plant
                                            ^                                |
                                            +------- update(u) --------------+

A :class:`Pilot` is what an experiment puts into the loop: a controller and the
estimator that feeds it (DK-MPC on a rotor-state model needs the rotor speeds,
which a :class:`~dkmpc.control.estimators.RotorObserver` estimates from the
commands, or :class:`~dkmpc.control.estimators.MeasuredRotors` reads).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Protocol, runtime_checkable

import numpy as np

from dkmpc.errors import ConfigError
from dkmpc.state import NU, NX


class Status(StrEnum):
    """What a control step did (``ControlResult.status``)."""

    OK = "ok"
    #: the solver failed; the previous plan, shifted by one step, gives the command
    FALLBACK_PLAN = "fallback_shifted_plan"
    #: the solver failed and no plan was left: the hover command
    FALLBACK_HOVER = "fallback_hover"
    #: set by the closed loop: the controller returned a non-finite command (a bug), replaced
    BUG_NONFINITE = "bug_nonfinite"
    #: set by the closed loop: the controller returned a command outside the bounds (a bug), clipped
    BUG_OUT_OF_BOUNDS = "bug_out_of_bounds"


class Rollout(Protocol):
    """A plan's prediction, computed when asked for (DK-MPC's step predicts only the rows its
    constraints check; a step whose prediction nobody reads computes no more)."""

    def states(self) -> np.ndarray:
        """``(H+1, 12)`` the predicted states [physical units], world frame."""
        ...

    def state(self, k: int) -> np.ndarray | None:
        """``(12,)`` the predicted state ``k`` steps ahead, or ``None`` beyond the horizon."""
        ...

    def positions(self) -> np.ndarray:
        """``(H+1, 3)`` the predicted positions [m], world frame (a new array)."""
        ...


class ControlResult:
    """What a controller returns each step.

    Attributes:
        u: ``(4,)`` rotor-speed command [rad/s], finite and inside the bounds.
        status: :attr:`Status.OK` or a fallback; a solver failure is reported
            here, never raised.
        solve_time_s: wall time of the whole ``compute`` call [s].
        predicted_x: ``(H+1, 12)`` predicted states [physical units] or ``None``; given, or computed
            from ``rollout`` the first time it is read.
    """

    __slots__ = ("_predicted_x", "_rollout", "solve_time_s", "status", "u")

    def __init__(
        self,
        u: np.ndarray,
        status: Status,
        solve_time_s: float,
        predicted_x: np.ndarray | None = None,
        rollout: Rollout | None = None,
    ) -> None:
        self.u = u
        self.status = status
        self.solve_time_s = solve_time_s
        self._predicted_x = predicted_x
        self._rollout = rollout if predicted_x is None else None

    @property
    def predicted_x(self) -> np.ndarray | None:
        if self._predicted_x is None and self._rollout is not None:
            self._predicted_x, self._rollout = self._rollout.states(), None
        return self._predicted_x

    @predicted_x.setter
    def predicted_x(self, value: np.ndarray | None) -> None:
        self._predicted_x, self._rollout = value, None

    @property
    def rollout(self) -> Rollout | None:
        """The rollout ``predicted_x`` is still to be computed from, or ``None`` (given, or computed already)."""
        return self._rollout

    def predicted_state(self, k: int) -> np.ndarray | None:
        """``(12,)`` the predicted state ``k`` steps ahead, or ``None`` (no prediction, or beyond it); from the
        rollout alone where the whole prediction was not asked for."""
        if self._predicted_x is None and self._rollout is not None:
            return self._rollout.state(k)
        p = self._predicted_x
        return None if p is None or not 0 <= k < p.shape[0] else p[k]

    def __repr__(self) -> str:
        return f"ControlResult(u={self.u!r}, status={self.status!r}, solve_time_s={self.solve_time_s!r})"


@dataclass(frozen=True)
class ObstacleWindow:
    """Keep-out spheres over a controller's horizon.

    Attributes:
        centers_m: ``(H+1, M, 3)`` obstacle centres, index 0 = now [m].
        radii_m: ``(M,)`` radii, the vehicle's own radius included [m].
    """

    centers_m: np.ndarray
    radii_m: np.ndarray

    def __post_init__(self) -> None:
        c = np.asarray(self.centers_m, dtype=float)
        r = np.asarray(self.radii_m, dtype=float).reshape(-1)
        if c.ndim != 3 or c.shape[2] != 3 or r.shape != (c.shape[1],):
            raise ConfigError(f"obstacles: centers {c.shape} and radii {r.shape}; expected (H+1, M, 3) and (M,)")
        object.__setattr__(self, "centers_m", c)
        object.__setattr__(self, "radii_m", r)

    @property
    def count(self) -> int:
        """Number of spheres M."""
        return int(self.radii_m.shape[0])

    @property
    def steps(self) -> int:
        """Rows of the window, H+1."""
        return int(self.centers_m.shape[0])


@runtime_checkable
class Controller(Protocol):
    """A feedback controller at a fixed rate.

    Attributes:
        dt_s: control period [s].
        horizon: prediction horizon H [steps], or ``None`` for a controller
            without one (it then gets a window of ``min_window`` rows).
        state_dim: length of the state ``compute`` takes: 12, or 16 with the
            rotor speeds (what its estimator must give).
    """

    @property
    def dt_s(self) -> float: ...

    @property
    def horizon(self) -> int | None: ...

    @property
    def state_dim(self) -> int: ...

    def reset(self) -> None:
        """Forget all internal state (warm starts, previous command)."""
        ...

    def compute(self, x: np.ndarray, ref: np.ndarray, obstacles: ObstacleWindow | None = None) -> ControlResult:
        """One control step.

        Args:
            x: ``(state_dim,)`` current state (from the estimator).
            ref: ``(H+1, 12)`` reference states from now on, one per step.
            obstacles: keep-out spheres over the horizon, or ``None``; a
                controller without obstacle handling ignores them.
        """
        ...


class ControllerWrapper:
    """The base of a controller around another one, ``inner`` (integral action, the disturbance observer,
    the rotor feed-forward): its period, horizon and state size are the inner controller's, and a reset
    resets the inner one too. A subclass sets ``inner`` and implements ``compute``."""

    inner: Controller

    @property
    def dt_s(self) -> float:
        return self.inner.dt_s

    @property
    def horizon(self) -> int | None:
        return self.inner.horizon

    @property
    def state_dim(self) -> int:
        return self.inner.state_dim

    def reset(self) -> None:
        """Reset the inner controller."""
        self.inner.reset()


@dataclass(frozen=True)
class Measurement:
    """What the sensors give a controller's estimator at one step.

    Attributes:
        x: ``(12,)`` measured state.
        rotor_speeds: ``(4,)`` measured rotor speeds [rad/s], or ``None`` where
            the vehicle has no rotor-speed sensing.
    """

    x: np.ndarray
    rotor_speeds: np.ndarray | None = None

    def __post_init__(self) -> None:
        x = np.asarray(self.x, dtype=float)
        if x.shape != (NX,):
            raise ConfigError(f"a measurement holds a ({NX},) state; found {x.shape}")
        object.__setattr__(self, "x", x)
        if self.rotor_speeds is not None:
            w = np.asarray(self.rotor_speeds, dtype=float)
            if w.shape != (NU,):
                raise ConfigError(f"measured rotor speeds have shape {w.shape}; expected ({NU},)")
            object.__setattr__(self, "rotor_speeds", w)


@runtime_checkable
class Estimator(Protocol):
    """Turns measurements (and the commands sent) into the state a controller takes.

    Attributes:
        state_dim: length of :meth:`estimate`'s output (the controller's ``state_dim``).
    """

    @property
    def state_dim(self) -> int: ...

    def reset(self) -> None:
        """Start over (before the first measurement of a run)."""
        ...

    def estimate(self, measurement: Measurement) -> np.ndarray:
        """``(state_dim,)`` the state estimate now."""
        ...

    def update(self, u: np.ndarray) -> None:
        """Record the command ``u`` (4,) [rad/s] applied after this step's estimate."""
        ...


class StateOnly:
    """The estimator of a 12-state controller: the measured state as it is."""

    state_dim = NX

    def reset(self) -> None:
        """Nothing to forget."""

    def estimate(self, measurement: Measurement) -> np.ndarray:
        return measurement.x

    def update(self, u: np.ndarray) -> None:
        """Nothing to record."""


@dataclass
class Pilot:
    """A controller and the estimator that feeds it: what fills a closed loop's control slot.

    Attributes:
        controller, estimator: as named.
        training_range: for a controller flying by a learned model, the ``{channel: [min, max]}`` its
            model was trained on (:mod:`dkmpc.koopman.ranges`; the experiments say when a flight leaves
            it), else ``None``.
        tilt_limit_rad: the largest roll and pitch the controller flies to [rad] (soft or hard, as the
            controller keeps it; the experiments record it beside each run), ``None``: no limit.
        backend: what computes the controller's steps: ``"python"``, or ``"c"`` for a DK-MPC pilot flown
            through its exported C step (:mod:`dkmpc.export.backend`); the experiments record it beside each run.

    Raises:
        ConfigError: the estimator's output does not fit the controller.
    """

    controller: Controller
    estimator: Estimator = field(default_factory=StateOnly)
    training_range: Mapping[str, Any] | None = None
    tilt_limit_rad: float | None = None
    backend: str = "python"

    def __post_init__(self) -> None:
        if self.estimator.state_dim != self.controller.state_dim:
            raise ConfigError(
                f"the estimator gives {self.estimator.state_dim} states but the controller takes "
                f"{self.controller.state_dim}"
            )
