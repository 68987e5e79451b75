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

from dkmpc.control.dkmpc.lean_kernel import for_step
from dkmpc.control.dkmpc.shaping import govern_reference
from dkmpc.control.dkmpc.step_data import FRAME_COLUMNS, StepData
from dkmpc.state import NX

if TYPE_CHECKING:
    from dkmpc.control.dkmpc.latent_mpc import LatentMPC


class LeanStep:
    """The fused step of one :class:`~dkmpc.control.dkmpc.latent_mpc.LatentMPC` (see the module docstring).

    Args:
        mpc: the controller (its heading frame is set to each step's state, as the general path sets it).
        data: the controller's step data (:attr:`~dkmpc.control.dkmpc.latent_mpc.LatentMPC.step_data`).
    """

    def __init__(self, mpc: LatentMPC, data: StepData) -> None:
        self.mpc = mpc
        self.data = d = data
        n, H = d.latent_dim, d.horizon
        self.n, self.H, self.ds, self.nU = n, H, d.state_dim, d.n_inputs
        self.frame = d.frame is not None
        #: ``v`` of this step (:mod:`~dkmpc.control.dkmpc.step_data`): the encoder writes z0 and zH straight into it
        self.v = d.first_vector()
        self._z2 = self.v[: 2 * n].reshape(2, n)
        #: ``(H-1, 12)`` the stage references in ``v`` (a view)
        self.stage_rows = self.v[d.stage].reshape(H - 1, NX)
        self._rows2 = np.empty((2, NX))
        nd = 0 if d.dist is None else d.dist.stop - d.dist.start
        #: ``[z0, U, d]``: the prediction's columns, this step
        self.zu = np.zeros(n + self.nU + nd)
        #: reference widths the fused step takes (16: the stage ignores the rotor columns, the terminal reads them)
        self.widths = d.widths
        #: the compiled arithmetic (:mod:`dkmpc.control.dkmpc.lean_kernel`), or ``None``: NumPy
        self.kernel = for_step(mpc.encoder, self) if mpc.config.compiled_step else None

    def _arithmetic(self, v: np.ndarray) -> tuple[bool, np.ndarray]:
        """The NumPy reference of :class:`~dkmpc.control.dkmpc.lean_kernel.LeanKernel`: encode the two filled
        input rows into ``v[:2n]``, fill ``[z0, U, d]``; ``(feasible, U)``."""
        d, n = self.data, self.n
        self.mpc.encoder.encode_inputs(2, self._z2)
        U = d.K @ v
        zu = self.zu
        zu[:n] = v[:n]
        zu[n : n + self.nU] = U
        if d.dist is not None:
            zu[n + self.nU :] = v[d.dist]
        feasible = bool((np.abs(U - d.u_mid) <= d.u_rad).all())
        box = d.box
        if feasible and box is not None:
            vals = box.pred @ zu
            vals += box.offset
            feasible = bool((vals <= box.upper).all() and (vals >= box.lower).all())
        return feasible, U

    def compute(self, x: np.ndarray, ref: np.ndarray) -> tuple[bool, np.ndarray]:
        """The arithmetic of one step on the model state ``x (ds,)`` and a ``(H+1, w)`` reference window (``w`` in
        :attr:`widths`): fills :attr:`v` and :attr:`zu`; ``(feasible, U)``, ``U (4H,)`` the unconstrained plan
        and ``feasible`` whether it meets every limit (the controller then takes it, else solves the QP on
        ``M v``: :meth:`~dkmpc.control.dkmpc.latent_mpc.LatentMPC.compute`)."""
        mpc, d = self.mpc, self.data
        if self.kernel is not None:
            return self._compiled(x, ref)
        if d.governor is not None:
            ref = govern_reference(x, ref, d.governor)
        enc, v = mpc.encoder, self.v
        inp = enc.inputs(2)
        if mpc.frame is not None:
            fr = mpc.frame.at(x)
            rot, shift = fr.affine(NX)
            rows = self._rows2
            rows[0] = x[:NX]
            rows[1] = ref[-1, :NX]
            inp[:, :NX] = fr.states(rows)
            np.dot(ref[1:-1, :NX], rot, out=self.stage_rows)  # the translation enters through v's frame entries
            v[d.frame] = shift[list(FRAME_COLUMNS)]
        else:
            inp[0, :NX] = x[:NX]
            inp[1, :NX] = ref[-1, :NX]
            self.stage_rows[:] = ref[1:-1, :NX]
        if self.ds > NX:
            inp[0, NX:] = x[NX:]
            inp[1, NX:] = ref[-1, NX:] if ref.shape[1] > NX else mpc.u_hover
        v[d.u_prev] = mpc.previous_input
        self._put_disturbance()
        return self._arithmetic(v)

    def _compiled(self, x: np.ndarray, ref: np.ndarray) -> tuple[bool, np.ndarray]:
        """:meth:`compute` through the compiled kernel (:mod:`dkmpc.control.dkmpc.lean_kernel`)."""
        self._put_disturbance()
        x = np.ascontiguousarray(x, dtype=float)
        ref = np.ascontiguousarray(ref, dtype=float)
        assert self.kernel is not None
        feasible, U = self.kernel.run(x, ref)
        return feasible, U.copy()

    def _put_disturbance(self) -> None:
        """This step's disturbance (model frame) into its entries of ``v`` (zero without one)."""
        dist = self.data.dist
        if dist is not None:
            d = self.mpc.disturbance_in_frame
            self.v[dist] = 0.0 if d is None else d
