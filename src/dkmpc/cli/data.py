"""``dkmpc data ...``: simulate, convert, info and plot flight logs."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from dkmpc.cli import args as a
from dkmpc.cli.outputs import claim_output
from dkmpc.data.loaders import flight_format, load_flights, save_flights
from dkmpc.data.summary import summarize
from dkmpc.errors import ConfigError, DataFormatError
from dkmpc.fileio import save_figure

#: What ``data convert`` writes into a folder, and ``data plot`` into its output folder.
#: The most flights, and samples in all, ``data simulate`` writes (1e7 samples: about 2 GB in memory).
MAX_SIM_FLIGHTS = 100_000
MAX_SIM_SAMPLES = 10_000_000
#: The strongest wind ``data simulate`` draws [m/s].
MAX_WIND_M_S = 30.0
CSV_PATTERNS = ("flight_*.csv",)
PLOT_PATTERNS = ("*.png",)


def _human(info: dict[str, Any]) -> str:
    lines = [
        f"{info['source'] or ''}  [{info['format']}]",
        f"  flights   {info['flights']}  "
        f"({info['samples_per_flight_min']}..{info['samples_per_flight_max']} samples each)",
        f"  samples   {info['samples']}  at dt = {info['dt_s']:g} s, {info['duration_s'] / 60:.2f} min in total",
    ]
    if info.get("vehicle"):
        lines.append(f"  vehicle   {info['vehicle']}")
    if info["angle_unit_detected"] is not None:
        lines.append(f"  angles    stored in {info['angle_unit_detected']} (detected), shown in rad")
    if info.get("segments", {}).get("per_log"):
        seg = info["segments"]
        lines.append(f"  segments  {seg['count']} airborne, from {len(seg['per_log'])} log(s)")
    if info.get("position_source"):
        lines.append(f"  position  {info['position_source']}")
    if info.get("dropouts"):
        lines.append(f"  dropouts  {len(info['dropouts'])} (rotor-speed samples lost; see --json)")
    if info.get("empty_reason"):
        lines.append(f"  empty     {info['empty_reason']}")
        return "\n".join(lines)
    lines.append(f"  rotor speeds measured: {'yes' if info['has_rotor_speeds'] else 'no'}")
    lines.append(f"  {'channel':<8}{'min':>12}{'max':>12}")
    for n, lo, hi in zip(info["state_names"], info["state_min"], info["state_max"]):
        lines.append(f"  {n:<8}{lo:>12.4g}{hi:>12.4g}")
    unit = info.get("input_unit") or "rad/s"
    source = info.get("input_source", "commanded")
    for n, lo, hi in zip(info["input_names"], info["input_min"], info["input_max"]):
        lines.append(f"  {n:<8}{lo:>12.4g}{hi:>12.4g}   ({source}, {unit})")
    return "\n".join(lines)


def _read(args: argparse.Namespace, path: str, *, allow_empty: bool = False) -> Any:
    """``load_flights`` with the command's ``--vehicle`` and, for a Pelican ``.mat``, its options."""
    return _read_judged(args, path, allow_empty=allow_empty)[0]


def _read_judged(args: argparse.Namespace, path: str, *, allow_empty: bool = False) -> tuple[Any, dict | None]:
    """:func:`_read`, and the input paths :func:`warn_vehicle` judged on the way (``None``: none)."""
    opts: dict[str, Any] = {}
    fmt = "csv-mapped" if args.mapping else flight_format(path)
    if fmt == "pelican-mat":
        opts = {"angle_unit": args.angle_unit, "motors": args.motors, "align": args.align}
    elif fmt == "ulog":
        opts = {"require_valid": not args.keep_invalid_position}
    fs = load_flights(path, vehicle=args.vehicle, allow_empty=allow_empty, mapping=args.mapping, **opts)
    return fs, warn_vehicle(fs, str(path))


def warn_vehicle(fs: Any, source: str | None = None, vehicle: Any = None) -> dict[str, Any] | None:
    """One line on stderr per sign that the flights are not their vehicle's: ``meta["vehicle_check"]``, and
    the moments and the collective thrust the logs identify against ``vehicle``'s, else the vehicle the set names
    (:func:`input_paths`; the lines of :func:`~dkmpc.koopman.identifiability.moment_warning` and
    :func:`~dkmpc.koopman.identifiability.collective_warning`, added to ``meta["vehicle_check"]``).

    Returns:
        The :func:`input_paths` it judged (``None``: no vehicle, no flights).
    """
    import numpy as np

    from dkmpc.koopman.identifiability import collective_warning, moment_warning

    paths = input_paths(fs, vehicle, source)
    if paths is not None:
        name, moments = paths["vehicle"], paths["moments"]
        checks = moment_warning(None if moments is None else np.asarray(moments), name, source)
        checks += collective_warning(paths["collective_commands"], paths["collective_measured"], name, source)
        fs.meta["vehicle_check"] = list(fs.meta.get("vehicle_check") or []) + checks
    for line in fs.meta.get("vehicle_check") or []:
        print(f"warning: {line}", file=sys.stderr)
    return paths


def cmd_simulate(args: argparse.Namespace) -> int:
    from dkmpc.plant.profiles import vehicle_profile
    from dkmpc.sim.datagen import simulate_flights

    samples = args.flights * round(args.duration_s / 0.01)
    if samples > MAX_SIM_SAMPLES:
        raise ConfigError(
            f"--flights {args.flights} x --duration-s {args.duration_s:g} is {samples:.3g} samples at 100 Hz; "
            f"expected at most {MAX_SIM_SAMPLES:.0e} (about 2 GB): write several files"
        )
    vehicle = vehicle_profile(args.vehicle)
    out = claim_output(args.out, force=args.force)
    kwargs: dict[str, Any] = {"progress": True, "vehicle": vehicle}
    if args.wind_m_s is not None:
        kwargs["wind_max_m_s"] = args.wind_m_s
    if args.workers is not None:
        kwargs["workers"] = args.workers
    if args.sequential:
        kwargs["batched"] = False
    fs = simulate_flights(args.flights, args.duration_s, args.seed, **kwargs)
    path = fs.save(out)
    redrawn = fs.meta.get("redrawn", [])
    note = ""
    if redrawn:
        why = sorted({str(r["reason"]).split(" (")[0] for r in redrawn})
        note = f"; {len(redrawn)} crashed path(s) redrawn ({', '.join(why)})"
    print(f"wrote {path}: {len(fs)} flights, {fs.samples} samples{note}", file=sys.stderr)
    return 0


def cmd_convert(args: argparse.Namespace) -> int:
    folder = None if args.output.lower().endswith((".npz", ".csv", ".mat")) else CSV_PATTERNS
    claim_output(
        args.output, inputs=[args.input, args.mapping], force=args.force, folder_patterns=folder, flag="OUTPUT"
    )
    fs = _read(args, args.input)
    out = save_flights(fs, args.output)
    print(f"wrote {out}: {len(fs)} flights, {fs.samples} samples", file=sys.stderr)
    return 0


def input_paths(fs: Any, vehicle: Any = None, source: str | None = None) -> dict[str, Any] | None:
    """What the flights identify of the input paths of ``vehicle``, else of the vehicle they name
    (:mod:`dkmpc.koopman.identifiability`): ``{"vehicle", "moments" (roll, pitch, yaw over the vehicle's, or
    ``None``), "collective_measured", "collective_commands" (over the hover linearisation's, or ``None``)}``;
    ``None`` for a set without a vehicle or without flights."""
    from dkmpc.data.loaders import stored_vehicle
    from dkmpc.koopman.identifiability import collective_gain, moment_gains

    stored = fs.meta.get("vehicle")
    if vehicle is None and stored is not None:
        vehicle = stored_vehicle(stored, source or "data")
    if vehicle is None or not len(fs):
        return None
    gains = moment_gains(fs, vehicle)
    return {
        "vehicle": vehicle.name,
        "moments": None if gains is None else [float(g) for g in gains],
        "collective_measured": collective_gain(fs, vehicle, measured=True),
        "collective_commands": collective_gain(fs, vehicle, measured=False),
    }


def _paths_line(paths: dict[str, Any]) -> str | None:
    """The human line of :func:`input_paths` (``None`` where nothing was judged)."""
    from dkmpc.koopman.identifiability import gains_text

    said = []
    if paths["moments"] is not None:
        said.append(f"moments {gains_text(paths['moments'])} of {paths['vehicle']}'s")
    col = [(k, paths[f"collective_{k}"]) for k in ("measured", "commands") if paths[f"collective_{k}"] is not None]
    if col:
        said.append(
            "collective " + ", ".join(f"{100 * g:.0f} % ({k})" for k, g in col) + " of the hover linearisation's"
        )
    return f"  input paths  {'; '.join(said)}" if said else None


def cmd_info(args: argparse.Namespace) -> int:
    fmt = "csv-mapped" if args.mapping else flight_format(args.file)
    fs, paths = _read_judged(args, args.file, allow_empty=True)
    info = summarize(fs, fmt, str(args.file))
    info["input_paths"] = paths
    if args.json:
        print(json.dumps(info))
        return 0
    text = _human(info)
    line = None if info["input_paths"] is None or info.get("empty_reason") else _paths_line(info["input_paths"])
    print(text if line is None else f"{text}\n{line}")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from dkmpc.plots.data_plots import data_figures

    out = claim_output(args.out, inputs=[args.file], force=args.force, folder_patterns=PLOT_PATTERNS)
    fs = _read(args, args.file)
    if len(fs) == 0:
        raise DataFormatError(f"{args.file}: holds no flights")
    out.mkdir(parents=True, exist_ok=True)
    for stem, fig in data_figures(fs, max_flights=args.max_flights).items():
        path = save_figure(fig, out / f"{stem}.png", dpi=args.dpi)
        print(f"wrote {path}", file=sys.stderr)
    return 0


def _add_pelican_flags(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("Pelican .mat options")
    g.add_argument(
        "--angle-unit",
        choices=("auto", "rad", "deg"),
        default="auto",
        help="unit of Euler in the .mat (default: detected)",
    )
    g.add_argument(
        "--motors",
        choices=("cmd", "measured"),
        default="cmd",
        help="inputs u from Motors_CMD (default) or measured Motors",
    )
    g.add_argument(
        "--align",
        choices=("truncate", "pad"),
        default="truncate",
        help="Vel/pqr of len-1: drop the last sample (default) or repeat their last row",
    )


def _add_vehicle_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--keep-invalid-position",
        action="store_true",
        help="PX4 ULog: keep position samples the estimator flags invalid (dropped by default)",
    )
    p.add_argument(
        "--vehicle",
        default=None,
        help="vehicle that flew the log: a profile name or a .toml file. Maps a ULog's motor commands to "
        "rotor speeds (without it they stay normalised 0..1) and a Crazyflie log's PWM (default crazyflie); "
        "recorded in files that name none",
    )


def _add_mapping_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--mapping",
        default=None,
        metavar="MAP.toml",
        help="read a CSV (or a folder of them) of another layout through this mapping file (docs/GUIDE.md)",
    )


def add_force(p: argparse.ArgumentParser) -> None:
    """The ``--force`` flag of a command that writes files."""
    p.add_argument("--force", action="store_true", help="replace an existing output (its stale files are removed)")


def add_commands(subparsers) -> None:
    """Register ``dkmpc data {simulate,convert,info,plot}``."""
    data = subparsers.add_parser("data", help="flight logs: simulate, convert, inspect, plot")
    sub = data.add_subparsers(dest="data_command", metavar="ACTION")
    sub.required = True

    p = sub.add_parser("simulate", help="fly the true plant on random excitation paths and log flights")
    p.add_argument(
        "--flights", type=a.int_at_least(1, MAX_SIM_FLIGHTS, "flights"), required=True, help="number of flights written"
    )
    p.add_argument(
        "--duration-s",
        type=a.float_above(0.02, a.MAX_DURATION_S, unit="s"),
        required=True,
        help="duration of each flight [s]",
    )
    p.add_argument("--seed", type=a.seed, default=0, help="random seed (default 0)")
    p.add_argument("--out", required=True, help="output .npz file")
    p.add_argument(
        "--vehicle", default="pelican", help="vehicle flown: a profile name or a .toml file (default pelican)"
    )
    p.add_argument(
        "--wind-m-s", type=a.float_in(0.0, MAX_WIND_M_S, "m/s"), default=None, help="maximum wind speed [m/s]"
    )
    p.add_argument("--workers", type=a.workers, default=None, help="parallel worker processes (default min(2, CPUs))")
    p.add_argument(
        "--sequential",
        action="store_true",
        help="one RotorPy plant and SE3 controller per flight (the reference the batched default equals to round-off)",
    )
    add_force(p)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser(
        "convert", help="convert flight logs (.ulg, Crazyflie uSD, .mat, .csv, CSV folder, .npz) to .npz or CSV"
    )
    p.add_argument("input", help="PX4 .ulg, Crazyflie uSD log or folder, Pelican .mat, .csv, folder of .csv, or .npz")
    p.add_argument("output", help=".npz, .csv (one flight) or a folder for one CSV per flight")
    _add_pelican_flags(p)
    _add_vehicle_flag(p)
    _add_mapping_flag(p)
    add_force(p)
    p.set_defaults(func=cmd_convert)

    p = sub.add_parser("info", help="summarise a flight log file")
    p.add_argument("file", help=".npz, .ulg, Crazyflie uSD log or folder, Pelican .mat, .csv or folder of .csv")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    _add_pelican_flags(p)
    _add_vehicle_flag(p)
    _add_mapping_flag(p)
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("plot", help="write PNG figures of a flight log file")
    p.add_argument("file", help=".npz, .ulg, Crazyflie uSD log or folder, Pelican .mat, .csv or folder of .csv")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--max-flights", type=a.int_at_least(1, 100, "flights"), default=3, help="flights in the time plots (default 3)"
    )
    p.add_argument("--dpi", type=a.dpi, default=110, help="figure resolution (20..1200, default 110)")
    _add_pelican_flags(p)
    _add_vehicle_flag(p)
    _add_mapping_flag(p)
    add_force(p)
    p.set_defaults(func=cmd_plot)
