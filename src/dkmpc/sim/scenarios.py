"""The references the experiments fly and the C export replays: one definition for both.

``STEP_TARGETS`` are the stabilization set-points (raw steps); :func:`avoid_scenario` builds the
obstacle-avoidance scenarios (a straight start-to-goal move and the spheres that cross it);
:func:`hover_at` is the hover state a flight starts from.
"""

from __future__ import annotations

import numpy as np

from dkmpc.errors import ConfigError
from dkmpc.sim.obstacles import Obstacle, ObstacleSet
from dkmpc.sim.references import Reference, linear_move, lissajous
from dkmpc.state import NX, POS, YAW

#: Stabilization set-points ``(x, y, z, yaw)`` [m, rad], flown as raw steps.
STEP_TARGETS = (
    (0.0, 0.0, 1.5, 0.0),
    (1.0, 0.0, 1.5, 0.0),
    (1.0, 1.0, 1.5, 0.0),
    (1.0, 1.0, 2.5, 0.0),
    (1.0, 1.0, 2.5, float(np.pi / 4)),
)
#: The avoidance move: start, goal [m].
AVOID_START = (0.0, 0.0, 1.5)
AVOID_GOAL = (4.0, 0.0, 1.5)
#: (x where it meets the reference path [m], velocity [m/s], radius [m]) per sphere.
AVOID_SCENARIOS: dict[str, tuple[tuple[float, tuple[float, float, float], float], ...]] = {
    "crossing": ((1.0, (0.0, -0.5, 0.0), 0.3), (2.0, (0.0, 0.6, 0.0), 0.3), (3.0, (0.0, -0.4, 0.05), 0.3)),
    "head_on": ((1.5, (-0.35, 0.35, 0.0), 0.3), (2.5, (-0.4, 0.0, 0.0), 0.3)),
}


#: Where the moving-target chase starts, relative to the target's start [m].
TARGET_START_OFFSET_M = (-0.5, 0.0, 0.0)


def target_path(duration_s: float, dt_s: float) -> Reference:
    """The moving target's hidden path (``dkmpc moving-target``, and the C export's replay of it): a 3-D
    Lissajous at 0.8 m/s mean speed, ramping up over 1 s."""
    return lissajous(
        (1.5, 1.0, 0.3), (1.0, 2.0, 1.0), (0.0, 0.0, 1.5708), 0.8, (0.0, 0.0, 1.5), duration_s=duration_s, dt_s=dt_s
    )


def hover_at(reference: Reference, offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """``(12,)`` hover state at the reference's first position (+ offset) and yaw, at rest."""
    x0 = np.zeros(NX)
    first = reference.states(1)[0]
    x0[POS] = first[POS] + np.asarray(offset_m, float)
    x0[YAW] = first[YAW]
    return x0


def avoid_scenario(
    name: str, duration_s: float, dt_s: float, prediction: str = "known"
) -> tuple[Reference, ObstacleSet]:
    """The straight start->goal reference and the spheres that meet it where it passes.

    The reference rests for 10 % of ``duration_s``, moves for 70 % (peak speed
    35/16 * 4 m / (0.7 duration_s): 1.25 m/s at 10 s), then holds the goal.
    """
    if name not in AVOID_SCENARIOS:
        raise ConfigError(f"unknown avoid scenario {name!r}; expected one of {sorted(AVOID_SCENARIOS)}")
    ref = linear_move(AVOID_START, AVOID_GOAL, 0.7 * duration_s, duration_s, start_s=0.1 * duration_s, dt_s=dt_s)
    px = ref.states(ref.n_samples)[:, 0]
    spheres = []
    for x_meet, vel, radius in AVOID_SCENARIOS[name]:
        k = int(np.argmin(np.abs(px - x_meet)))
        spheres.append(Obstacle.crossing((x_meet, AVOID_START[1], AVOID_START[2]), k * dt_s, vel, radius))
    return ref, ObstacleSet(spheres, dt_s, prediction)
