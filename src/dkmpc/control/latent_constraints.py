"""DK-MPC's soft constraint rows: the state box and the linearised obstacle keep-out.

Both act on the linear state read-out of the condensed prediction
(``s_sc = C (Phi_k z0 + Gamma_k U) + c0``) and share one slack per group.
"""

from __future__ import annotations

import numpy as np

NU = 4


def build_box(ctrl):
    """Soft state box rows ``G U - s <= b0 - E z0`` (both sides, steps k = 1..H).

    Args:
        ctrl: a :class:`~dkmpc.control.latent_mpc.LatentMPC` being set up.

    Returns:
        ``{"G": (2 H nb, 4H), "E": (2 H nb, n), "b0": (2 H nb,)}`` or ``None``
        without limits (``nb`` limited states).
    """
    cfg, H = ctrl.config, ctrl.H
    if not cfg.state_abs_max:
        return None
    names = ctrl.model.state_names
    idx = np.array([names.index(nm) for nm in cfg.state_abs_max])
    lim = np.array([cfg.state_abs_max[nm] for nm in cfg.state_abs_max], float)
    sh, sc = ctrl.model.s_half[idx], ctrl.model.s_center[idx]
    cphi = ctrl._cphi.reshape(H + 1, ctrl.ds, ctrl.n)[1:, idx]  # (H, nb, n)
    cgam = ctrl._cgam.reshape(H + 1, ctrl.ds, -1)[1:, idx]
    g = (sh[None, :, None] * cgam).reshape(-1, cgam.shape[-1])
    e = (sh[None, :, None] * cphi).reshape(-1, ctrl.n)
    off = np.tile(sh * ctrl.c0[idx] + sc, H)
    lim_t = np.tile(lim, H)
    return dict(G=np.vstack([g, -g]), E=np.vstack([e, -e]),
                b0=np.concatenate([lim_t - off, lim_t + off]))


def obstacle_rows(ctrl, z0: np.ndarray, qp):
    """Halfspaces ``n'(p_k - c_k) >= r + margin - s`` about the last predicted path.

    ``n`` is the unit vector from the obstacle centre to the previous plan's
    (shifted) predicted position; the keep-out ball is replaced by its tangent
    halfspace there.

    Args:
        ctrl: the :class:`~dkmpc.control.latent_mpc.LatentMPC`.
        z0: ``(n,)`` current latent. qp: the QP with the obstacle rows.

    Returns:
        The full constraint matrix (box rows kept) and the ``(H M,)`` right-hand sides.
    """
    c, r = ctrl._obstacles
    H, nU, m = ctrl.H, NU * ctrl.H, ctrl.model
    ph = m.s_half[:3]
    free = (ctrl._cphi @ z0).reshape(H + 1, ctrl.ds)[1:, :3]  # scaled, minus c0
    p_free = ph * (free + ctrl.c0[:3]) + m.s_center[:3]  # (H, 3) free-response positions
    if ctrl._pred_pos is None:
        lin = np.tile(ctrl._x_pos, (H, 1))  # no plan yet: linearise about where it is
    else:
        lin = np.vstack([ctrl._pred_pos[2:], ctrl._pred_pos[-1:]])
    d = lin[:, None, :] - c[1:]  # (H, M, 3)
    norm = np.linalg.norm(d, axis=-1, keepdims=True)
    nrm = np.where(norm > 1e-9, d / np.maximum(norm, 1e-12), np.array([1.0, 0.0, 0.0]))
    pg = (ph[None, :, None] * ctrl._cgam.reshape(H + 1, ctrl.ds, nU)[1:, :3])  # (H, 3, nU)
    rows = -np.einsum("kmi,kiu->kmu", nrm, pg).reshape(-1, nU)
    rhs = (-(r[None, :] + ctrl.config.obstacle_margin_m)
           + np.einsum("kmi,kmi->km", nrm, p_free[:, None, :] - c[1:])).reshape(-1)
    G = qp.G_full.copy()
    G[qp.n_box:, :nU] = rows
    return G, rhs



def governor_limits(cfg, horizon: int, dt_s: float) -> tuple[np.ndarray, np.ndarray] | None:
    """``(H+1,)`` position [m] and yaw [rad] funnels of the reference governor, or ``None`` if off."""
    if cfg.governor_distance_m is None:
        return None
    t = np.arange(horizon + 1) * dt_s
    return (cfg.governor_distance_m + cfg.governor_speed_m_s * t,
            cfg.governor_yaw_rad + cfg.governor_yaw_rate_rad_s * t)


def govern_reference(x: np.ndarray, ref: np.ndarray, limits: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """The reference window with every row pulled inside the governor's funnel.

    Row ``k``'s position is moved along the line to the vehicle until it lies
    within ``limits[0][k]`` of ``x``'s position, its yaw to within
    ``limits[1][k]`` of ``x``'s yaw; rows already inside are untouched (a
    smooth path flown closely is never changed, a raw step becomes a bounded
    "carrot" that moves with the vehicle).

    Args:
        x: ``(12,)`` current state.
        ref: ``(H+1, >=12)`` reference window.
        limits: from :func:`governor_limits`.

    Returns:
        ``ref`` itself when nothing is outside the funnel, else a governed copy.
    """
    lim_p, lim_y = limits
    d = ref[:, :3] - x[:3]
    n = np.sqrt(np.einsum("ki,ki->k", d, d))
    dy = ref[:, 5] - x[5]
    over, yover = n > lim_p, np.abs(dy) > lim_y
    if not (over.any() or yover.any()):
        return ref
    r = ref.copy()
    if over.any():
        r[over, :3] = x[:3] + d[over] * (lim_p[over] / n[over])[:, None]
    if yover.any():
        r[yover, 5] = x[5] + np.clip(dy[yover], -lim_y[yover], lim_y[yover])
    return r
