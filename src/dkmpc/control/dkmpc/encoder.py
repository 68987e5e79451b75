"""The encoder on the controller's hot path.

The same maths as :meth:`NumpyKoopman.encode` for the one or two rows a
control step encodes, where NumPy's per-call overhead, not arithmetic, is the
cost. So the calls are few:

* biases ride in the matrix products (every activation buffer carries a
  constant-1 column, every weight matrix a bias row), and the input scaling
  is folded into the first layer;
* the state part of a state-inclusive latent and the last (affine) layer are
  ONE product with a block matrix on ``[s, 1, h_last, 1]``, which also
  subtracts the latent offset.

A step is then one copy, one product and one in-place activation per hidden
layer, and one final product. Float64 throughout (docs/DESIGN.md: float32 was
no faster at these sizes).
"""

from __future__ import annotations

import numpy as np

from dkmpc.koopman.activations import ACTIVATIONS
from dkmpc.koopman.config import N_THRUST_FEATURES
from dkmpc.koopman.numpy_model import NumpyKoopman, thrust_observables

_INPLACE = {
    "tanh": lambda h, out: np.tanh(h, out=out),
    "relu": lambda h, out: np.maximum(h, 0.0, out=out),
}


class FastEncoder:
    """``phi(s)`` for up to ``max_rows`` rows at a time.

    Args:
        model: the latent model.
        max_rows: largest batch :meth:`encode` is called with.

    Attributes (not to be written):
        trig: the state columns whose sin and cos the encoder input appends; trig_columns: the same as a slice
            where they are contiguous.
        hidden: the hidden layers as ``[W'; b']`` (bias row last; the input scaling folded into the first).
        final: the final block matrix on ``[s, trig, 1, h_last, 1]``.
        thrust_w2: the thrust observables' hover ``w^2`` (0: none); thrust_fast: they are computed as
            monomials (``monomial_index``, ``monomial_coef``, ``quarter_w2``; :meth:`_setup_thrust`).
        rows_buffer: ``{k: (k, di + 1 + h + 1)}`` the ``[s, trig, 1, h_last, 1]`` buffer of a ``k``-row call.
    """

    def __init__(self, model: NumpyKoopman, max_rows: int = 2) -> None:
        self.model = model
        self._max_rows = max_rows
        ds, n = model.state_dim, model.latent_dim
        self.ds, self.n = ds, n
        self.trig = list(model.trig_inputs)
        t = len(self.trig)
        # a contiguous run of trig columns is read as a slice (a view), not by fancy indexing (a copy)
        if t and self.trig == list(range(self.trig[0], self.trig[0] + t)):
            self.trig_columns = slice(self.trig[0], self.trig[0] + t)
        else:
            self.trig_columns = self.trig
        self.di = di = ds + 2 * t  # encoder input [s, sin(s[trig]), cos(s[trig])]
        inv_half = np.ones(di)
        inv_half[:ds] = 1.0 / np.asarray(model.s_half, float)
        shift = np.zeros(di)
        shift[:ds] = np.asarray(model.s_center, float) * inv_half[:ds]  # s_sc = s * inv_half - shift
        off = np.asarray(model.z_offset, float)
        layers = [(np.asarray(w, float), np.asarray(b, float)) for w, b in model.encoder_layers]
        inc = bool(model.state_inclusive)
        self.thrust_w2 = float(model.thrust_w2) if inc else 0.0
        nf = N_THRUST_FEATURES if self.thrust_w2 > 0 else 0  # fixed thrust observables after the state
        # the hidden layers: h_{i+1} = act([h_i, 1] @ [W_i'; b_i'])
        self.hidden = []
        for i, (w, b) in enumerate(layers[:-1]):
            if i == 0:  # on raw s: fold the scaling in
                w, b = w * inv_half[None, :], b - w @ shift
            self.hidden.append(np.ascontiguousarray(np.vstack([w.T, b[None, :]])))
        # the final block product on [s, trig, 1, h_last, 1] -> z
        if layers:
            w_l, b_l = layers[-1]
            if len(layers) == 1:
                w_l, b_l = w_l * inv_half[None, :], b_l - w_l @ shift
            h_dim = w_l.shape[1] if len(layers) > 1 else 0
        else:
            h_dim = 0
        final = np.zeros((di + 1 + h_dim + 1, n))
        feat = slice(ds + nf, n) if inc else slice(0, n)
        if inc:
            final[:ds, :ds] = np.diag(inv_half[:ds])
            final[di, :ds] = -shift[:ds]
        if layers:
            if len(layers) == 1:  # the only layer acts on s directly
                final[:di, feat] += w_l.T
                final[di, feat] += b_l
            else:
                final[di + 1 : di + 1 + h_dim, feat] = w_l.T
                final[di + 1 + h_dim, feat] = b_l
        else:  # no MLP: the features are the scaled state itself
            final[:ds, feat] += np.diag(inv_half[:ds])[:, : n - ds] if inc else np.diag(inv_half[:ds])
            final[di, feat] -= shift[: n - ds] if inc else shift[:ds]
        final[di, :] -= off
        self.final = np.ascontiguousarray(final)
        act = model.activation
        if act in _INPLACE:
            self._act = _INPLACE[act]
        else:
            f = ACTIVATIONS[act].numpy
            self._act = lambda h, out: np.copyto(out, f(h))
        widths = [m.shape[1] for m in self.hidden]
        self.thrust_fast = bool(nf) and self.trig == [3, 4, 5]
        if self.thrust_fast:
            self._setup_thrust(ds, di)
        self.rows_buffer, self._aug, self._tmp = {}, {}, {}
        for k in range(1, max_rows + 1):
            cat = np.ones((k, di + 1 + h_dim + 1))  # [s, trig, 1, h_last, 1]
            self.rows_buffer[k] = cat
            self._aug[k] = [np.ones((k, wd + 1)) for wd in widths[:-1]]  # [h_i, 1] for inner layers
            self._tmp[k] = [np.empty((k, wd)) for wd in widths]

    def encode(self, s: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Encode ``s (k, state_dim)`` into ``out (k, n)`` (C-contiguous float64); returns ``out``."""
        self.rows_buffer[s.shape[0]][:, : self.ds] = s
        return self.encode_inputs(s.shape[0], out)

    def inputs(self, k: int) -> np.ndarray:
        """``(k, state_dim)`` the input buffer of a ``k``-row call: fill it, then :meth:`encode_inputs`."""
        return self.rows_buffer[k][:, : self.ds]

    def encode_inputs(self, k: int, out: np.ndarray) -> np.ndarray:
        """Encode the ``k`` states in :meth:`inputs`'s buffer into ``out (k, n)``; returns ``out``."""
        ds, di = self.ds, self.di
        cat = self.rows_buffer[k]
        s = cat[:, :ds]
        if self.trig:
            t = len(self.trig)
            ang = s[:, self.trig_columns]
            np.sin(ang, out=cat[:, ds : ds + t])
            np.cos(ang, out=cat[:, ds + t : di])
        if self.hidden:
            h = cat[:, : di + 1]
            last = len(self.hidden) - 1
            aug, tmp = self._aug[k], self._tmp[k]
            for i, w in enumerate(self.hidden):
                np.dot(h, w, out=tmp[i])
                dst = cat[:, di + 1 : -1] if i == last else aug[i][:, :-1]
                self._act(tmp[i], dst)
                h = cat[:, di + 1 :] if i == last else aug[i]
        np.dot(cat, self.final, out=out)
        if self.thrust_fast:
            g = self._g[k]
            np.take(cat, self.monomial_index, axis=1, out=g)
            m = np.multiply.reduce(g, axis=2)  # (k, monomials) of sin, cos, p, q, r
            f = m @ self.monomial_coef  # (k, 12) observables divided by T
            w = cat[:, 12:16]
            f *= ((w * w) @ self.quarter_w2)[:, None]  # times T = mean(w_i^2) / w_hover^2
            out[:, ds : ds + N_THRUST_FEATURES] += f
        elif self.thrust_w2:
            out[:, ds : ds + N_THRUST_FEATURES] += thrust_observables(s, self.thrust_w2, self.model.rotation2_scale)
        return out

    def _setup_thrust(self, ds: int, di: int) -> None:
        """The thrust observables as monomials of the columns ``encode`` already holds.

        Each of the observables of :func:`dkmpc.koopman.numpy_model.thrust_observables`
        (divided by ``T``) is a signed sum of products of up to five of: sin and cos of
        roll, pitch, yaw (written for the encoder input), the body rates ``p, q, r`` and
        the constant-1 column; one gather, one product, one matrix product and the
        scaling by ``T`` give all of them.
        """
        sr, sp, sy, cr, cp, cy, p, q, r = ds, ds + 1, ds + 2, ds + 3, ds + 4, ds + 5, 9, 10, 11
        e3 = [[(1, (cy, sp, cr)), (1, (sy, sr))], [(1, (sy, sp, cr)), (-1, (cy, sr))], [(1, (cp, cr))]]
        e1 = [[(1, (cy, cp))], [(1, (sy, cp))], [(-1, (sp,))]]
        e2 = [[(1, (cy, sp, sr)), (-1, (sy, cr))], [(1, (sy, sp, sr)), (1, (cy, cr))], [(1, (cp, sr))]]

        def times(terms, coef, *extra):
            return [(c * coef, f + extra) for c, f in terms]

        k = float(self.model.rotation2_scale)
        features = (
            [e3[i] for i in range(3)]
            + [times(e1[i], 1, q) for i in range(3)]
            + [times(e2[i], 1, p) for i in range(3)]
            + [
                times(e1[i], k, r, p) + times(e2[i], k, r, q) + times(e3[i], -k, p, p) + times(e3[i], -k, q, q)
                for i in range(3)
            ]
        )
        assert len(features) == N_THRUST_FEATURES
        monomials = [(j, c, f) for j, terms in enumerate(features) for c, f in terms]
        width = max(len(f) for _, _, f in monomials)
        self.monomial_index = np.array([f + (di,) * (width - len(f)) for _, _, f in monomials], dtype=np.intp)
        self.monomial_coef = np.zeros((len(monomials), N_THRUST_FEATURES))
        for i, (j, c, _) in enumerate(monomials):
            self.monomial_coef[i, j] = c
        self.quarter_w2 = np.full(4, 0.25 / self.thrust_w2)
        self._g = {n: np.empty((n,) + self.monomial_index.shape) for n in range(1, self._max_rows + 1)}


class WindowEncodings:
    """Latent references of a reference window, re-using the last window's encodings when the window
    shifted by one step or did not change (a latent stage cost encodes every row).

    Args:
        encoder: the encoder of the model.
    """

    def __init__(self, encoder: FastEncoder) -> None:
        self.encoder = encoder
        self.reset()

    def reset(self) -> None:
        """Forget the last window."""
        self._prev: np.ndarray | None = None
        self._codes: np.ndarray | None = None

    def encode(self, sr: np.ndarray) -> np.ndarray:
        """``(k, n)`` the encodings of the window ``sr (k, state_dim)``."""
        prev, zprev = self._prev, self._codes
        zr = np.empty((sr.shape[0], self.encoder.model.latent_dim))
        if prev is not None and zprev is not None and np.array_equal(sr[:-1], prev[1:]):
            zr[:-1] = zprev[1:]
            self.encoder.encode(sr[-1:], zr[-1:])
        elif prev is not None and zprev is not None and np.array_equal(sr, prev):
            zr[:] = zprev
        else:
            self.encoder.encode(sr, zr)
        self._prev, self._codes = sr.copy(), zr
        return zr
