"""What the tasks fly and how, from the command line: the controllers (``--controllers``, ``--model``),
what they believe (``--vehicle``) and the settings (``--set``), and where the runs go (``--backend``,
``--workers``)."""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from typing import Any

from dkmpc.cli import args as a
from dkmpc.cli.world import plant_vehicle
from dkmpc.errors import ConfigError
from dkmpc.experiments.setup import ENVELOPES, ControllerSpec
from dkmpc.plant.profiles import PELICAN, vehicle_profile
from dkmpc.plant.vehicle import Vehicle

DEFAULT_CONTROLLERS = ("dkmpc", "nmpc_fast", "se3")


def controller_names(args: argparse.Namespace) -> list[str]:
    """``--controllers``, else the default comparison."""
    return list(args.controllers or DEFAULT_CONTROLLERS)


#: The ``--set`` keys of the tasks beside ``dkmpc.FIELD`` and ``nmpc.FIELD``.
PILOT_SWITCHES = ("integral", "observer", "envelope")


def pilot_settings(pairs) -> dict[str, Any]:
    """``--set`` of a task: ``integral``, ``observer`` (true/false), ``envelope`` (shared/own, the tilt
    limits: :attr:`~dkmpc.experiments.setup.ControllerSpec.envelope`), ``dkmpc.FIELD`` (a
    :class:`~dkmpc.control.dkmpc.latent_config.LatentMPCConfig` field) and ``nmpc.FIELD`` (an
    :class:`~dkmpc.control.nmpc.NMPCConfig` field), checked here: a bad one is refused before any work.

    Returns:
        ``{"integral": bool, "observer": bool, "envelope": str, "dkmpc": {...}, "nmpc": {...}}``.

    Raises:
        ConfigError: an unknown key or a value its config refuses.
    """
    given = a.settings(pairs)
    out: dict[str, Any] = {"integral": True, "observer": True, "envelope": "shared", "dkmpc": {}, "nmpc": {}}
    for key, value in given.items():
        part, dot, field = key.partition(".")
        if key == "envelope":
            if value not in ENVELOPES:
                raise ConfigError(f"--set envelope={value!r}: expected one of {', '.join(ENVELOPES)}")
            out[key] = value
        elif not dot and key in PILOT_SWITCHES:
            if not isinstance(value, bool):
                raise ConfigError(f"--set {key}={value!r}: expected true or false")
            out[key] = value
        elif dot and part in ("dkmpc", "nmpc") and field:
            out[part][field] = value
        else:
            raise ConfigError(
                f"--set {key}: unknown; expected {', '.join(PILOT_SWITCHES)}, dkmpc.FIELD or nmpc.FIELD "
                "(the fields of LatentMPCConfig and NMPCConfig, docs/CONTROL.md)"
            )
    if out["dkmpc"]:
        from dkmpc.control.dkmpc.latent_config import LatentMPCConfig

        _check_fields("dkmpc", LatentMPCConfig, out["dkmpc"])
    if out["nmpc"]:
        from dkmpc.control.nmpc import NMPCConfig

        _check_fields("nmpc", NMPCConfig, out["nmpc"])
    return out


def _check_fields(part: str, config: type, values: dict[str, Any]) -> None:
    """Build ``config`` from ``values`` alone, so an unknown field or a refused value is said now; ``none`` is
    ``None`` for a field that may be ``None`` and is not text (``dkmpc.governor_distance_m=none``: no governor)."""
    fields = {f.name: str(f.type) for f in dataclasses.fields(config) if f.name not in ("horizon", "solver")}
    names = list(fields)
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise ConfigError(f"--set {part}.{unknown[0]}: unknown; expected one of {part}.{{{','.join(names)}}}")
    for key, value in values.items():
        kind = fields[key]
        if isinstance(value, str) and value.lower() == "none" and "None" in kind and "str" not in kind:
            values[key] = None
        elif isinstance(value, str) and kind.split(" | ")[0] in ("float", "int"):
            raise ConfigError(f"--set {part}.{key}={value!r}: expected a number ({kind})")
    try:
        config(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})
    except (ConfigError, TypeError, ValueError) as exc:
        raise ConfigError(f"--set {part}.*: {exc}") from None


def warn_model_moments(model: Any, path: str) -> None:
    """A warning on stderr where a DK-MPC model's own moments disagree with its vehicle's
    (:func:`~dkmpc.koopman.identifiability.model_moment_mismatch`): said before a task flies it."""
    from dkmpc.koopman.identifiability import model_moment_mismatch

    for line in model_moment_mismatch(model, path):
        print(f"warning: {line}", file=sys.stderr)


def warn_flown_model_moments(factories: dict[str, Any]) -> None:
    """:func:`warn_model_moments` for the model the DK-MPC factory among ``factories`` has loaded (if any)."""
    from dkmpc.experiments.factories import DkmpcFactory

    f = factories.get("dkmpc")
    if isinstance(f, DkmpcFactory):
        warn_model_moments(f.model, f.model_path)


def believed_vehicle(args: argparse.Namespace, names: list[str]) -> Vehicle:
    """``--vehicle``, else ``--plant``, else the DK-MPC model's own vehicle when DK-MPC flies, else the Pelican."""
    if getattr(args, "vehicle", None):
        return vehicle_profile(args.vehicle)
    if getattr(args, "plant", None):
        return vehicle_profile(args.plant)
    if "dkmpc" in names:
        from dkmpc.experiments.setup import model_vehicle, shipped_model_path
        from dkmpc.koopman.io import load_numpy_model

        own = model_vehicle(load_numpy_model(args.model or shipped_model_path()))
        if own is not None:
            return own
    return PELICAN


def controller_spec(args: argparse.Namespace, vehicle: Vehicle = PELICAN) -> ControllerSpec:
    """The :class:`ControllerSpec` of a task's flags: the names, the model files, ``--set`` and what the
    controllers believe (``vehicle``) apart from what flies (``--plant``)."""
    s = pilot_settings(args.set)
    return ControllerSpec(
        names=tuple(controller_names(args)),
        model_path=args.model,
        dkmpc=s["dkmpc"],
        nmpc=s["nmpc"],
        integral=s["integral"],
        vehicle=vehicle,
        observer=s["observer"],
        plant=plant_vehicle(args),
        envelope=s["envelope"],
        residual_model=getattr(args, "residual_model", None),
    )


def ray_address(args: argparse.Namespace) -> str | None:
    """The Ray cluster a ``--backend ray`` run joins: Ray's own ``RAY_ADDRESS`` (none: a local Ray)."""
    return os.environ.get("RAY_ADDRESS") or None if args.backend == "ray" else None


def add_runner(p: argparse.ArgumentParser, default_workers: str) -> None:
    from dkmpc.experiments.runner import BACKENDS

    p.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help="local processes (default) or a Ray cluster ('pip install dkmpc[ray]')",
    )
    p.add_argument(
        "--workers",
        type=a.workers,
        default=None,
        help=f"local processes, or the CPUs of a local Ray (default {default_workers}); --backend ray joins the "
        "cluster at RAY_ADDRESS where it is set",
    )


def add_vehicle_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--vehicle",
        default=None,
        help="the vehicle flown (plant and controllers): a profile name or a .toml file (default: the DK-MPC "
        "model's own vehicle, else pelican); a model of another vehicle is refused",
    )


def add_pilot_settings(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--set",
        type=a.setting,
        action="append",
        metavar="KEY=VALUE",
        help="a controller setting, repeatable: integral=false or observer=false (DK-MPC and NMPC both fly "
        "without it; on by default), envelope=own (each controller its own tilt limit; default shared: all "
        "the tightest), dkmpc.FIELD=VALUE or nmpc.FIELD=VALUE (a field of LatentMPCConfig or "
        "NMPCConfig, e.g. dkmpc.r_rate=0.1 or nmpc.r_input=2)",
    )
    p.add_argument(
        "--residual-model",
        default=None,
        metavar="FILE",
        help="the acceleration residual nmpc_residual flies (from 'dkmpc train --preset nmpc-residual'; learned "
        "on the model of the vehicle NMPC believes)",
    )
