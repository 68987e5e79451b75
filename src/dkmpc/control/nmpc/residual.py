"""A learned acceleration residual for NMPC (``nmpc_residual``): the nominal model plus an MLP.

What users pick instead of a learned Koopman model (the ``neural-mpc`` / ``ml-casadi`` recipe):
NMPC keeps its first-principles model of the vehicle it believes (:mod:`dkmpc.control.nmpc.model`)
and adds a small network trained on the same flights to predict what that model gets wrong in the
translational acceleration,

    r_b = R^T (a_measured - a_model(x, w))        [m/s^2, body frame],

from the body airspeed ``va = R^T v`` [m/s], the body rates [rad/s] and the rotor speeds over the
hover speed (the drag, lift and thrust errors a wrong vehicle makes depend on those). ``a_measured`` is
the central difference of the logged velocity, ``w`` the measured rotor speeds (the commands through
the vehicle's motor lag where a log has none). In the prediction NMPC adds ``R r_b`` to its
acceleration; the network is written into the CasADi graph as the plain ``tanh`` layers it is
(:meth:`ResidualModel.casadi`), so the solver differentiates it exactly and nothing is compiled
beside CasADi's own code.

The file: one safetensors file (float64 weights; header ``format`` = ``dkmpc-nmpc-residual``,
``format_version`` 1, ``spec`` JSON: feature names and scales, the believed vehicle's name and
facts, the NMPC model the residual is relative to, the training report; ``weights_sha256``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dkmpc.errors import ConfigError, ModelFileError
from dkmpc.fileio import atomic_output
from dkmpc.plant.vehicle import Vehicle
from dkmpc.state import NU, NX, euler_to_rotmat
from dkmpc.tensor_files import read_safetensors
from dkmpc.version import __version__

FORMAT_NAME = "dkmpc-nmpc-residual"
FORMAT_VERSION = 1
#: The network's inputs, in order.
FEATURES = ("va_x", "va_y", "va_z", "p", "q", "r", "w1", "w2", "w3", "w4")
#: Its outputs: the body-frame acceleration residual [m/s^2].
OUTPUTS = ("ax_b", "ay_b", "az_b")


@dataclass(frozen=True)
class ResidualConfig:
    """How the residual is learned (``dkmpc train --preset nmpc-residual --set KEY=VALUE``).

    Attributes:
        hidden: the hidden layer widths (``tanh``).
        epochs: passes over the training samples (the epoch of the lowest validation loss is kept).
        lr: Adam's learning rate.
        batch_size: samples per step.
        weight_decay: Adam's L2 weight.
        val_fraction: the share of flights held out for selecting the epoch (whole flights, seeded).
        nmpc_model: the NMPC model the residual corrects (:data:`~dkmpc.control.nmpc.model.MODELS`).
        seed: seeds the split, the weights and the batches.
    """

    hidden: tuple[int, ...] = (32, 32)
    epochs: int = 30
    lr: float = 3e-3
    batch_size: int = 256
    weight_decay: float = 1e-5
    val_fraction: float = 0.2
    nmpc_model: str = "full"
    seed: int = 0

    def __post_init__(self) -> None:
        from dkmpc.control.nmpc.model import MODELS

        hidden = tuple(self.hidden) if isinstance(self.hidden, (list, tuple)) else (self.hidden,)
        if not hidden or not all(isinstance(h, int) and not isinstance(h, bool) and 1 <= h <= 1024 for h in hidden):
            raise ConfigError(f"hidden = {self.hidden!r}; expected 1 to 8 widths in [1, 1024]")
        if len(hidden) > 8:
            raise ConfigError(f"hidden = {self.hidden!r}; expected at most 8 layers")
        object.__setattr__(self, "hidden", hidden)
        checks = (
            ("epochs", isinstance(self.epochs, int) and 1 <= self.epochs <= 100_000, "an integer in [1, 100000]"),
            ("lr", _number(self.lr) and 0 < self.lr <= 1, "a number in (0, 1]"),
            ("batch_size", isinstance(self.batch_size, int) and 1 <= self.batch_size <= 1_000_000, "an integer >= 1"),
            ("weight_decay", _number(self.weight_decay) and 0 <= self.weight_decay <= 1, "a number in [0, 1]"),
            ("val_fraction", _number(self.val_fraction) and 0 < self.val_fraction < 1, "a number in (0, 1)"),
            ("seed", isinstance(self.seed, int) and 0 <= self.seed < 2**32, "an integer in [0, 2^32)"),
        )
        for name, ok, expected in checks:
            value = getattr(self, name)
            if isinstance(value, bool) or not ok:
                raise ConfigError(f"{name} = {value!r}; expected {expected}")
        if self.nmpc_model not in MODELS:
            raise ConfigError(f"nmpc_model = {self.nmpc_model!r}; expected one of {list(MODELS)}")

    def replace(self, **changes: Any) -> ResidualConfig:
        """A copy with ``changes`` (unknown names refused)."""
        unknown = sorted(set(changes) - set(asdict(self)))
        if unknown:
            raise ConfigError(f"unknown config keys {unknown}; expected {list(asdict(self))}")
        return ResidualConfig(**{**asdict(self), **changes})


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def features(x: np.ndarray, w: np.ndarray, hover_speed_rad_s: float) -> np.ndarray:
    """``(N, 10)`` the network's inputs (:data:`FEATURES`): the body airspeed ``R^T v`` [m/s], the body rates
    [rad/s] and the rotor speeds over ``hover_speed_rad_s``, of states ``x`` ``(N, 12)`` and rotor speeds
    ``w`` ``(N, 4)``."""
    x = np.atleast_2d(np.asarray(x, float))
    w = np.atleast_2d(np.asarray(w, float))
    rot = euler_to_rotmat(x[:, 3:6])  # (N, 3, 3) body to world
    va = np.einsum("nji,nj->ni", rot, x[:, 6:9])  # R^T v
    return np.concatenate([va, x[:, 9:12], w / hover_speed_rad_s], axis=1)


@dataclass(frozen=True)
class ResidualModel:
    """The learned residual: a ``tanh`` MLP on scaled features (module docstring).

    Attributes:
        weights, biases: the layers, ``weights[i]`` ``(out, in)``; the last layer is linear.
        feature_center, feature_scale: ``(10,)`` features are ``(f - center) / scale`` before the network.
        output_scale: ``(3,)`` the network's output times this is the residual [m/s^2].
        hover_speed_rad_s: the rotor speed the ``w`` features are divided by.
        vehicle: the vehicle NMPC believes (the residual is relative to its model).
        nmpc_model: that model's name.
        report: what training measured (RMSE before and after on the held-out flights, ...).
    """

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    feature_center: np.ndarray
    feature_scale: np.ndarray
    output_scale: np.ndarray
    hover_speed_rad_s: float
    vehicle: Vehicle
    nmpc_model: str = "full"
    report: dict = field(default_factory=dict)

    def features(self, x: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``(N, 10)`` features of states ``x`` ``(N, 12)`` and rotor speeds ``w`` ``(N, 4)`` (:func:`features`)."""
        return features(x, w, self.hover_speed_rad_s)

    def __call__(self, x: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``(N, 3)`` body-frame acceleration residual [m/s^2] at ``x`` ``(N, 12)``, ``w`` ``(N, 4)``."""
        h = (self.features(x, w) - self.feature_center) / self.feature_scale
        for i, (W, b) in enumerate(zip(self.weights, self.biases)):
            h = h @ W.T + b
            if i < len(self.weights) - 1:
                h = np.tanh(h)
        return h * self.output_scale

    def casadi(self):
        """The residual as ``casadi.Function('r', [x (12), w (4)], [r_b (3)])`` (SX: exact derivatives)."""
        import casadi as ca

        x = ca.SX.sym("x", NX)
        w = ca.SX.sym("w", NU)
        cr, sr, cp, sp = ca.cos(x[3]), ca.sin(x[3]), ca.cos(x[4]), ca.sin(x[4])
        cy, sy = ca.cos(x[5]), ca.sin(x[5])
        rot = ca.vertcat(
            ca.horzcat(cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
            ca.horzcat(sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
            ca.horzcat(-sp, cp * sr, cp * cr),
        )
        f = ca.vertcat(rot.T @ x[6:9], x[9:12], w / self.hover_speed_rad_s)
        h = (f - ca.DM(self.feature_center)) / ca.DM(self.feature_scale)
        for i, (W, b) in enumerate(zip(self.weights, self.biases)):
            h = ca.DM(W) @ h + ca.DM(b)
            if i < len(self.weights) - 1:
                h = ca.tanh(h)
        return ca.Function("r", [x, w], [h * ca.DM(self.output_scale)], ["x", "w"], ["r_b"])


def residual_targets(
    flights, vehicle: Vehicle, nmpc_model: str = "full"
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[int]]:
    """The training samples of ``flights`` (a :class:`~dkmpc.data.flight.FlightSet`) for a residual on
    ``nmpc_model`` of ``vehicle``.

    Returns:
        ``x`` ``(N, 12)``, ``w`` ``(N, 4)``, ``r_b`` ``(N, 3)`` (module docstring) and the flight index of
        every sample (the interior samples of each flight: the central difference needs both neighbours).

    Raises:
        ConfigError: no flight of at least 3 samples.
    """
    from dkmpc.control.nmpc.model import casadi_body_xdot

    f = casadi_body_xdot(vehicle, aero=nmpc_model == "full")
    xs, ws, rs, owner = [], [], [], []
    for i, fl in enumerate(flights):
        if len(fl.t_s) < 3:
            continue
        w = fl.rotor_speeds if fl.rotor_speeds is not None else _lagged(fl.u, fl.t_s, vehicle.motor_tau_s)
        dt = fl.t_s[2:] - fl.t_s[:-2]
        a_meas = (fl.x[2:, 6:9] - fl.x[:-2, 6:9]) / dt[:, None]
        x, wk = fl.x[1:-1], w[1:-1]
        xdot = np.asarray(f.map(len(x))(x.T, wk.T)).T  # (N, 12)
        rot = euler_to_rotmat(x[:, 3:6])
        rs.append(np.einsum("nji,nj->ni", rot, a_meas - xdot[:, 6:9]))
        xs.append(x)
        ws.append(wk)
        owner += [i] * len(x)
    if not xs:
        raise ConfigError("no flight with 3 samples or more to learn a residual from")
    return np.concatenate(xs), np.concatenate(ws), np.concatenate(rs), owner


def _lagged(u: np.ndarray, t_s: np.ndarray, tau_s: float) -> np.ndarray:
    """The rotor speeds the commands ``u`` give through a first-order lag of ``tau_s`` (from the first command)."""
    w = np.empty_like(np.asarray(u, float))
    w[0] = u[0]
    for k in range(1, len(u)):
        a = math.exp(-(t_s[k] - t_s[k - 1]) / tau_s) if tau_s > 0 else 0.0
        w[k] = u[k - 1] + (w[k - 1] - u[k - 1]) * a
    return w


def fit_residual(flights, vehicle: Vehicle, config: ResidualConfig | None = None) -> ResidualModel:
    """Learn the residual of ``config.nmpc_model`` of ``vehicle`` from ``flights`` (module docstring).

    Whole flights are held out for validation (seeded); the weights of the epoch with the lowest
    validation loss are kept. The report says the held-out RMSE of the model alone and with the residual.

    Raises:
        ConfigError: fewer than 2 flights (one is held out), or too few samples.
    """
    import torch

    cfg = config or ResidualConfig()
    x, w, r, owner = residual_targets(flights, vehicle, cfg.nmpc_model)
    n_flights = len(set(owner))
    if n_flights < 2:
        raise ConfigError(f"a residual needs 2 flights or more (one is held out); found {n_flights}")
    rng = np.random.default_rng(cfg.seed)
    ids = sorted(set(owner))
    n_val = max(1, round(cfg.val_fraction * len(ids)))
    val_ids = set(rng.permutation(ids)[:n_val].tolist())
    is_val = np.array([o in val_ids for o in owner])
    hover = float(np.mean(vehicle.hover_input))
    feats = features(x, w, hover)
    center, scale = feats[~is_val].mean(0), feats[~is_val].std(0) + 1e-6
    out_scale = r[~is_val].std(0) + 1e-6
    torch.manual_seed(cfg.seed)
    widths = (len(FEATURES), *cfg.hidden)
    layers: list[torch.nn.Module] = []
    for a, b in itertools.pairwise(widths):
        layers += [torch.nn.Linear(a, b, dtype=torch.float64), torch.nn.Tanh()]
    layers.append(torch.nn.Linear(widths[-1], len(OUTPUTS), dtype=torch.float64))
    net = torch.nn.Sequential(*layers)
    xin = torch.as_tensor((feats - center) / scale)
    yout = torch.as_tensor(r / out_scale)
    tr_idx, va_idx = np.flatnonzero(~is_val), np.flatnonzero(is_val)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    best, best_state = math.inf, None
    gen = torch.Generator().manual_seed(cfg.seed)
    for _ in range(cfg.epochs):
        order = torch.as_tensor(tr_idx)[torch.randperm(len(tr_idx), generator=gen)]
        for start in range(0, len(order), cfg.batch_size):
            b = order[start : start + cfg.batch_size]
            opt.zero_grad()
            loss = torch.mean((net(xin[b]) - yout[b]) ** 2)
            loss.backward()
            opt.step()
        with torch.no_grad():
            val = float(torch.mean((net(xin[va_idx]) - yout[va_idx]) ** 2))
        if val < best:
            best, best_state = val, [p.detach().clone() for p in net.parameters()]
    assert best_state is not None  # epochs >= 1
    params = [p.numpy() for p in best_state]
    model = ResidualModel(
        tuple(params[0::2]), tuple(params[1::2]), center, scale, out_scale, hover, vehicle, cfg.nmpc_model
    )
    before = float(np.sqrt(np.mean(r[va_idx] ** 2)))
    after = float(np.sqrt(np.mean((r[va_idx] - model(x[va_idx], w[va_idx])) ** 2)))
    report = {
        "samples": len(r),
        "flights": n_flights,
        "val_flights": len(val_ids),
        "val_rmse_model_m_s2": before,
        "val_rmse_with_residual_m_s2": after,
        "config": {**asdict(cfg), "hidden": list(cfg.hidden)},
    }
    return dataclasses.replace(model, report=report)


def _sha256(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name], dtype=np.float64)
        h.update(f"{name}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _arrays(model: ResidualModel) -> dict[str, np.ndarray]:
    out = {f"layer{i}.weight": W for i, W in enumerate(model.weights)}
    out.update({f"layer{i}.bias": b for i, b in enumerate(model.biases)})
    out.update(feature_center=model.feature_center, feature_scale=model.feature_scale, output_scale=model.output_scale)
    return {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in out.items()}


def save_residual(path: str | os.PathLike, model: ResidualModel) -> Path:
    """Write ``model`` to ``path`` atomically (any file name; conventionally ``*.safetensors``)."""
    from safetensors.numpy import save_file

    arrays = _arrays(model)
    spec = {
        "features": list(FEATURES),
        "outputs": list(OUTPUTS),
        "layers": len(model.weights),
        "hover_speed_rad_s": model.hover_speed_rad_s,
        "nmpc_model": model.nmpc_model,
        "vehicle": model.vehicle.to_dict(),
        "report": model.report,
        "package_version": __version__,
    }
    header = {
        "format": FORMAT_NAME,
        "format_version": str(FORMAT_VERSION),
        "spec": json.dumps(spec),
        "weights_sha256": _sha256(arrays),
    }
    path = Path(path)
    with atomic_output(path) as tmp:
        save_file(arrays, str(tmp), metadata=header)
    return path


def load_residual(path: str | os.PathLike) -> ResidualModel:
    """Read a residual written by :func:`save_residual`.

    Raises:
        ModelFileError: missing, not a residual file, a newer version, changed weights or broken metadata.
    """
    path = Path(path)
    header, arrays = read_safetensors(path, "numpy", "residual model file")
    if header.get("format") != FORMAT_NAME:
        hint = " (a DK-MPC model: give it to --model)" if header.get("format") == "dkmpc-koopman-model" else ""
        raise ModelFileError(f"{path}: format {header.get('format')!r}; expected {FORMAT_NAME!r}{hint}")
    if header.get("format_version") != str(FORMAT_VERSION):
        raise ModelFileError(f"{path}: format version {header.get('format_version')!r}; this dkmpc reads 1")
    if header.get("weights_sha256") != _sha256(arrays):
        raise ModelFileError(f"{path}: the weights do not match their SHA-256 (the file changed after it was written)")
    try:
        spec = json.loads(header["spec"])
        n = int(spec["layers"])
        weights = tuple(arrays[f"layer{i}.weight"] for i in range(n))
        biases = tuple(arrays[f"layer{i}.bias"] for i in range(n))
        vehicle = Vehicle.from_dict(spec["vehicle"])
        model = ResidualModel(
            weights,
            biases,
            arrays["feature_center"],
            arrays["feature_scale"],
            arrays["output_scale"],
            float(spec["hover_speed_rad_s"]),
            vehicle,
            str(spec["nmpc_model"]),
            dict(spec.get("report", {})),
        )
    except (KeyError, TypeError, ValueError, ConfigError) as exc:
        raise ModelFileError(f"{path}: broken metadata ({exc})") from None
    if not all(np.isfinite(a).all() for a in arrays.values()):
        raise ModelFileError(f"{path}: the weights hold NaN or inf values")
    return model
