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
layer, and one final product. Float64 throughout (float32 measured no faster
at these sizes).
"""

from __future__ import annotations

import numpy as np

from dkmpc.koopman.numpy_model import ACTIVATIONS, NumpyKoopman

_INPLACE = {
    "tanh": lambda h, out: np.tanh(h, out=out),
    "relu": lambda h, out: np.maximum(h, 0.0, out=out),
}


class FastEncoder:
    """``phi(s)`` for up to ``max_rows`` rows at a time.

    Args:
        model: the latent model.
        max_rows: largest batch :meth:`encode` is called with.
    """

    def __init__(self, model: NumpyKoopman, max_rows: int = 2) -> None:
        self.model = model
        ds, n = model.state_dim, model.latent_dim
        self.ds, self.n = ds, n
        self._trig = list(model.trig_inputs)
        t = len(self._trig)
        # a contiguous run of trig columns is read as a slice (a view), not by fancy indexing (a copy)
        if t and self._trig == list(range(self._trig[0], self._trig[0] + t)):
            self._trig_idx = slice(self._trig[0], self._trig[0] + t)
        else:
            self._trig_idx = self._trig
        self.di = di = ds + 2 * t  # encoder input [s, sin(s[trig]), cos(s[trig])]
        inv_half = np.ones(di)
        inv_half[:ds] = 1.0 / np.asarray(model.s_half, float)
        shift = np.zeros(di)
        shift[:ds] = np.asarray(model.s_center, float) * inv_half[:ds]  # s_sc = s * inv_half - shift
        off = np.asarray(model.z_offset, float)
        layers = [(np.asarray(w, float), np.asarray(b, float)) for w, b in model.encoder_layers]
        inc = bool(model.state_inclusive)
        # the hidden layers: h_{i+1} = act([h_i, 1] @ [W_i'; b_i'])
        self._hidden = []
        for i, (w, b) in enumerate(layers[:-1]):
            if i == 0:  # on raw s: fold the scaling in
                w, b = w * inv_half[None, :], b - w @ shift
            self._hidden.append(np.ascontiguousarray(np.vstack([w.T, b[None, :]])))
        # the final block product on [s, trig, 1, h_last, 1] -> z
        if layers:
            w_l, b_l = layers[-1]
            if len(layers) == 1:
                w_l, b_l = w_l * inv_half[None, :], b_l - w_l @ shift
            h_dim = w_l.shape[1] if len(layers) > 1 else 0
        else:
            h_dim = 0
        final = np.zeros((di + 1 + h_dim + 1, n))
        feat = slice(ds, n) if inc else slice(0, n)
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
        self._final = np.ascontiguousarray(final)
        act = model.activation
        if act in _INPLACE:
            self._act = _INPLACE[act]
        else:
            f = ACTIVATIONS[act]
            self._act = lambda h, out: np.copyto(out, f(h))
        widths = [m.shape[1] for m in self._hidden]
        self._cat, self._aug, self._tmp = {}, {}, {}
        for k in range(1, max_rows + 1):
            cat = np.ones((k, di + 1 + h_dim + 1))  # [s, trig, 1, h_last, 1]
            self._cat[k] = cat
            self._aug[k] = [np.ones((k, wd + 1)) for wd in widths[:-1]]  # [h_i, 1] for inner layers
            self._tmp[k] = [np.empty((k, wd)) for wd in widths]

    def encode(self, s: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Encode ``s (k, state_dim)`` into ``out (k, n)`` (C-contiguous float64); returns ``out``."""
        k, ds, di = s.shape[0], self.ds, self.di
        cat = self._cat[k]
        cat[:, :ds] = s
        if self._trig:
            t = len(self._trig)
            ang = s[:, self._trig_idx]
            np.sin(ang, out=cat[:, ds : ds + t])
            np.cos(ang, out=cat[:, ds + t : di])
        if self._hidden:
            h = cat[:, : di + 1]
            last = len(self._hidden) - 1
            aug, tmp = self._aug[k], self._tmp[k]
            for i, w in enumerate(self._hidden):
                np.dot(h, w, out=tmp[i])
                dst = cat[:, di + 1 : -1] if i == last else aug[i][:, :-1]
                self._act(tmp[i], dst)
                h = cat[:, di + 1 :] if i == last else aug[i]
        np.dot(cat, self._final, out=out)
        return out
