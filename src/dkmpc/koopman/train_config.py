"""The training configuration of a deep Koopman model (:class:`TrainConfig`), and the helpers the
configuration classes share. Re-exported by :mod:`dkmpc.koopman.config`, where the presets live."""

from __future__ import annotations

import dataclasses
import math
import numbers
import typing
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dkmpc.data.windows import SPLIT_RULES
from dkmpc.errors import ConfigError

#: Prediction-loss channel weights of the ``default`` preset (16-state): position 300, velocity 3,
#: the rest 1 (in min-max scaled units position errors are tiny and roll/pitch/p/q dominated the loss).
DEFAULT_PREDICTION_WEIGHTS = (300.0,) * 3 + (1.0,) * 3 + (3.0,) * 3 + (1.0,) * 7
INITS = ("random", "near_stable", "lstsq")
SCHEDULES = ("constant", "cosine")
OPTIMIZERS = ("adam",)


#: Upper bounds of the sizes and rates a config takes (its checks and the CLI flags share them).
MAX_LATENT_DIM = 1024
MAX_WIDTH = 4096
MAX_LAYERS = 16
MAX_LR = 1.0
MAX_EPOCHS = 100_000
MAX_BATCH_SIZE = 65_536
MAX_MULTISTEP_LEN = 1000
MAX_WINDOW_STRIDE = 10_000
MAX_POLISH_ITERS = 10_000
MAX_SEED = 2**32 - 1


def _typed(value: Any, hint: Any) -> tuple[bool, Any]:
    """``(ok, value converted)`` for a field of type ``hint`` (bool, int, float, str, tuples of them, ``| None``)."""
    args = typing.get_args(hint)
    if type(None) in args:
        if value is None:
            return True, None
        (hint,) = [h for h in args if h is not type(None)]
    if hint is bool:
        return isinstance(value, (bool, np.bool_)), bool(value) if isinstance(value, (bool, np.bool_)) else value
    if hint is int:
        ok = isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))
        return ok, int(value) if ok else value
    if hint is float:
        ok = isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))
        return ok, float(value) if ok else value
    if hint is str:
        return isinstance(value, str), value
    if typing.get_origin(hint) is tuple:
        if not isinstance(value, (list, tuple)):
            return False, value
        items = [_typed(v, typing.get_args(hint)[0]) for v in value]
        return all(ok for ok, _ in items), tuple(v for _, v in items)
    return True, value


def check_types(obj: Any) -> None:
    """Check (and normalise in place) every field of a frozen config dataclass against its annotation.

    ``true`` is not an int, ``1`` is a float (converted), a list is a tuple (converted).

    Raises:
        ConfigError: a field of another type, named with what was found.
    """
    hints = typing.get_type_hints(type(obj))
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        ok, converted = _typed(value, hints[f.name])
        if not ok:
            expected = str(hints[f.name]).replace("typing.", "").replace("<class '", "").replace("'>", "")
            raise ConfigError(f"{f.name} is {value!r} ({type(value).__name__}); expected {expected}")
        object.__setattr__(obj, f.name, converted)


def check_field(ok: bool, name: str, expected: str, found: Any) -> None:
    if not ok:
        raise ConfigError(f"{name} is {found!r}; expected {expected}")


def dataclass_from_dict(cls, d: Any, what: str):
    if not isinstance(d, dict):
        raise ConfigError(f"a {what} must be a JSON object; found {type(d).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise ConfigError(f"unknown {what} keys {unknown}; expected a subset of {sorted(names)}")
    try:
        return cls(**d)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"invalid {what}: {exc}") from None


def dataclass_to_dict(obj) -> dict[str, Any]:
    d = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
    return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


@dataclass(frozen=True)
class TrainConfig:
    """How a deep Koopman model is trained (kept in the model file for provenance only).

    Loss ``L = recon_weight L_recon + linear_weight L_linear + stability_weight L_stab
    + weight_decay ||W||^2 + prediction_weight L_pred`` (:mod:`dkmpc.koopman.losses`;
    the first four are the paper's lambda1..lambda4).

    Attributes:
        optimizer: one of :data:`OPTIMIZERS` (Adam).
        lr: learning rate.
        dynamics_lr_scale: learning rate of ``A, B`` relative to ``lr``.
        lr_schedule: ``constant`` or ``cosine`` (decay to 5 % of ``lr``).
        batch_size: windows per gradient step.
        epochs: passes over the training windows.
        recon_weight: weight of the reconstruction loss (lambda1).
        linear_weight: weight of the latent linear-dynamics loss (lambda2).
        stability_weight: weight of ``max(0, rho(A) - 1)^2`` (lambda3).
        weight_decay: weight of the squared encoder/decoder weights (lambda4).
        prediction_weight: weight of the L-step decoded prediction loss.
        prediction_channel_weights: per-channel weights of the prediction loss,
            one per model state (12 or 16), or ``None`` for equal weights.
        position_error_m, velocity_error_m_s: when given, the position
            (velocity) channels of the prediction loss weigh ``(s_half /
            error)^2``, the squared number of such errors in the channel's
            training half-range: the weight of a physical error, whatever the
            arena's size (:func:`dkmpc.koopman.losses.channel_weights`).
        multistep_len: window length L (1 = the paper's one-step loss).
        step_weight_power: the prediction loss weighs step ``j`` of a window by ``j^-power``
            (normalised to mean 1). At 0 every step weighs alike, so the last steps, whose errors
            grow fastest, decide the fit; at 1 the short horizons get their share (docs/REAL_FLIGHTS.md).
        linear_loss_steps: steps of each window in the linear-dynamics loss
            (``None``: all L); the encoder then runs on only that many + 1 states per window.
        window_stride: stride between training window starts [samples].
        init: ``random`` (PyTorch default), ``near_stable`` (A = 0.99 I + noise)
            or ``lstsq`` (A, B fitted by least squares to the initial encoder's latents).
        ridge: ridge weight of the least-squares initialisation.
        grad_clip: max gradient norm, or ``None``.
        polish_iters: after Adam, refit ``A, B`` with the encoder frozen by this
            many L-BFGS iterations (0 = no polish; kept only if validation does
            not get worse).
        frame_jitter_rad, frame_jitter_m: with a heading-frame model, each
            training window's frame is turned by a random yaw in
            ``+-frame_jitter_rad`` and moved by a random offset in
            ``+-frame_jitter_m`` per horizontal axis.
        hover_input_rad_s: hover rotor speed [rad/s]; ``None`` estimates it as
            the median commanded rotor speed of the training flights.
        hover_per_motor: estimate the hover per motor (``hover_input_rad_s``
            None): the latent origin's inputs are the median command of each
            motor and its rotor states the median measured speed of each (real
            vehicles hover at unequal speeds: up to 6 % apart on the
            Crazyflie logs), else one speed for all four.
        select_kinematics: with ``kinematic_rows`` (and ``init`` lstsq), train the model twice, with the
            position rows the trapezoid of the velocity and with them fitted (``kinematics_fitted``), and
            keep the one whose validation loss is lower (a log's velocity need not be its position's
            derivative; the validation flights decide). Needs validation flights.
        seed: seeds weights and shuffling.
        val_fraction, test_fraction: share of whole logs (flights, where the
            flights name no source log) held out.
        split_rule: ``"random"`` (held-out logs drawn with ``seed``),
            ``"speed"`` (the fastest logs are the test split: train slow,
            judge fast) or ``"time"`` (the last part of every flight held out:
            for a set of one long log; :func:`dkmpc.data.windows.split_flights`).
    """

    optimizer: str = "adam"
    lr: float = 1e-3
    dynamics_lr_scale: float = 1.0
    lr_schedule: str = "cosine"
    batch_size: int = 256
    epochs: int = 10
    recon_weight: float = 1.0
    linear_weight: float = 1.0
    stability_weight: float = 1.0
    weight_decay: float = 1e-6
    prediction_weight: float = 1.0
    prediction_channel_weights: tuple[float, ...] | None = field(default=DEFAULT_PREDICTION_WEIGHTS)
    position_error_m: float | None = None
    velocity_error_m_s: float | None = None
    multistep_len: int = 25
    step_weight_power: float = 0.0
    linear_loss_steps: int | None = 1
    window_stride: int = 2
    init: str = "lstsq"
    ridge: float = 1e-6
    grad_clip: float | None = 1.0
    polish_iters: int = 0
    frame_jitter_rad: float = 1.0
    frame_jitter_m: float = 1.0
    hover_input_rad_s: float | None = None
    hover_per_motor: bool = False
    select_kinematics: bool = False
    seed: int = 0
    val_fraction: float = 0.15
    test_fraction: float = 0.15
    split_rule: str = "random"

    def __post_init__(self) -> None:
        check_types(self)
        check_field(self.split_rule in SPLIT_RULES, "split_rule", f"one of {SPLIT_RULES}", self.split_rule)
        if self.prediction_channel_weights is not None:
            w = tuple(float(v) for v in self.prediction_channel_weights)
            object.__setattr__(self, "prediction_channel_weights", w)
            check_field(
                len(w) in (12, 16) and all(v >= 0 for v in w) and any(v > 0 for v in w),
                "prediction_channel_weights",
                "None or 12 or 16 non-negative weights, not all zero",
                w,
            )
        check_field(self.optimizer in OPTIMIZERS, "optimizer", f"one of {OPTIMIZERS}", self.optimizer)
        check_field(self.init in INITS, "init", f"one of {INITS}", self.init)
        check_field(self.lr_schedule in SCHEDULES, "lr_schedule", f"one of {SCHEDULES}", self.lr_schedule)
        check_field(0 < self.lr <= MAX_LR, "lr", f"a value in (0, {MAX_LR:g}]", self.lr)
        check_field(self.dynamics_lr_scale > 0, "dynamics_lr_scale", "> 0", self.dynamics_lr_scale)
        for name, hi in (
            ("batch_size", MAX_BATCH_SIZE),
            ("epochs", MAX_EPOCHS),
            ("multistep_len", MAX_MULTISTEP_LEN),
            ("window_stride", MAX_WINDOW_STRIDE),
        ):
            v = getattr(self, name)
            check_field(1 <= v <= hi, name, f"an int in [1, {hi}]", v)
        check_field(0 <= self.seed <= MAX_SEED, "seed", f"an int in [0, {MAX_SEED}]", self.seed)
        check_field(
            math.isfinite(self.step_weight_power) and 0 <= self.step_weight_power <= 4,
            "step_weight_power",
            "a value in [0, 4]",
            self.step_weight_power,
        )
        for name in ("recon_weight", "linear_weight", "stability_weight", "weight_decay", "prediction_weight", "ridge"):
            v = getattr(self, name)
            check_field(math.isfinite(v) and v >= 0, name, "a finite value >= 0", v)
        check_field(
            self.linear_loss_steps is None
            or (isinstance(self.linear_loss_steps, int) and 1 <= self.linear_loss_steps <= self.multistep_len),
            "linear_loss_steps",
            "None or an int in [1, multistep_len]",
            self.linear_loss_steps,
        )
        check_field(
            0 <= self.polish_iters <= MAX_POLISH_ITERS,
            "polish_iters",
            f"an int in [0, {MAX_POLISH_ITERS}]",
            self.polish_iters,
        )
        check_field(self.grad_clip is None or self.grad_clip > 0, "grad_clip", "None or > 0", self.grad_clip)
        check_field(
            self.hover_input_rad_s is None or self.hover_input_rad_s > 0,
            "hover_input_rad_s",
            "None or > 0",
            self.hover_input_rad_s,
        )
        for name in ("position_error_m", "velocity_error_m_s"):
            v = getattr(self, name)
            check_field(v is None or (math.isfinite(v) and v > 0), name, "None or a finite value > 0", v)
        for name in ("frame_jitter_rad", "frame_jitter_m"):
            v = getattr(self, name)
            check_field(math.isfinite(v) and v >= 0, name, "a finite value >= 0", v)
        check_field(
            0 <= self.val_fraction < 1 and 0 <= self.test_fraction < 1 and self.val_fraction + self.test_fraction < 1,
            "val_fraction/test_fraction",
            "fractions in [0, 1) summing below 1",
            (self.val_fraction, self.test_fraction),
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict of every field."""
        return dataclass_to_dict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        """Build from a dict; unknown keys raise ConfigError."""
        return dataclass_from_dict(cls, d, "training config")
