"""What ``dkmpc control info`` says of a DK-MPC controller's QP (sizes, conditioning, settings)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from dkmpc.state import NU

if TYPE_CHECKING:
    from dkmpc.control.dkmpc.latent_mpc import LatentMPC


def qp_info(ctrl: LatentMPC) -> dict:
    """Size and conditioning of the QP (for the structure without obstacles)."""
    lay = ctrl.layout(0)
    ev = np.linalg.eigvalsh(lay.qp.H)
    return {
        "solver": ctrl.config.solver,
        "horizon": ctrl.horizon,
        "latent_dim": ctrl.n,
        "state_dim": ctrl.state_dim,
        "variables": lay.qp.n,
        "input_variables": NU * ctrl.horizon,
        "slack_variables": lay.n_slack,
        "simple_bounds": lay.qp.n,
        "constraints": lay.m,
        "obstacle_rows_per_obstacle": ctrl.keep_out.row_count(1),
        "hessian_shape": list(lay.qp.H.shape),
        "hessian_condition": float(ev[-1] / ev[0]),
        "terminal": ctrl.config.terminal,
        "dare_regularised": bool(ctrl.dare_regularised),
        "u_hover_rad_s": [float(v) for v in ctrl.u_hover],
        "u_min_rad_s": [float(v) for v in ctrl.u_min],
        "u_max_rad_s": [float(v) for v in ctrl.u_max],
    }
