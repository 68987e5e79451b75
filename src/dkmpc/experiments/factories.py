"""The controller factories the experiments fly: ``f(horizon) -> Pilot`` of DK-MPC, NMPC and SE3.

Picklable objects (the model travels with a DK-MPC factory to a worker), built by
:meth:`~dkmpc.experiments.setup.ControllerSpec.factories`, which says which vehicle each believes and
what envelope they share.
"""

from __future__ import annotations

from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dkmpc.control.base import Pilot
from dkmpc.errors import ConfigError, DkmpcError
from dkmpc.experiments.common import ControllerFactory
from dkmpc.plant.profiles import PELICAN
from dkmpc.plant.vehicle import Vehicle, vehicle_differences

if TYPE_CHECKING:
    from dkmpc.export.backend import Backend

#: The model file shipped inside the package (see ``make default-model``).
SHIPPED_MODEL = "default_model.safetensors"


def shipped_model_path() -> Path:
    """Path of the default model shipped with the package.

    Raises:
        DkmpcError: the package was installed without it.
    """
    path = Path(str(resources.files("dkmpc") / "assets" / SHIPPED_MODEL))
    if not path.is_file():
        raise DkmpcError(f"the shipped model {path} is missing; regenerate it with 'make default-model'")
    return path


def model_vehicle(model: Any) -> Vehicle | None:
    """The vehicle a model (:class:`~dkmpc.koopman.numpy_model.NumpyKoopman`) was trained on, if its file says."""
    facts = getattr(model, "vehicle", None)
    return getattr(facts, "vehicle", None)


class DkmpcFactory:
    """``f(horizon) -> Pilot`` of DK-MPC (picklable: the model travels with it to a worker).

    Args:
        model_path: the model file (``None``: the shipped model), loaded once here.
        overrides: :class:`~dkmpc.control.dkmpc.latent_config.LatentMPCConfig` overrides.
        obstacles: the ``obstacles`` preset instead of ``default`` (:mod:`dkmpc.control.presets`; DK-MPC
            as the preset flies it, its integral action included).
        integral: ``False`` flies it without the integral action.
        preset: another DK-MPC preset by name (e.g. ``"paper"``), instead of ``default`` / ``obstacles``.
        vehicle: the vehicle flown (its bounds and envelope; the plant's nominal vehicle); ``None``: the
            model's own.
        tilt_rad: the envelope's tilt instead of the vehicle's own (a comparison's shared one).
        backend: ``"auto"``, ``"c"`` or ``"python"`` (:mod:`dkmpc.export.backend`; default ``$DKMPC_BACKEND``,
            else ``"auto"``: the pilot's exported C step where it can be built, else its Python reference).

    Raises:
        ConfigError: the model was trained on another vehicle than ``vehicle``.
    """

    uses_horizon = True

    def __init__(
        self,
        model_path: str | Path | None,
        overrides: Mapping[str, Any] | None = None,
        *,
        obstacles: bool = False,
        integral: bool = True,
        preset: str | None = None,
        vehicle: Vehicle | None = None,
        observer: bool = True,
        tilt_rad: float | None = None,
        backend: str | None = None,
    ) -> None:
        from dkmpc.koopman.io import load_numpy_model

        self.backend = backend
        self.tilt_rad = tilt_rad
        self.integral = integral
        self.observer = observer
        self.model_path = str(model_path or shipped_model_path())
        self.overrides = dict(overrides or {})
        self.preset = preset or ("obstacles" if obstacles else "default")
        self.model = load_numpy_model(self.model_path)
        own = model_vehicle(self.model)
        diff = vehicle_differences(own, vehicle) if vehicle is not None and own is not None else []
        if diff and own is not None and vehicle is not None:
            raise ConfigError(
                f"{self.model_path}: a model of the {own.name!r} cannot fly the {vehicle.name!r} "
                f"({'; '.join(diff[:3])}, model vs flown); fly it on its own vehicle ({own.name}) or train one on "
                "this vehicle's flights"
            )
        self.vehicle = vehicle or own or PELICAN

    def __call__(self, horizon: int) -> Pilot:
        return self.with_backend(horizon)[0]

    def with_backend(self, horizon: int) -> tuple[Pilot, Backend]:
        """The pilot at ``horizon`` on the backend :func:`~dkmpc.export.backend.compiled_pilot` picks (its C step
        where a compiler is there and it covers the pilot, else the Python reference), and which it is."""
        from dkmpc.control.presets import pilot_motor_tau_s, preset_pilot
        from dkmpc.export.backend import compiled_pilot

        pilot = preset_pilot(
            self.model,
            horizon,
            self.preset,
            self.vehicle,
            self.overrides,
            integral=self.integral,
            observer=self.observer,
            tilt_rad=self.tilt_rad,
        )
        tau = pilot_motor_tau_s(self.model, self.vehicle)
        return compiled_pilot(pilot, tau, self.backend, obstacles=self.preset == "obstacles")


class NmpcFactory:
    """``f(horizon) -> Pilot`` of NMPC with ``solver`` ``"ipopt"`` or ``"fast"`` on its model of ``vehicle``
    (:class:`~dkmpc.control.nmpc.NMPCConfig` ``model``: the full physics by default),
    with integral action (:data:`~dkmpc.control.presets.NMPC_INTEGRAL`) unless ``integral=False`` and DK-MPC's
    disturbance observer (:data:`~dkmpc.control.presets.OBSERVER`) unless ``observer=False``; ``tilt_rad``
    bounds its roll and pitch; ``residual_model``: the learned acceleration residual added to its model
    (:mod:`dkmpc.control.nmpc.residual`, loaded here: a file of another vehicle is refused)."""

    uses_horizon = True

    def __init__(
        self,
        solver: str,
        overrides: Mapping[str, Any] | None = None,
        *,
        integral: bool = True,
        vehicle: Vehicle = PELICAN,
        observer: bool = True,
        tilt_rad: float | None = None,
        residual_model: str | Path | None = None,
    ) -> None:
        self.solver = solver
        self.tilt_rad = tilt_rad
        self.residual = None
        if residual_model is not None:
            from dkmpc.control.nmpc.residual import load_residual

            self.residual = load_residual(residual_model)
            diff = vehicle_differences(self.residual.vehicle, vehicle)
            if diff:
                raise ConfigError(
                    f"{residual_model}: a residual learned on the model of {self.residual.vehicle.name!r} cannot "
                    f"correct NMPC believing {vehicle.name!r} ({'; '.join(diff[:3])}); learn it with --vehicle "
                    f"{vehicle.name}"
                )
        self.overrides = dict(overrides or {})
        self.integral = integral
        self.vehicle = vehicle
        self.observer = observer

    def __call__(self, horizon: int) -> Pilot:
        from dkmpc.control.base import Controller
        from dkmpc.control.disturbance import AccelerationObserver, DisturbanceRejection
        from dkmpc.control.nmpc import NMPC, NMPCConfig
        from dkmpc.control.offset_free import IntegralAction
        from dkmpc.control.presets import NMPC_INTEGRAL, OBSERVER

        fixed: dict[str, Any] = {"horizon": int(horizon), "solver": self.solver}
        if self.tilt_rad is not None:
            fixed["tilt_max_rad"] = float(self.tilt_rad)
        if self.residual is not None:
            fixed["model"] = self.residual.nmpc_model
        cfg = NMPCConfig(**{**self.overrides, **fixed})
        nmpc = NMPC(self.vehicle, config=cfg, residual=self.residual)
        ctrl: Controller = nmpc
        if self.observer:
            ctrl = DisturbanceRejection(nmpc, nmpc, AccelerationObserver(OBSERVER, nmpc.dt_s))
        if self.integral:
            ctrl = IntegralAction(ctrl, NMPC_INTEGRAL, nmpc.u_min, nmpc.u_max)
        return Pilot(ctrl, tilt_limit_rad=cfg.tilt_max_rad)


class Se3Factory:
    """``f(horizon) -> Pilot`` of RotorPy's geometric controller (feed-forward on; the horizon is ignored;
    with ``tilt_rad`` the commanded thrust kept within that tilt)."""

    uses_horizon = False

    def __init__(self, vehicle: Vehicle = PELICAN, tilt_rad: float | None = None) -> None:
        self.vehicle = vehicle
        self.tilt_rad = tilt_rad

    def __call__(self, horizon: int) -> Pilot:
        from dkmpc.control.classic.se3 import SE3Controller

        se3 = SE3Controller(self.vehicle, feedforward=True, tilt_max_rad=self.tilt_rad)
        return Pilot(se3, tilt_limit_rad=self.tilt_rad)


def dkmpc_factory(
    model_path: str | Path | None,
    overrides: Mapping[str, Any] | None = None,
    *,
    obstacles: bool = False,
    integral: bool = True,
) -> ControllerFactory:
    """DK-MPC on the model file at ``model_path`` (:class:`DkmpcFactory`)."""
    return DkmpcFactory(model_path, overrides, obstacles=obstacles, integral=integral)


def nmpc_factory(
    solver: str, overrides: Mapping[str, Any] | None = None, *, integral: bool = True
) -> ControllerFactory:
    """NMPC with ``solver`` (:class:`NmpcFactory`)."""
    return NmpcFactory(solver, overrides, integral=integral)


def se3_factory(vehicle: Vehicle = PELICAN) -> ControllerFactory:
    """RotorPy's SE3 controller (:class:`Se3Factory`)."""
    return Se3Factory(vehicle)
