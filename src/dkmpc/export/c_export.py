"""DK-MPC as a self-contained C99 controller: the files ``dkmpc export`` writes.

An export of a model and a preset at a horizon is a folder::

    dkmpc_controller.h / .c   the step (hand-written, generic; :mod:`dkmpc.export` ``csrc/``)
    dkmpc_params.h            sizes and switches of this controller (generated)
    dkmpc_data.c              its numbers, every double written to round-trip exactly (generated)
    daqp/                     DAQP's C solver (src/, include/, LICENSE) from its PyPI sources
    example.c, Makefile       a small program and the build (``make``: libdkmpc.a and ./example)
    dkmpc_replay.c            the replay driver ``--verify`` loads (``make replay``)
    export.json               what was exported (model, preset, horizon, sizes, coverage)

The numbers are read off the Python controller itself (its condensed problem,
its fused step's maps, its QP layout), so the C step computes what
:class:`~dkmpc.control.dkmpc.latent_mpc.LatentMPC` does; what the export covers is
:data:`COVERS`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from dkmpc.control.dkmpc.latent_config import LatentMPCConfig
from dkmpc.control.dkmpc.latent_mpc import LatentMPC
from dkmpc.control.dkmpc.qp import FixedHessianQP
from dkmpc.export.daqp_source import DAQP_VERSION, ExportError
from dkmpc.fileio import copy_file, write_text
from dkmpc.koopman.numpy_model import NumpyKoopman
from dkmpc.state import NU, NX

#: What the C controller does (and does not).
COVERS = (
    "the DK-MPC step without obstacles on 12-state measurements and 12-column reference windows: "
    "rotor observer (rotor-state model), reference governor, heading frame, encoder (trig inputs, thrust "
    "observables, MLP), condensed QP with the soft state limits (unconstrained minimiser, else DAQP), "
    "fallbacks (shifted plan, then hover), bounds; not: obstacles (keep-out rows, reference deflection)"
)
#: The files an export writes into its folder (what a build made there is left alone unless ``--verify`` built it).
EXPORT_PATTERNS = (
    "dkmpc_controller.h",
    "dkmpc_controller.c",
    "dkmpc_params.h",
    "dkmpc_data.c",
    "dkmpc_replay.c",
    "example.c",
    "Makefile",
    "export.json",
    "daqp/**/*.c",
    "daqp/**/*.h",
    "daqp/LICENSE",
)
_ACTIVATIONS = {"tanh": 0, "relu": 1, "elu": 2, "gelu_tanh": 3}
_TEMPLATES = ("dkmpc_controller.h", "dkmpc_controller.c", "dkmpc_replay.c", "example.c")

MAKEFILE = """\
# Build of the exported DK-MPC controller: needs a C99 compiler and libm.
CC ?= cc
# Tuned for the machine that builds it, where the compiler takes -march=native (the step's vectors follow the
# target: AVX-512, AVX2 or the compiler's own; dkmpc_controller.c, "Panels"). For another target (a cross
# build, a CPU other than this one) give CFLAGS, e.g. make CFLAGS="-std=c99 -O3 -mcpu=cortex-a72".
TUNE = -march=native -ffp-contract=fast
NATIVE := $(shell $(CC) $(TUNE) -E -x c /dev/null >/dev/null 2>&1 && echo $(TUNE))
CFLAGS ?= -std=c99 -O3 $(NATIVE) -Wall
# DAQP's own build flags (as its Python package is compiled: the same arithmetic)
DAQP_FLAGS = -O3 -fassociative-math -fno-signed-zeros -fno-trapping-math
INC = -I. -Idaqp/include
DAQP_OBJ = $(patsubst daqp/src/%.c,daqp/src/%.o,$(wildcard daqp/src/*.c))
OBJ = dkmpc_controller.o dkmpc_data.o

all: libdkmpc.a example

daqp/src/%.o: daqp/src/%.c
\t$(CC) -std=c99 $(DAQP_FLAGS) -fPIC -Idaqp/include -c $< -o $@

%.o: %.c dkmpc_params.h dkmpc_controller.h
\t$(CC) $(CFLAGS) -fPIC $(INC) -c $< -o $@

libdkmpc.a: $(OBJ) $(DAQP_OBJ)
\tar rcs $@ $^

example: example.c libdkmpc.a
\t$(CC) $(CFLAGS) $(INC) example.c libdkmpc.a -lm -o $@

libdkmpc.so: $(OBJ) $(DAQP_OBJ)
\t$(CC) -shared $^ -lm -o $@

# the replay driver of `dkmpc export --verify` (counts heap allocations through --wrap)
replay: libdkmpc_replay.so
libdkmpc_replay.so: dkmpc_replay.c $(OBJ) $(DAQP_OBJ)
\t$(CC) $(CFLAGS) -fPIC $(INC) -shared dkmpc_replay.c $(OBJ) $(DAQP_OBJ) -lm \\
\t\t-Wl,--wrap=malloc,--wrap=calloc,--wrap=realloc -o $@

# the flags this build uses (`dkmpc export --verify` reports them)
flags:
\t@echo $(CFLAGS)

clean:
\trm -f $(OBJ) $(DAQP_OBJ) libdkmpc.a libdkmpc.so libdkmpc_replay.so example

.PHONY: all clean replay flags
"""


@dataclass(frozen=True)
class ExportedController:
    """What an export wrote.

    Attributes:
        out_dir: the folder. files: the files written (relative to it).
        horizon: H. sizes: dimensions of the controller (latent, QP variables and rows, ...).
    """

    out_dir: Path
    files: tuple[str, ...]
    horizon: int
    sizes: dict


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


#: Blocks of 8 rows per panel (``DK_PB`` in the C step).
PANEL_BLOCKS = 4


def panels(a: np.ndarray) -> np.ndarray:
    """``a (rows, cols)`` as the C step's panels (``matvec_p``), flat: the rows padded with zeros to a multiple
    of 8, cut into panels of up to :data:`PANEL_BLOCKS` blocks of 8 rows; each panel holds its columns one
    after the other. Size ``ceil(rows / 8) * 8 * cols``."""
    a = np.asarray(a, float)
    rows, cols = a.shape
    nvec = -(-rows // 8)
    padded = np.zeros((nvec * 8, cols))
    padded[:rows] = a
    parts = [padded[8 * p : 8 * min(p + PANEL_BLOCKS, nvec)].T.reshape(-1) for p in range(0, nvec, PANEL_BLOCKS)]
    return np.concatenate(parts) if parts else np.zeros(0)


def row_starts(a: np.ndarray) -> np.ndarray:
    """For the C step's ``matvec_from_t``: of each group of four columns of ``a`` (rows x cols; the last group
    the columns left), the first row that is not zero in any of them (``rows`` where all are zero)."""
    a = np.asarray(a)
    rows, cols = a.shape
    starts = []
    for j in range(0, max(cols, 1), 4):
        nz = np.flatnonzero(np.any(a[:, j : j + 4] != 0.0, axis=1))
        starts.append(int(nz[0]) if nz.size else rows)
    return np.array(starts, int)


def controller_arrays(ctrl: LatentMPC, motor_tau_s: float) -> tuple[dict[str, float | int | str], dict[str, tuple]]:
    """The C controller's switches, sizes and macros (a string: its body), and its arrays ``name -> (values, ctype)``.

    Raises:
        ExportError: a controller the C export does not cover (see :data:`COVERS`).
    """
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
    box, limits = ctrl.box, sd.box
    if box is not None and limits is not None:
        idx = limits.index
        pbox, pbox_off, hi, lo = pb.pred_matrix[idx], limits.offset, limits.upper, limits.lower
        E, b0 = box.E, box.b0
    else:
        pbox = pbox_off = hi = lo = np.zeros(0)
        E, b0 = np.zeros((0, n)), np.zeros(0)
    gov = sd.governor or (np.zeros(H + 1), np.zeros(H + 1))
    # the entries of v that K and M read: not the columns that are zero in both, nor the disturbance's (the C
    # step runs no disturbance observer: they stay zero)
    live = np.any(sd.K != 0.0, axis=0) | np.any(sd.M != 0.0, axis=0)
    if sd.dist is not None:
        live[sd.dist] = False
    vcols = np.flatnonzero(live) if live.any() else np.zeros(1, int)  # C99 has no empty arrays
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
        "dk_predt": (pb.pred_matrix.T, "double"),
        "dk_pred_from": (row_starts(pb.pred_matrix), "int"),
        "dk_pred_off": (pb.pred_offset, "double"),
    }
    return consts, arrays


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
    model: NumpyKoopman,
    config: LatentMPCConfig,
    motor_tau_s: float,
    out_dir: str | Path,
    daqp_root: str | Path,
    *,
    description: dict | None = None,
) -> ExportedController:
    """Write the C controller of DK-MPC on ``model`` with ``config`` (and the rotor observer of ``motor_tau_s``).

    Args:
        model: the latent model.
        config: the controller's settings (a preset at a horizon, :func:`dkmpc.control.presets.dkmpc_config`).
        motor_tau_s: the rotor observer's motor time constant [s] (a rotor-state model).
        out_dir: the folder (created; the caller claims it, :func:`dkmpc.cli.outputs.claim_output`).
        daqp_root: an unpacked DAQP source distribution (:func:`dkmpc.export.daqp_source.daqp_sources`).
        description: what to record in ``export.json`` besides the sizes (model file, preset).

    Raises:
        ExportError: a controller the export does not cover.
    """
    ctrl = LatentMPC(model, config)
    consts, arrays = controller_arrays(ctrl, motor_tau_s)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    what = json.dumps({**(description or {}), "horizon": ctrl.horizon})
    files = []
    write_text(out / "dkmpc_params.h", _params_header(consts, arrays, what))
    data = ["/* The numbers of this DK-MPC controller, written by `dkmpc export`. */", '#include "dkmpc_params.h"', ""]
    data += [_array(name, a, ctype) for name, (a, ctype) in arrays.items()]
    write_text(out / "dkmpc_data.c", "\n".join(data))
    files += ["dkmpc_params.h", "dkmpc_data.c"]
    src = resources.files("dkmpc.export") / "csrc"
    for name in _TEMPLATES:
        write_text(out / name, (src / name).read_text())
        files.append(name)
    write_text(out / "Makefile", MAKEFILE)
    files.append("Makefile")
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
    manifest = {**(description or {}), "daqp_version": DAQP_VERSION, "covers": COVERS, "sizes": sizes}
    write_text(out / "export.json", json.dumps(manifest, indent=2) + "\n")
    files.append("export.json")
    return ExportedController(out, tuple(files), ctrl.horizon, sizes)
