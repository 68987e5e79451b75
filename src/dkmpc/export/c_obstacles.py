"""The keep-out spheres of DK-MPC's C step: the numbers an export with obstacle slots adds.

A preset with ``max_obstacles > 0`` (``obstacles``) exports the keep-out as the Python controller flies it
(:class:`~dkmpc.control.dkmpc.constraints.ObstacleKeepOut`, :mod:`dkmpc.control.dkmpc.obstacle_qp`): the rows'
steps and linearisation steps, the free response of the positions they read (``[P D] [z0; d] + off``), the
positions' rows on the plan (plain for the unconstrained shortcut's check, whitened for DAQP's rows) and the
whitened QP of the layout with every slot taken (its Hessian, fixed rows ``[R^-1; box rows]``, bounds and
slack weights). A step with fewer spheres leaves the other slots' rows empty (bound ``+INF``): the same QP.
Everything is read off the controller's public objects: its problem, keep-out and layouts.
"""

from __future__ import annotations

import numpy as np

from dkmpc.control.dkmpc.latent_mpc import LatentMPC
from dkmpc.control.dkmpc.obstacle_qp import WhitenedQP
from dkmpc.export.c_layout import panels
from dkmpc.export.daqp_source import ExportError
from dkmpc.state import NU


def keep_out_arrays(ctrl: LatentMPC, nd: int) -> tuple[dict[str, float | int], dict[str, tuple]]:
    """The C step's keep-out switches and arrays for ``ctrl`` (``nd``: the disturbance's columns, 0 or 3);
    ``{"DKMPC_KO_SLOTS": 0}`` and nothing else for a controller without obstacle slots.

    Raises:
        ExportError: obstacle slots on a QP the C step cannot solve with them (not DAQP's whitened one).
    """
    cfg, slots = ctrl.config, int(ctrl.config.max_obstacles)
    if slots == 0:
        return {"DKMPC_KO_SLOTS": 0}, {}
    ko, pb, H = ctrl.keep_out, ctrl.problem, ctrl.horizon
    n_rows = ko.row_count(slots)
    lay = ctrl.layout(n_rows)
    if not isinstance(lay.qp, WhitenedQP) or lay.pos_white is None:
        raise ExportError("the C step's keep-out rows need DAQP without a time limit (the whitened QP)")
    vel = [ctrl.model.state_names.index(v) for v in ("vx", "vy", "vz")]
    P, off = ko.free_rows(pb, vel)
    if nd:
        D = ko.free_dist_rows(pb, vel)
        P = np.hstack([P, np.zeros((P.shape[0], nd)) if D is None else D])
    nU = NU * H
    qp = lay.qp.qp  # DAQP's problem in y = R U: [y, slacks], rows [R^-1; box rows; keep-out rows]
    rinv = lay.qp.whitening.Rinv
    look = int(ko.tau_s > 0)
    consts: dict[str, float | int] = {
        "DKMPC_KO_SLOTS": slots,
        "DKMPC_KO_K": int(ko.keep_out_steps.size),
        "DKMPC_KO_LOOK": look,
        "DKMPC_KO_ROWS": n_rows,
        "DKMPC_KO_NV": int(qp.n),
        "DKMPC_KO_M": int(qp.m),
        "DKMPC_KO_TAU": float(ko.tau_s),
        "DKMPC_KO_MARGIN": float(cfg.obstacle_margin_m),
        "DKMPC_KO_DEFLECT": int(cfg.deflect_reference),
    }
    if qp.m != nU + lay.n_box + n_rows:
        raise ExportError(f"the keep-out QP has {qp.m} rows; expected {nU + lay.n_box + n_rows}")
    arrays: dict[str, tuple] = {
        "dk_ko_steps": (ko.keep_out_steps, "int"),
        "dk_ko_lin": (ko.linearisation_steps, "int"),
        "dk_ko_P": (panels(P), "double"),
        "dk_ko_off": (off, "double"),
        "dk_ko_pos": (panels(ko.position_rows(pb, vel).reshape(-1, nU)), "double"),
        "dk_ko_posw": (lay.pos_white.reshape(-1, nU), "double"),
        "dk_ko_hess": (qp.H, "double"),
        "dk_ko_A0": (qp.rows, "double"),
        "dk_ko_lb": (qp.lower, "double"),
        "dk_ko_ub": (qp.upper, "double"),
        "dk_ko_f_slack": (lay.f[nU:], "double"),
        "dk_ko_rinv": (panels(rinv), "double"),
        "dk_ko_rinvt": (panels(rinv.T), "double"),
    }
    return consts, arrays
