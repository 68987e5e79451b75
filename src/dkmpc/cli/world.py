"""The world flags of the ``dkmpc`` tasks (wind, gusts, mismatch, sensors, delays) and the
:class:`~dkmpc.experiments.setup.PlantSpec` they set."""

from __future__ import annotations

import argparse

from dkmpc.cli import args as a
from dkmpc.errors import ConfigError
from dkmpc.experiments.setup import MAX_GUST_M_S, MAX_SCALE, MAX_WIND_M_S, MIN_SCALE, PlantSpec
from dkmpc.plant.profiles import PELICAN, vehicle_profile
from dkmpc.plant.vehicle import Vehicle
from dkmpc.sim.sensors import SensorModel
from dkmpc.sim.world import MAX_DELAY_STEPS

#: The world flags' PlantSpec fields.
SCALE_FLAGS = {
    "mass_scale": "--mass-scale",
    "inertia_scale": "--inertia-scale",
    "thrust_scale": "--thrust-scale",
    "torque_scale": "--torque-scale",
    "motor_tau_scale": "--motor-tau-scale",
    "drag_scale": "--drag-scale",
}


def sensor_noise(s: str) -> SensorModel:
    """``--sensor-noise``: none, nominal or the standard deviations (:meth:`SensorModel.parse`)."""
    try:
        return SensorModel.parse(s)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(f"{exc}; or one of none, nominal") from None


def plant_vehicle(args: argparse.Namespace) -> Vehicle | None:
    """``--plant``: the vehicle the plant simulates, where it is given."""
    return vehicle_profile(args.plant) if getattr(args, "plant", None) else None


def plant_spec(args: argparse.Namespace, vehicle: Vehicle = PELICAN) -> PlantSpec:
    """The world the world flags of ``args`` describe, around ``--plant`` (else the nominal ``vehicle``)."""
    vehicle = plant_vehicle(args) or vehicle
    wind = tuple(args.wind_m_s) if args.wind_m_s else (0.0, 0.0, 0.0)
    try:
        return PlantSpec(
            vehicle=vehicle,
            aero=not args.no_aero,
            wind_m_s=wind,  # type: ignore[arg-type]
            gusts_sigma_m_s=args.gusts,
            sensors=args.sensor_noise,
            act_delay_steps=args.delay_steps,
            meas_delay_steps=args.meas_delay_steps,
            **{field: getattr(args, field) for field in SCALE_FLAGS},
        )
    except ConfigError as exc:
        raise ConfigError(f"{'/'.join(SCALE_FLAGS.values())}: {exc}") from None


def add_world_flags(p: argparse.ArgumentParser) -> None:
    """The flags that set the world a task flies in (PlantSpec)."""
    g = p.add_argument_group("the world (true plant, wind, sensors, delays; the controllers stay nominal)")
    g.add_argument(
        "--plant",
        default=None,
        metavar="VEHICLE",
        help="the vehicle simulated (a profile name or a .toml file, aerodynamics included); --vehicle stays "
        "what NMPC and SE3 believe (default: the plant), DK-MPC's model must be of the plant",
    )
    g.add_argument(
        "--wind-m-s",
        type=a.number_list(a.float_in(-MAX_WIND_M_S, MAX_WIND_M_S, "m/s"), 3),
        default=None,
        help="mean wind vx,vy,vz [m/s]",
    )
    g.add_argument(
        "--gusts",
        type=a.float_in(0.0, MAX_GUST_M_S, "m/s"),
        default=0.0,
        metavar="SIGMA",
        help="Dryden gust intensity about the mean wind [m/s] (default 0: none)",
    )
    for field, flag in SCALE_FLAGS.items():
        what = field.removesuffix("_scale").replace("_", " ")
        g.add_argument(
            flag,
            dest=field,
            type=a.float_in(MIN_SCALE, MAX_SCALE),
            default=1.0,
            metavar="S",
            help=f"true {what} over nominal (default 1)",
        )
    g.add_argument(
        "--sensor-noise",
        type=sensor_noise,
        default=SensorModel(),
        metavar="none|nominal|p,att,v,rates",
        help="sensor noise: none (default), nominal (1 cm, 0.5 deg, 2 cm/s, 1 deg/s) or the standard "
        "deviations p,att,v,rates[,rotors] in m, deg, m/s, deg/s, rad/s",
    )
    delay = a.int_at_least(0, MAX_DELAY_STEPS, "steps")
    g.add_argument(
        "--delay-steps",
        type=delay,
        default=0,
        metavar="K",
        help="actuation delay [steps]: the plant applies the command of K steps ago",
    )
    g.add_argument(
        "--meas-delay-steps",
        type=delay,
        default=0,
        metavar="K",
        help="measurement delay [steps]: the controller sees the measurement of K steps ago",
    )
    g.add_argument("--no-aero", action="store_true", help="turn RotorPy's aerodynamics off")
