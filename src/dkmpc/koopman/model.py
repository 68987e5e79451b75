"""The deep Koopman model: :class:`DeepKoopman` (encoder, decoder, ``A``, ``B``).

The maths is that of :mod:`dkmpc.koopman.numpy_model` (the NumPy export the
controllers run): scaled state ``s_sc = (s - s_center) / s_half``, scaled input
``u_sc = (u - u_center) / u_half``, latent ``z = enc(s) - z_offset`` (with
``enc(s) = [s_sc, mlp(h)]`` when state-inclusive, ``h = s_sc`` or, with
``cfg.trig_inputs``, ``[s_sc, sin, cos of roll, pitch, yaw]``), ``z[k+1] = A z[k] +
B u_sc[k]`` and a decoder (MLP on ``z + z_offset``, or the linear read-out
``s_sc = z[:ds] + z_offset[:ds]``).

With ``cfg.hover_origin`` the offset is ``z_offset = enc(hover_sc)``,
recomputed from the current encoder at every call, so hover maps to ``z = 0``
exactly during and after training; the inputs are then centred at the hover
rotor speed by whoever builds the model (see :func:`dkmpc.koopman.fit.build_model`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from dkmpc.errors import ConfigError
from dkmpc.koopman.activations import ACTIVATIONS
from dkmpc.koopman.config import ModelConfig
from dkmpc.koopman.numpy_model import NumpyKoopman, heading_columns, thrust_terms
from dkmpc.koopman.physics_rows import integrator_entries, physics_entries
from dkmpc.koopman.spec import ModelSpec, VehicleFacts
from dkmpc.plant.profiles import PELICAN
from dkmpc.state import EULER, POS, RATES, VEL, model_state_names


def _mlp(sizes: Sequence[int], activation: str) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(ACTIVATIONS[activation].torch_module())
    return nn.Sequential(*layers)


def rate_row_mask(cfg: ModelConfig, n: int) -> torch.Tensor:
    """``(3, n)`` which latent coordinates the ``p, q, r`` rows of ``A`` may take (``cfg.rate_rows``)."""
    m = torch.ones(3, n)
    if cfg.rate_rows in ("pose_free", "rotors"):
        m[:, 2:6] = 0.0
    if cfg.rate_rows == "rotors":  # p, q: the body rates (9..11) and the rotor states (12..15) only
        m[:2] = 0.0
        m[:2, 9:16] = 1.0
    return m


class DeepKoopman(nn.Module):
    """Encoder, decoder and linear latent dynamics, with the scaler inside.

    Args:
        cfg: the model's configuration (sizes, activation, observables, frame).
        s_center, s_half: ``(state_dim,)`` state scaler (physical units).
        u_center, u_half: ``(4,)`` input scaler [rad/s].
        hover_state: ``(state_dim,)`` physical hover state (used when
            ``cfg.hover_origin``); zeros if not given.
        dt_s: sample time [s].
        vehicle: the facts of the vehicle the model is for (default: the
            Pelican's, with the hover at the input scaler's centre).
        seed: seeds the initial weights (without touching the global RNG).
        meta: provenance kept in the model file (training data, split, ...).
    """

    # buffers (registered in __init__), typed for the checker
    s_center: torch.Tensor
    s_half: torch.Tensor
    u_center: torch.Tensor
    u_half: torch.Tensor
    hover_state: torch.Tensor
    _position_mask: torch.Tensor
    _fixed: torch.Tensor
    _fixed_values: torch.Tensor
    decoder: nn.Sequential | None

    def __init__(
        self,
        cfg: ModelConfig,
        *,
        s_center: np.ndarray,
        s_half: np.ndarray,
        u_center: np.ndarray,
        u_half: np.ndarray,
        hover_state: np.ndarray | None = None,
        dt_s: float = 0.01,
        vehicle: VehicleFacts | None = None,
        seed: int = 0,
        meta: dict[str, Any] | None = None,
    ) -> None:
        super().__init__()
        self.cfg = cfg
        self.dt_s = float(dt_s)
        self.meta = dict(meta or {})
        self.vehicle = vehicle or VehicleFacts.of(PELICAN, u_center)
        ds = cfg.state_dim
        for name, arr, size in (
            ("s_center", s_center, ds),
            ("s_half", s_half, ds),
            ("u_center", u_center, 4),
            ("u_half", u_half, 4),
        ):
            a = np.asarray(arr, dtype=float)
            if a.shape != (size,):
                raise ConfigError(f"{name} has shape {a.shape}; expected ({size},) for this config")
            if name.endswith("half") and np.any(a <= 0):
                raise ConfigError(f"{name} must be > 0 everywhere; found {a}")
            self.register_buffer(name, torch.tensor(a, dtype=torch.float32))
        hs = np.zeros(ds) if hover_state is None else np.asarray(hover_state, dtype=float)
        if hs.shape != (ds,):
            raise ConfigError(f"hover_state has shape {hs.shape}; expected ({ds},)")
        self.register_buffer("hover_state", torch.tensor(hs, dtype=torch.float32))
        n = cfg.latent_dim
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(seed))
            self.trig_idx = (3, 4, 5) if cfg.trig_inputs else ()
            n_in = ds + 2 * len(self.trig_idx)
            self.encoder = _mlp((n_in, *cfg.hidden, cfg.feature_dim), cfg.activation)
            self.decoder = None if cfg.state_inclusive else _mlp((n, *reversed(cfg.hidden), ds), cfg.activation)
            self.A = nn.Linear(n, n, bias=False)
            mask = torch.ones(n, n)
            if cfg.heading_frame:  # state-inclusive: latent coordinates 0, 1 are px, py
                mask[2:, :2] = 0.0
            if cfg.rate_rows != "full":
                mask[RATES] *= rate_row_mask(cfg, n)
            self.register_buffer("_position_mask", mask, persistent=False)
            fixed, values = physics_entries(
                cfg, self.vehicle, hs, np.asarray(s_half, float), np.asarray(u_half, float), self.dt_s
            )
            fixed_i, values_i = integrator_entries(cfg)  # rows apart from physics_entries' (the 12-state's
            fixed, values = fixed | fixed_i, np.where(fixed_i, values_i, values)  # position and attitude)
            self.register_buffer("_fixed", torch.tensor(fixed), persistent=False)  # (n, n + 4) over [A B]
            self.register_buffer("_fixed_values", torch.tensor(values, dtype=torch.float32), persistent=False)
            self.B = nn.Linear(4, n, bias=False)

    @property
    def _structured(self) -> bool:
        """``A, B`` are not the raw weights: masked or with fixed kinematic rows (see :meth:`dynamics`)."""
        c = self.cfg
        return (
            c.kinematic_rows
            or c.kinematic_attitude
            or c.motor_rows
            or c.physics_rows
            or c.heading_frame
            or c.rate_rows != "full"
        )

    # --- scaled coordinates -------------------------------------------------
    @property
    def fixed_entries(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(mask, values)``, both ``(n, n + 4)`` over ``[A B]``: the entries the physics and integrator rows fix."""
        return self._fixed, self._fixed_values

    @property
    def state_dim(self) -> int:
        return self.cfg.state_dim

    @property
    def rotor_states(self) -> bool:
        return self.cfg.rotor_states

    @property
    def latent_dim(self) -> int:
        return self.cfg.latent_dim

    @property
    def state_names(self) -> tuple[str, ...]:
        return model_state_names(self.cfg.rotor_states)

    @property
    def spec(self) -> ModelSpec:
        """The model contract this model fulfils (stored in its file)."""
        return ModelSpec.build(self.cfg, self.dt_s, self.vehicle)

    def _lift(self, s_sc: torch.Tensor) -> torch.Tensor:
        h = s_sc
        if self.cfg.heading_frame:  # the MLP does not see the horizontal position
            h = torch.cat([torch.zeros_like(s_sc[..., :2]), s_sc[..., 2:]], dim=-1)
        if self.trig_idx:
            idx = list(self.trig_idx)
            ang = s_sc[..., idx] * self.s_half[idx] + self.s_center[idx]
            h = torch.cat([h, torch.sin(ang), torch.cos(ang)], dim=-1)
        feat = self.encoder(h)
        if not self.cfg.state_inclusive:
            return feat
        if self.cfg.thrust_features:
            return torch.cat([s_sc, self._thrust(s_sc), feat], dim=-1)
        return torch.cat([s_sc, feat], dim=-1)

    def thrust_w2(self) -> float:
        """Normaliser of the thrust observables: mean squared hover rotor speed [rad^2/s^2] (0: none)."""
        if not self.cfg.thrust_features:
            return 0.0
        w = self.hover_state[12:16].double()
        if not bool(torch.all(w > 0)):  # no hover state: the centre of the input scaler
            w = self.u_center.double()
        return float(torch.mean(w**2))

    def _thrust(self, s_sc: torch.Tensor) -> torch.Tensor:
        """Torch twin of :func:`dkmpc.koopman.numpy_model.thrust_observables` on scaled states."""
        s = s_sc[..., 3:16] * self.s_half[3:16] + self.s_center[3:16]  # roll .. rotor speeds
        t = torch.mean(s[..., 9:13] ** 2, dim=-1) / self.thrust_w2()
        terms = thrust_terms(torch.sin(s[..., :3]), torch.cos(s[..., :3]), s[..., 6:9], t, self.cfg.rotation2_scale)
        return torch.stack(terms, dim=-1)

    def heading_frame_scaled(
        self, s_sc: torch.Tensor, origin_sc: torch.Tensor | None = None, inverse: bool = False
    ) -> torch.Tensor:
        """Scaled states ``(N, L, ds)`` in (``inverse``: out of) the heading frame of
        ``origin_sc (N, ds)`` (default: each row's first state), in scaled coordinates
        (torch twin of :func:`dkmpc.koopman.numpy_model.to_heading_frame`)."""
        o = (s_sc[:, 0] if origin_sc is None else origin_sc)[:, None]
        ch, cc = self.s_half, self.s_center
        phys = [s_sc[..., i] * ch[i] + cc[i] for i in (0, 1, 5, 6, 7)]
        x0, y0, yaw0 = (o[..., 0] * ch[0] + cc[0], o[..., 1] * ch[1] + cc[1], o[..., 5] * ch[5] + cc[5])
        px, py, yaw, vx, vy = phys
        cols = heading_columns(px, py, yaw, vx, vy, x0, y0, yaw0, torch.cos(yaw0), torch.sin(yaw0), inverse)
        out = s_sc.clone()
        for i, col in zip((0, 1, 5, 6, 7), cols):
            out[..., i] = (col - cc[i]) / ch[i]
        return out

    def z_offset(self) -> torch.Tensor:
        """``(n,)`` latent offset: the lift of hover, or zeros."""
        if not self.cfg.hover_origin:
            return torch.zeros(self.latent_dim, dtype=self.s_half.dtype, device=self.s_half.device)
        return self._lift(self.scale_s(self.hover_state)[None])[0]

    def scale_s(self, s: torch.Tensor) -> torch.Tensor:
        return (s - self.s_center) / self.s_half

    def unscale_s(self, s_sc: torch.Tensor) -> torch.Tensor:
        return s_sc * self.s_half + self.s_center

    def scale_u(self, u: torch.Tensor) -> torch.Tensor:
        return (u - self.u_center) / self.u_half

    def encode_scaled(self, s_sc: torch.Tensor, z_offset: torch.Tensor | None = None) -> torch.Tensor:
        """``(..., ds)`` scaled states -> ``(..., n)`` latents."""
        off = self.z_offset() if z_offset is None else z_offset
        return self._lift(s_sc) - off

    def decode_scaled(self, z: torch.Tensor, z_offset: torch.Tensor | None = None) -> torch.Tensor:
        """``(..., n)`` latents -> ``(..., ds)`` scaled states."""
        off = self.z_offset() if z_offset is None else z_offset
        if self.decoder is not None:
            return self.decoder(z + off)
        ds = self.state_dim
        return z[..., :ds] + off[:ds]

    def dynamics(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The latent ``(A (n, n), B (n, 4))`` the model steps with.

        These are ``A.weight`` and ``B.weight``, except with
        ``cfg.kinematic_rows``: the position rows are then the trapezoidal
        integral of the velocity rows, ``A_p = E_p + c (E_v + A_v)``,
        ``B_p = c B_v`` with ``c = dt / 2 * s_half_v / s_half_p`` per axis
        (in these latent coordinates position and velocity are scaled and
        vanish at hover, where the velocity is zero), and the stored position
        rows of ``A.weight`` are ignored (see :meth:`sync_dynamics`). With
        ``cfg.heading_frame`` the horizontal-position columns of ``A`` are zero
        outside the position rows (the dynamics do not depend on where the vehicle
        is; in the heading frame the training positions stay near 0, so nothing
        else would keep those entries at 0). With ``cfg.kinematic_attitude`` the roll, pitch and
        yaw rows are likewise the trapezoidal integral of the ``p, q, r`` rows (the small-angle
        Euler kinematics; everything else about the attitude is left to those rate rows).
        """
        a, b = self.A.weight, self.B.weight
        if self.cfg.heading_frame or self.cfg.rate_rows != "full":  # the masked couplings (see __init__)
            a = a * self._position_mask
        if self.cfg.physics_rows or self.cfg.kinematics_fitted:  # fixed entries (dkmpc.koopman.physics_rows)
            fv = self._fixed_values.to(a.dtype)
            a = torch.where(self._fixed[:, :-4], fv[:, :-4], a)
            b = torch.where(self._fixed[:, -4:], fv[:, -4:], b)
        fitted = self.cfg.kinematics_fitted  # the position rows: their fixed entries above, the rest fitted
        pairs = ([(POS, VEL)] if self.cfg.kinematic_rows and not fitted else []) + (
            [(EULER, RATES)] if self.cfg.kinematic_attitude else []
        )
        if not (pairs or self.cfg.motor_rows):
            return a, b
        rows_a, rows_b = list(a.unbind(0)), list(b.unbind(0))
        n = a.shape[1]
        for out, rate in pairs:  # integrated rows: x[k+1] = x[k] + dt (d[k] + d[k+1]) / 2, in latent units
            c = (0.5 * self.dt_s * self.s_half[rate] / self.s_half[out]).to(a.dtype)
            for j, (i, d) in enumerate(zip(range(out.start, out.stop), range(rate.start, rate.stop))):
                e = torch.zeros(n, dtype=a.dtype, device=a.device)
                e[i] = 1.0
                e[d] = c[j]
                rows_a[i] = e + c[j] * a[d]
                rows_b[i] = c[j] * b[d]
        if self.cfg.motor_rows:  # w - w_h follows u - u_h through the first-order motor lag
            alpha = 1.0 - math.exp(-self.dt_s / self.vehicle.motor_tau_s)
            gain = (alpha * self.u_half / self.s_half[12:16]).to(a.dtype)
            for j in range(4):
                e = torch.zeros(n, dtype=a.dtype, device=a.device)
                e[12 + j] = 1.0 - alpha
                rows_a[12 + j] = e
                f = torch.zeros(4, dtype=a.dtype, device=a.device)
                f[j] = gain[j]
                rows_b[12 + j] = f
        return torch.stack(rows_a), torch.stack(rows_b)

    @torch.no_grad()
    def sync_dynamics(self) -> None:
        """Write :meth:`dynamics` into ``A.weight, B.weight`` (a no-op without kinematic rows
        and heading frame), so the stored weights are the matrices the model steps with."""
        a, b = self.dynamics()
        a, b = a.clone(), b.clone()
        self.A.weight.copy_(a)
        self.B.weight.copy_(b)

    def step(self, z: torch.Tensor, u_sc: torch.Tensor) -> torch.Tensor:
        """One latent step ``A z + B u_sc``: ``(..., n), (..., 4) -> (..., n)``."""
        if not self._structured:
            return self.A(z) + self.B(u_sc)
        a, b = self.dynamics()
        return z @ a.T + u_sc @ b.T

    def rollout_latent(self, z0: torch.Tensor, u_sc: torch.Tensor) -> torch.Tensor:
        """``(N, n)`` and ``(N, L, 4)`` scaled inputs -> ``(N, L+1, n)`` latents."""
        zs = [z0]
        z = z0
        if not self._structured:
            for k in range(u_sc.shape[1]):
                z = self.step(z, u_sc[:, k])
                zs.append(z)
            return torch.stack(zs, dim=1)
        a, b = self.dynamics()  # built once per rollout
        at, bu = a.T, u_sc @ b.T
        for k in range(u_sc.shape[1]):
            z = z @ at + bu[:, k]
            zs.append(z)
        return torch.stack(zs, dim=1)

    # --- physical units -----------------------------------------------------
    def encode(self, s: torch.Tensor) -> torch.Tensor:
        """``(..., ds)`` physical model states -> ``(..., n)`` latents."""
        return self.encode_scaled(self.scale_s(s))

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """``(..., n)`` latents -> ``(..., ds)`` physical model states."""
        return self.unscale_s(self.decode_scaled(z))

    @torch.no_grad()
    def rollout(self, s0: np.ndarray | torch.Tensor, u: np.ndarray | torch.Tensor) -> np.ndarray:
        """Open-loop prediction in physical units.

        Args:
            s0: ``(N, ds)`` initial model states.
            u: ``(N, L, 4)`` commanded rotor speeds [rad/s].

        Returns:
            ``(N, L+1, ds)`` predicted model states (the first is the
            reconstruction of ``s0``), float64 NumPy, computed in the model's
            dtype (float32 unless ``model.double()`` was called).
        """
        dtype = self.A.weight.dtype
        s0 = torch.as_tensor(np.asarray(s0), dtype=dtype)
        u = torch.as_tensor(np.asarray(u), dtype=dtype)
        off = self.z_offset()
        s0_sc = self.scale_s(s0)
        if self.cfg.heading_frame:
            s0_f = self.heading_frame_scaled(s0_sc[:, None])[:, 0]
            zz = self.rollout_latent(self.encode_scaled(s0_f, off), self.scale_u(u))
            out = self.heading_frame_scaled(self.decode_scaled(zz, off), s0_sc, inverse=True)
        else:
            zz = self.rollout_latent(self.encode_scaled(s0_sc, off), self.scale_u(u))
            out = self.decode_scaled(zz, off)
        return self.unscale_s(out).double().numpy()

    @torch.no_grad()
    def eigenvalues(self) -> np.ndarray:
        """``(n,)`` complex eigenvalues of ``A``."""
        return np.linalg.eigvals(self.dynamics()[0].double().numpy())

    def to_numpy(self) -> NumpyKoopman:
        """The model as a :class:`NumpyKoopman` (float64), exactly equivalent."""

        def layers(seq: nn.Sequential | None) -> list[tuple[np.ndarray, np.ndarray]]:
            if seq is None:
                return []
            return [
                (m.weight.detach().double().numpy().copy(), m.bias.detach().double().numpy().copy())
                for m in seq
                if isinstance(m, nn.Linear)
            ]

        with torch.no_grad():
            a, b = self.dynamics()
            enc = layers(self.encoder)
            if self.cfg.heading_frame:  # the MLP ignores the horizontal position: say so in its weights
                enc[0][0][:, :2] = 0.0
            return NumpyKoopman(
                A=a.detach().double().numpy().copy(),
                B=b.detach().double().numpy().copy(),
                encoder_layers=enc,
                decoder_layers=layers(self.decoder),
                activation=self.cfg.activation,
                state_inclusive=self.cfg.state_inclusive,
                s_center=self.s_center.double().numpy().copy(),
                s_half=self.s_half.double().numpy().copy(),
                u_center=self.u_center.double().numpy().copy(),
                u_half=self.u_half.double().numpy().copy(),
                z_offset=self.z_offset().double().numpy().copy(),
                state_names=self.state_names,
                dt_s=self.dt_s,
                meta=dict(self.meta),
                trig_inputs=tuple(self.trig_idx),
                thrust_w2=self.thrust_w2(),
                rotation2_scale=float(self.cfg.rotation2_scale),
                heading_frame=bool(self.cfg.heading_frame),
                vehicle=self.vehicle,
            )
