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
from typing import Any

from dkmpc.errors import ConfigError
from dkmpc.experiments.common import ControllerFactory, World
from dkmpc.experiments.factories import (  # noqa: F401 (re-exported: the factories' names where experiments look)
    SHIPPED_MODEL,
    DkmpcFactory,
    NmpcFactory,
    Se3Factory,
    dkmpc_factory,
    model_vehicle,
    nmpc_factory,
    se3_factory,
    shipped_model_path,
)
from dkmpc.plant.profiles import PELICAN
from dkmpc.plant.rotorpy_plant import RotorPyPlant
from dkmpc.plant.vehicle import Vehicle
from dkmpc.plant.wind import ConstantWind, DrydenGusts, WindField
from dkmpc.sim.sensors import SensorModel
from dkmpc.sim.world import SignalChain

#: Controller names an experiment accepts.
CONTROLLER_NAMES = ("dkmpc", "nmpc_fast", "nmpc_ipopt", "nmpc_residual", "se3")
#: How a comparison sets the controllers' tilt limits (:attr:`ControllerSpec.envelope`).
ENVELOPES = ("shared", "own")
#: Obstacle slots the controllers get in the avoid task (its scenarios have at most 3 spheres).
AVOID_MAX_OBSTACLES = 3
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
        envelope: ``"shared"``: every controller flies the same tilt limit, the tightest of the
            controllers' own (:meth:`tilt_limits_rad`, :meth:`shared_tilt_rad`); ``"own"``: DK-MPC its
            vehicle's (:func:`~dkmpc.control.presets.tilt_limit_rad`), NMPC the same rule on the vehicle it
            believes, SE3 none (RotorPy's).
        tilt_rad: the tilt limit every controller flies, given (a comparison across several specs, as
            ``dkmpc learning`` makes); ``None``: from ``envelope``.
        residual_model: the learned acceleration residual ``nmpc_residual`` flies
            (:mod:`dkmpc.control.nmpc.residual`; its vehicle must be ``vehicle``).
    """

    names: Sequence[str] = ("dkmpc", "nmpc_fast", "se3")
    model_path: str | None = None
    dkmpc: Mapping[str, Any] = field(default_factory=dict)
    nmpc: Mapping[str, Any] = field(default_factory=dict)
    integral: bool = True
    vehicle: Vehicle = PELICAN
    observer: bool = True
    plant: Vehicle | None = None
    envelope: str = "shared"
    tilt_rad: float | None = None
    residual_model: str | None = None

    def __post_init__(self) -> None:
        bad = [n for n in self.names if n not in CONTROLLER_NAMES]
        if bad or not self.names:
            raise ConfigError(
                f"controllers {list(self.names)}: expected a non-empty subset of {list(CONTROLLER_NAMES)}"
            )
        if self.envelope not in ENVELOPES:
            raise ConfigError(f"envelope {self.envelope!r}: expected one of {list(ENVELOPES)}")
        if self.tilt_rad is not None and not 0.0 < self.tilt_rad < math.pi / 2:
            raise ConfigError(f"tilt_rad = {self.tilt_rad!r}; expected a tilt in (0, pi/2) rad")
        if "nmpc_residual" in self.names and not self.residual_model:
            raise ConfigError(
                "nmpc_residual needs its residual model (--residual-model FILE; train it with "
                "'dkmpc train --preset nmpc-residual')"
            )

    def tilt_limits_rad(self) -> dict[str, float]:
        """Each MPC's own tilt limit [rad] (:func:`~dkmpc.control.presets.tilt_limit_rad`): DK-MPC's from the
        vehicle it flies (the plant's), NMPC's from the vehicle it believes; SE3 has none of its own."""
        from dkmpc.control.presets import tilt_limit_rad

        own = {"dkmpc": tilt_limit_rad(self.plant or self.vehicle)}
        own.update({n: tilt_limit_rad(self.vehicle) for n in self.names if n.startswith("nmpc_")})
        return {n: v for n, v in own.items() if n in self.names}

    def shared_tilt_rad(self) -> tuple[float, str] | None:
        """The tilt limit every controller flies with the ``shared`` envelope [rad] and whose it is (the
        tightest of :meth:`tilt_limits_rad`; SE3 alone: its vehicle's rule), ``None`` with ``own``; the given
        ``tilt_rad`` where there is one."""
        if self.tilt_rad is not None:
            return self.tilt_rad, "given"
        if self.envelope != "shared":
            return None
        from dkmpc.control.presets import tilt_limit_rad

        own = self.tilt_limits_rad() or {"se3": tilt_limit_rad(self.vehicle)}
        name = min(own, key=lambda n: (own[n], n))
        return own[name], name

    def envelope_note(self) -> str:
        """One line saying which tilt limit the controllers fly and where it comes from."""
        shared = self.shared_tilt_rad()
        if shared is None:
            own = ", ".join(f"{n} {math.degrees(v):.0f} deg" for n, v in self.tilt_limits_rad().items())
            return f"each controller flies its own tilt limit ({own or 'none'}; SE3 none)"
        tilt, whose = shared
        if whose == "given":
            return f"every controller flies the given tilt limit of {math.degrees(tilt):.0f} deg ({tilt:.3f} rad)"
        vehicle = (self.plant or self.vehicle) if whose == "dkmpc" else self.vehicle
        return (
            f"every controller flies a tilt limit of {math.degrees(tilt):.0f} deg ({tilt:.3f} rad): {whose}'s, the "
            f"tightest, from {vehicle.name}'s thrust-to-weight of {vehicle.thrust_to_weight:.2f}"
        )

    def factories(self, max_obstacles: int = 0) -> dict[str, ControllerFactory]:
        """name -> ``f(horizon) -> Controller``.

        Args:
            max_obstacles: obstacles the controllers must handle. NMPC supports
                them only with IPOPT, so with obstacles every NMPC flies as
                ``nmpc_ipopt`` (named so in the results).
        """
        shared = self.shared_tilt_rad()
        tilt = shared[0] if shared is not None else None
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
                    tilt_rad=tilt,
                )
            elif name.startswith("nmpc_"):
                nmpc = {**self.nmpc, "max_obstacles": int(max_obstacles)} if max_obstacles else dict(self.nmpc)
                residual = self.residual_model if name == "nmpc_residual" else None
                solver = "ipopt" if max_obstacles else "fast" if residual else name.removeprefix("nmpc_")
                out[name if residual else f"nmpc_{solver}"] = NmpcFactory(
                    solver,
                    nmpc,
                    integral=self.integral,
                    vehicle=self.vehicle,
                    observer=self.observer,
                    tilt_rad=tilt,
                    residual_model=residual,
                )
            else:
                out[name] = Se3Factory(self.vehicle, tilt_rad=tilt)
        return out
