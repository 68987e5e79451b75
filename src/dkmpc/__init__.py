"""dkmpc: deep Koopman model predictive control for quadrotors.

The names a script needs are here, loaded when first used (``import dkmpc`` stays light)::

    import dkmpc

    pilot = dkmpc.pilot("dkmpc", horizon=10)              # DK-MPC on the shipped model, as the experiments fly it
    plant = dkmpc.RotorPyPlant(dkmpc.vehicle("pelican"))  # the true plant
    result = dkmpc.simulate(plant, pilot, dkmpc.circle(radius_m=1.0, speed_m_s=1.0))
    print(dkmpc.metrics(result)["rmse_position_m"])

They are defined in :mod:`dkmpc.api` (the list: ``dkmpc.api.__all__``).
"""

from dkmpc.version import __version__

__all__ = ["__version__"]


def _api():
    import importlib

    return importlib.import_module("dkmpc.api")  # the facade imports every layer: only when a name is asked for


def __getattr__(name: str):
    if name.startswith("__"):
        raise AttributeError(name)
    api = _api()
    if name in api.__all__:
        return getattr(api, name)
    raise AttributeError(f"module 'dkmpc' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_api().__all__])
