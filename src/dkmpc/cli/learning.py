"""``dkmpc learning``: DK-MPC and NMPC's learned residual against nominal and oracle NMPC on drawn vehicles."""

from __future__ import annotations

import argparse
import sys

from dkmpc.cli import args as a
from dkmpc.cli.data import add_force
from dkmpc.cli.outputs import claim_output
from dkmpc.cli.pilots import add_runner, ray_address
from dkmpc.cli.world import add_conditions_flag, add_horizons_flag
from dkmpc.errors import ConfigError

#: What the experiment writes into its output folder.
LEARNING_PATTERNS = ("metrics.json", "plan.json", "report.md", "*.png", "data/*", "models/*")


def _plan(args: argparse.Namespace):
    """The :class:`~dkmpc.experiments.learning.LearningPlan` of the flags (``--set dkmpc.F=V`` / ``residual.F=V``:
    training settings of the two learners)."""
    from dkmpc.control.nmpc.residual import ResidualConfig
    from dkmpc.experiments.learning import LearningPlan
    from dkmpc.koopman.config import preset
    from dkmpc.plant.profiles import vehicle_profile

    settings: dict[str, dict] = {"dkmpc": {}, "residual": {}}
    for key, value in a.settings(args.set).items():
        part, dot, name = key.partition(".")
        if not dot or part not in settings or not name:
            raise ConfigError(f"--set {key}: expected dkmpc.FIELD (a training config field) or residual.FIELD")
        settings[part][name] = value
    try:
        preset("default").replace(**settings["dkmpc"])
        ResidualConfig().replace(**settings["residual"])
    except ConfigError as exc:
        raise ConfigError(f"--set: {exc}") from None
    return LearningPlan(
        profile=vehicle_profile(args.vehicle),
        seeds=tuple(range(args.seed, args.seed + args.seeds)),
        minutes=tuple(args.minutes),
        speeds_m_s=tuple(args.speeds_m_s),
        paths=tuple(args.paths),
        conditions=tuple(args.conditions),
        horizons=tuple(args.horizons),
        dkmpc_settings=tuple(settings["dkmpc"].items()),
        residual_settings=tuple(settings["residual"].items()),
    )


def cmd_learning(args: argparse.Namespace) -> int:
    from dkmpc.experiments.learning import learning

    plan = _plan(args)  # a refused plan leaves no output behind
    out = claim_output(args.out, force=args.force, folder_patterns=LEARNING_PATTERNS)
    learning(out, plan, backend=args.backend, workers=args.workers, address=ray_address(args), progress=True)
    print(f"wrote {out}/metrics.json, {out}/report.md and the figures", file=sys.stderr)
    return 0


def add_commands(subparsers) -> None:
    """Register ``dkmpc learning``."""
    from dkmpc.experiments.learning import (
        DEFAULT_CONDITIONS,
        DEFAULT_HORIZONS,
        DEFAULT_MINUTES,
        DEFAULT_PATHS,
        DEFAULT_SPEEDS_M_S,
        PATH_SIZES_M,
    )

    text = (
        "does learning pay on vehicles unlike their profile: DK-MPC and NMPC with a learned residual, trained on "
        "each drawn vehicle's flights, against nominal and oracle NMPC"
    )
    p = subparsers.add_parser("learning", help=text, description=text)
    p.add_argument("--vehicle", default="pelican", help="the profile the vehicles are drawn around (default pelican)")
    p.add_argument(
        "--seeds", type=a.int_at_least(1, 100, "vehicles"), default=3, help="vehicles drawn, one per seed (default 3)"
    )
    p.add_argument("--seed", type=a.seed, default=0, help="the first seed (default 0)")
    p.add_argument(
        "--minutes",
        type=a.number_list(a.float_above(0.0, 600.0, unit="min")),
        default=list(DEFAULT_MINUTES),
        help=f"minutes of each vehicle's flights to learn from (default {','.join(f'{m:g}' for m in DEFAULT_MINUTES)})",
    )
    p.add_argument(
        "--speeds-m-s",
        type=a.number_list(a.float_above(0.0, 10.0, unit="m/s")),
        default=list(DEFAULT_SPEEDS_M_S),
        help="peak speeds [m/s] (default 0.5 to 4 by 0.5)",
    )
    p.add_argument(
        "--paths",
        type=a.name_list(tuple(PATH_SIZES_M)),
        default=list(DEFAULT_PATHS),
        help=f"paths, comma-separated (default {','.join(DEFAULT_PATHS)}; sizes {PATH_SIZES_M} m)",
    )
    add_conditions_flag(p, DEFAULT_CONDITIONS)
    add_horizons_flag(p, DEFAULT_HORIZONS)
    p.add_argument(
        "--set",
        type=a.setting,
        action="append",
        metavar="KEY=VALUE",
        help="a training setting of the learners, repeatable: dkmpc.FIELD=VALUE (DK-MPC's config, e.g. "
        "dkmpc.epochs=5) or residual.FIELD=VALUE (the residual's, e.g. residual.epochs=10)",
    )
    add_runner(p, "the CPU count")
    p.add_argument("--out", required=True, help="output folder: metrics.json, report.md, figures, data/, models/")
    add_force(p)
    p.set_defaults(func=cmd_learning)
