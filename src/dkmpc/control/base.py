"""The controller contract shared by DK-MPC, NMPC and the SE3 baseline."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

#: ``ControlResult.status`` values.
STATUS_OK = "ok"
STATUS_FALLBACK_PLAN = "fallback_shifted_plan"
STATUS_FALLBACK_HOVER = "fallback_hover"


@dataclass
class ControlResult:
    """What a controller returns each step.

    Attributes:
        u: ``(4,)`` rotor-speed command [rad/s], finite and inside the bounds.
        status: ``"ok"`` or a fallback status (see module constants); a solver
            failure is reported here, never raised.
        solve_time_s: wall time of the whole ``compute`` call [s].
        predicted_x: ``(H+1, 12)`` predicted states [physical units] or ``None``.
    """

    u: np.ndarray
    status: str
    solve_time_s: float
    predicted_x: np.ndarray | None = None


@runtime_checkable
class Controller(Protocol):
    """A feedback controller at a fixed rate."""

    dt_s: float

    def reset(self) -> None:
        """Forget all internal state (warm starts, previous command)."""

    def compute(self, x: np.ndarray, ref: np.ndarray) -> ControlResult:
        """One control step.

        Args:
            x: ``(12,)`` current state.
            ref: ``(H+1, 12)`` reference states from now on, one per step.
        """
