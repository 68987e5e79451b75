"""The plant contract: what a closed loop flies."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Plant(Protocol):
    """A simulated vehicle stepped at a fixed rate.

    Attributes:
        dt_s: step length [s].
    """

    dt_s: float

    def reset(self, x0: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Start from state ``x0`` (12,) at rest rotor speeds for hover; returns x (12,)."""

    def step(self, u: np.ndarray) -> np.ndarray:
        """Hold rotor-speed command ``u`` (4,) [rad/s] for one step; returns new x (12,)."""
