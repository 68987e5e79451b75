"""``dkmpc control info``: the DK-MPC problem a model gives, under a named preset."""

from __future__ import annotations

import argparse
import json
from typing import Any

from dkmpc.cli import args as a
from dkmpc.control.presets import PRESETS
from dkmpc.errors import ConfigError


def control_info(model, horizon: int, preset: str = "default", overrides: dict[str, Any] | None = None) -> dict:
    """The QP's size, the solver and the latent dimension for ``model`` at ``horizon`` under ``preset``.

    Args:
        model: a :class:`~dkmpc.koopman.numpy_model.NumpyKoopman`.
        horizon: H [steps].
        preset: a DK-MPC preset (:mod:`dkmpc.control.presets`): what the experiments fly by default.
        overrides: config fields on top of the preset.
    """
    from dkmpc.control.presets import pilot_layers, pilot_motor_tau_s, preset_pilot
    from dkmpc.export.backend import compiled_pilot
    from dkmpc.plant.profiles import PELICAN

    vehicle = model.vehicle.vehicle if model.vehicle is not None else PELICAN
    # DK-MPC as the experiments fly it (preset_pilot): the QP inside the integral action and the feed-forward
    pilot = preset_pilot(model, horizon, preset, vehicle, overrides)
    parts = pilot_layers(pilot.controller)  # the wrappers from the outside in, DK-MPC last
    ia, rej, ff, ctrl = parts.integral, parts.observer, parts.feedforward, parts.mpc
    info = ctrl.qp_info()
    info.update(
        integral=None
        if ia is None
        else {
            "k_i_per_s": ia.gains.k_i_per_s,
            "turn_rate_rad_s": ia.gains.turn_rate_rad_s,
            "path_share": ia.gains.path_share,
            "max_shift_m": ia.gains.max_shift_m,
        },
        feedforward_tilt_rad=None if ff is None else ff.tilt_rad,
        observer=None
        if rej is None
        else {
            "time_constant_s": rej.observer.gains.time_constant_s,
            "max_accel_m_s2": rej.observer.gains.max_accel_m_s2,
        },
    )
    info.update(
        preset=preset,
        vehicle=vehicle.name,
        state_inclusive=bool(model.state_inclusive),
        rotor_states=bool(model.rotor_states),
        dt_s=float(model.dt_s),
        state_limits=dict(ctrl.config.state_abs_max),
        state_floors=dict(ctrl.config.state_min),
        governor=ctrl.governor is not None,
    )
    # the backend the commands fly this pilot on (dkmpc.export.backend: its C step where it can be built)
    _, backend = compiled_pilot(pilot, pilot_motor_tau_s(model, vehicle))
    info.update(backend=backend.name, backend_reason=backend.reason)
    return info


def _info(args: argparse.Namespace) -> int:
    from dkmpc.koopman.io import load_numpy_model

    path = args.model_opt or args.model
    if not path:
        raise ConfigError("control info needs a model file (MODEL or --model MODEL)")
    if args.model and args.model_opt and args.model != args.model_opt:
        raise ConfigError(f"two model files given ({args.model} and --model {args.model_opt}); give one")
    overrides: dict[str, Any] = {"solver": args.solver}
    if args.tilt_max_rad is not None:
        from dkmpc.control.presets import dkmpc_settings

        model = load_numpy_model(path)
        base = dict(dkmpc_settings(model, args.preset).get("state_abs_max", {}))
        overrides["state_abs_max"] = {**base, "roll": args.tilt_max_rad, "pitch": args.tilt_max_rad}
    else:
        model = load_numpy_model(path)
    info = control_info(model, args.horizon, args.preset, overrides)
    info["model"] = path
    if args.json:
        print(json.dumps(info))
        return 0
    print(f"{path}: DK-MPC at H = {info['horizon']} (dt = {info['dt_s']:g} s), preset {info['preset']!r}")
    print(
        f"  latent dimension   {info['latent_dim']}  (model state {info['state_dim']}, "
        f"state-inclusive {info['state_inclusive']}, rotor states {info['rotor_states']})"
    )
    print(
        f"  QP variables       {info['variables']}  ({info['input_variables']} inputs + "
        f"{info['slack_variables']} slack)"
    )
    print(
        f"  QP constraints     {info['simple_bounds']} simple bounds + {info['constraints']} general rows "
        f"(+{info['obstacle_rows_per_obstacle']} rows per obstacle)"
    )
    print(
        f"  Hessian            {info['hessian_shape'][0]} x {info['hessian_shape'][1]}, "
        f"condition {info['hessian_condition']:.3g}, fixed (factored once)"
    )
    print(f"  solver             {info['solver']}")
    print(f"  backend            {info['backend']}: {info['backend_reason']}")
    print(f"  terminal cost      {info['terminal']}" + (" (regularised)" if info["dare_regularised"] else ""))
    print(
        f"  rotor speeds       {info['u_min_rad_s'][0]:.1f}..{info['u_max_rad_s'][0]:.1f} rad/s "
        f"(vehicle {info['vehicle']}), soft limits {info['state_limits'] or 'none'}"
    )
    ig, ff, ob = info["integral"], info["feedforward_tilt_rad"], info["observer"]
    print(
        "  around it          "
        + (f"rotor feed-forward (reference tilt capped at {ff:.3f} rad), " if ff is not None else "")
        + (f"disturbance observer (time constant {ob['time_constant_s']:g} s), " if ob is not None else "")
        + (
            f"integral action ({ig['k_i_per_s']:g} / s"
            + (f", faded on turns of {ig['turn_rate_rad_s']:g} rad/s" if ig["turn_rate_rad_s"] else "")
            + (f", {ig['path_share']:g} of it turning with the path" if ig["path_share"] else "")
            + ")"
            if ig is not None
            else "no integral action"
        )
    )
    return 0


def add_commands(subparsers) -> None:
    """Register ``dkmpc control``."""
    control = subparsers.add_parser("control", help="controllers: inspect the DK-MPC problem of a model")
    sub = control.add_subparsers(dest="control_command", metavar="SUBCOMMAND")
    sub.required = True
    p = sub.add_parser("info", help="print the QP's size, the solver and the latent dimension")
    p.add_argument("model", nargs="?", help="model file (or --model)")
    p.add_argument("--model", dest="model_opt", metavar="MODEL", help="model file")
    p.add_argument("--horizon", type=a.horizon, default=10, help="prediction horizon H [steps] (default 10)")
    p.add_argument("--preset", choices=PRESETS, default="default", help="DK-MPC settings (default: the experiments')")
    p.add_argument("--solver", choices=("daqp", "osqp"), default="daqp")
    p.add_argument(
        "--tilt-max-rad", type=a.float_above(0.0, 1.5, unit="rad"), default=None, help="soft roll/pitch limit [rad]"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_info)
