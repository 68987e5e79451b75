"""The keep-out spheres of DK-MPC's C step: the numbers an export with obstacle slots adds.

A preset with ``max_obstacles > 0`` (``obstacles``) exports the keep-out as the Python controller flies it,
from its step data's :class:`~dkmpc.control.dkmpc.step_data.KeepOutData`: the rows' steps and linearisation
steps, the free response of the positions they read (``[P D] [z0; d] + off``), the positions' rows on the
plan (plain for the unconstrained shortcut's check, whitened for DAQP's rows) and the whitened QP of every
slot taken (its Hessian, fixed rows ``[R^-1; box rows]``, bounds and slack weights). A step with fewer
spheres leaves the other slots' rows empty (bound ``+INF``): the same QP.
"""

from __future__ import annotations

import numpy as np

from dkmpc.control.dkmpc.step_data import StepData
from dkmpc.export.c_layout import panels
from dkmpc.export.daqp_source import ExportError
from dkmpc.state import NU


def keep_out_arrays(sd: StepData, slots: int, nd: int, n_box: int) -> tuple[dict[str, float | int], dict[str, tuple]]:
    """The C step's keep-out switches and arrays of step data ``sd`` for ``slots`` spheres (``nd``: the
    disturbance's columns, 0 or 3; ``n_box``: the soft limits' rows of the QP without spheres, which the
    keep-out QP holds too); ``{"DKMPC_KO_SLOTS": 0}`` and nothing else for ``slots`` 0.

    Raises:
        ExportError: obstacle slots without the whitened QP that takes them (OSQP, a time limit).
    """
    if slots == 0:
        return {"DKMPC_KO_SLOTS": 0}, {}
    ko = sd.keep_out
    if ko is None or ko.slots != slots:
        raise ExportError("the C step's keep-out rows need DAQP without a time limit (the whitened QP)")
    nU = NU * sd.horizon
    P = ko.free
    if nd:
        P = np.hstack([P, np.zeros((P.shape[0], nd)) if ko.free_dist is None else ko.free_dist])
    n_rows = (ko.steps.size + ko.look) * slots
    consts: dict[str, float | int] = {
        "DKMPC_KO_SLOTS": slots,
        "DKMPC_KO_K": int(ko.steps.size),
        "DKMPC_KO_LOOK": ko.look,
        "DKMPC_KO_ROWS": n_rows,
        "DKMPC_KO_NV": int(ko.hessian.shape[0]),
        "DKMPC_KO_M": int(ko.rows.shape[0]),
        "DKMPC_KO_TAU": ko.tau_s,
        "DKMPC_KO_MARGIN": ko.margin_m,
        "DKMPC_KO_DEFLECT": int(ko.deflect),
    }
    if ko.rows.shape[0] != nU + n_box + n_rows:
        raise ExportError(f"the keep-out QP has {ko.rows.shape[0]} rows; expected {nU + n_box + n_rows}")
    arrays: dict[str, tuple] = {
        "dk_ko_steps": (ko.steps, "int"),
        "dk_ko_lin": (ko.linearisation_steps, "int"),
        "dk_ko_P": (panels(P), "double"),
        "dk_ko_off": (ko.free_offset, "double"),
        "dk_ko_pos": (panels(ko.positions.reshape(-1, nU)), "double"),
        "dk_ko_posw": (ko.positions_white.reshape(-1, nU), "double"),
        "dk_ko_hess": (ko.hessian, "double"),
        "dk_ko_A0": (ko.rows, "double"),
        "dk_ko_lb": (ko.lower, "double"),
        "dk_ko_ub": (ko.upper, "double"),
        "dk_ko_f_slack": (ko.slack_linear, "double"),
        "dk_ko_rinv": (panels(ko.rinv), "double"),
        "dk_ko_rinvt": (panels(ko.rinv.T), "double"),
    }
    return consts, arrays
