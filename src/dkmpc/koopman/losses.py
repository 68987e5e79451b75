"""Loss terms of the deep Koopman model, in scaled coordinates.

``L = recon_weight L_recon + linear_weight L_linear + stability_weight L_stab
+ weight_decay ||W||^2 + prediction_weight L_pred`` (:class:`~dkmpc.koopman.config.TrainConfig`;
the first four are the paper's lambda1..lambda4) with

* ``L_recon = mean ||s_k - dec(enc(s_k))||^2`` over every state of a window;
* ``L_linear = mean_j ||enc(s_{j+1}) - (A enc(s_j) + B u_j)||^2`` (one-step
  latent consistency at every step of the window, or at the first
  ``cfg.linear_loss_steps``; the paper's term for L = 1);
* ``L_stab = max(0, rho(A) - 1)^2``, rho the spectral radius (exact value,
  analytic gradient of the dominant eigenvalue, see :func:`spectral_radius`);
* ``||W||^2``: sum of squares of the encoder and decoder weight matrices
  (biases and ``A, B`` excluded, so it does not pull the dynamics to zero);
* ``L_pred = mean_{j=1..L} ||s_j - dec(A^j-propagated latent)||^2``: the
  decoded multi-step prediction over the window (beyond the paper), each
  channel weighted by :func:`channel_weights` (normalised to mean 1) if given,
  and step ``j`` by ``j^-step_weight_power`` (normalised to mean 1).

"Mean" is over batch, steps and state channels (a mean squared error).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch

from dkmpc.koopman.config import TrainConfig

if TYPE_CHECKING:
    from dkmpc.koopman.model import DeepKoopman

TERMS = ("recon", "linear", "stab", "weights", "pred", "total")


class _SpectralRadius(torch.autograd.Function):
    """rho(A) with d rho / dA = Re(conj(lam) / |lam| * outer(w, v)) for the
    dominant eigenvalue ``lam`` (right eigenvector ``v``, left ``w`` with
    ``w v = 1``). When the eigenvector matrix is numerically singular (repeated
    defective eigenvalues) the gradient falls back to that of the spectral norm
    ``sigma_max(A) >= rho(A)``: ``outer(u1, v1)``."""

    @staticmethod
    def forward(ctx, a: torch.Tensor) -> torch.Tensor:
        a64 = a.detach().double().cpu().numpy()
        lam, vecs = np.linalg.eig(a64)
        i = int(np.argmax(np.abs(lam)))
        rho = float(np.abs(lam[i]))
        grad = None
        if rho > 0 and np.linalg.cond(vecs) < 1e8:
            w = np.linalg.inv(vecs)[i]
            g = np.real(np.conj(lam[i]) / rho * np.outer(w, vecs[:, i]))
            if np.all(np.isfinite(g)):
                grad = g
        if grad is None:
            uu, _, vt = np.linalg.svd(a64)
            grad = np.outer(uu[:, 0], vt[0])
        ctx.save_for_backward(torch.as_tensor(grad, dtype=a.dtype, device=a.device))
        return torch.as_tensor(rho, dtype=a.dtype, device=a.device)

    @staticmethod
    def backward(ctx, grad_out: torch.Tensor) -> torch.Tensor:
        (g,) = ctx.saved_tensors
        return grad_out * g


def spectral_radius(a: torch.Tensor) -> torch.Tensor:
    """Differentiable spectral radius of a square matrix ``a`` (n, n) -> ()."""
    return _SpectralRadius.apply(a)


def stability_loss(a: torch.Tensor) -> torch.Tensor:
    """``max(0, rho(A) - 1)^2``: zero for stable A, smooth at the boundary."""
    return torch.clamp(spectral_radius(a) - 1.0, min=0.0) ** 2


def weight_penalty(model: DeepKoopman) -> torch.Tensor:
    """Sum of squares of encoder and decoder weight matrices."""
    total = torch.zeros((), dtype=model.A.weight.dtype, device=model.A.weight.device)
    for part in (model.encoder, model.decoder):
        if part is None:
            continue
        for name, p in part.named_parameters():
            if name.endswith("weight"):
                total = total + (p * p).sum()
    return total


def prediction_loss(
    model, z0: torch.Tensor, s_next: torch.Tensor, u_sc: torch.Tensor, off: torch.Tensor, cfg: TrainConfig
) -> torch.Tensor:
    """``L_pred``: decoded ``A^j``-propagated latents from ``z0 (B, n)`` against
    ``s_next (B, L, ds)`` (scaled states 1..L of the windows) under ``u_sc (B, L, 4)``."""
    zz = model.rollout_latent(z0, u_sc)[:, 1:]
    sq = (model.decode_scaled(zz, off) - s_next) ** 2
    w = channel_weights(cfg, model.s_half)
    if w is not None:
        sq = sq * (w * (w.numel() / w.sum())).to(device=sq.device, dtype=sq.dtype)  # weights normalised to mean 1
    if cfg.step_weight_power > 0:  # step j of the window weighs j^-power, normalised to mean 1
        j = torch.arange(1, sq.shape[1] + 1, dtype=sq.dtype, device=sq.device)
        wj = j ** (-cfg.step_weight_power)
        sq = sq * (wj / wj.mean())[None, :, None]
    return torch.mean(sq)


def channel_weights(cfg: TrainConfig, s_half: torch.Tensor) -> torch.Tensor | None:
    """``(ds,)`` prediction-loss weights per scaled channel, or ``None`` for equal weights.

    ``cfg.prediction_channel_weights`` (or ones), with the three position and the three velocity
    channels set to ``(h / cfg.position_error_m)^2`` and ``(h / cfg.velocity_error_m_s)^2`` where those
    are given, ``h`` the largest half-range of the three (``s_half``; one weight for the three axes,
    as before): the weight of a physical error, the same in a 2 m arena as in a 12 m one.
    """
    ds = int(s_half.shape[0])
    if cfg.prediction_channel_weights is None and cfg.position_error_m is None and cfg.velocity_error_m_s is None:
        return None
    w = torch.ones(ds, dtype=torch.float64, device=s_half.device)
    if cfg.prediction_channel_weights is not None:
        w = torch.as_tensor(cfg.prediction_channel_weights, dtype=torch.float64, device=s_half.device)
    half = s_half.detach().double()
    for sl, scale in ((slice(0, 3), cfg.position_error_m), (slice(6, 9), cfg.velocity_error_m_s)):
        if scale is not None:
            w[sl] = (half[sl].max() / scale) ** 2
    return w


def loss_terms(model, s_sc: torch.Tensor, u_sc: torch.Tensor, cfg: TrainConfig) -> dict[str, torch.Tensor]:
    """Every loss term for a batch of windows.

    Args:
        model: a :class:`~dkmpc.koopman.model.DeepKoopman`.
        s_sc: ``(B, L+1, ds)`` scaled model states.
        u_sc: ``(B, L, 4)`` scaled inputs.
        cfg: the training configuration (loss weights).

    Returns:
        ``{term: scalar tensor}`` for every name in :data:`TERMS` (unweighted
        terms; ``total`` is the weighted sum).
    """
    off = model.z_offset()
    k = u_sc.shape[1] if cfg.linear_loss_steps is None else min(cfg.linear_loss_steps, u_sc.shape[1])
    z = model.encode_scaled(s_sc[:, : k + 1], off)  # (B, k+1, n)
    zero = torch.zeros((), dtype=z.dtype, device=z.device)
    if model.decoder is not None and cfg.recon_weight > 0:
        recon = torch.mean((model.decode_scaled(z, off) - s_sc[:, : k + 1]) ** 2)
    else:
        recon = zero  # linear read-out reconstructs exactly
    z_next = model.step(z[:, :-1], u_sc[:, :k])
    linear = torch.mean((z[:, 1:] - z_next) ** 2)
    stab = stability_loss(model.dynamics()[0]) if cfg.stability_weight > 0 else zero
    weights = weight_penalty(model) if cfg.weight_decay > 0 else zero
    with torch.set_grad_enabled(torch.is_grad_enabled() and cfg.prediction_weight > 0):
        pred = prediction_loss(model, z[:, 0], s_sc[:, 1:], u_sc, off, cfg)  # always reported
    total = (
        cfg.recon_weight * recon
        + cfg.linear_weight * linear
        + cfg.stability_weight * stab
        + cfg.weight_decay * weights
        + cfg.prediction_weight * pred
    )
    return {"recon": recon, "linear": linear, "stab": stab, "weights": weights, "pred": pred, "total": total}
