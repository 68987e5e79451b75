"""``dkmpc train``, ``dkmpc evaluate``, ``dkmpc model info``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from dkmpc.cli import args as a
from dkmpc.cli.data import add_force, warn_vehicle
from dkmpc.cli.outputs import claim_output
from dkmpc.data.windows import SPLIT_RULES
from dkmpc.errors import ConfigError
from dkmpc.fileio import read_input_text
from dkmpc.koopman.config import PRESETS, KoopmanConfig, preset

#: The ``train --preset`` that learns NMPC's acceleration residual instead of a Koopman model.
RESIDUAL_PRESET = "nmpc-residual"
#: What ``evaluate`` writes into its output folder.
EVALUATE_PATTERNS = ("metrics.json", "*.png")


def resolve_config(args: argparse.Namespace) -> KoopmanConfig:
    """The preset, updated by ``--config FILE`` (JSON or TOML, nested or flat), then by ``--set``, ``--seed``
    and ``--split``."""
    cfg = preset(args.preset)
    if args.config:
        cfg = _apply_config_file(cfg, Path(args.config))
    changes = a.settings(args.set)
    current = {**cfg.to_dict()["model"], **cfg.to_dict()["train"]}
    for key, value in changes.items():
        if isinstance(current.get(key), list) and not isinstance(value, list):
            changes[key] = [value]  # hidden=128: one layer
    for flag, key, value in (("--seed", "seed", args.seed), ("--split", "split_rule", args.split)):
        if value is not None:
            if key in changes:
                raise ConfigError(f"{flag} and --set {key} both set {key}; give one")
            changes[key] = value
    try:
        return cfg.replace(**changes) if changes else cfg
    except ConfigError as exc:
        raise ConfigError(f"--set: {exc}") from None


def _read_config_file(path: Path):
    """The content of ``--config``: a JSON file, or TOML where its name ends in ``.toml``."""
    import tomllib

    text = read_input_text(path, "config file")
    try:
        return tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        kind = "TOML" if path.suffix.lower() == ".toml" else "JSON"
        raise ConfigError(f"--config {path}: not a readable {kind} config ({exc})") from None


def _apply_config_file(cfg: KoopmanConfig, path: Path) -> KoopmanConfig:
    """``cfg`` updated by the JSON or TOML config file at ``path``."""
    loaded = _read_config_file(path)
    try:
        return KoopmanConfig.from_dict(loaded, base=cfg)
    except ConfigError as exc:
        raise ConfigError(f"--config {path}: {exc}") from None


def _residual_config(args: argparse.Namespace):
    """``--preset nmpc-residual``'s :class:`~dkmpc.control.nmpc.residual.ResidualConfig`: ``--config``,
    ``--set``, ``--seed`` over the defaults."""
    from dataclasses import asdict

    from dkmpc.control.nmpc.residual import ResidualConfig

    if args.split is not None:
        raise ConfigError("--split is for the Koopman presets; the residual holds whole flights out (val_fraction)")
    changes: dict = {}
    if args.config:
        path = Path(args.config)
        loaded = _read_config_file(path)
        if not isinstance(loaded, dict):
            raise ConfigError(f"--config {path}: a config must be an object of fields")
        changes.update(loaded)
    given = a.settings(args.set)
    if args.seed is not None:
        if "seed" in given:
            raise ConfigError("--seed and --set seed both set seed; give one")
        given["seed"] = args.seed
    changes.update(given)
    base = ResidualConfig()
    if isinstance(changes.get("hidden"), int):
        changes["hidden"] = [changes["hidden"]]  # hidden=32: one layer
    try:
        return base.replace(**{k: tuple(v) if isinstance(v, list) else v for k, v in changes.items()})
    except ConfigError as exc:
        raise ConfigError(f"--set/--config: {exc}; the fields: {list(asdict(base))}") from None


def _train_residual(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    cfg = _residual_config(args)
    if args.show_config:
        print(json.dumps({**asdict(cfg), "hidden": list(cfg.hidden)}, indent=2))
        return 0
    if not args.data or not args.out:
        raise ConfigError("train needs --data FILE and --out FILE (or --show-config)")
    out = claim_output(args.out, inputs=[args.data], force=args.force)
    from dkmpc.control.nmpc.residual import fit_residual, save_residual
    from dkmpc.data.loaders import load_flights
    from dkmpc.koopman.fit import data_vehicle
    from dkmpc.plant.profiles import vehicle_profile

    fs = load_flights(args.data)
    believed = vehicle_profile(args.vehicle) if args.vehicle else data_vehicle(fs)
    model = fit_residual(fs, believed, cfg)
    path = save_residual(out, model)
    r = model.report
    print(
        f"learned NMPC's acceleration residual on {believed.name}'s {cfg.nmpc_model} model from {r['flights']} flights "
        f"({r['samples']} samples): held-out RMSE {r['val_rmse_model_m_s2']:.3g} -> "
        f"{r['val_rmse_with_residual_m_s2']:.3g} m/s^2; wrote {path} (fly it: --controllers nmpc_residual "
        f"--residual-model {path})"
    )
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    if args.preset == RESIDUAL_PRESET:
        return _train_residual(args)
    cfg = resolve_config(args)
    if args.show_config:
        print(json.dumps(cfg.to_dict(), indent=2))
        return 0
    if not args.data or not args.out:
        raise ConfigError("train needs --data FILE and --out MODEL (or --show-config)")
    if args.resume and not args.checkpoint:
        raise ConfigError("--resume needs --checkpoint FILE, the checkpoint to resume from")
    out = claim_output(args.out, inputs=[args.data, args.checkpoint], force=args.force)
    if args.checkpoint and not args.resume:
        claim_output(args.checkpoint, inputs=[args.data, args.out], force=args.force, flag="--checkpoint")
    from dkmpc.data.loaders import load_flights
    from dkmpc.data.plausibility import vehicle_mismatch
    from dkmpc.koopman.fit import fit_from_flights
    from dkmpc.koopman.io import save_model
    from dkmpc.koopman.train import resolve_device
    from dkmpc.plant.profiles import vehicle_profile

    resolve_device(args.device)  # no CUDA where it is asked for: say so before the data is read

    fs = load_flights(args.data)
    vehicle = vehicle_profile(args.vehicle) if args.vehicle else None
    if vehicle is not None and not fs.meta.get("vehicle"):
        fs.meta["vehicle_check"] = vehicle_mismatch(fs, vehicle, source=str(args.data))
    warn_vehicle(fs, str(args.data), vehicle)
    fit = fit_from_flights(
        fs,
        cfg,
        vehicle=vehicle,
        checkpoint=args.checkpoint,
        resume=args.resume,
        progress=not args.no_progress,
        device=args.device,
    )
    r = fit.result
    if r.resumed_from_epoch:
        print(f"resumed from epoch {r.resumed_from_epoch} of {cfg.train.epochs} ({args.checkpoint})", file=sys.stderr)
    path = save_model(
        out,
        fit.model,
        training=cfg.train,
        history=r.history,
        extra_meta={"preset": args.preset, "data_file": str(args.data)},
    )
    print(
        f"trained {args.preset} on {len(fit.train)} flights ({len(fit.val)} val, {len(fit.test)} test held out) "
        f"in {r.train_time_s:.1f} s ({r.samples_per_s:.0f} windows/s on {r.device}); best epoch {r.best_epoch}, "
        f"val loss {r.best_val:.4g}; wrote {path}"
    )
    sel = fit.model.meta.get("kinematics_selection")
    if sel:
        vals = ", ".join(f"{n} {v:.4g}" for n, v in sel["best_val"].items())
        print(f"position rows: {sel['chosen']} (validation loss {vals}; select_kinematics)")
    if r.polish:
        pol = r.polish
        print(
            f"polish of A, B ({pol['evaluations']} loss evaluations, {pol['time_s']:.1f} s): validation prediction "
            f"loss {pol['val_loss_before']:.4g} -> {pol['val_loss_after']:.4g}, "
            f"{'kept' if pol['kept'] else 'dropped (worse)'}"
        )
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from dkmpc.experiments.evaluation import evaluate_model_file

    out = claim_output(
        args.out,
        inputs=[args.model, args.data, args.baseline_data],
        force=args.force,
        folder_patterns=EVALUATE_PATTERNS,
    )
    metrics = evaluate_model_file(
        args.model, args.data, out, horizons=args.horizons, stride=args.stride, baseline_data=args.baseline_data
    )
    for line in metrics.get("warnings", []):
        print(f"warning: {line}", file=sys.stderr)
    if args.json:
        print(json.dumps(metrics))
    else:
        print(format_table(metrics))
        print(f"test set: {metrics['test_set']}; baselines fitted on {metrics['baseline_set']}")
        print(f"wrote {out}/metrics.json and figures")
    return 0


def format_table(metrics: dict) -> str:
    """Position / attitude RMSE per model and horizon as a plain-text table."""
    hs = metrics["horizons"]
    lines = [
        "model          "
        + "".join(f"{'pos@' + str(h):>11}" for h in hs)
        + "".join(f"{'att@' + str(h):>11}" for h in hs)
    ]
    for name, m in metrics["models"].items():
        cells = [
            f"{v:11.4g}" if v is not None else f"{'diverged':>11}"
            for v in m["position_rmse_m"] + m["attitude_rmse_rad"]
        ]
        lines.append(f"{name:<15}" + "".join(cells))
    return "\n".join(lines) + "\n(position RMSE [m], attitude RMSE [rad], per horizon in steps)"


def cmd_model_info(args: argparse.Namespace) -> int:
    from dkmpc.koopman.io import model_info

    info = model_info(args.model)
    if args.json:
        print(json.dumps(info))
        return 0
    c, v = info["config"]["model"], info["vehicle"]
    print(
        f"{info['path']}: deep Koopman model (format {info['format']} v{info['format_version']}, "
        f"dkmpc {info['package_version']})"
    )
    print(f"  latent {info['latent_dim']}, state {info['state_dim']} ({', '.join(info['state_names'])})")
    print(
        f"  state_inclusive={c['state_inclusive']} hover_origin={c['hover_origin']} "
        f"trig_inputs={c['trig_inputs']} thrust_features={c['thrust_features']} "
        f"kinematic_rows={c['kinematic_rows']} heading_frame={c['heading_frame']} hidden={c['hidden']} "
        f"activation={c['activation']}, {info['parameters']} parameters"
    )
    print(f"  dt {info['dt_s']} s, spectral radius of A {info['spectral_radius']:.6f}")
    hover = ", ".join(f"{w:.1f}" for w in v["hover_input_rad_s"])
    print(
        f"  vehicle {v['name']}: hover input [{hover}] rad/s, motor time constant {v['motor_tau_s']} s, "
        f"rotor speeds {v['u_min_rad_s'][0]:.1f}..{v['u_max_rad_s'][0]:.1f} rad/s"
    )
    train = info["config"]["train"]
    if train:
        print(
            f"  trained with {train.get('optimizer', 'adam')} (lr {train.get('lr')}, {train.get('epochs')} epochs, "
            f"batch {train.get('batch_size')})"
        )
    meta = info["meta"]
    for key in ("preset", "data_fingerprint", "data_file", "train_time_s", "best_epoch"):
        if key in meta:
            print(f"  {key}: {meta[key]}")
    if "kinematics_selection" in meta:
        sel = meta["kinematics_selection"]
        print(f"  position rows: {sel['chosen']}, chosen on validation loss {sel['best_val']}")
    gains = info["moment_gains"]
    if gains is not None:
        said = ", ".join(f"{a} {100 * g:.0f} %" for a, g in zip(("roll", "pitch", "yaw"), gains))
        print(f"  moments: {said} of {v['name']}'s (one step from hover)")
    for line in info.get("moment_warnings", []):
        print(f"warning: {line}", file=sys.stderr)
    return 0


def add_commands(subparsers) -> None:
    """Register ``dkmpc train``, ``dkmpc evaluate`` and ``dkmpc model info``."""
    p = subparsers.add_parser("train", help="train a deep Koopman model on flight logs")
    p.add_argument("--data", help="flight logs (.npz, Pelican .mat, .csv or a folder of .csv)")
    p.add_argument(
        "--preset",
        choices=[*sorted(PRESETS), RESIDUAL_PRESET],
        default="default",
        help="configuration (default: default); nmpc-residual learns NMPC's acceleration residual instead of a "
        "Koopman model (its --vehicle: the vehicle NMPC believes, default the data's)",
    )
    p.add_argument(
        "--config",
        metavar="FILE",
        help="a JSON or TOML file of config fields overriding the preset (flat, or in [model] and [train])",
    )
    p.add_argument(
        "--set",
        type=a.setting,
        action="append",
        metavar="KEY=VALUE",
        help="one config field overriding the preset and --config, by its name (--show-config lists them): "
        "--set epochs=5 --set hidden=128,128 --set lr=1e-3; repeatable",
    )
    p.add_argument("--seed", type=a.seed, default=None, help="the seed of the split, the weights and the batches")
    p.add_argument(
        "--split",
        choices=SPLIT_RULES,
        default=None,
        help="how the test data are held out: random (whole logs, seeded), speed (the fastest logs: train slow, "
        "judge fast) or time (the last part of every flight: for one long log); override split_rule",
    )
    p.add_argument("--vehicle", default=None, help="the vehicle that flew the data, where the file does not say")
    p.add_argument("--out", help="model file to write")
    p.add_argument("--checkpoint", help="checkpoint file written after every epoch")
    p.add_argument("--resume", action="store_true", help="resume from --checkpoint (which must exist)")
    p.add_argument("--no-progress", action="store_true", help="no progress report")
    p.add_argument(
        "--device",
        choices=("cpu", "cuda", "auto"),
        default="cpu",
        help="train on the CPU (default), a CUDA GPU, or CUDA where there is one (auto)",
    )
    p.add_argument("--show-config", action="store_true", help="print the resolved config as JSON and exit")
    add_force(p)
    p.set_defaults(func=cmd_train)

    p = subparsers.add_parser("evaluate", help="open-loop prediction metrics and figures of a model")
    p.add_argument("--model", required=True, help="model file")
    p.add_argument(
        "--data",
        required=True,
        help="flight logs; the model's held-out flights are used when this is its training data",
    )
    p.add_argument(
        "--baseline-data",
        help="flights to fit DMDc/EDMD on when --data is not the model's training data and the training data "
        "file the model records is gone (its training split if it is that file, else all of it)",
    )
    p.add_argument("--out", required=True, help="output folder (metrics.json, PNG figures)")
    p.add_argument(
        "--horizons",
        type=a.number_list(a.int_at_least(1, 10_000)),
        default=[1, 10, 25, 50, 100],
        help="comma-separated steps (default 1,10,25,50,100)",
    )
    p.add_argument(
        "--stride",
        type=a.int_at_least(1, 100_000, "samples"),
        default=10,
        help="samples between prediction start points",
    )
    p.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    add_force(p)
    p.set_defaults(func=cmd_evaluate)

    p = subparsers.add_parser("model", help="inspect model files")
    sub = p.add_subparsers(dest="model_command", metavar="ACTION")
    sub.required = True
    q = sub.add_parser("info", help="summarise a model file")
    q.add_argument("model", help="model file")
    q.add_argument("--json", action="store_true", help="print one JSON object")
    q.set_defaults(func=cmd_model_info)
