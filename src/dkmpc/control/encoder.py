"""The encoder on the controller's hot path: the same maths as
:meth:`NumpyKoopman.encode`, with transposed contiguous weights, preallocated
buffers and in-place activations (a few rows per step, where NumPy's per-call
overhead, not arithmetic, is the cost).

``dtype="float32"`` runs the MLP layers in single precision (the scaled state
part of a state-inclusive latent stays float64 and exact); their rounding is
about 1e-7 relative.
"""

from __future__ import annotations

import numpy as np

from dkmpc.errors import ConfigError
from dkmpc.koopman.numpy_model import NumpyKoopman

_INPLACE = {
    "tanh": lambda h: np.tanh(h, out=h),
    "relu": lambda h: np.maximum(h, 0.0, out=h),
}


class FastEncoder:
    """``phi(s)`` for up to ``max_rows`` rows at a time.

    Args:
        model: the latent model.
        dtype: ``"float64"`` or ``"float32"`` for the MLP layers.
        max_rows: largest batch :meth:`encode` is called with.
    """

    def __init__(self, model: NumpyKoopman, dtype: str = "float64", max_rows: int = 2) -> None:
        if dtype not in ("float64", "float32"):
            raise ConfigError(f"encoder dtype {dtype!r}; expected 'float64' or 'float32'")
        dt = np.dtype(dtype)
        self.model = model
        self.ds, self.n = model.state_dim, model.latent_dim
        inv_half = 1.0 / np.asarray(model.s_half, float)
        center = np.asarray(model.s_center, float)
        off = np.asarray(model.z_offset, float)
        self._inv_half = inv_half
        self._inc = bool(model.state_inclusive)
        nf = self.n - self.ds if self._inc else self.n
        # fold the input scaling into the first layer and the latent offset into the last bias
        w = [np.asarray(wi, float) for wi, _ in model.encoder_layers]
        b = [np.asarray(bi, float).copy() for _, bi in model.encoder_layers]
        if w:
            b[0] = b[0] - w[0] @ (center * inv_half)
            w[0] = w[0] * inv_half[None, :]
            b[-1] = b[-1] - off[self.n - nf :]
        self._state_shift = center * inv_half + (off[: self.ds] if self._inc else 0.0)
        self._plain_shift = center * inv_half  # an encoder without layers: z = s_sc - off
        self._off = off
        self._wt = [np.ascontiguousarray(wi.T, dtype=dt) for wi in w]
        self._b = [bi.astype(dt) for bi in b]
        self._dt = dt
        act = model.activation
        if act in _INPLACE:
            self._act = _INPLACE[act]
        else:  # any other activation of the model, not in place
            from dkmpc.koopman.numpy_model import ACTIVATIONS

            f = ACTIVATIONS[act]
            self._act = lambda h: np.copyto(h, f(h))
        self._bufs = {k: [np.empty((k, wi.shape[1]), dtype=dt) for wi in self._wt] for k in range(1, max_rows + 1)}
        self._sin = {k: np.empty((k, self.ds), dtype=dt) for k in range(1, max_rows + 1)}

    def encode(self, s: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Encode ``s (k, state_dim)`` into ``out (k, n)`` (float64) and return ``out``."""
        k, ds = s.shape[0], self.ds
        if not self._wt:
            np.multiply(s, self._inv_half, out=out[:, :ds])
            out[:, :ds] -= self._plain_shift
            if self._inc:
                out[:, ds:] = out[:, :ds]
            out -= self._off
            return out
        bufs = self._bufs[k]
        h = s
        if self._dt != np.float64:
            h = self._sin[k]
            h[...] = s
        last = len(self._wt) - 1
        for i, (wt, b) in enumerate(zip(self._wt, self._b)):
            if i < last:
                np.dot(h, wt, out=bufs[i])
                bufs[i] += b
                self._act(bufs[i])
                h = bufs[i]
            else:
                np.dot(h, wt, out=bufs[i])
        if self._inc:
            np.add(bufs[last], self._b[last], out=out[:, ds:])
            np.multiply(s, self._inv_half, out=out[:, :ds])
            out[:, :ds] -= self._state_shift
        else:
            np.add(bufs[last], self._b[last], out=out)
        return out
