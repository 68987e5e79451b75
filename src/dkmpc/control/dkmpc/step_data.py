"""The numbers of DK-MPC's step, as one frozen, public object.

A step without obstacles on a state-inclusive model (the stage cost on the model states) is a few maps
of one vector ``v``::

    v = [z0, zH, r_1 .. r_{H-1}, u_prev, 1, (x0, y0, yaw0), (d)]

(``z0`` and ``zH`` the encodings of the state and of the window's last row, ``r_k`` the stage
references, ``u_prev`` the previous command (scaled), the frame's translation of a heading-frame model,
the acceleration disturbance in the model's frame), and ``f = M v`` is the QP's linear term, ``U = K v``
its unconstrained minimiser, ``pred [z0, U, d] + pred_offset`` the plan's predicted states. The soft
state limits are the predictions at the limited (step, state) entries. A step among keep-out spheres adds
their rows (:class:`KeepOutData`: the free response and the plan's rows of the positions they read, and
the QP in whitened coordinates that takes them). :class:`StepData` holds these maps and limits; the C
export (:mod:`dkmpc.export.c_export`) and the tests read it, never the controller's private attributes;
:class:`~dkmpc.control.dkmpc.latent_mpc.LatentMPC` is the reference it is checked against (the exported
step flies the same commands, ``tests/export``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dkmpc.control.dkmpc.condensed import CondensedProblem
from dkmpc.control.dkmpc.constraints import BoxRows, ObstacleKeepOut
from dkmpc.control.dkmpc.obstacle_qp import QPLayout, WhitenedQP
from dkmpc.state import NU, NX

#: Frame columns of the 12-state: px, py, yaw (the translation).
FRAME_COLUMNS = (0, 1, 5)


@dataclass(frozen=True)
class BoxLimits:
    """The soft state limits as predicted entries: ``lower <= pred[index] @ [z0, U, d] + offset <= upper``.

    Attributes:
        index: ``(nb,)`` flat indices into the ``(H+1) x 12`` prediction (step-major).
        pred: ``(nb, n + nU + nd)`` the prediction's rows at those entries. offset: ``(nb,)``.
        upper, lower: ``(nb,)`` the limits (model units; ``inf`` where a side has none).
    """

    index: np.ndarray
    pred: np.ndarray
    offset: np.ndarray
    upper: np.ndarray
    lower: np.ndarray


@dataclass(frozen=True)
class KeepOutData:
    """A step's keep-out spheres (:class:`~dkmpc.control.dkmpc.constraints.ObstacleKeepOut`), the numbers of
    its rows and of the QP that takes them (:class:`~dkmpc.control.dkmpc.obstacle_qp.WhitenedQP`, every slot
    taken; a step with fewer spheres leaves the other slots' rows empty). Arrays are read-only.

    Attributes:
        slots: the spheres a step takes at most (``max_obstacles``). steps: ``(K,)`` the prediction steps with
            rows. linearisation_steps: ``(K,)`` the last path's rows they are linearised at.
        tau_s: the look-ahead past the horizon's end [s] (0: no look-ahead row). margin_m: the clearance [m].
        deflect: the window is pushed out of each ball before the step.
        free: ``(3 (K + look), n)`` the free response of the rows' positions (and, with a look-ahead, the
            velocity at step H) on ``z0``; free_offset: ``(3 (K + look),)``; free_dist: ``(3 (K + look), 3)``
            its columns of the disturbance (``None``: no disturbance maps).
        positions: ``(K + look, 3, 4H)`` the rows' positions on the plan ``U``; positions_white: the same on
            the whitened plan ``y = R U``.
        hessian: ``(nv, nv)`` the whitened QP's Hessian (identity on ``y``, the slacks' weights). rows:
            ``(4H + nb + rows, nv)`` its general rows ``[R^-1; box rows; keep-out rows]`` (the keep-out rows' plan
            columns 0: a step writes them). lower, upper: ``(nv,)`` its simple bounds. slack_linear: the
            slacks' linear weights. rinv: ``(4H, 4H)`` ``R^-1`` (``U = R^-1 y``).
    """

    slots: int
    steps: np.ndarray
    linearisation_steps: np.ndarray
    tau_s: float
    margin_m: float
    deflect: bool
    free: np.ndarray
    free_offset: np.ndarray
    free_dist: np.ndarray | None
    positions: np.ndarray
    positions_white: np.ndarray
    hessian: np.ndarray
    rows: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    slack_linear: np.ndarray
    rinv: np.ndarray

    @property
    def look(self) -> int:
        """1 with a look-ahead row per sphere, else 0."""
        return int(self.tau_s > 0)


def keep_out_data(
    keep_out: ObstacleKeepOut,
    problem: CondensedProblem,
    velocity_index: list[int],
    layout: QPLayout,
    slots: int,
    deflect: bool,
) -> KeepOutData | None:
    """The :class:`KeepOutData` of ``layout``, the QP of ``slots`` spheres; ``None`` where that QP is not the
    whitened one (OSQP, a time limit)."""
    qp = layout.qp
    if not isinstance(qp, WhitenedQP) or layout.pos_white is None:
        return None
    P, off = keep_out.free_rows(problem, velocity_index)
    D = keep_out.free_dist_rows(problem, velocity_index)
    inner = qp.qp
    return KeepOutData(
        slots=int(slots),
        steps=np.asarray(keep_out.keep_out_steps).copy(),
        linearisation_steps=np.asarray(keep_out.linearisation_steps).copy(),
        tau_s=float(keep_out.tau_s),
        margin_m=float(keep_out.margin_m),
        deflect=bool(deflect),
        free=_frozen(P),
        free_offset=_frozen(off),
        free_dist=None if D is None else _frozen(D),
        positions=_frozen(keep_out.position_rows(problem, velocity_index)),
        positions_white=_frozen(layout.pos_white),
        hessian=_frozen(inner.H),
        rows=_frozen(inner.rows),
        lower=_frozen(inner.lower),
        upper=_frozen(inner.upper),
        slack_linear=_frozen(layout.f[NU * problem.horizon :]),
        rinv=_frozen(qp.whitening.Rinv),
    )


@dataclass(frozen=True)
class StepData:
    """DK-MPC's step without obstacles as maps of ``v`` (module docstring). Arrays are read-only.

    Attributes:
        horizon: ``H``. latent_dim: ``n``. state_dim: the model's states (12, or 16 with rotor speeds).
        M: ``(4H, nv)`` ``f = M v``. K: ``(4H, nv)`` ``U = K v`` (``K = -Hess^{-1} M``).
        stage: the entries of ``v`` of the ``H-1`` stage references (12 each, step-major).
        u_prev: the entries of the previous command (4, scaled); the next entry is the constant 1.
        frame: the three entries of the heading frame's translation (``None``: a world-frame model).
        dist: the three entries of the disturbance (model frame) [m/s^2] (``None``: no disturbance columns).
        pred: ``((H+1) * 12, n + 4H + nd)`` the prediction on ``[z0, U, d]``. pred_offset: ``((H+1) * 12,)``.
        box: the soft state limits (``None``: none).
        u_mid, u_rad: ``(4H,)`` the middle and half-width of the scaled input bounds.
        u_hover: ``(4,)`` hover rotor speeds [rad/s].
        governor: the reference governor's ``(position (H+1,) [m], yaw (H+1,) [rad])`` limits, or ``None``.
        widths: the reference widths this step takes (12, and 16 where the stage ignores the rotor columns).
        keep_out: the keep-out spheres' rows and QP (``None``: a controller without obstacle slots).
    """

    horizon: int
    latent_dim: int
    state_dim: int
    M: np.ndarray
    K: np.ndarray
    stage: slice
    u_prev: slice
    frame: slice | None
    dist: slice | None
    pred: np.ndarray
    pred_offset: np.ndarray
    box: BoxLimits | None
    u_mid: np.ndarray
    u_rad: np.ndarray
    u_hover: np.ndarray
    governor: tuple[np.ndarray, np.ndarray] | None
    widths: tuple[int, ...]
    keep_out: KeepOutData | None = None

    @property
    def n_inputs(self) -> int:
        """``4H``, the plan's scaled inputs."""
        return NU * self.horizon

    def first_vector(self) -> np.ndarray:
        """``(nv,)`` a ``v`` with its constant 1 set and every other entry 0."""
        v = np.zeros(self.M.shape[1])
        v[self.u_prev.stop] = 1.0
        return v


def _frozen(a: np.ndarray) -> np.ndarray:
    """A read-only, C-contiguous float copy of ``a`` (the controller's own arrays stay writable)."""
    a = np.array(a, dtype=float, order="C", copy=True)
    a.setflags(write=False)
    return a


def step_data(
    problem: CondensedProblem,
    box: BoxRows | None,
    heading_frame: bool,
    u_hover_rad_s: np.ndarray,
    lb_scaled: np.ndarray,
    ub_scaled: np.ndarray,
    governor: tuple[np.ndarray, np.ndarray] | None,
    keep_out: KeepOutData | None = None,
) -> StepData | None:
    """The step data of a condensed problem on the quadrotor's 12 states (and the rotor speeds), or ``None``
    where the step has no such form: limits on entries the prediction does not hold.

    Args:
        problem: the condensed problem (its stage cost on the model states).
        box: the soft state limits' rows, or ``None``.
        heading_frame: a heading-frame model (three more entries of ``v``: the frame's translation).
        u_hover_rad_s: ``(4,)`` hover rotor speeds [rad/s].
        lb_scaled, ub_scaled: ``(4,)`` the input bounds, scaled.
        governor: the reference governor's limits, or ``None``.
        keep_out: the keep-out spheres' numbers (:func:`keep_out_data`), or ``None``.
    """
    pb, H, n = problem, problem.horizon, problem.n
    ds = pb.ds
    m = pb.linear_map(NX, u_hover_rad_s) if ds == NX + NU else pb.linear_map(NX)
    stage = slice(2 * n, 2 * n + NX * (H - 1))
    up = slice(stage.stop, stage.stop + NU)
    cols = [m]
    frame = None
    if heading_frame:  # the frame's translation of the stage references: three more columns
        st = m[:, stage].reshape(NU * H, H - 1, NX)
        frame = slice(m.shape[1], m.shape[1] + 3)
        cols.append(st[:, :, list(FRAME_COLUMNS)].sum(axis=1))
    dist = None
    if pb.dist_linear is not None:  # a constant disturbance: its columns last
        start = sum(c.shape[1] for c in cols)
        dist = slice(start, start + pb.dist_linear.shape[1])
        cols.append(pb.dist_linear)
    M = np.hstack(cols)
    limits = None
    if box is not None:
        idx = box.flat_index(NX)
        if idx is None:
            return None
        limits = BoxLimits(
            np.asarray(idx).copy(), _frozen(pb.pred_full[idx]), _frozen(pb.pred_offset[idx]),
            _frozen(box.upper), _frozen(box.lower),
        )  # fmt: skip
    wsc = pb.stage.Wsc
    rotor_free = ds == NX + NU and wsc is not None and not (np.any(wsc[NX:]) or np.any(wsc[:, NX:]))
    lb, ub = np.tile(lb_scaled, H), np.tile(ub_scaled, H)
    gov = None if governor is None else (_frozen(governor[0]), _frozen(governor[1]))
    return StepData(
        horizon=H,
        latent_dim=n,
        state_dim=ds,
        M=_frozen(M),
        K=_frozen(pb.neg_hinv @ M),
        stage=stage,
        u_prev=up,
        frame=frame,
        dist=dist,
        pred=_frozen(pb.pred_full),
        pred_offset=_frozen(pb.pred_offset),
        box=limits,
        u_mid=_frozen(0.5 * (lb + ub)),
        u_rad=_frozen(0.5 * (ub - lb)),
        u_hover=_frozen(u_hover_rad_s),
        governor=gov,
        widths=(NX, NX + NU) if rotor_free else (NX,),
        keep_out=keep_out,
    )
