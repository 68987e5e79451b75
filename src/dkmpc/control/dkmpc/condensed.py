"""The condensed latent MPC problem: prediction, cost, linear term and read-out as fixed matrices.

For ``z[k+1] = A z[k] + B u[k]`` and the stacked scaled inputs ``U = [u_0; ..;
u_{H-1}]`` (``nU = 4 H``) the prediction is ``z_k = Phi_k z_0 + Gamma_k U``, and
the cost of :mod:`dkmpc.control.dkmpc.latent_mpc` becomes ``0.5 U' Hess U + f' U``
with a Hessian fixed by ``A, B`` and the weights, and a linear term that is ONE
matrix-vector product each step::

    f = M v,   v = [z_0, z_H^ref, stage references, u_prev, 1]

The stage references are either raw model states (a stage cost on the scaled
states through the linear read-out ``s_sc = C z + c0``, the scaling folded into
``M``) or latents (a latent stage weight ``W``); with a rotor-state model and
12-column references the hover rotor references are folded into the constant
column. The read-out of the predicted states, ``s = S_pred [z_0, U] + s_0``, is
one matrix too.

A constant disturbance ``d`` entering every step as ``z[k+1] = A z[k] + B u[k] + E d``
(an acceleration the model does not know, :mod:`dkmpc.control.disturbance`) adds
``Psi_k d`` to each prediction, ``Psi_k = sum_{m<k} A^m E``: one more term
``F_d d`` in the linear term and ``S_d d`` in the read-out, both fixed matrices.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from dkmpc.control.classic.lqr import prediction_matrices
from dkmpc.koopman.numpy_model import heading_columns, heading_positions, to_heading_frame
from dkmpc.state import NU, NX

if TYPE_CHECKING:
    from dkmpc.control.base import ControlResult
    from dkmpc.control.dkmpc.frame import HeadingFrame


def acceleration_step(dt_s: float, state_dim: int = NX) -> np.ndarray:
    """``(state_dim, 3)`` what a constant acceleration ``a`` [m/s^2] adds to a quadrotor state (px, py, pz
    first, vx, vy, vz at 6..8) in one step of ``dt_s``: ``a dt^2 / 2`` to the positions, ``a dt`` to the
    velocities (DK-MPC's and NMPC's disturbance both)."""
    J = np.zeros((state_dim, 3))
    J[0:3] = 0.5 * dt_s * dt_s * np.eye(3)
    J[6:9] = dt_s * np.eye(3)
    return J


def acceleration_input(C: np.ndarray, s_half: np.ndarray, dt_s: float) -> np.ndarray:
    """``(n, 3)`` ``E`` of a constant acceleration on a quadrotor model (:func:`acceleration_step`), put
    into the latent through the least-squares inverse of the read-out ``C`` (for a state-inclusive model:
    into its state coordinates, scaled)."""
    J = acceleration_step(dt_s, C.shape[0])
    return np.linalg.pinv(C) @ (J / np.asarray(s_half, float)[:, None])


@dataclass(frozen=True)
class StageCost:
    """How the stage cost sees the references.

    Attributes:
        W: ``(n, n)`` latent stage weight (``C' Wsc C`` in the state mode).
        Wsc: ``(ds, ds)`` weight on scaled states, or ``None``: a latent stage cost on encoded references.
    """

    W: np.ndarray
    Wsc: np.ndarray | None = None

    @property
    def on_states(self) -> bool:
        return self.Wsc is not None


class CondensedProblem:
    """The fixed matrices of one condensed problem (see the module docstring).

    Args:
        A, B: ``(n, n)``, ``(n, 4)`` latent dynamics (scaled inputs).
        C, c0: ``(ds, n)``, ``(ds,)`` linear read-out ``s_sc ~ C z + c0``.
        s_center, s_half: ``(ds,)`` the model's state scaler.
        stage: the stage cost. P: ``(n, n)`` terminal weight.
        R, S: ``(4, 4)`` input and input-rate weights. u_bar: ``(4,)`` scaled input the input cost pulls to.
        horizon: H.
        dist_input: ``(n, nd)`` ``E``, how a constant disturbance enters each step (module docstring),
            or ``None``: no disturbance maps (:attr:`dist_linear` and :attr:`dist_pred` are ``None``).
    """

    def __init__(
        self,
        A: np.ndarray,
        B: np.ndarray,
        C: np.ndarray,
        c0: np.ndarray,
        s_center: np.ndarray,
        s_half: np.ndarray,
        stage: StageCost,
        P: np.ndarray,
        R: np.ndarray,
        S: np.ndarray,
        u_bar: np.ndarray,
        horizon: int,
        dist_input: np.ndarray | None = None,
    ) -> None:
        H, n, ds = horizon, A.shape[0], C.shape[0]
        self.horizon, self.n, self.ds, self.nU = H, n, ds, NU * H
        self.s_center, self.s_half, self.c0 = np.asarray(s_center, float), np.asarray(s_half, float), c0
        self.stage = stage
        phi, gam = prediction_matrices(A, B, H)
        self.phi, self.gam = phi, gam
        nU = self.nU
        hess = np.zeros((nU, nU))
        fz = np.zeros((nU, n))
        for k in range(1, H + 1):
            w = P if k == H else stage.W
            gw = gam[k].T @ w
            hess += 2.0 * gw @ gam[k]
            fz += 2.0 * gw @ phi[k]
        hess += 2.0 * np.kron(np.eye(H), R)
        D = np.eye(nU) - np.eye(nU, k=-NU)  # (D U)_k = u_k - u_{k-1}, u_{-1} handled in f
        hess += 2.0 * D.T @ np.kron(np.eye(H), S) @ D
        self.hessian = hess
        self.neg_hinv = -np.linalg.inv(0.5 * (hess + hess.T))
        f_prev = np.zeros((nU, NU))
        f_prev[:NU] = -2.0 * S  # from (u_0 - u_prev)' S (u_0 - u_prev)
        f_const = -2.0 * np.tile(R @ u_bar, H)
        fterm = 2.0 * gam[H].T @ P
        if stage.Wsc is not None:  # stage references are raw model states: fold the scaling in
            fstage = (
                np.concatenate([2.0 * gam[k].T @ C.T @ stage.Wsc for k in range(1, H)], axis=1)
                if H > 1
                else np.zeros((nU, 0))
            )
            inv_h = np.tile(1.0 / self.s_half, H - 1)
            shift = np.tile(self.s_center / self.s_half + c0, H - 1)
            fstage, f0 = fstage * inv_h, f_const + fstage @ shift
        else:
            fstage = (
                np.concatenate([2.0 * gam[k].T @ stage.W for k in range(1, H)], axis=1) if H > 1 else np.zeros((nU, 0))
            )
            f0 = f_const
        # columns of M: [z_0 (n), z_H ref (n), stage refs ((H-1) w), u_prev (4), 1]
        self._m_full = np.ascontiguousarray(np.hstack([fz, -fterm, -fstage, f_prev, f0[:, None]]))
        self._maps: dict[int, np.ndarray] = {}
        # linear read-out of the predicted states, s_sc = C z + c0, every k at once
        self.cphi = np.einsum("sn,knm->ksm", C, phi)  # (H+1, ds, n)
        self.cgam = np.einsum("sn,knm->ksm", C, gam)  # (H+1, ds, nU)
        keep = min(NX, ds)  # what a controller returns: the 12 physical states
        sh = np.tile(self.s_half[:keep], H + 1)
        self.pred_matrix = np.ascontiguousarray(
            sh[:, None] * np.hstack([self.cphi[:, :keep].reshape(-1, n), self.cgam[:, :keep].reshape(-1, nU)])
        )
        self.pred_offset = sh * np.tile(c0[:keep], H + 1) + np.tile(self.s_center[:keep], H + 1)
        #: ``(H+1, ds, nd)`` ``C Psi_k``; ``(nU, nd)`` ``F_d``; ``((H+1) keep, nd)`` ``S_d`` (None without ``E``)
        self.cpsi: np.ndarray | None = None
        self._psi: np.ndarray | None = None
        self.dist_linear: np.ndarray | None = None
        self.dist_pred: np.ndarray | None = None
        if dist_input is not None:
            E = np.asarray(dist_input, float)
            psi = np.zeros((H + 1, n, E.shape[1]))
            for k in range(1, H + 1):
                psi[k] = A @ psi[k - 1] + E
            fd = np.zeros((nU, E.shape[1]))
            for k in range(1, H + 1):
                fd += 2.0 * gam[k].T @ (P if k == H else stage.W) @ psi[k]
            cpsi = np.einsum("sn,knd->ksd", C, psi)
            self._psi, self.cpsi, self.dist_linear = psi, cpsi, fd
            self.dist_pred = np.ascontiguousarray(sh[:, None] * cpsi[:, :keep].reshape(-1, E.shape[1]))
        #: the prediction's map on ``[z_0, U, d]`` (``pred_matrix`` with ``dist_pred``'s columns, if any)
        dp = self.dist_pred
        self.pred_full = self.pred_matrix if dp is None else np.ascontiguousarray(np.hstack([self.pred_matrix, dp]))
        #: the positions' rows of ``pred_full`` and ``pred_offset`` (a plan's path without the rest of its prediction)
        self.pred_pos: tuple[np.ndarray, np.ndarray] | None = None
        if keep == NX:
            rows = (np.arange(H + 1)[:, None] * NX + np.arange(3)).reshape(-1)
            self.pred_pos = (np.ascontiguousarray(self.pred_full[rows]), self.pred_offset[rows].copy())

    def stage_width(self) -> int:
        """Columns of one stage reference in :meth:`linear_map`'s full layout: ds (states) or n (latents)."""
        return self.ds if self.stage.on_states else self.n

    def linear_map(self, width: int, hover_rotors: np.ndarray | None = None) -> np.ndarray:
        """``M`` for stage references of ``width`` columns (built once per width).

        ``width`` is :meth:`stage_width`, or 12 for a 16-state model on the state
        stage cost: the rotor references are then ``hover_rotors`` (4,), folded into
        the constant column.
        """
        if width in self._maps:
            return self._maps[width]
        full = self._m_full
        if width == self.stage_width():
            m = full
        else:
            if not (self.stage.on_states and self.ds == NX + NU and width == NX and hover_rotors is not None):
                raise ValueError(f"no linear map for {width}-column stage references")
            n, H, ds = self.n, self.horizon, self.ds
            st = np.arange(H - 1)[:, None] * ds + 2 * n
            i12, irot = (st + np.arange(NX)).reshape(-1), (st + np.arange(NX, ds)).reshape(-1)
            const = full[:, -1] + full[:, irot] @ np.tile(hover_rotors, H - 1)
            m = np.ascontiguousarray(np.hstack([full[:, : 2 * n], full[:, i12], full[:, -NU - 1 : -1], const[:, None]]))
        self._maps[width] = m
        return m

    def unconstrained(self, f: np.ndarray, out: np.ndarray) -> np.ndarray:
        """``U = -Hess^{-1} f`` into ``out`` (4H,)."""
        return np.dot(self.neg_hinv, f, out=out)

    def predict(self, zu: np.ndarray, d: np.ndarray | None = None) -> np.ndarray:
        """``(H+1, min(12, ds))`` predicted physical states from ``zu = [z_0, U]`` (linear read-out), with the
        disturbance ``d`` (nd,) when given."""
        s = self.pred_matrix @ zu
        s += self.pred_offset
        if d is not None and self.dist_pred is not None:
            s += self.dist_pred @ d
        return s.reshape(self.horizon + 1, -1)

    def rollout(self, z0: np.ndarray, U: np.ndarray, d: np.ndarray | None = None) -> PlanRollout:
        """:meth:`predict`'s prediction along ``U`` from ``z0`` (with ``d``), computed when read (model frame)."""
        parts = [z0, U] if self.dist_pred is None else [z0, U, np.zeros(self.dist_pred.shape[1]) if d is None else d]
        return PlanRollout(self.pred_full, self.pred_offset, np.concatenate(parts), None, self.pred_pos)

    def latents(self, z0: np.ndarray, U: np.ndarray, d: np.ndarray | None = None) -> np.ndarray:
        """``(H+1, n)`` predicted latents (for a model read out by a decoder), with the disturbance ``d``."""
        z = np.einsum("knm,m->kn", self.phi, z0) + np.einsum("knu,u->kn", self.gam, U)
        if d is not None and self._psi is not None:
            z += self._psi @ d
        return z


class PlanRollout:
    """A plan's prediction, computed when read (implements :class:`~dkmpc.control.base.Rollout`):
    ``pred = P [z_0, U, d] + off`` (:attr:`CondensedProblem.pred_full`), then out of the heading frame.

    Args:
        pred_matrix: ``(12 (H+1), m)`` the prediction's map ``P``. offset: ``(12 (H+1),)``.
        zu: ``(m,)`` the step's ``[z_0, U, d]`` (kept: pass a copy).
        origin: ``(12,)`` the state whose heading frame the plan was made in (kept: pass a copy), or
            ``None`` (the states as predicted); settable until the prediction is read.
        pos: the positions' rows of ``pred_matrix`` and ``offset`` (:attr:`CondensedProblem.pred_pos`), or
            ``None`` (:meth:`positions` from the whole prediction).
    """

    __slots__ = ("_P", "_off", "_pos", "_zu", "origin")

    def __init__(
        self,
        pred_matrix: np.ndarray,
        offset: np.ndarray,
        zu: np.ndarray,
        origin: np.ndarray | None,
        pos: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        self._P, self._off, self._zu, self.origin, self._pos = pred_matrix, offset, zu, origin, pos

    def positions(self) -> np.ndarray:
        """``(H+1, 3)`` the predicted positions (world frame where :attr:`origin` is set), from their rows alone."""
        if self._pos is None:
            return self.states()[:, :3].copy()
        P, off = self._pos
        p = P @ self._zu
        p += off
        p = p.reshape(-1, 3)
        return p if self.origin is None else heading_positions(p, self.origin, inverse=True)

    def states(self) -> np.ndarray:
        """``(H+1, 12)`` the predicted states (world frame where :attr:`origin` is set)."""
        p = self._P @ self._zu
        p += self._off
        p = p.reshape(-1, NX)
        return p if self.origin is None else to_heading_frame(p, self.origin, inverse=True)

    def state(self, k: int) -> np.ndarray | None:
        """``(12,)`` the predicted state ``k`` steps ahead (``None`` beyond the horizon)."""
        if not 0 <= k < self._off.size // NX:
            return None
        rows = slice(NX * k, NX * (k + 1))
        p = self._P[rows] @ self._zu
        p += self._off[rows]
        o = self.origin
        if o is None:
            return p
        r, x0, y0, yaw0 = p.tolist(), float(o[0]), float(o[1]), float(o[5])  # one row: Python floats are cheapest
        c, s = math.cos(yaw0), math.sin(yaw0)
        r[0], r[1], r[5], r[6], r[7] = heading_columns(r[0], r[1], r[5], r[6], r[7], x0, y0, yaw0, c, s, True)
        return np.array(r)


def plan_in_world(res: ControlResult, x: np.ndarray, frame: HeadingFrame | None) -> np.ndarray | PlanRollout | None:
    """Put ``res``, a plan made in the heading frame of ``x`` (or in the world frame, ``frame`` ``None``), into
    the world frame: its rollout's origin set (computed when read), or its given prediction turned.

    Returns:
        The plan's path for the next step's keep-out: the rollout, or ``(H+1, 3)`` predicted positions;
        ``None`` without a prediction.
    """
    r = res.rollout
    if isinstance(r, PlanRollout):
        r.origin = None if frame is None else np.array(x[:NX], dtype=float)
        return r
    p = res.predicted_x
    if p is None:
        return None
    if frame is not None:
        res.predicted_x = p = frame.at(x).states(p, inverse=True)
    return p[:, :3].copy()
