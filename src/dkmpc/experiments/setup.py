"""Building what the experiments fly: the true plant and the controllers.

This is the one place that knows how a model file, the nominal model and the
plant become the ``plant_factory`` and ``controllers`` mappings the experiment
functions take (see :mod:`dkmpc.experiments.common`). The factories are
picklable objects, so a sweep can send them to worker processes or a Ray
cluster (:mod:`dkmpc.experiments.runner`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

from dkmpc.control.base import Pilot
from dkmpc.errors import ConfigError, DkmpcError
from dkmpc.experiments.common import ControllerFactory, World
from dkmpc.plant.profiles import PELICAN
from dkmpc.plant.rotorpy_plant import RotorPyPlant
from dkmpc.plant.vehicle import Vehicle, vehicle_differences
from dkmpc.plant.wind import ConstantWind, DrydenGusts, WindField
from dkmpc.sim.sensors import SensorModel
from dkmpc.sim.world import SignalChain

#: Controller names an experiment accepts.
CONTROLLER_NAMES = ("dkmpc", "nmpc_fast", "nmpc_ipopt", "se3")
#: The model file shipped inside the package (see ``make default-model``).
SHIPPED_MODEL = "default_model.safetensors"
#: Obstacle slots the controllers get in the avoid task (its scenarios have at most 3 spheres).
AVOID_MAX_OBSTACLES = 3


def shipped_model_path() -> Path:
    """Path of the default model shipped with the package.

    Raises:
        DkmpcError: the package was installed without it.
    """
    path = Path(str(resources.files("dkmpc") / "assets" / SHIPPED_MODEL))
    if not path.is_file():
        raise DkmpcError(f"the shipped model {path} is missing; regenerate it with 'make default-model'")
    return path


#: The strongest mean wind per axis and gust intensity a :class:`PlantSpec` takes [m/s].
MAX_WIND_M_S = 30.0
MAX_GUST_M_S = 20.0
#: The range of a :class:`PlantSpec`'s scales (true over nominal): beyond it the plant is another machine
#: (a torque 1e12 times the nominal makes the motor equations too stiff to integrate).
MIN_SCALE, MAX_SCALE = 0.1, 10.0
#: The plant parameters a :class:`PlantSpec` scales, by the name of its scale.
SCALED = {
    "mass_scale": ("mass_kg",),
    "inertia_scale": ("ixx_kg_m2", "iyy_kg_m2", "izz_kg_m2"),
    "thrust_scale": ("k_thrust",),
    "torque_scale": ("k_torque",),
    "motor_tau_scale": ("motor_tau_s",),
    "drag_scale": ("drag_cdx", "drag_cdy", "drag_cdz", "rotor_drag_kd"),
}


@dataclass(frozen=True)
class PlantSpec:
    """The world the experiments fly in: the true plant (RotorPy), its wind, its sensors and delays.

    The true vehicle is ``vehicle`` with its mass, inertia, thrust and torque coefficients, motor
    time constant and drag scaled (plant mismatch); the controllers keep the nominal vehicle and model. Calling
    the spec builds a fresh plant; :meth:`factory` gives the :class:`~dkmpc.experiments.common.World`
    the experiments take (the plant and the signal chain every controller flies through).

    Attributes:
        aero: RotorPy's aerodynamic wrench on (default) or off (wind then has no effect).
        wind_m_s: mean world wind [m/s] (acts through the aero terms).
        gusts_sigma_m_s: Dryden gust intensity about the mean wind [m/s] (0: none;
            :class:`~dkmpc.plant.wind.DrydenGusts`, drawn from the run's seed).
        mass_scale, inertia_scale, thrust_scale, torque_scale, motor_tau_scale: true over nominal.
        drag_scale: the parasitic drag coefficients and the rotor drag, true over nominal.
        sensors: the sensor model (default perfect).
        meas_delay_steps, act_delay_steps: measurement and actuation delay [steps].
        motor_noise_std_rad_s: rotor-speed noise per step [rad/s].
        integrator: ``"RK45"`` (RotorPy's default) or ``"rk4"``.
        dt_s: the plant step [s].
        vehicle: the nominal vehicle.
    """

    aero: bool = True
    wind_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gusts_sigma_m_s: float = 0.0
    mass_scale: float = 1.0
    inertia_scale: float = 1.0
    thrust_scale: float = 1.0
    torque_scale: float = 1.0
    motor_tau_scale: float = 1.0
    drag_scale: float = 1.0
    sensors: SensorModel = field(default_factory=SensorModel)
    meas_delay_steps: int = 0
    act_delay_steps: int = 0
    motor_noise_std_rad_s: float = 0.0
    integrator: str = "RK45"
    dt_s: float = 0.01
    vehicle: Vehicle = PELICAN

    def __post_init__(self) -> None:
        wind = tuple(float(v) for v in self.wind_m_s)
        if len(wind) != 3 or not all(math.isfinite(v) and abs(v) <= MAX_WIND_M_S for v in wind):
            raise ConfigError(
                f"wind_m_s = {self.wind_m_s!r}; expected 3 numbers in [-{MAX_WIND_M_S:g}, {MAX_WIND_M_S:g}] m/s"
            )
        object.__setattr__(self, "wind_m_s", wind)
        for name in (*SCALED, "gusts_sigma_m_s", "motor_noise_std_rad_s", "dt_s"):
            v = getattr(self, name)
            positive = name in SCALED or name == "dt_s"
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float))
                or not math.isfinite(v)
                or v < 0
                or (positive and v == 0)
            ):
                raise ConfigError(f"{name} = {v!r}; expected a finite number {'> 0' if positive else '>= 0'}")
        for name in SCALED:
            if not MIN_SCALE <= getattr(self, name) <= MAX_SCALE:
                raise ConfigError(
                    f"{name} = {getattr(self, name)!r}; expected a scale in [{MIN_SCALE:g}, {MAX_SCALE:g}]"
                )
        if self.gusts_sigma_m_s > MAX_GUST_M_S:
            raise ConfigError(f"gusts_sigma_m_s = {self.gusts_sigma_m_s!r}; expected at most {MAX_GUST_M_S:g} m/s")
        self.signals()  # checks the delays
        try:
            self.true_vehicle()
        except ConfigError as exc:
            raise ConfigError(f"the scaled plant is not a vehicle: {exc}") from None

    def true_vehicle(self) -> Vehicle:
        """The vehicle the plant flies: ``vehicle`` with the scales applied."""
        changes = {}
        for scale, names in SCALED.items():
            for n in names:
                changes[n] = getattr(self.vehicle, n) * getattr(self, scale)
        return self.vehicle.replace(**changes)

    def wind_field(self) -> WindField | None:
        """The wind the plant meets (a fresh field: random ones are redrawn at every plant reset)."""
        if self.gusts_sigma_m_s > 0:
            return DrydenGusts(self.wind_m_s, self.gusts_sigma_m_s, dt_s=self.dt_s)
        return ConstantWind(self.wind_m_s) if any(self.wind_m_s) else None

    def signals(self) -> SignalChain:
        """The sensors and delays between the plant and every controller."""
        return SignalChain(self.sensors, self.meas_delay_steps, self.act_delay_steps)

    def __call__(self) -> RotorPyPlant:
        """A fresh true plant."""
        return RotorPyPlant(
            self.true_vehicle(),
            dt_s=self.dt_s,
            aero=self.aero,
            wind=self.wind_field(),
            motor_noise_std_rad_s=self.motor_noise_std_rad_s,
            integrator=self.integrator,
        )

    def factory(self) -> World:
        """The plant factory with this spec's signal chain (what the experiment functions take)."""
        return World(self, self.signals())

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able description."""
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("sensors", "vehicle")}
        d["sensors"] = asdict(self.sensors)
        d["vehicle"] = self.vehicle.name
        return d


@dataclass(frozen=True)
class ControllerSpec:
    """Which controllers to fly and how.

    Attributes:
        names: subset of :data:`CONTROLLER_NAMES`.
        model_path: DK-MPC's model file (``None``: the shipped model).
        dkmpc: overrides of :class:`~dkmpc.control.dkmpc.latent_config.LatentMPCConfig`
            (except ``horizon``).
        nmpc: overrides of :class:`~dkmpc.control.nmpc.NMPCConfig` (except
            ``horizon`` and ``solver``).
        integral: DK-MPC and NMPC both fly with integral action on the position error
            (:class:`~dkmpc.control.offset_free.IntegralAction`, :data:`~dkmpc.control.presets.NMPC_INTEGRAL`),
            so neither has an advantage against steady disturbances; ``False`` flies both without.
        observer: DK-MPC and NMPC fly with the same disturbance observer
            (:class:`~dkmpc.control.disturbance.DisturbanceRejection`, inside the integral action);
            ``False``: both without.
        vehicle: the vehicle NMPC and SE3 fly by (bounds, nominal model, the envelope): what they
            believe; the plant's nominal vehicle unless ``plant`` is given.
        plant: the vehicle the plant simulates where it differs from ``vehicle`` (``None``: the same).
            DK-MPC flies by it: its model learned that vehicle, and a model of another one is refused.
    """

    names: Sequence[str] = ("dkmpc", "nmpc_fast", "se3")
    model_path: str | None = None
    dkmpc: Mapping[str, Any] = field(default_factory=dict)
    nmpc: Mapping[str, Any] = field(default_factory=dict)
    integral: bool = True
    vehicle: Vehicle = PELICAN
    observer: bool = True
    plant: Vehicle | None = None

    def __post_init__(self) -> None:
        bad = [n for n in self.names if n not in CONTROLLER_NAMES]
        if bad or not self.names:
            raise ConfigError(
                f"controllers {list(self.names)}: expected a non-empty subset of {list(CONTROLLER_NAMES)}"
            )

    def factories(self, max_obstacles: int = 0) -> dict[str, ControllerFactory]:
        """name -> ``f(horizon) -> Controller``.

        Args:
            max_obstacles: obstacles the controllers must handle. NMPC supports
                them only with IPOPT, so with obstacles every NMPC flies as
                ``nmpc_ipopt`` (named so in the results).
        """
        out: dict[str, ControllerFactory] = {}
        for name in self.names:
            if name == "dkmpc":
                out[name] = DkmpcFactory(
                    self.model_path,
                    self.dkmpc,
                    obstacles=bool(max_obstacles),
                    integral=self.integral,
                    vehicle=self.plant or self.vehicle,
                    observer=self.observer,
                )
            elif name.startswith("nmpc_"):
                if max_obstacles:
                    nmpc = {**self.nmpc, "max_obstacles": int(max_obstacles)}
                    out["nmpc_ipopt"] = NmpcFactory(
                        "ipopt", nmpc, integral=self.integral, vehicle=self.vehicle, observer=self.observer
                    )
                else:
                    solver = name.removeprefix("nmpc_")
                    out[name] = NmpcFactory(
                        solver, self.nmpc, integral=self.integral, vehicle=self.vehicle, observer=self.observer
                    )
            else:
                out[name] = Se3Factory(self.vehicle)
        return out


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
    ) -> None:
        from dkmpc.koopman.io import load_numpy_model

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
        from dkmpc.control.presets import preset_pilot

        return preset_pilot(
            self.model,
            horizon,
            self.preset,
            self.vehicle,
            self.overrides,
            integral=self.integral,
            observer=self.observer,
        )


class NmpcFactory:
    """``f(horizon) -> Pilot`` of NMPC with ``solver`` ``"ipopt"`` or ``"fast"`` on the nominal model, with
    integral action (:data:`~dkmpc.control.presets.NMPC_INTEGRAL`) unless ``integral=False`` and DK-MPC's
    disturbance observer (:data:`~dkmpc.control.presets.OBSERVER`) unless ``observer=False``."""

    uses_horizon = True

    def __init__(
        self,
        solver: str,
        overrides: Mapping[str, Any] | None = None,
        *,
        integral: bool = True,
        vehicle: Vehicle = PELICAN,
        observer: bool = True,
    ) -> None:
        self.solver = solver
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

        cfg = NMPCConfig(**{**self.overrides, "horizon": int(horizon), "solver": self.solver})
        nmpc = NMPC(self.vehicle, config=cfg)
        ctrl: Controller = nmpc
        if self.observer:
            ctrl = DisturbanceRejection(nmpc, nmpc, AccelerationObserver(OBSERVER, nmpc.dt_s))
        if not self.integral:
            return Pilot(ctrl)
        return Pilot(IntegralAction(ctrl, NMPC_INTEGRAL, nmpc.u_min, nmpc.u_max))


class Se3Factory:
    """``f(horizon) -> Pilot`` of RotorPy's geometric controller (feed-forward on; the horizon is ignored)."""

    uses_horizon = False

    def __init__(self, vehicle: Vehicle = PELICAN) -> None:
        self.vehicle = vehicle

    def __call__(self, horizon: int) -> Pilot:
        from dkmpc.control.classic.se3 import SE3Controller

        return Pilot(SE3Controller(self.vehicle, feedforward=True))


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
