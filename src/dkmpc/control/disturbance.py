"""Offset-free DK-MPC, part two: a disturbance observer whose estimate the prediction carries.

The integral action (:mod:`dkmpc.control.offset_free`) removes a constant offset, but only as fast
as an integrator of the position error can move (its time constant is about ``1 / k_i``). On a path
a disturbance does not stay constant: the drag of a steady wind changes with the vehicle's velocity
along it, so a figure-eight in a steady wind left a tracking error that moved with the path
(docs/CONTROL.md). :class:`AccelerationObserver` estimates the disturbance itself,
as an acceleration ``a`` [m/s^2] on the vehicle's centre of mass, from the difference between the
velocity each step measures and the velocity the previous plan predicted for it::

    a <- a + (v_measured - v_predicted) / tau

clamped to ``max_accel_m_s2`` per axis, and only while the vehicle is near its reference (the
integral action's bands: with an actuation delay, a raw step's transient looks like a disturbance;
docs/CONTROL.md, 4.2). With a true constant disturbance ``a*`` the one-step
difference is ``(a* - a) dt``, so the estimate reaches ``a*`` with the time constant ``tau``.
:class:`DisturbanceRejection` gives the estimate to DK-MPC
(:meth:`~dkmpc.control.dkmpc.latent_mpc.LatentMPC.set_disturbance`), whose prediction then adds it to
every step (``z[k+1] = A z[k] + B u[k] + E a``, :mod:`dkmpc.control.dkmpc.condensed`): the plan leans
into the wind, or adds the thrust a heavier vehicle needs, before a position error has built up.

What it covers: what acts on the vehicle as a force that changes slowly against ``tau``: the drag
of a steady wind, a heavier or lighter vehicle, weaker or stronger rotors (as the collective thrust
they miss). It does not see mismatch in the moments (inertia, torque coefficient), which shows in
the attitude, not the velocity; nor does it turn a mismatch of the model into a cost-free plan:
the input cost still pulls towards the model's hover, so the integral action stays on around it
for what is left at steady state. It also takes the model's own one-step error for a disturbance,
which is what it should do with a model that is wrong in a steady way.

The exported C step holds the same observer (:mod:`dkmpc.export.c_export`: ``disturbance_observer``);
this Python code is its reference.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from dkmpc.control.base import Controller, ControllerWrapper, ControlResult, ObstacleWindow, Status
from dkmpc.control.offset_free import near_reference
from dkmpc.errors import ConfigError

#: State columns of the world-frame velocity; the position axes.
_V = slice(6, 9)
_AXES = [0, 1, 2]


@dataclass(frozen=True)
class ObserverGains:
    """Disturbance observer settings.

    Attributes:
        time_constant_s: ``tau``, the time constant with which the estimate follows a step of the
            disturbance [s] (shorter: faster, and more of the sensor noise passes into the plan).
        max_accel_m_s2: the largest estimate per axis [m/s^2].
        error_band_m, speed_band_m_s: the estimate moves only while every axis' position and velocity error
            to the reference are below these [m], [m/s] (as the integral action's: a raw step's transient,
            where the model's own error and an actuation delay look like a disturbance, moves nothing).
    """

    time_constant_s: float = 0.2
    max_accel_m_s2: float = 5.0
    error_band_m: float = 0.25
    speed_band_m_s: float = 0.2

    def __post_init__(self) -> None:
        for name in ("time_constant_s", "max_accel_m_s2", "error_band_m", "speed_band_m_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"ObserverGains.{name} = {v!r}; expected a finite value > 0")


class AccelerationObserver:
    """A constant acceleration disturbance from one-step velocity prediction errors (module docstring).

    Args:
        gains: the observer's settings.
        dt_s: the control period [s] (the estimate moves by ``dt / tau`` of the error per step).

    Raises:
        ConfigError: a time constant shorter than one step.
    """

    def __init__(self, gains: ObserverGains, dt_s: float) -> None:
        if gains.time_constant_s < dt_s:
            raise ConfigError(
                f"observer time_constant_s = {gains.time_constant_s!r} is shorter than one step ({dt_s} s)"
            )
        self.gains = gains
        self.dt_s = float(dt_s)
        self._rate = 1.0 / gains.time_constant_s
        self._a = np.zeros(3)

    @property
    def estimate_m_s2(self) -> np.ndarray:
        """``(3,)`` the disturbance estimate (world frame) [m/s^2] (a copy)."""
        return self._a.copy()

    def reset(self) -> None:
        """Back to no disturbance."""
        self._a[:] = 0.0

    def correct(self, v_measured_m_s: Sequence[float], v_predicted_m_s: Sequence[float]) -> np.ndarray:
        """Update with the measured and the predicted velocity of the same step (3 numbers each) [m/s]; returns the
        estimate (the observer's own buffer: copy it to keep it). A non-finite difference changes nothing."""
        lim, a = self.gains.max_accel_m_s2, self._a.tolist()
        for i, (m, p) in enumerate(zip(v_measured_m_s, v_predicted_m_s)):
            e = float(m) - float(p)
            if math.isfinite(e):
                a[i] = min(lim, max(-lim, a[i] + self._rate * e))
        self._a[:] = a
        return self._a


def disturbance_vector(accel_m_s2) -> np.ndarray:
    """``(3,)`` an acceleration disturbance [m/s^2] as floats, checked (what ``set_disturbance`` takes).

    Raises:
        ConfigError: not 3 finite numbers.
    """
    if len(accel_m_s2) != 3 or not all(math.isfinite(float(v)) for v in accel_m_s2):
        raise ConfigError(f"disturbance {accel_m_s2!r}; expected 3 finite accelerations [m/s^2]")
    return np.asarray(accel_m_s2, dtype=float)


class DisturbedPrediction(Protocol):
    """A controller whose prediction can carry an acceleration disturbance (DK-MPC)."""

    def set_disturbance(self, accel_m_s2: np.ndarray | None) -> None: ...


class DisturbanceRejection(ControllerWrapper):
    """A controller whose model prediction carries an observed disturbance (module docstring).

    Implements :class:`~dkmpc.control.base.Controller` around ``inner``.

    Args:
        inner: the controller flown (DK-MPC, or a wrapper of it that returns its prediction).
        prediction: the DK-MPC under ``inner`` that takes the estimate.
        observer: the disturbance observer.

    Each step compares the velocity of the state with the one the last step's plan predicted for it
    (its ``predicted_state(1)``), updates the observer, hands the estimate to ``prediction`` and flies
    ``inner``. A step without a prediction (a fallback) leaves the estimate for the next.
    """

    def __init__(
        self,
        inner: Controller,
        prediction: DisturbedPrediction,
        observer: AccelerationObserver,
    ) -> None:
        self.inner = inner
        self.prediction = prediction
        self.observer = observer
        #: the velocity the last plan predicted for this step [m/s]
        self._v_next: list[float] | None = None

    @property
    def estimate_m_s2(self) -> np.ndarray:
        """``(3,)`` the disturbance the next step predicts with [m/s^2]."""
        return self.observer.estimate_m_s2

    def reset(self) -> None:
        """Forget the estimate and the prediction; reset the inner controller."""
        self.observer.reset()
        self._v_next = None
        self.inner.reset()
        self.prediction.set_disturbance(None)

    def compute(self, x: np.ndarray, ref: np.ndarray, obstacles: ObstacleWindow | None = None) -> ControlResult:
        """Correct the estimate with ``x``'s velocity (near the reference ``ref[0]``), then fly ``inner`` with it."""
        g = self.observer.gains
        x, ref = np.asarray(x, dtype=float), np.asarray(ref, dtype=float)
        if self._v_next is not None:
            xs = x[:9].tolist()
            if near_reference(xs, ref[0, :9].tolist(), _AXES, g.error_band_m, g.speed_band_m_s):
                self.prediction.set_disturbance(self.observer.correct(xs[6:9], list(self._v_next)))
        res = self.inner.compute(x, ref, obstacles)
        p = res.predicted_state(1) if res.status == Status.OK else None
        self._v_next = None if p is None else p[_V].tolist()
        return res
