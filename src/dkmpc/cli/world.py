"""The world of the ``dkmpc`` tasks: ``--plant`` (the vehicle simulated) and ``--condition`` / ``--world``
(wind, gusts, mismatch, sensors, delays: a condition name or a TOML world file), and the
:class:`~dkmpc.experiments.setup.PlantSpec` they set."""

from __future__ import annotations

import argparse

from dkmpc.errors import ConfigError, DkmpcError
from dkmpc.experiments.conditions import GRAMMAR, Condition
from dkmpc.experiments.setup import PlantSpec
from dkmpc.plant.profiles import PELICAN, vehicle_profile
from dkmpc.plant.vehicle import Vehicle


def condition(s: str) -> Condition:
    """``--condition``: a condition name (``wind6+mass+20``) or a ``.toml`` world file."""
    try:
        return Condition.from_toml(s) if s.strip().lower().endswith(".toml") else Condition.parse(s)
    except DkmpcError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def condition_list(s: str) -> list[str]:
    """``--conditions``: comma-separated condition names, each checked (no files: a sweep names its worlds)."""
    from dkmpc.experiments.conditions import parse_conditions

    try:
        return [c.name for c in parse_conditions(s)]
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_conditions_flag(p: argparse.ArgumentParser, default: tuple[str, ...]) -> None:
    """``--conditions NAME,...`` (robustness, learning)."""
    p.add_argument(
        "--conditions",
        type=condition_list,
        default=list(default),
        help=f"comma-separated conditions, e.g. calm,wind6,mass+20,wind6+mass+20,gusts2,noise,delay2,noaero "
        f"(default {','.join(default)})",
    )


def add_horizons_flag(p: argparse.ArgumentParser, default: tuple[int, ...]) -> None:
    """``--horizons H,...`` (sweep, robustness, learning)."""
    from dkmpc.cli import args as a

    p.add_argument(
        "--horizons",
        type=a.number_list(a.horizon),
        default=list(default),
        help=f"comma-separated horizons [steps] (each 1..{a.MAX_HORIZON}; default {','.join(map(str, default))})",
    )


def plant_vehicle(args: argparse.Namespace) -> Vehicle | None:
    """``--plant``: the vehicle the plant simulates, where it is given."""
    return vehicle_profile(args.plant) if getattr(args, "plant", None) else None


def plant_spec(args: argparse.Namespace, vehicle: Vehicle = PELICAN) -> PlantSpec:
    """The world ``--condition`` describes, around ``--plant`` (else the nominal ``vehicle``)."""
    base = PlantSpec(vehicle=plant_vehicle(args) or vehicle)
    cond: Condition | None = getattr(args, "condition", None)
    try:
        return cond.apply(base) if cond is not None else base
    except ConfigError as exc:
        raise ConfigError(f"--condition: {exc}") from None


def add_plant_flag(p: argparse.ArgumentParser) -> None:
    """``--plant VEHICLE``."""
    p.add_argument(
        "--plant",
        default=None,
        metavar="VEHICLE",
        help="the vehicle simulated (a profile name or a .toml file, aerodynamics included); --vehicle stays "
        "what NMPC and SE3 believe (default: the plant), DK-MPC's model must be of the plant",
    )


def add_world_flags(p: argparse.ArgumentParser) -> None:
    """The flags that set the world a task flies in (PlantSpec)."""
    g = p.add_argument_group("the world (true plant, wind, sensors, delays; the controllers stay nominal)")
    add_plant_flag(g)  # type: ignore[arg-type]
    g.add_argument(
        "--condition",
        "--world",
        type=condition,
        default=None,
        metavar="NAME|FILE.toml",
        help=f"the world flown in: a condition name, {GRAMMAR} (wind6+mass+20, gusts2+noise, drag+200+tau+100, "
        "noaero), or a TOML world file of PlantSpec fields (docs/GUIDE.md); default calm",
    )
