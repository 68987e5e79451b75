"""DK-MPC's fused step: the same numbers as the general path, in few NumPy calls.

It serves the common case, a step without obstacles on 12-column references
with the stage cost on the model states (a state-inclusive model), or on
16-column references of a rotor-state model whose stage cost leaves the rotor
states out (then only the last row's rotor speeds count, through the terminal
cost: the rotor feed-forward, :mod:`dkmpc.control.dkmpc.feedforward`); anything
else takes the general path of :class:`~dkmpc.control.dkmpc.latent_mpc.LatentMPC`,
which stays the reference implementation (``LatentMPCConfig.lean_step=False``
selects it always; the tests replay flights through both).

What is fused, all exact up to round-off:

* the heading frame of the stage references: the rotation is applied to the
  ``H-1`` reference rows by one product straight into the vector ``v`` of the
  linear term, the translation (``x0, y0, yaw0`` of the frame) becomes three
  more columns of the linear-term map (the sums of its stage columns of px, py
  and yaw);
* the unconstrained minimiser is ``U = K v`` with ``K = -Hess^{-1} M``
  precomputed (no linear term is formed unless the QP has to run);
* the soft state limits are checked on the predicted states at the limited
  states and steps only (the box rows are those predictions), one product; the
  rest of the plan's prediction is computed when a caller reads it
  (:class:`~dkmpc.control.dkmpc.condensed.PlanRollout`: ``ControlResult.predicted_x``, or one row
  of it), on the QP's plan as on the shortcut's;
* a constant disturbance (:meth:`~dkmpc.control.dkmpc.latent_mpc.LatentMPC.set_disturbance`)
  is three more entries of ``v`` (its columns of the linear term) and three
  more columns of the prediction.

With numba the arithmetic of a step (all of the above but the QP) runs as one
compiled call (:mod:`dkmpc.control.dkmpc.lean_kernel`); this module's NumPy code is
its reference (``LatentMPCConfig.compiled_step=False``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from dkmpc.control.dkmpc.condensed import PlanRollout, plan_in_world
from dkmpc.control.dkmpc.lean_kernel import for_step
from dkmpc.control.dkmpc.shaping import govern_reference
from dkmpc.state import NU, NX

if TYPE_CHECKING:
    from dkmpc.control.dkmpc.latent_mpc import LatentMPC

#: Frame columns of the 12-state: px, py, yaw (the translation).
_PX, _PY, _YAW = 0, 1, 5


class LeanStep:
    """The fused step of one :class:`~dkmpc.control.dkmpc.latent_mpc.LatentMPC` (see the module docstring).

    Args:
        mpc: the controller (its problem, box and buffers are read; its heading frame is set to each step's
            state, as the general path sets it).
    """

    def __init__(self, mpc: LatentMPC) -> None:
        self.mpc = mpc
        pb, n, H, ds = mpc.problem, mpc.n, mpc.horizon, mpc.state_dim
        self.n, self.H, self.ds, self.nU = n, H, ds, NU * H
        m = pb.linear_map(NX, mpc.u_hover) if ds == NX + NU else pb.linear_map(NX)
        self.frame = mpc.frame is not None
        self._st = slice(2 * n, 2 * n + NX * (H - 1))  # stage references in v
        self._up = slice(self._st.stop, self._st.stop + NU)  # u_prev in v
        cols = [m]
        if self.frame:  # the frame's translation of the stage references: three more columns
            stage = m[:, self._st].reshape(self.nU, H - 1, NX)
            cols.append(stage[:, :, [_PX, _PY, _YAW]].sum(axis=1))
        self._dist: slice | None = None
        if pb.dist_linear is not None:  # a constant disturbance: its columns last
            start = sum(c.shape[1] for c in cols)
            self._dist = slice(start, start + pb.dist_linear.shape[1])
            cols.append(pb.dist_linear)
        self.M = np.ascontiguousarray(np.hstack(cols))  # f = M v
        self.K = np.ascontiguousarray(pb.neg_hinv @ self.M)  # U = K v
        self.v = np.zeros(self.M.shape[1])
        self.v[self._up.stop] = 1.0
        self._z2 = self.v[: 2 * n].reshape(2, n)  # the encoder writes z0 and zH straight into v
        self._vst = self.v[self._st].reshape(H - 1, NX)
        self._rows2 = np.empty((2, NX))
        dp = pb.dist_pred
        self._zu = np.zeros(n + self.nU + (0 if dp is None else dp.shape[1]))  # [z0, U, d]: the prediction's columns
        self._pred_off = pb.pred_offset
        self._pred_m = pb.pred_full  # the prediction's map on [z0, U, d]
        box = mpc.box
        self._box_idx: np.ndarray | None = None
        if box is not None:
            # the box rows are the predicted states: (step, state) entries of the prediction, both sides
            idx, hi, lo = box.flat_index(NX), box.upper, box.lower
            if idx is not None:
                self._box_idx, self._box_hi, self._box_lo = idx, hi, lo
                self._box_p = np.ascontiguousarray(self._pred_m[idx])  # the prediction's rows at the box entries
                self._box_off = self._pred_off[idx]
        self.usable = box is None or self._box_idx is not None
        wsc = pb.stage.Wsc
        rotor_free = ds == NX + NU and wsc is not None and not (np.any(wsc[NX:]) or np.any(wsc[:, NX:]))
        #: reference widths the fused step takes (16: the stage ignores the rotor columns, the terminal reads them)
        self.widths = (NX, NX + NU) if rotor_free else (NX,)
        #: the compiled arithmetic (:mod:`dkmpc.control.dkmpc.lean_kernel`), or ``None``: NumPy
        self.kernel = for_step(mpc._enc, self) if mpc.config.compiled_step and self.usable else None

    def _arithmetic(self, v: np.ndarray) -> tuple[bool, np.ndarray]:
        """The NumPy reference of :class:`~dkmpc.control.dkmpc.lean_kernel.LeanKernel`: encode the two filled
        input rows into ``v[:2n]``, fill ``[z0, U, d]``; ``(feasible, U)``."""
        mpc, n = self.mpc, self.n
        mpc._enc.encode_inputs(2, self._z2)
        U = self.K @ v
        zu = self._zu
        zu[:n] = v[:n]
        zu[n : n + self.nU] = U
        if self._dist is not None:
            zu[n + self.nU :] = v[self._dist]
        feasible = bool((np.abs(U - mpc._u_mid) <= mpc._u_rad).all())
        if feasible and self._box_idx is not None:
            vals = self._box_p @ zu
            vals += self._box_off
            feasible = bool((vals <= self._box_hi).all() and (vals >= self._box_lo).all())
        return feasible, U

    def compute(self, x: np.ndarray, ref: np.ndarray):
        """One step on the model state ``x (ds,)`` and a ``(H+1, w)`` reference window (``w`` in :attr:`widths`)."""
        mpc = self.mpc
        if self.kernel is not None:
            return self._compiled(x, ref)
        if mpc._gov_limits is not None:
            ref = govern_reference(x, ref, mpc._gov_limits)
        enc, v = mpc._enc, self.v
        inp = enc.inputs(2)
        if mpc.frame is not None:
            fr = mpc.frame.at(x)
            rot, shift = fr.affine(NX)
            rows = self._rows2
            rows[0] = x[:NX]
            rows[1] = ref[-1, :NX]
            inp[:, :NX] = fr.states(rows)
            np.dot(ref[1:-1, :NX], rot, out=self._vst)  # the translation enters through v's three frame entries
            v[self._up.stop + 1 : self._up.stop + 4] = shift[[_PX, _PY, _YAW]]
        else:
            inp[0, :NX] = x[:NX]
            inp[1, :NX] = ref[-1, :NX]
            self._vst[:] = ref[1:-1, :NX]
        if self.ds > NX:
            inp[0, NX:] = x[NX:]
            inp[1, NX:] = ref[-1, NX:] if ref.shape[1] > NX else mpc.u_hover
        v[self._up] = mpc._u_prev
        self._put_disturbance()
        feasible, U = self._arithmetic(v)
        return self._conclude(x, feasible, U)

    def _compiled(self, x: np.ndarray, ref: np.ndarray):
        """:meth:`compute` through the compiled kernel (:mod:`dkmpc.control.dkmpc.lean_kernel`)."""
        self._put_disturbance()
        x = np.ascontiguousarray(x, dtype=float)
        ref = np.ascontiguousarray(ref, dtype=float)
        assert self.kernel is not None
        feasible, U = self.kernel.run(x, ref)
        return self._conclude(x, feasible, U.copy())

    def _put_disturbance(self) -> None:
        """This step's disturbance (model frame) into its entries of ``v`` (zero without one)."""
        if self._dist is not None:
            d = self.mpc._d
            self.v[self._dist] = 0.0 if d is None else d

    def _conclude(self, x: np.ndarray, feasible: bool, U: np.ndarray):
        """The result of a step whose ``v`` and ``[z0, U, d]`` are filled: the plan ``U`` when ``feasible``
        (its prediction a :class:`~dkmpc.control.dkmpc.condensed.PlanRollout`), else the QP; the prediction in the
        world frame."""
        mpc, v, n = self.mpc, self.v, self.n
        if feasible:
            mpc.solve_counts["unconstrained"] += 1
            origin = np.array(x[:NX], dtype=float) if self.frame else None
            rollout = PlanRollout(self._pred_m, self._pred_off, self._zu.copy(), origin, self.mpc.problem.pred_pos)
            res = mpc._finish(U, v[:n], True, rollout)
            mpc._path = rollout
            return res
        res = mpc._solve_and_finish(self.M @ v, v[:n].copy(), None, None, None, shortcut=False)
        p = plan_in_world(res, x, mpc.frame)  # the QP's plan: predicted when read, in the world frame then
        mpc._path = mpc._path if p is None else p
        return res
