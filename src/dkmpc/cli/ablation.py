"""``dkmpc ablation``: from the ``paper`` preset to ``default``, one change at a time, open and closed loop."""

from __future__ import annotations

import argparse
import sys

from dkmpc.cli import args as a
from dkmpc.cli.data import add_force
from dkmpc.cli.outputs import claim_output
from dkmpc.cli.pilots import add_runner, ray_address
from dkmpc.cli.world import add_horizons_flag
from dkmpc.errors import ConfigError

#: What the experiment writes into its output folder.
ABLATION_PATTERNS = ("metrics.json", "plan.json", "report.md", "*.png", "data/*", "models/*")


def _plan(args: argparse.Namespace):
    from dkmpc.experiments.ablation import AblationPlan, ladder_configs

    overrides = tuple(a.settings(args.set).items())
    try:
        ladder_configs(overrides)
    except ConfigError as exc:
        raise ConfigError(f"--set: {exc}") from None
    return AblationPlan(
        flights=args.flights,
        test_flights=args.test_flights,
        flight_s=args.flight_s,
        seed=args.seed,
        steps=tuple(args.steps),
        horizons=tuple(args.horizons),
        path=args.path,
        speed_m_s=args.speed_m_s,
        run_s=args.duration_s,
        overrides=overrides,
    )


def cmd_ablation(args: argparse.Namespace) -> int:
    from dkmpc.experiments.ablation import ablation

    plan = _plan(args)  # a refused plan leaves no output behind
    out = claim_output(args.out, force=args.force, folder_patterns=ABLATION_PATTERNS)
    ablation(out, plan, backend=args.backend, workers=args.workers, address=ray_address(args), progress=True)
    print(f"wrote {out}/report.md, {out}/metrics.json and {out}/ablation.png", file=sys.stderr)
    return 0


def add_commands(subparsers) -> None:
    """Register ``dkmpc ablation``."""
    from dkmpc.experiments.ablation import STEP_KEYS
    from dkmpc.experiments.track import PATH_SIZES_M

    text = "the paper's recipe explained: from the paper preset to default, one change at a time, open and closed loop"
    p = subparsers.add_parser("ablation", help=text, description=text)
    p.add_argument(
        "--flights", type=a.int_at_least(3, 1000, "flights"), default=20, help="training flights (default 20)"
    )
    p.add_argument(
        "--test-flights",
        type=a.int_at_least(1, 1000, "flights"),
        default=6,
        help="judged flights, simulated with the next seed (default 6)",
    )
    p.add_argument(
        "--flight-s",
        type=a.float_above(2.0, 600.0, inclusive=True, unit="s"),
        default=40.0,
        help="length of each simulated flight [s] (default 40)",
    )
    p.add_argument("--seed", type=a.seed, default=0, help="data, split and training seed (default 0)")
    p.add_argument(
        "--steps",
        type=a.name_list(STEP_KEYS),
        default=list(STEP_KEYS),
        help=f"a subset of the ladder, in its order (default all: {','.join(STEP_KEYS)})",
    )
    add_horizons_flag(p, (10, 25))
    p.add_argument("--path", choices=sorted(PATH_SIZES_M), default="helix", help="the path flown (default helix)")
    p.add_argument(
        "--speed-m-s", type=a.float_above(0.0, 10.0, unit="m/s"), default=1.0, help="the path's speed (default 1)"
    )
    p.add_argument("--duration-s", type=a.duration_s, default=12.0, help="each flight's length [s] (default 12)")
    p.add_argument(
        "--set",
        type=a.setting,
        action="append",
        metavar="KEY=VALUE",
        help="a training setting given to every step alike, repeatable (e.g. epochs=2 for a quick run)",
    )
    add_runner(p, "the CPU count")
    p.add_argument("--out", required=True, help="output folder: report.md, metrics.json, ablation.png, data/, models/")
    add_force(p)
    p.set_defaults(func=cmd_ablation)
