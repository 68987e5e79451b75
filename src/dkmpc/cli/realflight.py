"""``dkmpc realflight``: fly a model learned from real Crazyflie logs on the simulated Crazyflie."""

from __future__ import annotations

import argparse
import json
import sys

from dkmpc.cli import args as a
from dkmpc.cli.data import add_force
from dkmpc.cli.outputs import claim_output
from dkmpc.cli.pilots import warn_model_moments

#: What the command writes into its output folder.
PATTERNS = ("metrics.json", "*.png")
#: The paths it flies (:data:`dkmpc.experiments.realflights.PATHS`, named here to keep ``--help`` light).
PATH_NAMES = ("hover", "circle", "figure_eight")


def _realflight(args: argparse.Namespace) -> int:
    from dkmpc.cli.experiments import warn_range
    from dkmpc.experiments.common import jsonable
    from dkmpc.experiments.realflights import fly_real_model
    from dkmpc.koopman.io import load_numpy_model

    out = claim_output(args.out, inputs=[args.model], force=args.force, folder_patterns=PATTERNS)
    warn_model_moments(load_numpy_model(args.model), str(args.model))
    m = fly_real_model(
        args.model,
        out,
        horizon=args.horizon,
        paths=tuple(args.paths),
        duration_s=args.duration_s,
        se3=not args.no_se3,
        progress=not args.json,
    )
    warn_range(m)
    if args.json:
        print(json.dumps(jsonable(m)))
        return 0
    for path, per in m["paths"].items():
        for name, r in per.items():
            crash = f"  crashed: {r['crash_reason']}" if r["crashed"] else ""
            print(
                f"{path:<13}{name:<7}R2 {r['r2_position']:.5f}  RMSE {100 * r['rmse_position_m']:.2f} cm  "
                f"offset {100 * r['steady_offset_m']:.2f} cm{crash}"
            )
    print(f"wrote {out}/metrics.json and {len(m['figures'])} figure(s)", file=sys.stderr)
    return 0


def add_commands(subparsers) -> None:
    """Register ``dkmpc realflight``."""
    text = "fly a model trained on Crazyflie logs on RotorPy's Crazyflie: hover, circle, figure-eight"
    p = subparsers.add_parser("realflight", help=text, description=text)
    p.add_argument("--model", required=True, help="a model file trained on (brushed or brushless) Crazyflie flights")
    p.add_argument("--horizon", type=a.horizon, default=10, help="DK-MPC horizon [steps] (1..200, default 10)")
    p.add_argument(
        "--paths",
        type=a.name_list(PATH_NAMES),
        default=list(PATH_NAMES),
        help=f"comma-separated subset of {','.join(PATH_NAMES)} (default all)",
    )
    p.add_argument("--duration-s", type=a.duration_s, default=12.0, help="length of each path [s] (default 12)")
    p.add_argument("--no-se3", action="store_true", help="do not fly RotorPy's SE3 controller beside it")
    p.add_argument("--out", required=True, help="output folder for metrics.json and figures")
    p.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    add_force(p)
    p.set_defaults(func=_realflight)
