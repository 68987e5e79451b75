"""The heading frame as a wrapper around a controller's inputs and outputs.

A heading-frame model (:attr:`dkmpc.koopman.numpy_model.NumpyKoopman.heading_frame`)
predicts in the frame of the state a prediction starts from: world frame
translated to that state's horizontal position and turned about the vertical by
its yaw (:func:`dkmpc.koopman.numpy_model.to_heading_frame`). DK-MPC therefore
maps the state, the references, the obstacles and the path it linearises about
into the frame of the current state each step, and the predicted plan back; the
rotor commands are body-frame quantities and need no mapping.

:class:`HeadingFrame` is that map for one origin at a time, as one small affine
map ``s -> s M + b`` per direction (the same numbers as ``to_heading_frame``,
in a reused buffer).
"""

from __future__ import annotations

import math

import numpy as np


class HeadingFrame:
    """States and positions into and out of the heading frame of an origin state.

    Args:
        state_dim: the widest states mapped (12 or 16); narrower ones (12 of 16) use the same map.
    """

    def __init__(self, state_dim: int) -> None:
        self.state_dim = state_dim
        self._maps = ((np.eye(state_dim), np.zeros(state_dim)), (np.eye(state_dim), np.zeros(state_dim)))
        widths = {12, state_dim}
        self._views = {w: tuple((m[:w, :w], b[:w]) for m, b in self._maps) for w in widths}
        self._views[3] = tuple((m[:3, :3], b[:3]) for m, b in self._maps)  # the positions' block

    def at(self, origin: np.ndarray) -> HeadingFrame:
        """Set the frame to the heading frame of ``origin`` (``(>=12,)``: its px, py and yaw); returns ``self``."""
        x0, y0, yaw0 = float(origin[0]), float(origin[1]), float(origin[5])
        c, si = math.cos(yaw0), math.sin(yaw0)
        (mf, bf), (mi, bi) = self._maps
        for m, sg in ((mf, 1.0), (mi, -1.0)):
            for i in (0, 6):
                m[i, i] = m[i + 1, i + 1] = c
                m[i + 1, i], m[i, i + 1] = sg * si, -sg * si
        bf[0], bf[1], bf[5] = -(c * x0 + si * y0), si * x0 - c * y0, -yaw0
        bi[0], bi[1], bi[5] = x0, y0, yaw0
        return self

    def affine(self, width: int, inverse: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """``(M (width, width), b (width,))`` of the map ``s -> s M + b`` into (``inverse``: out of) the frame
        (views of the frame's own buffers: valid until the next :meth:`at`)."""
        return self._views[width][int(inverse)]

    def states(self, a: np.ndarray, inverse: bool = False) -> np.ndarray:
        """States ``(..., 12 or state_dim)``, or positions ``(..., 3)``, into (``inverse``: out of) the frame
        (a new array)."""
        m, b = self.affine(a.shape[-1], inverse)
        out = a @ m
        out += b
        return out

    def positions(self, p: np.ndarray, inverse: bool = False) -> np.ndarray:
        """World positions ``(..., 3)`` into (``inverse``: out of) the frame (a new array)."""
        return self.states(np.asarray(p, dtype=float), inverse)


def yaw_vector(a: np.ndarray, yaw_rad: float, out: np.ndarray) -> np.ndarray:
    """A world vector ``a`` (3,) in the heading frame of yaw ``yaw_rad`` (turned by ``-yaw`` about the
    vertical), into ``out`` (3,); returns ``out``."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    ax, ay = float(a[0]), float(a[1])
    out[0], out[1], out[2] = c * ax + s * ay, c * ay - s * ax, a[2]
    return out
