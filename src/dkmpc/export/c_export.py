"""DK-MPC as a self-contained C99 controller: the files ``dkmpc export`` writes.

An export of a model and a preset at a horizon is a folder::

    dkmpc_controller.h / .c   the step (hand-written, generic; :mod:`dkmpc.export` ``csrc/``)
    dkmpc_params.h            sizes and switches of this controller (generated)
    dkmpc_data.c              its numbers, every double written to round-trip exactly (generated)
    daqp/                     DAQP's C solver (src/, include/, LICENSE) from its PyPI sources
    example.c, Makefile       a small program and the build (``make``: libdkmpc.a and ./example)
    dkmpc_replay.c            the replay driver ``--verify`` loads (``make replay``)
    replay_main.c             the same replay as a program on the target, from a file (``make replay_main``)
    export.json               what was exported (model, preset, horizon, sizes, coverage)

The numbers are read off the Python controller itself (its condensed problem,
its step data (:mod:`dkmpc.control.dkmpc.step_data`), its QP layout), so the C step computes what
:class:`~dkmpc.control.dkmpc.latent_mpc.LatentMPC` does, with the pilot's integral action, disturbance
observer and rotor feed-forward where the exported pilot has them, and the keep-out rows of a preset with
obstacle slots (:mod:`dkmpc.export.c_obstacles`); what an export holds is :func:`covers` (of :data:`PARTS`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from dkmpc.control.base import Controller
from dkmpc.control.dkmpc.qp import FixedHessianQP
from dkmpc.control.offset_free import TURN_SPEED_M_S
from dkmpc.control.presets import PilotLayers, pilot_layers
from dkmpc.errors import ConfigError
from dkmpc.export.c_layout import panels, row_starts
from dkmpc.export.c_obstacles import keep_out_arrays
from dkmpc.export.daqp_source import DAQP_VERSION, ExportError
from dkmpc.fileio import copy_file, write_text
from dkmpc.state import NU, NX

#: The parts of the pilot the C step can hold, by name (``export.json``'s and ``--verify``'s ``covers`` list those
#: an export holds: the parts its pilot has).
PARTS = (
    "encoder",
    "governor",
    "qp",
    "soft_constraints",
    "obstacles",
    "feedforward",
    "disturbance_observer",
    "integral",
    "fallbacks",
)
#: The files an export writes into its folder (what a build made there is left alone unless ``--verify`` built it).
EXPORT_PATTERNS = (
    "dkmpc_controller.h",
    "dkmpc_controller.c",
    "dkmpc_params.h",
    "dkmpc_data.c",
    "dkmpc_replay.c",
    "replay_main.c",
    "example.c",
    "Makefile",
    "export.json",
    "daqp/**/*.c",
    "daqp/**/*.h",
    "daqp/LICENSE",
)
_ACTIVATIONS = {"tanh": 0, "relu": 1, "elu": 2, "gelu_tanh": 3}
#: The hand-written files of an export (``csrc/``), copied as they are.
TEMPLATES = ("dkmpc_controller.h", "dkmpc_controller.c", "dkmpc_replay.c", "replay_main.c", "example.c", "Makefile")


@dataclass(frozen=True)
class ExportedController:
    """What an export wrote.

    Attributes:
        out_dir: the folder. files: the files written (relative to it).
        horizon: H. sizes: dimensions of the controller (latent, QP variables and rows, ...).
        covers: the parts of the pilot the C step holds (of :data:`PARTS`).
    """

    out_dir: Path
    files: tuple[str, ...]
    horizon: int
    sizes: dict
    covers: list[str]


def _array(name: str, a, ctype: str = "double") -> str:
    flat = np.asarray(a).reshape(-1)
    if flat.size == 0:  # C99 has no empty arrays
        flat = np.zeros(1)
    if ctype == "int":
        body = ", ".join(str(int(v)) for v in flat)
    else:
        if not np.all(np.isfinite(flat)):
            raise ExportError(f"the controller's {name} holds non-finite numbers; nothing to export")
        body = ", ".join(repr(float(v)) for v in flat)
    lines, line = [], ""
    for tok in body.split(", "):
        if len(line) + len(tok) > 100:
            lines.append(line)
            line = ""
        line += tok + ", "
    lines.append(line)
    align = "DKMPC_ALIGN " if ctype == "double" else ""
    ctype = "dk_real" if ctype == "double" else ctype  # double, or float under DAQP_SINGLE_PRECISION
    return f"{align}const {ctype} {name}[{flat.size}] = {{\n  " + "\n  ".join(lines) + "\n};\n"


def controller_arrays(
    controller: Controller, motor_tau_s: float
) -> tuple[dict[str, float | int | str], dict[str, tuple]]:
    """The C controller's switches, sizes and macros (a string: its body), and its arrays ``name -> (values, ctype)``.

    Args:
        controller: DK-MPC, or a pilot's controller around it (:func:`~dkmpc.control.presets.dkmpc_pilot`: the
            integral action, the disturbance observer and the rotor feed-forward go into the C step too).
        motor_tau_s: the rotor observer's motor time constant [s].

    Raises:
        ExportError: a controller the C export does not cover (not DK-MPC's step data, another solver).
    """
    try:
        parts = pilot_layers(controller)
    except ConfigError as exc:
        raise ExportError(f"the C export covers a DK-MPC pilot; {exc}") from None
    ctrl = parts.mpc
    sd, cfg, model = ctrl.step_data, ctrl.config, ctrl.model
    if sd is None:
        raise ExportError(
            "the C export covers DK-MPC on a state-inclusive model of the 12-state (or it and the rotor speeds) "
            "with the stage cost on the states and the unconstrained shortcut on; this controller is not one"
        )
    if cfg.solver != "daqp" or cfg.time_limit_s is not None:
        raise ExportError(f"the C export solves with DAQP and no time limit; the config asks for {cfg.solver}")
    pb, n, H, ds = ctrl.problem, ctrl.n, ctrl.horizon, ctrl.state_dim
    lay = ctrl.layout(0)
    qp = lay.qp
    if not isinstance(qp, FixedHessianQP):
        raise ExportError("the C export solves the QP without obstacle rows; this layout is not one")
    layers = [(np.asarray(w, float), np.asarray(b, float)) for w, b in model.encoder_layers]
    inclusive = bool(model.state_inclusive) and bool(layers)
    thrust = inclusive and float(model.thrust_w2) > 0
    if model.activation not in _ACTIVATIONS:
        raise ExportError(f"activation {model.activation!r} has no C form; expected one of {sorted(_ACTIVATIONS)}")
    trig = list(model.trig_inputs)
    di = ds + 2 * len(trig)
    dims = [di] + [w.shape[0] for w, _ in layers]
    calls, enc_w, w_off, b_off = [], [], 0, 0
    for lay_i, (w, _) in enumerate(layers):
        act = int(lay_i < len(layers) - 1)
        calls.append(f"X({lay_i}, {dims[lay_i]}, {dims[lay_i + 1]}, {w_off}, {b_off}, {act})")
        enc_w.append(panels(w))
        w_off, b_off = w_off + enc_w[-1].size, b_off + w.shape[0]
    if parts.feedforward is not None and NX + NU not in sd.widths:
        raise ExportError("the C step's rotor feed-forward needs a stage cost that leaves the rotor states out")
    nd = 0 if parts.observer is None or sd.dist is None else 3  # the prediction's columns [z0, U, d]
    npred = n + NU * H + nd
    box, limits = ctrl.box, sd.box
    if box is not None and limits is not None:
        pbox, pbox_off, hi, lo = limits.pred[:, :npred], limits.offset, limits.upper, limits.lower
        E, b0 = box.E, box.b0
        if nd:  # the rows move with the disturbance: E [z0; d]
            E = np.hstack([E, box.D if box.D is not None else np.zeros((E.shape[0], nd))])
    else:
        pbox, pbox_off, hi, lo = np.zeros((0, npred)), np.zeros(0), np.zeros(0), np.zeros(0)
        E, b0 = np.zeros((0, n + nd)), np.zeros(0)
    gov = sd.governor or (np.zeros(H + 1), np.zeros(H + 1))
    # the entries of v that K and M read: not the columns that are zero in both, nor the disturbance's where the
    # pilot has no observer (they stay zero)
    live = np.any(sd.K != 0.0, axis=0) | np.any(sd.M != 0.0, axis=0)
    if sd.dist is not None and not nd:
        live[sd.dist] = False
    vcols = np.flatnonzero(live) if live.any() else np.zeros(1, int)  # C99 has no empty arrays
    ko_consts, ko_arrays = keep_out_arrays(sd, int(cfg.max_obstacles), nd, lay.m)
    consts: dict[str, float | int | str] = {
        "DKMPC_H": H,
        "DKMPC_N": n,
        "DKMPC_DS": ds,
        "DKMPC_NU": NU * H,
        "DKMPC_NV": qp.n,
        "DKMPC_M": lay.m,
        "DKMPC_NSLACK": lay.n_slack,
        "DKMPC_NBOX": int(pbox_off.size),
        "DKMPC_NVEC": sd.M.shape[1],
        "DKMPC_NVC": int(vcols.size),
        "DKMPC_DI": di,
        "DKMPC_NLAYERS": len(layers),
        "DKMPC_WMAX": max(dims + [ds]),
        "DKMPC_NTRIG": len(trig),
        "DKMPC_ACT": _ACTIVATIONS[model.activation],
        "DKMPC_HEADING_FRAME": int(ctrl.frame is not None),
        "DKMPC_OBSERVER": int(ds == NX + NU),
        "DKMPC_GOVERNOR": int(sd.governor is not None),
        "DKMPC_STATE_INCLUSIVE": int(inclusive),
        "DKMPC_THRUST": int(thrust),
        "DKMPC_ITER_LIMIT": int(cfg.qp_iter_limit),
        "DKMPC_THRUST_W2": float(model.thrust_w2) if thrust else 1.0,
        "DKMPC_ROT2": float(model.rotation2_scale),
        "DKMPC_ALPHA": 1.0 - math.exp(-ctrl.dt_s / motor_tau_s),
        "DKMPC_DT": float(ctrl.dt_s),
        "DKMPC_NDIST": nd,
        **_pilot_consts(parts, nd),
        **ko_consts,
        # X(layer, in, out, weight offset, bias offset, activation?) for each layer of the encoder
        "DKMPC_ENC_LAYERS(X)": " ".join(calls),
    }
    nU = NU * H
    arrays: dict[str, tuple] = {
        "dk_s_center": (model.s_center, "double"),
        "dk_s_half": (model.s_half, "double"),
        "dk_z_offset": (model.z_offset, "double"),
        "dk_trig": (np.array(trig, int), "int"),
        "dk_enc_w": (np.concatenate(enc_w) if enc_w else np.zeros(0), "double"),
        "dk_enc_b": (np.concatenate([b for _, b in layers]) if layers else np.zeros(0), "double"),
        "dk_u_hover": (ctrl.u_hover, "double"),
        "dk_u_center": (model.u_center, "double"),
        "dk_u_half": (model.u_half, "double"),
        "dk_u_min": (ctrl.u_min, "double"),
        "dk_u_max": (ctrl.u_max, "double"),
        "dk_lb_sc": (ctrl.lb_u, "double"),
        "dk_ub_sc": (ctrl.ub_u, "double"),
        "dk_u_mid": (sd.u_mid[:NU], "double"),
        "dk_u_rad": (sd.u_rad[:NU], "double"),
        "dk_vcols": (vcols, "int"),
        "dk_K": (panels(sd.K[:, vcols]), "double"),
        "dk_M": (panels(sd.M[:, vcols]), "double"),
        "dk_pboxt": (pbox.T, "double"),
        "dk_pbox_from": (row_starts(pbox), "int"),
        "dk_pbox_off": (pbox_off, "double"),
        "dk_box_hi": (hi, "double"),
        "dk_box_lo": (lo, "double"),
        "dk_E": (panels(E), "double"),
        "dk_b0": (b0, "double"),
        "dk_hess": (qp.H, "double"),
        "dk_G": (qp.rows, "double"),
        "dk_qp_lb": (qp.lower, "double"),
        "dk_qp_ub": (qp.upper, "double"),
        "dk_f_slack": (lay.f[nU:], "double"),
        "dk_gov_p": (gov[0], "double"),
        "dk_gov_y": (gov[1], "double"),
        "dk_predt": (sd.pred[:, :npred].T, "double"),
        "dk_pred_from": (row_starts(sd.pred[:, :npred]), "int"),
        # the next step's predicted velocity (the observer's): its three rows alone, so that a build without
        # dkmpc_predict leaves the whole prediction out
        "dk_pred_v1": (sd.pred[NX + 6 : NX + 9, :npred], "double"),
        "dk_pred_v1_off": (sd.pred_offset[NX + 6 : NX + 9], "double"),
        "dk_pred_off": (pb.pred_offset, "double"),
    }
    ia = parts.integral
    axes = [int(ia is not None and a in ia.gains.axes) for a in range(3)]
    lo_tol, hi_tol = ia.saturation_rad_s if ia is not None else (np.zeros(NU), np.zeros(NU))
    arrays.update({"dk_i_axes": (np.array(axes), "int"), "dk_u_lo_tol": (lo_tol, "double")})
    arrays["dk_u_hi_tol"] = (hi_tol, "double")
    arrays.update(ko_arrays)
    return consts, arrays


def _pilot_consts(parts: PilotLayers, nd: int) -> dict[str, float | int]:
    """The switches and settings of the pilot's wrappers in the C step (0 where a wrapper is absent)."""
    ia, dr, ff = parts.integral, parts.observer if nd else None, parts.feedforward
    out: dict[str, float | int] = {
        "DKMPC_INTEGRAL": int(ia is not None),
        "DKMPC_DISTURBANCE": int(dr is not None),
        "DKMPC_FEEDFORWARD": int(ff is not None),
    }
    if ia is not None:
        g = ia.gains
        w0 = g.turn_rate_rad_s
        out.update(DKMPC_KI=float(g.k_i_per_s), DKMPC_I_EBAND=float(g.error_band_m))
        out.update(DKMPC_I_VBAND=float(g.speed_band_m_s), DKMPC_I_LIMIT=float(ia.limit_m_s))
        out["DKMPC_I_W0"] = 0.0 if w0 is None else float(w0)
        out.update(DKMPC_I_PATH=float(g.path_share), DKMPC_I_TURN_SPEED=float(TURN_SPEED_M_S))
    if dr is not None:
        o = dr.observer.gains
        out.update(DKMPC_OBS_RATE=1.0 / float(o.time_constant_s), DKMPC_OBS_MAX=float(o.max_accel_m_s2))
        out.update(DKMPC_OBS_EBAND=float(o.error_band_m), DKMPC_OBS_VBAND=float(o.speed_band_m_s))
    if ff is not None:
        out.update(DKMPC_FF_COS=math.cos(ff.tilt_rad), DKMPC_FF_TAN=math.tan(ff.tilt_rad), DKMPC_G=float(ff.g_m_s2))
    return out


def covers(consts: dict) -> list[str]:
    """The parts of :data:`PARTS` an export with these switches (:func:`controller_arrays`) holds."""
    absent = {
        "governor": not consts["DKMPC_GOVERNOR"],
        "soft_constraints": not consts["DKMPC_NBOX"],
        "obstacles": not consts.get("DKMPC_KO_SLOTS"),
        "feedforward": not consts["DKMPC_FEEDFORWARD"],
        "disturbance_observer": not consts["DKMPC_DISTURBANCE"],
        "integral": not consts["DKMPC_INTEGRAL"],
    }
    return [p for p in PARTS if not absent.get(p, False)]


def _params_header(consts: dict, arrays: dict, what: str) -> str:
    out = [
        "/* Sizes and switches of this DK-MPC controller, written by `dkmpc export`. */",
        f"/* {what} */",
        "#ifndef DKMPC_PARAMS_H",
        "#define DKMPC_PARAMS_H",
        "",
    ]
    out += [
        "/* the numbers' alignment: one cache line, where the compiler has a way to ask for it */",
        "#if defined(__GNUC__) || defined(__clang__)",
        "#define DKMPC_ALIGN __attribute__((aligned(64)))",
        "#elif defined(__STDC_VERSION__) && __STDC_VERSION__ >= 201112L",
        "#define DKMPC_ALIGN _Alignas(64)",
        "#else",
        "#define DKMPC_ALIGN",
        "#endif",
        "",
        "/* the precision of the numbers and of the step: DAQP's c_float (float under DAQP_SINGLE_PRECISION) */",
        "#ifdef DAQP_SINGLE_PRECISION",
        "typedef float dk_real;",
        "#else",
        "typedef double dk_real;",
        "#endif",
        "",
    ]
    for k, v in consts.items():
        text = v if isinstance(v, str) else repr(float(v)) if isinstance(v, float) else int(v)
        out.append(f"#define {k} {text}")
    out.append("")
    for name, (a, ctype) in arrays.items():
        ctype = "dk_real" if ctype == "double" else ctype
        out.append(f"extern const {ctype} {name}[{max(1, int(np.asarray(a).size))}];")
    out += ["", "#endif", ""]
    return "\n".join(out)


def export_c(
    controller: Controller,
    motor_tau_s: float,
    out_dir: str | Path,
    daqp_root: str | Path,
    *,
    description: dict | None = None,
) -> ExportedController:
    """Write the C controller of a DK-MPC pilot (and the rotor observer of ``motor_tau_s``).

    Args:
        controller: the pilot's controller: DK-MPC (:class:`~dkmpc.control.dkmpc.latent_mpc.LatentMPC`) or the
            wrappers :func:`~dkmpc.control.presets.dkmpc_pilot` puts around it (``preset_pilot(...).controller``:
            the pilot as the experiments fly it); its state is not changed.
        motor_tau_s: the rotor observer's motor time constant [s] (a rotor-state model).
        out_dir: the folder (created; the caller claims it, :func:`dkmpc.cli.outputs.claim_output`).
        daqp_root: an unpacked DAQP source distribution (:func:`dkmpc.export.daqp_source.daqp_sources`).
        description: what to record in ``export.json`` besides the sizes (model file, preset).

    Raises:
        ExportError: a controller the export does not cover.
    """
    ctrl = controller
    consts, arrays = controller_arrays(ctrl, motor_tau_s)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    what = json.dumps({**(description or {}), "horizon": consts["DKMPC_H"]})
    files = []
    write_text(out / "dkmpc_params.h", _params_header(consts, arrays, what))
    data = ["/* The numbers of this DK-MPC controller, written by `dkmpc export`. */", '#include "dkmpc_params.h"', ""]
    data += [_array(name, a, ctype) for name, (a, ctype) in arrays.items()]
    write_text(out / "dkmpc_data.c", "\n".join(data))
    files += ["dkmpc_params.h", "dkmpc_data.c"]
    src = resources.files("dkmpc.export") / "csrc"
    for name in TEMPLATES:
        write_text(out / name, (src / name).read_text())
        files.append(name)
    root = Path(daqp_root)
    for sub in ("src", "include"):
        dst = out / "daqp" / sub
        dst.mkdir(parents=True, exist_ok=True)
        for f in sorted((root / "csrc" / sub).iterdir()):
            if f.suffix in (".c", ".h"):
                copy_file(f, dst / f.name)
                files.append(f"daqp/{sub}/{f.name}")
    if (root / "LICENSE").is_file():
        copy_file(root / "LICENSE", out / "daqp" / "LICENSE")
        files.append("daqp/LICENSE")
    sizes = {k.removeprefix("DKMPC_").lower(): v for k, v in consts.items() if isinstance(v, int)}
    manifest = {**(description or {}), "daqp_version": DAQP_VERSION, "covers": covers(consts), "sizes": sizes}
    write_text(out / "export.json", json.dumps(manifest, indent=2) + "\n")
    files.append("export.json")
    return ExportedController(out, tuple(files), int(consts["DKMPC_H"]), sizes, covers(consts))
