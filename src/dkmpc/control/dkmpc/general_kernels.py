"""The general path's per-step work as compiled calls (numba), where NumPy's per-call overhead dominates.

A step with obstacles takes :class:`~dkmpc.control.dkmpc.latent_mpc.LatentMPC`'s general path; before any
QP it governs the window (:func:`~dkmpc.control.dkmpc.shaping.govern_reference`), pushes it out of the
keep-out balls (:func:`~dkmpc.control.dkmpc.shaping.deflect_reference`), linearises the keep-out
(:meth:`~dkmpc.control.dkmpc.constraints.ObstacleKeepOut.normals`) and encodes two rows
(:meth:`~dkmpc.control.dkmpc.encoder.FastEncoder.encode`): each a few dozen small NumPy calls on arrays of
tens of numbers. :class:`StepKernels` gives the four to the controller, compiled, or the NumPy
functions themselves, which stay the reference (``LatentMPCConfig.compiled_step=False``; tests replay
avoid flights through both: the same commands up to round-off).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from dkmpc.control.base import ObstacleWindow
from dkmpc.control.dkmpc.encoder_kernel import two_row_encoder
from dkmpc.control.dkmpc.shaping import deflect_reference, govern_reference
from dkmpc.control.jit import njit

if TYPE_CHECKING:
    from collections.abc import Sequence

    from dkmpc.control.dkmpc.condensed import CondensedProblem
    from dkmpc.control.dkmpc.constraints import ObstacleKeepOut
    from dkmpc.control.dkmpc.encoder import FastEncoder


def _govern(x, ref, lim_p, lim_y):
    """:func:`~dkmpc.control.dkmpc.shaping.govern_reference` as loops: ``ref`` itself, or a governed copy."""
    g = ref
    copied = False
    for k in range(ref.shape[0]):
        d0, d1, d2 = ref[k, 0] - x[0], ref[k, 1] - x[1], ref[k, 2] - x[2]
        dn = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        dy = ref[k, 5] - x[5]
        if dn > lim_p[k] or abs(dy) > lim_y[k]:
            if not copied:
                g = ref.copy()
                copied = True
            if dn > lim_p[k]:
                f = lim_p[k] / dn
                g[k, 0], g[k, 1], g[k, 2] = x[0] + d0 * f, x[1] + d1 * f, x[2] + d2 * f
            if abs(dy) > lim_y[k]:
                g[k, 5] = x[5] + (lim_y[k] if dy > 0 else -lim_y[k])
    return g


def _deflect(ref, centers, radii, keep_m):
    """:func:`~dkmpc.control.dkmpc.shaping.deflect_reference` as loops: ``ref`` itself, or a deflected copy."""
    r = ref
    copied = False
    for m in range(centers.shape[1]):  # the balls one after another, as the NumPy function
        reach = radii[m] + keep_m
        for k in range(ref.shape[0]):
            d0, d1, d2 = r[k, 0] - centers[k, m, 0], r[k, 1] - centers[k, m, 1], r[k, 2] - centers[k, m, 2]
            n = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            if n < reach:
                if not copied:
                    r = ref.copy()
                    copied = True
                s0, s1, s2 = (d0 / n, d1 / n, d2 / n) if n > 1e-9 else (0.0, 0.0, 1.0)
                r[k, 0] = centers[k, m, 0] + reach * s0
                r[k, 1] = centers[k, m, 1] + reach * s1
                r[k, 2] = centers[k, m, 2] + reach * s2
    return r


def _normals(P, off, shift, z0, c, radii, margin_m, tau_s, dt_s, ks, lin_at, path, has_path, pos):  # fmt: skip
    """:meth:`~dkmpc.control.dkmpc.constraints.ObstacleKeepOut.normals` as loops: ``(K+look, M, 3)`` normals and
    ``((K+look) M,)`` right-hand sides (``shift`` all zeros for none, ``path`` any array when ``has_path``
    is false)."""
    K, M = ks.shape[0], c.shape[1]
    look = 1 if tau_s > 0 else 0
    fr = np.dot(P, z0)
    p_free, cc, lin = np.empty((K + look, 3)), np.empty((K + look, M, 3)), np.empty((K + look, 3))
    for k in range(K):
        for i in range(3):
            p_free[k, i] = fr[3 * k + i] + off[3 * k + i] + shift[3 * k + i]
            lin[k, i] = path[lin_at[k], i] if has_path else pos[i]
        for m in range(M):
            for i in range(3):
                cc[k, m, i] = c[ks[k], m, i]
    if look:  # the look-ahead row: the plan's end and the obstacles extrapolated by tau
        last = c.shape[0] - 1
        prev = last - 1 if c.shape[0] > 1 else last
        for i in range(3):
            p_free[K, i] = p_free[K - 1, i] + tau_s * (fr[3 * K + i] + off[3 * K + i] + shift[3 * K + i])
            v_lin = (path[-1, i] - path[-2, i]) / dt_s if has_path and path.shape[0] >= 2 else 0.0
            lin[K, i] = lin[K - 1, i] + tau_s * v_lin
            for m in range(M):
                cc[K, m, i] = c[last, m, i] + tau_s * (c[last, m, i] - c[prev, m, i]) / dt_s
    nrm, rhs = np.empty((K + look, M, 3)), np.empty((K + look) * M)
    for k in range(K + look):
        for m in range(M):
            d0, d1, d2 = lin[k, 0] - cc[k, m, 0], lin[k, 1] - cc[k, m, 1], lin[k, 2] - cc[k, m, 2]
            norm = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            if norm <= 1e-9:
                n0, n1, n2 = 1.0, 0.0, 0.0
            else:
                q = max(norm, 1e-12)
                n0, n1, n2 = d0 / q, d1 / q, d2 / q
            nrm[k, m, 0], nrm[k, m, 1], nrm[k, m, 2] = n0, n1, n2
            a = n0 * (p_free[k, 0] - cc[k, m, 0]) + n1 * (p_free[k, 1] - cc[k, m, 1])
            rhs[k * M + m] = a + n2 * (p_free[k, 2] - cc[k, m, 2]) - (radii[m] + margin_m)
    return nrm, rhs


_govern_c = _deflect_c = _normals_c = None


def _compiled() -> bool:
    global _govern_c, _deflect_c, _normals_c
    if _govern_c is None:
        _govern_c, _deflect_c, _normals_c = njit(_govern), njit(_deflect), njit(_normals)
    return _govern_c is not None


class StepKernels:
    """The general path's governor, deflection, keep-out normals and two-row encoding, compiled or NumPy.

    Args:
        enc: the controller's encoder.
        compiled: the compiled calls where numba is there and covers them; ``False``: the NumPy functions.
    """

    def __init__(self, enc: FastEncoder, compiled: bool = True) -> None:
        self.compiled = bool(compiled) and _compiled()
        self._enc = enc
        self._two = two_row_encoder(enc) if self.compiled else None
        self._no_path = np.zeros((2, 3))

    def warm_up(
        self, keep_out: ObstacleKeepOut | None, problem: CondensedProblem, velocity_index: Sequence[int]
    ) -> None:
        """One call of each on a state at rest, so that loading (or compiling) them falls into the set-up,
        not into a flight's first step with obstacles. It leaves nothing behind that a step reads."""
        if not self.compiled:
            return
        H1, x = problem.horizon + 1, np.zeros(12)
        ref, lim = np.zeros((H1, 12)), (np.ones(H1), np.ones(H1))
        self.govern(x, ref, lim)
        self.deflect(ref, np.ones((H1, 1, 3)), np.ones(1), 0.1)
        self.encode(np.zeros((2, self._enc.ds)), np.empty((2, problem.n)))
        if keep_out is not None:
            obs = ObstacleWindow(np.ones((H1, 1, 3)), np.ones(1))
            self.normals(keep_out, problem, velocity_index, np.zeros(problem.n), obs, None, x[:3])

    def govern(self, x: np.ndarray, ref: np.ndarray, limits: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """:func:`~dkmpc.control.dkmpc.shaping.govern_reference`."""
        if not self.compiled:
            return govern_reference(x, ref, limits)
        x, ref = np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(ref, dtype=float)
        return _govern_c(x, ref, limits[0], limits[1])  # pyright: ignore[reportOptionalCall]

    def deflect(self, ref: np.ndarray, centers: np.ndarray, radii: np.ndarray, keep_m: float) -> np.ndarray:
        """:func:`~dkmpc.control.dkmpc.shaping.deflect_reference`."""
        if not self.compiled:
            return deflect_reference(ref, centers, radii, keep_m)
        r, c = np.ascontiguousarray(ref, dtype=float), np.ascontiguousarray(centers, dtype=float)
        return _deflect_c(r, c, np.ascontiguousarray(radii, dtype=float), float(keep_m))  # pyright: ignore[reportOptionalCall]

    def encode(self, s: np.ndarray, out: np.ndarray) -> np.ndarray:
        """:meth:`~dkmpc.control.dkmpc.encoder.FastEncoder.encode` (two rows compiled, any other count NumPy)."""
        if self._two is None or s.shape[0] != 2:
            return self._enc.encode(s, out)
        return self._two.encode(s, out)

    def normals(
        self,
        keep_out: ObstacleKeepOut,
        problem: CondensedProblem,
        velocity_index: Sequence[int],
        z0: np.ndarray,
        obstacles: ObstacleWindow,
        path_m: np.ndarray | None,
        position_m: np.ndarray,
        free: tuple[np.ndarray, np.ndarray] | None = None,
        free_shift: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`~dkmpc.control.dkmpc.constraints.ObstacleKeepOut.normals` (its arguments after ``keep_out``)."""
        if not self.compiled:
            return keep_out.normals(problem, velocity_index, z0, obstacles, path_m, position_m, free, free_shift)
        P, off = keep_out.free_rows(problem, velocity_index) if free is None else free
        # every array C-contiguous float64 (the indices int64): one compiled signature, loaded at warm-up
        c64 = np.ascontiguousarray
        shift = np.zeros(off.shape[0]) if free_shift is None else c64(free_shift, dtype=float)
        has_path = path_m is not None
        path = c64(path_m, dtype=float) if path_m is not None else self._no_path
        return _normals_c(  # pyright: ignore[reportOptionalCall]
            P, off, shift, c64(z0, dtype=float), c64(obstacles.centers_m, dtype=float),
            c64(obstacles.radii_m, dtype=float), float(keep_out.margin_m), float(keep_out.tau_s),
            float(keep_out.dt_s), keep_out.keep_out_steps, keep_out.linearisation_steps, path, has_path,
            c64(position_m, dtype=float),
        )  # fmt: skip
