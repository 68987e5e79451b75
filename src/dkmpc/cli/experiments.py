"""``dkmpc stabilize|track|moving-target|avoid|sweep|robustness|demo|reproduce``."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

from dkmpc.cli import args as a
from dkmpc.cli.data import add_force
from dkmpc.cli.outputs import claim_output
from dkmpc.cli.pilots import (
    DEFAULT_CONTROLLERS,
    add_pilot_settings,
    add_runner,
    add_vehicle_flag,
    believed_vehicle,
    controller_names,
    controller_spec,
    ray_address,
    warn_flown_model_moments,
)
from dkmpc.cli.world import add_conditions_flag, add_horizons_flag, add_plant_flag, add_world_flags, plant_spec
from dkmpc.errors import ConfigError
from dkmpc.experiments.setup import AVOID_MAX_OBSTACLES, CONTROLLER_NAMES, ControllerSpec, PlantSpec

#: What a task writes into its output folder.
TASK_PATTERNS = ("metrics.json", "*.png")
#: What the robustness sweep writes into its output folder.
ROBUSTNESS_PATTERNS = ("metrics.json", "report.md", "*.png")
#: What the demo writes into its output folder.
DEMO_PATTERNS = ("report.md", "report.html", "summary.json", "data/*", "models/*", "evaluate/**/*", "tasks/**/*")
#: The built-in paths of ``track --path`` (experiments.track.PATH_SIZES_M).
PATH_NAMES = ("circle", "figure_eight", "helix", "lissajous")


def _track_paths(s: str) -> list[str] | str:
    """``track --path``: built-in path names (a list) or a CSV reference file (its path: a name that ends in
    ``.csv``, holds a folder separator or exists)."""
    names = all(part.strip() in PATH_NAMES for part in s.split(","))
    if not names and (s.strip().lower().endswith(".csv") or os.sep in s or Path(s).exists()):
        return s
    return a.name_list(PATH_NAMES)(s)


def _emit(args: argparse.Namespace, metrics: dict, what: str = "metrics.json") -> int:
    from dkmpc.experiments.common import jsonable

    if getattr(args, "json", False):
        print(json.dumps(jsonable(metrics)))
    else:
        print(f"wrote {args.out}/{what} and {len(metrics.get('figures', []))} figure(s)", file=sys.stderr)
    return 0


def _track(args: argparse.Namespace, ctrl, plant, out, dur: dict, common: dict) -> dict:
    from dkmpc.experiments import track

    refs = None
    if isinstance(args.path, str):
        if args.speed_m_s is not None or args.radius_m is not None:
            raise ConfigError(
                f"--path {args.path} flies the CSV as it is; --speed-m-s and --radius-m are for the built-in paths"
            )
        from dkmpc.sim.references import from_csv

        refs = {Path(args.path).stem: from_csv(args.path)}
    named = {"paths": tuple(args.path)} if isinstance(args.path, list) else {}
    if args.speed_m_s is not None:
        named["speed_m_s"] = args.speed_m_s
    if args.radius_m is not None:
        named["size_m"] = args.radius_m
    return track.track(ctrl, plant, out, horizon=args.horizon, references=refs, **named, **dur, **common)


def _warn_beyond_envelope(demand: dict, spec: ControllerSpec) -> None:
    """One line on stderr per path that asks for more tilt than DK-MPC's soft tilt limit allows."""
    shared = spec.shared_tilt_rad()
    limit = shared[0] if shared is not None else spec.tilt_limits_rad()["dkmpc"]
    vehicle = spec.plant or spec.vehicle
    for name, d in demand.items():
        if d["peak_tilt_rad"] > limit:
            print(
                f"warning: {name} asks for {math.degrees(d['peak_tilt_rad']):.0f} deg of tilt (peak speed "
                f"{d['peak_speed_m_s']:.2f} m/s, acceleration {d['peak_accel_m_s2']:.1f} m/s^2); DK-MPC's soft tilt "
                f"limit for {vehicle.name} is {math.degrees(limit):.0f} deg, so it will cut the turns",
                file=sys.stderr,
            )


def cmd_task(args: argparse.Namespace) -> int:
    from dkmpc.experiments import avoid, moving_target, stabilize, sweep

    # the controllers and the plant first: a refused combination leaves no output behind
    vehicle = believed_vehicle(args, controller_names(args))
    spec = controller_spec(args, vehicle)
    ctrl = spec.factories(max_obstacles=AVOID_MAX_OBSTACLES if args.command == "avoid" else 0)
    plant = plant_spec(args, vehicle).factory()
    reference = args.path if isinstance(getattr(args, "path", None), str) and args.command == "track" else None
    out = claim_output(
        args.out, inputs=[args.model, reference, args.residual_model], force=args.force, folder_patterns=TASK_PATTERNS
    )
    if len(spec.names) > 1:
        print(f"note: {spec.envelope_note()}", file=sys.stderr)
    warn_flown_model_moments(ctrl)
    common = {"seed": args.seed, "progress": not getattr(args, "json", False)}
    # --duration-s overrides each task's own default length
    dur = {"duration_s": args.duration_s} if args.duration_s else {}
    if args.command == "stabilize":
        # the run is one hold per set-point: --duration-s is split evenly over them
        hold = {"hold_s": args.duration_s / len(stabilize.DEFAULT_TARGETS)} if args.duration_s else {}
        m = stabilize.stabilize(ctrl, plant, out, horizon=args.horizon, **hold, **common)
    elif args.command == "track":
        m = _track(args, ctrl, plant, out, dur, common)
        if "dkmpc" in ctrl:
            _warn_beyond_envelope(m["demand"], spec)
        warn_range(m)
        if args.json and len(ctrl) == 1 and len(m["paths"]) == 1:
            # one controller on one path: print that run's metrics object
            (only,) = m["paths"].values()
            (metrics,) = only.values()
            return _emit(args, metrics) or solver_status(m)
    elif args.command == "moving-target":
        m = moving_target.moving_target(ctrl, plant, out, horizon=args.horizon, **dur, **common)
    elif args.command == "avoid":
        m = avoid.avoid(ctrl, plant, out, horizon=args.horizon, **dur, **common)
    else:
        extra = {"speed_m_s": args.speed_m_s} if args.speed_m_s is not None else {}
        m = sweep.sweep(
            ctrl,
            plant,
            out,
            horizons=tuple(args.horizons),
            path=args.path,
            backend=args.backend,
            workers=args.workers or 1,
            address=ray_address(args),
            **extra,
            **dur,
            **common,
        )
    if args.command != "track":
        warn_range(m)
    return _emit(args, m) or solver_status(m)


def warn_range(m: dict) -> None:
    """One line on stderr per run that flew beyond its model's training range."""
    from dkmpc.experiments.common import range_warnings

    for line in range_warnings(m):
        print(f"warning: {line}", file=sys.stderr)


#: The exit status of a task whose run finished but whose solver failed past the stated share.
EXIT_SOLVER_FAILED = 3


def solver_status(m: dict) -> int:
    """One line on stderr per run whose solver failed past the share; the exit status it makes (0 or 3)."""
    from dkmpc.experiments.common import solver_warnings

    lines = solver_warnings(m)
    for line in lines:
        print(f"error: {line}", file=sys.stderr)
    return EXIT_SOLVER_FAILED if lines else 0


def cmd_robustness(args: argparse.Namespace) -> int:
    from dkmpc.experiments.robustness import robustness

    names = controller_names(args)
    spec = controller_spec(args, believed_vehicle(args, names))  # refused here: no output left behind
    factories = spec.factories()  # the model files read and checked against the vehicles before any output
    inputs = [args.model, args.residual_model]
    out = claim_output(args.out, inputs=inputs, force=args.force, folder_patterns=ROBUSTNESS_PATTERNS)
    if len(names) > 1:
        print(f"note: {spec.envelope_note()}", file=sys.stderr)
    warn_flown_model_moments(factories)
    m = robustness(
        out,
        conditions=args.conditions,
        scenarios=args.scenarios,
        controllers=names,
        horizons=args.horizons,
        seeds=args.seeds,
        seed=args.seed,
        duration_s=args.duration_s,
        base=PlantSpec(vehicle=spec.plant or spec.vehicle),
        pilots=spec,
        backend=args.backend,
        workers=args.workers,
        address=ray_address(args),
        progress=True,
    )
    return _emit(args, m, "metrics.json, report.md")


def cmd_demo(args: argparse.Namespace) -> int:
    from dkmpc.experiments.demo import DemoConfig, run_demo

    out = claim_output(args.out, force=args.force, folder_patterns=DEMO_PATTERNS)
    cfg = (
        DemoConfig.reproduce()
        if args.command == "reproduce"
        else DemoConfig.demo(shipped_model=getattr(args, "shipped_model", False))
    )
    run_demo(out, cfg, seed=args.seed)
    print(f"report: {out}/report.md and {out}/report.html", file=sys.stderr)
    return 0


def _add_robustness(subparsers, names) -> None:
    from dkmpc.experiments.robustness import DEFAULT_CONDITIONS, DEFAULT_HORIZONS, DEFAULT_SCENARIOS, SCENARIOS

    text = "Monte Carlo sweep: conditions x scenarios x controllers x horizons x seeds"
    p = subparsers.add_parser("robustness", help=text, description=text)
    add_conditions_flag(p, DEFAULT_CONDITIONS)
    p.add_argument(
        "--scenarios",
        type=a.name_list(SCENARIOS),
        default=list(DEFAULT_SCENARIOS),
        help=f"comma-separated subset of {','.join(SCENARIOS)} (default {','.join(DEFAULT_SCENARIOS)})",
    )
    p.add_argument(
        "--controllers",
        type=names,
        default=list(DEFAULT_CONTROLLERS),
        help=f"comma-separated subset of {','.join(CONTROLLER_NAMES)} (default {','.join(DEFAULT_CONTROLLERS)})",
    )
    add_horizons_flag(p, DEFAULT_HORIZONS)
    p.add_argument(
        "--seeds", type=a.int_at_least(1, 1000, "seeds"), default=3, help="seeds per random condition (default 3)"
    )
    p.add_argument("--seed", type=a.seed, default=0, help="the first seed (default 0)")
    p.add_argument(
        "--duration-s",
        type=a.duration_s,
        default=None,
        help="every scenario's length [s] (default hover 10, steps 20, circle 12)",
    )
    p.add_argument("--model", default=None, help="DK-MPC model file (default: the shipped model)")
    add_plant_flag(p)
    add_pilot_settings(p)
    add_vehicle_flag(p)
    add_runner(p, "the CPU count")
    p.add_argument("--out", required=True, help="output folder for metrics.json, report.md and figures")
    add_force(p)
    p.set_defaults(func=cmd_robustness)


def add_commands(subparsers) -> None:
    """Register the experiment subcommands."""
    helps = {
        "stabilize": "fly raw position/yaw set-point steps",
        "track": "track smooth paths or a CSV reference (t_s,px,py,pz[,yaw])",
        "moving-target": "follow a target whose future is unknown",
        "avoid": "reach a goal while moving spheres cross the path",
        "sweep": "R2 and time per step versus horizon",
    }
    names = a.name_list(CONTROLLER_NAMES)
    for name, text in helps.items():
        p = subparsers.add_parser(name, help=text, description=text)
        p.add_argument("--model", default=None, help="DK-MPC model file (default: the shipped model)")
        p.add_argument(
            "--controllers",
            type=names,
            default=None,
            help=f"comma-separated subset of {','.join(CONTROLLER_NAMES)} (default {','.join(DEFAULT_CONTROLLERS)})",
        )
        if name == "track":
            p.add_argument(
                "--path",
                type=_track_paths,
                default=None,
                metavar="NAMES|FILE.csv",
                help=f"built-in path(s), comma-separated: {','.join(PATH_NAMES)} (default circle,figure_eight,"
                "helix), or a CSV reference t_s,px,py,pz[,yaw] flown as it is",
            )
        if name in ("track", "sweep"):
            p.add_argument(
                "--speed-m-s",
                type=a.float_above(0.0, 20.0, unit="m/s"),
                default=None,
                help="speed along the built-in paths [m/s] (default 1)",
            )
        if name == "track":
            p.add_argument(
                "--radius-m",
                type=a.float_above(0.0, 100.0, unit="m"),
                default=None,
                help="size of the built-in paths [m]: the circle's and helix's radius (default 1), the "
                "figure-eight's half-width (1.5), the Lissajous' x/y amplitude (1.2)",
            )
        if name == "sweep":
            p.add_argument("--path", choices=PATH_NAMES, default="circle", help="the path flown (default circle)")
            add_horizons_flag(p, (5, 10, 15, 20, 25))
            add_runner(p, "1: step times measured alone")
        else:
            p.add_argument("--horizon", type=a.horizon, default=10, help="MPC horizon [steps] (1..200, default 10)")
        p.add_argument("--duration-s", type=a.duration_s, default=None, help="run length [s] (task default)")
        add_pilot_settings(p)
        add_vehicle_flag(p)
        add_world_flags(p)
        p.add_argument("--seed", type=a.seed, default=0, help="seeds the gusts and the sensor noise (default 0)")
        p.add_argument("--out", required=True, help="output folder for metrics.json and figures")
        if name != "sweep":  # a sweep's many runs are read from its metrics.json
            p.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
        add_force(p)
        p.set_defaults(func=cmd_task)
    _add_robustness(subparsers, names)
    for name, text in (
        ("demo", "the main job: data, training, evaluation, every task, report"),
        ("reproduce", "the paper's results at full size: paper and default presets"),
    ):
        p = subparsers.add_parser(name, help=text, description=text)
        p.add_argument("--out", default=f"out/{name}")
        if name == "demo":
            p.add_argument("--shipped-model", action="store_true", help="fly the shipped model instead of training")
        p.add_argument("--seed", type=a.seed, default=0)
        add_force(p)
        p.set_defaults(func=cmd_demo)
