"""Training windows in a model's scaled coordinates, loss evaluation over them, and the initial ``A, B``."""

from __future__ import annotations

import numpy as np
import torch

from dkmpc.errors import ConfigError
from dkmpc.koopman.config import TrainConfig
from dkmpc.koopman.losses import TERMS, loss_terms
from dkmpc.koopman.model import DeepKoopman, rate_row_mask

EVAL_CHUNK = 4096


class ScaledWindows:
    """Windows in the model's scaled coordinates, gathered per batch (no copies), on the model's device.

    Args:
        model: supplies the scaler and the device.
        windows: a :class:`dkmpc.data.windows.Windows` (physical units).
    """

    def __init__(self, model: DeepKoopman, windows) -> None:
        states = np.asarray(windows.states, dtype=float)
        if states.ndim != 2 or states.shape[1] != model.state_dim:
            raise ConfigError(
                f"windows hold {states.shape[-1]}-dim model states; this model expects {model.state_dim} "
                f"(rotor_states={model.cfg.rotor_states})"
            )
        dtype, dev = model.A.weight.dtype, model.A.weight.device
        self.device = dev
        with torch.no_grad():
            self.states = model.scale_s(torch.as_tensor(states, dtype=dtype, device=dev)).contiguous()
            inputs = torch.as_tensor(np.asarray(windows.inputs, float), dtype=dtype, device=dev)
            self.inputs = model.scale_u(inputs).contiguous()
        self.index = torch.as_tensor(np.asarray(windows.index, dtype=np.int64), device=dev)
        self._frame = model.heading_frame_scaled if model.cfg.heading_frame else None
        self._half = model.s_half.to(dtype)
        self.length = int(windows.length)
        self._steps = torch.arange(self.length + 1, device=dev)

    def __len__(self) -> int:
        return int(self.index.shape[0])

    def batch(
        self, which: torch.Tensor | slice, gen: torch.Generator | None = None, jitter: tuple[float, float] = (0.0, 0.0)
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``s_sc (B, L+1, ds)``, ``u_sc (B, L, 4)`` for windows ``which``.

        For a heading-frame model each window is in the heading frame of its first
        state, moved (with ``gen``) by a random yaw in ``+-jitter[0]`` rad and a
        random horizontal offset in ``+-jitter[1]`` m per axis (drawn on the CPU, whatever the device).
        """
        if isinstance(which, torch.Tensor):
            which = which.to(self.device)
        rows = self.index[which][:, None] + self._steps
        s = self.states[rows]
        if self._frame is None:
            return s, self.inputs[rows[:, :-1]]
        origin = s[:, 0]
        if gen is not None and (jitter[0] > 0 or jitter[1] > 0):
            r = (2 * torch.rand(s.shape[0], 3, generator=gen, dtype=s.dtype) - 1).to(s.device)
            sh = self._half
            origin = origin.clone()
            origin[:, 0] += r[:, 0] * jitter[1] / sh[0]
            origin[:, 1] += r[:, 1] * jitter[1] / sh[1]
            origin[:, 5] += r[:, 2] * jitter[0] / sh[5]
        return self._frame(s, origin), self.inputs[rows[:, :-1]]


@torch.no_grad()
def init_dynamics_lstsq(model: DeepKoopman, data: ScaledWindows, ridge: float = 1e-6, max_pairs: int = 200_000) -> None:
    """Set ``A, B`` to the ridge least-squares fit ``z_{k+1} ~ A z_k + B u_k``
    of the current encoder's latents over the first step of every window
    (evenly thinned to at most ``max_pairs`` pairs)."""
    which = torch.arange(len(data), device=data.device)
    if len(data) > max_pairs:
        which = torch.linspace(0, len(data) - 1, max_pairs, device=data.device).long()
    rows = data.index[which]
    off = model.z_offset()
    s01 = data.states[rows[:, None] + torch.arange(2, device=data.device)]
    if model.cfg.heading_frame:
        s01 = model.heading_frame_scaled(s01)
    z0 = model.encode_scaled(s01[:, 0], off).double()
    z1 = model.encode_scaled(s01[:, 1], off).double()
    uu = data.inputs[rows].double()
    x = torch.cat([z0, uu], dim=1)
    g = (x.T @ x / x.shape[0]).cpu()  # the solve on the CPU: gelsd has no CUDA version
    g = g + ridge * torch.eye(g.shape[0], dtype=g.dtype)
    rhs = (x.T @ z1 / x.shape[0]).cpu()
    theta = torch.linalg.lstsq(g, rhs, driver="gelsd").solution  # (n+4, n)
    n = z0.shape[1]
    constrained = torch.zeros(n, dtype=torch.bool)
    allowed = torch.ones(n, n + 4, dtype=torch.bool)
    if model.cfg.rate_rows != "full":  # each rate row on the columns it may use (DeepKoopman.dynamics)
        allowed[9:12, :n] = rate_row_mask(model.cfg, n).bool()
        constrained[9:12] = True
    mask, fixed_values = model.fixed_entries  # (n, n + 4) entries of [A B] physics fixes (physics_rows)
    fixed, values = mask.cpu().clone(), fixed_values.cpu().double()
    constrained |= fixed.any(dim=1)
    if model.cfg.heading_frame:
        allowed[:, :2] = False
    for r in torch.nonzero(constrained).flatten().tolist():  # row r: the free columns, on what the fixed leave
        keep = allowed[r] & ~fixed[r]
        fix_cols = torch.nonzero(fixed[r]).flatten()
        target = rhs[:, r] - g[:, fix_cols] @ values[r, fix_cols]
        theta[:, r] = 0.0
        if bool(keep.any()):
            sol = torch.linalg.lstsq(g[keep][:, keep], target[keep][:, None], driver="gelsd").solution
            theta[keep, r] = sol[:, 0]
        theta[fix_cols, r] = values[r, fix_cols]
    model.A.weight.copy_(theta[:n].T.to(model.A.weight.dtype))
    model.B.weight.copy_(theta[n:].T.to(model.B.weight.dtype))


@torch.no_grad()
def init_dynamics_near_stable(model: DeepKoopman, seed: int) -> None:
    """Set ``A = 0.99 I + noise / sqrt(n)`` (scale 0.01) and shrink ``B`` tenfold (seeded)."""
    n = model.latent_dim
    g = torch.Generator().manual_seed(int(seed))
    model.A.weight.copy_(0.99 * torch.eye(n) + 0.01 * torch.randn(n, n, generator=g) / n**0.5)
    model.B.weight.mul_(0.1)


@torch.no_grad()
def evaluate_terms(model: DeepKoopman, data: ScaledWindows, cfg: TrainConfig) -> dict[str, float]:
    """Every loss term averaged over all windows (in chunks, no gradients)."""
    sums: dict[str, float] = dict.fromkeys(TERMS, 0.0)
    n = len(data)
    for i in range(0, n, EVAL_CHUNK):
        terms = loss_terms(model, *data.batch(slice(i, i + EVAL_CHUNK)), cfg)
        w = min(EVAL_CHUNK, n - i) / n
        for k in TERMS:
            sums[k] += float(terms[k]) * w
    return sums
