"""The fused step's arithmetic as one compiled call (numba), where NumPy's per-call overhead dominates.

:class:`~dkmpc.control.dkmpc.lean_step.LeanStep` fills the encoder's input rows and the vector ``v`` of the
linear term in NumPy (the heading frame, the references, the previous command, the disturbance);
:class:`LeanKernel` then does in one call what the NumPy path does in some thirty: the two-row
encoder (trig inputs, the hidden layers, the final block product and the thrust observables, with the
matrices :class:`~dkmpc.control.dkmpc.encoder.FastEncoder` prepared), ``U = K v``, and the feasibility of
``U`` against the input bounds and the box rows (the prediction at the box's entries only; the rest of
the prediction is computed when a caller reads it, :class:`~dkmpc.control.dkmpc.condensed.PlanRollout`).
The same numbers as the NumPy path up to round-off (the compiled loops may sum in another order);
the NumPy path stays the reference (``LatentMPCConfig.compiled_step=False``; tests replay flights
through both).

It needs numba (a dependency of the package); without it, or for an encoder it does not cover (an
activation other than tanh and relu, thrust observables not on roll, pitch and yaw), the NumPy path
runs. The first use compiles the kernel (cached on disk by numba).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from dkmpc.control.jit import njit

if TYPE_CHECKING:
    from dkmpc.control.dkmpc.encoder import FastEncoder
    from dkmpc.control.dkmpc.lean_step import LeanStep

#: Activations the kernel implements, by code.
_ACT = {"tanh": 0, "relu": 1}


def _encode2(cat, ds, t, trig, hid, act, final, mono, mono_coef, quarter, n_thrust):  # fmt: skip
    """The latents ``(2, n)`` of the two model states in ``cat[:, :ds]`` (the encoder's two-row buffer
    ``[s, trig, 1, h_last, 1]``, filled here but for ``s``), as :meth:`FastEncoder.encode_inputs`."""
    di = ds + 2 * t
    for r in range(2):  # trig inputs
        for j in range(t):
            a = cat[r, trig[j]]
            cat[r, ds + j] = math.sin(a)
            cat[r, ds + t + j] = math.cos(a)
    h = np.ascontiguousarray(cat[:, : di + 1])  # [s, trig, 1]
    nh = len(hid)
    for L in range(nh):  # h = act([h_prev, 1] @ W_L)
        y = np.dot(h, hid[L])
        for r in range(2):
            for j in range(y.shape[1]):
                a = y[r, j]
                if act == 0:  # tanh a = sign(a) (1 - e) / (1 + e), e = exp(-2|a|): faster than libm's tanh
                    e = math.exp(-2.0 * min(abs(a), 20.0))
                    y[r, j] = (1.0 - e) / (1.0 + e) if a >= 0 else (e - 1.0) / (1.0 + e)
                else:
                    y[r, j] = max(a, 0.0)
        if nh - 1 == L:
            cat[:, di + 1 : di + 1 + y.shape[1]] = y
        else:
            h = np.ones((2, y.shape[1] + 1))
            h[:, : y.shape[1]] = y
    z = np.dot(cat, final)  # the final block product [s, trig, 1, h_last, 1] @ final
    if n_thrust:  # the thrust observables: signed monomials of the encoder's columns, times T
        for r in range(2):
            T = 0.0
            for j in range(4):
                w = cat[r, 12 + j]
                T += w * w * quarter[j]
            for m in range(mono.shape[0]):
                p = T
                for k in range(mono.shape[1]):
                    p *= cat[r, mono[m, k]]
                for q in range(n_thrust):
                    z[r, ds + q] += p * mono_coef[m, q]
    return z


def _core(
    cat, ds, t, trig, hid, act, final, mono, mono_coef, quarter, n_thrust,
    v, n, K, zu, nU, dist0, nd, U, u_mid, u_rad, box_p, box_off, box_hi, box_lo,
):  # fmt: skip
    """Encode the two rows of ``cat`` into ``v[:2n]``, then ``U = K v`` and its feasibility."""
    z = _encode2_c(cat, ds, t, trig, hid, act, final, mono, mono_coef, quarter, n_thrust)  # pyright: ignore[reportOptionalCall]
    for r in range(2):
        for c in range(n):
            v[r * n + c] = z[r, c]
    U[:] = np.dot(K, v)
    zu[:n] = v[:n]
    zu[n : n + nU] = U
    zu[n + nU :] = v[dist0 : dist0 + nd]
    for i in range(nU):
        if abs(U[i] - u_mid[i]) > u_rad[i]:
            return False
    if box_p.shape[0]:  # the prediction at the box's entries
        vals = np.dot(box_p, zu)
        for i in range(box_p.shape[0]):
            x = vals[i] + box_off[i]
            if x > box_hi[i] or x < box_lo[i]:
                return False
    return True


def _full(
    x, ref, lim_p, lim_y, use_gov, use_frame, u_hover, u_prev, up0, vst, tpos,
    cat, ds, t, trig, hid, act, final, mono, mono_coef, quarter, n_thrust,
    v, n, K, zu, nU, dist0, nd, U, u_mid, u_rad, box_p, box_off, box_hi, box_lo,
):  # fmt: skip
    """The whole fused step but the QP: the governor, the heading frame and the rows of ``v`` (as
    :meth:`~dkmpc.control.dkmpc.lean_step.LeanStep.compute` in NumPy), then :func:`_core`."""
    H1, w = ref.shape
    g = ref.copy()
    if use_gov:  # dkmpc.control.dkmpc.shaping.govern_reference
        for k in range(H1):
            d0, d1, d2 = g[k, 0] - x[0], g[k, 1] - x[1], g[k, 2] - x[2]
            dn = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            if dn > lim_p[k]:
                f = lim_p[k] / dn
                g[k, 0], g[k, 1], g[k, 2] = x[0] + d0 * f, x[1] + d1 * f, x[2] + d2 * f
            dy = g[k, 5] - x[5]
            if abs(dy) > lim_y[k]:
                g[k, 5] = x[5] + (lim_y[k] if dy > 0 else -lim_y[k])
    c, s, t0, t1, t2 = 1.0, 0.0, 0.0, 0.0, 0.0
    if use_frame:  # the heading frame of x: turned by -yaw, translated to x's position and yaw
        c, s = math.cos(x[5]), math.sin(x[5])
        t0, t1, t2 = -(c * x[0] + s * x[1]), s * x[0] - c * x[1], -x[5]
    for r in range(2):
        for j in range(12):
            cat[r, j] = x[j] if r == 0 else g[H1 - 1, j]
        if use_frame:
            px, py, vx, vy = cat[r, 0], cat[r, 1], cat[r, 6], cat[r, 7]
            cat[r, 0], cat[r, 1] = c * px + s * py + t0, c * py - s * px + t1
            cat[r, 6], cat[r, 7] = c * vx + s * vy, c * vy - s * vx
            cat[r, 5] += t2
    for k in range(1, H1 - 1):
        for j in range(12):
            vst[k - 1, j] = g[k, j]
        if use_frame:
            px, py, vx, vy = g[k, 0], g[k, 1], g[k, 6], g[k, 7]
            vst[k - 1, 0], vst[k - 1, 1] = c * px + s * py, c * py - s * px
            vst[k - 1, 6], vst[k - 1, 7] = c * vx + s * vy, c * vy - s * vx
    if use_frame:
        tpos[0], tpos[1], tpos[2] = t0, t1, t2
    for j in range(12, ds):  # rotor states: the state's, the last row's or hover
        cat[0, j] = x[j]
        cat[1, j] = g[H1 - 1, j] if w > 12 else u_hover[j - 12]
    for j in range(4):
        v[up0 + j] = u_prev[j]
    return _core_c(  # pyright: ignore[reportOptionalCall] (jitted before _full is, in _kernel)
        cat, ds, t, trig, hid, act, final, mono, mono_coef, quarter, n_thrust,
        v, n, K, zu, nU, dist0, nd, U, u_mid, u_rad, box_p, box_off, box_hi, box_lo,
    )  # fmt: skip


_compiled = None
_core_c = None
_encode2_c = None


def _kernel():
    global _compiled, _core_c, _encode2_c
    if _compiled is None:
        _encode2_c = njit(_encode2, fastmath=True)
        _core_c = njit(_core, fastmath=True)
        _compiled = njit(_full, fastmath=True)
    return _compiled


class TwoRowEncoder:
    """The two-row encoding of a :class:`~dkmpc.control.dkmpc.encoder.FastEncoder` as one compiled call.

    The general path encodes two rows a step (the state and the window's last row); this gives the same
    latents as :meth:`FastEncoder.encode` up to round-off. Use :func:`two_row_encoder`, which gives
    ``None`` where the kernel does not apply.
    """

    def __init__(self, enc: FastEncoder) -> None:
        self.cat = enc.rows_buffer[2]
        self._ds = enc.ds
        nt = enc.thrust_fast
        mono = enc.monomial_index.astype(np.int64) if nt else np.zeros((0, 1), dtype=np.int64)
        mono_coef = enc.monomial_coef if nt else np.zeros((0, 1))
        #: the encoder's arguments of the kernels, after ``cat``
        self.args = (
            enc.ds, len(enc.trig), np.asarray(enc.trig, dtype=np.int64),
            tuple(np.ascontiguousarray(w) for w in enc.hidden), _ACT[enc.model.activation], enc.final,
            mono, mono_coef, enc.quarter_w2 if nt else np.zeros(4), mono_coef.shape[1] if nt else 0,
        )  # fmt: skip

    def encode(self, s: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Encode ``s (2, state_dim)`` into ``out (2, n)``; returns ``out``."""
        self.cat[:, : self._ds] = s
        out[:] = _encode2_c(self.cat, *self.args)  # pyright: ignore[reportOptionalCall] (compiled in _kernel)
        return out


def two_row_encoder(enc: FastEncoder) -> TwoRowEncoder | None:
    """The compiled two-row encoder of ``enc``, or ``None`` (no numba, an activation or thrust
    observables the kernel does not cover)."""
    if _kernel() is None or enc.model.activation not in _ACT or not enc.hidden:
        return None
    if enc.thrust_w2 and not enc.thrust_fast:
        return None
    return TwoRowEncoder(enc)


class LeanKernel:
    """The compiled arithmetic of one :class:`~dkmpc.control.dkmpc.lean_step.LeanStep` (module docstring).

    Use :func:`for_step`, which gives ``None`` where the kernel does not apply.
    """

    def __init__(self, enc: TwoRowEncoder, step: LeanStep, kernel) -> None:
        self._f = kernel
        self._enc = enc
        self._step = step
        d = step.data
        self._U = np.empty(step.nU)
        box = d.box
        if box is not None:
            self._box = (box.pred, box.offset, box.upper, box.lower)
        else:
            self._box = (np.zeros((0, step.zu.size)), np.zeros(0), np.zeros(0), np.zeros(0))
        self._dist0, self._nd = (0, 0) if d.dist is None else (d.dist.start, d.dist.stop - d.dist.start)
        H1 = step.H + 1
        self._gov = (np.zeros(H1), np.zeros(H1)) if d.governor is None else d.governor
        self._tpos = step.v[d.frame] if d.frame is not None else np.zeros(3)

    def warm_up(self) -> None:
        """One call on a state at rest, so that loading (or compiling) the kernel falls into the set-up,
        not into the first step of a flight. It leaves nothing behind that a step reads."""
        st = self._step
        self.run(np.zeros(st.ds), np.zeros((st.H + 1, 12)))

    def run(self, x: np.ndarray, ref: np.ndarray) -> tuple[bool, np.ndarray]:
        """The step of ``x`` on the window ``ref`` (the disturbance already in ``v``): fills the step's
        ``v`` and ``[z0, U, d]``; returns ``(feasible, U)`` (``U`` the kernel's own buffer: copy it to keep it)."""
        st = self._step
        d = st.data
        lim_p, lim_y = self._gov
        ok = self._f(
            x, ref, lim_p, lim_y, d.governor is not None, st.frame, d.u_hover, st.mpc.previous_input,
            d.u_prev.start, st.stage_rows, self._tpos, self._enc.cat, *self._enc.args, st.v, st.n, d.K, st.zu,
            st.nU, self._dist0, self._nd, self._U, d.u_mid, d.u_rad, *self._box,
        )  # fmt: skip
        return bool(ok), self._U


def for_step(enc: FastEncoder, step: LeanStep) -> LeanKernel | None:
    """The kernel for ``step``, or ``None`` where it does not apply (as :func:`two_row_encoder`)."""
    two = two_row_encoder(enc)
    return None if two is None else LeanKernel(two, step, _kernel())
