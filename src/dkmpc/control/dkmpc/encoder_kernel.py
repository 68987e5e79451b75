"""The two-row encoding of a control step as one compiled call (numba), where NumPy's per-call overhead dominates.

A step without a latent stage cost encodes two rows: the state and the reference window's last row.
:class:`TwoRowEncoder` does it in one call with the matrices :class:`~dkmpc.control.dkmpc.encoder.FastEncoder`
prepared (trig inputs, the hidden layers, the final block product, the thrust observables); the same
latents as :meth:`FastEncoder.encode` up to round-off (the compiled loops may sum in another order).
:class:`~dkmpc.control.dkmpc.general_kernels.StepKernels` calls it; without numba, or for an encoder it
does not cover (an activation other than tanh and relu, thrust observables not on roll, pitch and yaw),
the NumPy encoder runs. The first use compiles it (cached on disk by numba).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from dkmpc.control.jit import njit

if TYPE_CHECKING:
    from dkmpc.control.dkmpc.encoder import FastEncoder

#: Activations the kernel implements, by code.
_ACT = {"tanh": 0, "relu": 1}
_encode2_c = None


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


def _compiled():
    """The compiled two-row encoder (compiled at the first call), or ``None`` without numba."""
    global _encode2_c
    if _encode2_c is None:
        _encode2_c = njit(_encode2, fastmath=True)
    return _encode2_c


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
        out[:] = _encode2_c(self.cat, *self.args)  # pyright: ignore[reportOptionalCall] (compiled in _compiled)
        return out


def two_row_encoder(enc: FastEncoder) -> TwoRowEncoder | None:
    """The compiled two-row encoder of ``enc``, or ``None`` (no numba, an activation or thrust
    observables the kernel does not cover)."""
    if _compiled() is None or enc.model.activation not in _ACT or not enc.hidden:
        return None
    if enc.thrust_w2 and not enc.thrust_fast:
        return None
    return TwoRowEncoder(enc)
