"""dkmpc.experiments: the paper's closed-loop tasks as pure functions.

Each takes ``controllers`` (name -> factory ``f(horizon) -> Controller``), a
``plant_factory() -> Plant`` and an output folder, writes ``metrics.json`` and
PNG figures there, and returns the metrics dict.
"""

from dkmpc.experiments.avoid import avoid
from dkmpc.experiments.moving_target import moving_target
from dkmpc.experiments.stabilize import stabilize
from dkmpc.experiments.sweep import sweep
from dkmpc.experiments.track import track

__all__ = ["avoid", "moving_target", "stabilize", "sweep", "track"]
