"""Configuration of a deep Koopman model (:class:`ModelConfig`) and of its training (:class:`TrainConfig`).

The two are separate on purpose: a model file stores the model's
:class:`ModelConfig` inside its :class:`~dkmpc.koopman.spec.ModelSpec` (what
loading needs), and the :class:`TrainConfig` only for provenance (loading never
reads it, so a training option can be renamed without breaking model files).
:class:`KoopmanConfig` pairs them. ``KoopmanConfig()`` holds the dataclass defaults, which stay
what a model file that lacks a newer key was trained with; the presets (:data:`PRESETS`):

* ``paper``: the paper's Table 1 exactly (Adam, lr 1e-4, batch 32, latent 8,
  50 epochs, loss weights 1, 50, 1, 1e-4, one-step loss, 12-state, MLP decoder).
  The paper does not state hidden sizes; we use 128-128 tanh.
* ``fast``: a small state-inclusive model with the physics structure of
  ``default`` (latent 36 = 16 states + 12 thrust observables + 8 MLP
  features, heading frame with a +-0.5 rad jitter) that trains in seconds
  on the demo's data (demo and tests).
* ``default``: the most accurate configuration measured on held-out simulated
  flights and real Crazyflie logs (docs/MODEL.md, docs/REAL_FLIGHTS.md have the
  numbers that chose it): state-inclusive latent of 48 (16 scaled states incl.
  rotor states, 12 thrust observables, 20 MLP features), linear read-out,
  kinematic position and attitude rows, body-rate rows from the rates and
  rotor states only, rotor states from the commands' motor lag, predictions in
  the heading frame of their initial state (training frames jittered by +-1 rad
  and +-1 m), A and B started from a least-squares fit, the data's per-motor
  hover as latent origin, 25-step prediction loss weighted towards position by
  a physical error scale (0.31 m, 1.72 m/s), 10 epochs.
* ``physics``: ``default`` with the input paths a controller inverts taken from
  the vehicle's physics (motor lag, moments, thrust): a model to fly when the
  logs were flown under feedback and do not identify them (it predicts the
  logs' attitude worse; docs/REAL_FLIGHTS.md).
* ``plain``: ``default`` without its physics structure (no thrust observables,
  learned position rows, world frame, equal loss channels): the ablation the
  structure is measured against.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from dkmpc.errors import ConfigError
from dkmpc.koopman.activations import ACTIVATIONS
from dkmpc.koopman.train_config import DEFAULT_PREDICTION_WEIGHTS as DEFAULT_PREDICTION_WEIGHTS
from dkmpc.koopman.train_config import INITS as INITS
from dkmpc.koopman.train_config import (
    MAX_LATENT_DIM,
    MAX_LAYERS,
    MAX_WIDTH,
    check_field,
    check_types,
    dataclass_from_dict,
    dataclass_to_dict,
)
from dkmpc.koopman.train_config import TrainConfig as TrainConfig

#: Fixed thrust observables of ``thrust_features`` (see dkmpc.koopman.numpy_model.thrust_observables).
N_THRUST_FEATURES = 12
#: Default weight of the three second-order rotation observables among them (docs/MODEL.md).
ROTATION2_SCALE = 0.02
RATE_ROWS = ("full", "pose_free", "rotors")
ROTOR_SOURCES = ("measured", "commands")


_check = check_field
_from_dict = dataclass_from_dict
_to_dict = dataclass_to_dict


@dataclass(frozen=True)
class ModelConfig:
    """What a deep Koopman model is: architecture, observables and frame (stored in the model file).

    Attributes:
        latent_dim: latent size n. With ``state_inclusive`` it includes the
            scaled model states (and the thrust observables), so it must exceed them.
        hidden: hidden layer widths of the encoder MLP (the decoder MLP, when
            there is one, uses them reversed).
        activation: a name in :data:`dkmpc.koopman.activations.ACTIVATIONS`.
        state_inclusive: latent ``z = [s_sc, psi(s_sc)]`` with a linear read-out.
        rotor_states: model state = 12-state + 4 measured rotor speeds (16).
        rotor_source: what the rotor states are: ``"measured"`` (the log's
            rotor-speed sensor) or ``"commands"`` (the commands through the
            vehicle's first-order motor lag, :mod:`dkmpc.koopman.rotors`: what
            DK-MPC's rotor observer estimates in flight).
        trig_inputs: feed sin and cos of roll, pitch and yaw to the encoder MLP
            besides the scaled state (a tanh MLP on min-max scaled yaw, which
            spans several turns, did not learn the thrust direction; docs/MODEL.md).
        thrust_features: 12 fixed observables of the 16-state in a
            state-inclusive lift, after the scaled state and before the MLP
            features: the world-frame thrust vector ``T R e3`` (``R`` from the
            Euler angles, ``T = mean(w_i^2) / w_hover^2`` the normalised
            collective thrust), the two terms of its rotation, ``q T R e1`` and
            ``p T R e2``, and the second-order rotation term ``T (r (p R e1 + q
            R e2) - (p^2 + q^2) R e3)`` weighted by ``rotation2_scale``: the
            velocity rows of ``A`` carry the thrust acceleration linearly, and
            its first two derivatives are linear in the observables up to the
            rate and thrust changes. Needs ``rotor_states`` and ``state_inclusive``.
        rotation2_scale: weight of the second-order rotation observables.
        hover_origin: offset the latent so hover maps to ``z = 0`` and centre
            the inputs at the hover rotor speed (hover is then an equilibrium
            of the bias-free ``A, B``).
        kinematic_rows: the position rows of ``A, B`` are not learned but fixed
            by the kinematics ``p[k+1] = p[k] + dt (v[k] + v[k+1]) / 2``, so
            position is exactly the integral of the predicted velocity. Needs
            ``state_inclusive`` and ``hover_origin``.
        kinematic_attitude: the roll, pitch and yaw rows of ``A, B`` are fixed
            by the small-angle kinematics ``angle[k+1] = angle[k] + dt (rate[k] +
            rate[k+1]) / 2`` with the body rates ``p, q, r`` (like ``kinematic_rows``
            for position). Needs ``state_inclusive`` and ``hover_origin``.
        kinematics_fitted: the position rows are fitted instead of ``kinematic_rows``' trapezoid:
            ``p[k+1] = p[k] + `` a linear function of the state, the fixed observables and the
            inputs (not the learned features), the least-squares start's (``init="lstsq"``), held
            while the rest trains. For logs whose velocity is not the derivative of their position
            (an estimator's velocity against motion capture: on the Crazyflie payload logs ``dp/dt``
            is 0.93 / 0.91 / 1.07 of the logged ``v``); docs/REAL_FLIGHTS.md has where it helps
            and where it does not. Needs ``kinematic_rows``.
        motor_rows: the rotor-state rows of ``A, B`` are not learned but the
            first-order motor lag of the vehicle (``motor_tau_s`` of the model's
            vehicle facts): ``w[k+1] - w_h = (1 - alpha) (w[k] - w_h) + alpha (u[k]
            - u_h)`` per motor, ``alpha = 1 - exp(-dt / tau)``, the motor model the
            vehicle's command map was fitted with and DK-MPC's rotor observer
            runs. Learned rotor rows on the Crazyflie logs coupled the motors
            (the four commands of a mixer are nearly collinear) and barely moved
            with the commands (docs/MODEL.md). Needs ``rotor_states``,
            ``state_inclusive`` and ``hover_origin``.
        physics_rows: the input paths a controller inverts are physics, not
            fitted (:mod:`dkmpc.koopman.physics_rows`): the body-rate rows'
            rotor-state columns are the vehicle's moments linearised at hover,
            the velocity rows' thrust-vector columns ``dt g``; the rest of each
            row is learned. Logs flown under feedback do not identify them.
            Needs ``thrust_features`` and ``hover_origin``.
        physics_translation: with ``physics_rows``, the whole translational chain
            is physics too: the velocity rows are ``v + dt g (T R e3 - e3)``, the
            thrust vector follows the body rates and the rotor speeds, linearised at
            hover, nothing of either learned (:mod:`dkmpc.koopman.physics_rows`). The
            ``physics`` preset's; ``False`` keeps a file trained before it as it was.
        rate_rows: what the body-rate rows of ``A`` (``p, q, r``) may take:
            ``"full"`` every latent coordinate; ``"pose_free"`` nothing from
            the height, roll, pitch and yaw coordinates (the moments on a
            quadrotor do not depend on them); ``"rotors"`` as ``"pose_free"``,
            and the ``p, q`` rows only the body rates and the rotor states (the
            roll and pitch moments are the rotors' thrust differences and the
            gyroscopic coupling; docs/MODEL.md has what each did on the
            Crazyflie logs). Needs ``state_inclusive`` unless ``"full"``.
        heading_frame: the model works in the heading frame of the state each
            prediction starts from (horizontal position relative to it, turned
            by its yaw; :func:`dkmpc.koopman.numpy_model.to_heading_frame`); the
            encoder MLP does not see the horizontal position and the
            horizontal-position columns of ``A`` are zero outside the position
            rows (translation invariance). In the world frame the effect of a
            rotor command on the horizontal motion turns with the yaw, which no
            constant ``B`` follows (docs/MODEL.md). Needs ``state_inclusive``.
    """

    latent_dim: int = 48
    hidden: tuple[int, ...] = (128, 128)
    activation: str = "tanh"
    state_inclusive: bool = True
    rotor_states: bool = True
    rotor_source: str = "measured"
    trig_inputs: bool = True
    thrust_features: bool = True
    rotation2_scale: float = ROTATION2_SCALE
    hover_origin: bool = True
    kinematic_rows: bool = True
    kinematic_attitude: bool = False
    kinematics_fitted: bool = False
    motor_rows: bool = False
    physics_rows: bool = False
    physics_translation: bool = False
    rate_rows: str = "full"
    heading_frame: bool = True

    def __post_init__(self) -> None:
        check_types(self)
        ds = self.state_dim
        _check(
            1 <= self.latent_dim <= MAX_LATENT_DIM, "latent_dim", f"an int in [1, {MAX_LATENT_DIM}]", self.latent_dim
        )
        if self.thrust_features and not (self.rotor_states and self.state_inclusive):
            raise ConfigError(
                "thrust_features needs rotor_states and state_inclusive (they are observables of the "
                "16-state placed in a state-inclusive latent)"
            )
        nf = self.n_fixed_features
        if self.state_inclusive and self.latent_dim <= ds + nf:
            raise ConfigError(
                f"latent_dim is {self.latent_dim}; a state-inclusive latent needs more than the {ds} model states"
                + (f" and {nf} thrust features" if nf else "")
            )
        _check(
            math.isfinite(self.rotation2_scale) and self.rotation2_scale >= 0,
            "rotation2_scale",
            "a finite value >= 0",
            self.rotation2_scale,
        )
        _check(self.rotor_source in ROTOR_SOURCES, "rotor_source", f"one of {ROTOR_SOURCES}", self.rotor_source)
        _check(self.rate_rows in RATE_ROWS, "rate_rows", f"one of {RATE_ROWS}", self.rate_rows)
        if self.rate_rows != "full" and not self.state_inclusive:
            raise ConfigError(
                "rate_rows other than 'full' needs state_inclusive (the state must be latent coordinates)"
            )
        if self.heading_frame and not self.state_inclusive:
            raise ConfigError(
                "heading_frame needs state_inclusive (the horizontal position must be a latent "
                "coordinate for the dynamics to leave it out)"
            )
        if self.kinematics_fitted and not self.kinematic_rows:
            raise ConfigError("kinematics_fitted needs kinematic_rows (the rows it fits)")
        if self.motor_rows and not self.rotor_states:
            raise ConfigError("motor_rows needs rotor_states (the rows it fixes are the rotor states')")
        if self.physics_rows and not self.thrust_features:
            raise ConfigError("physics_rows needs thrust_features (the thrust vector is a thrust observable)")
        if self.physics_translation and not self.physics_rows:
            raise ConfigError("physics_translation needs physics_rows (it fixes more of the rows physics_rows fixes)")
        for name in ("kinematic_rows", "kinematic_attitude", "motor_rows", "physics_rows"):
            if getattr(self, name) and not (self.state_inclusive and self.hover_origin):
                raise ConfigError(
                    f"{name} needs state_inclusive and hover_origin (the integrated states and their rates "
                    "must be latent coordinates that vanish at hover)"
                )
        _check(
            1 <= len(self.hidden) <= MAX_LAYERS and all(1 <= h <= MAX_WIDTH for h in self.hidden),
            "hidden",
            f"1 to {MAX_LAYERS} widths in [1, {MAX_WIDTH}]",
            self.hidden,
        )
        _check(self.activation in ACTIVATIONS, "activation", f"one of {sorted(ACTIVATIONS)}", self.activation)

    @property
    def state_dim(self) -> int:
        """Model state size: 16 with rotor states, else 12."""
        return 16 if self.rotor_states else 12

    @property
    def n_fixed_features(self) -> int:
        """Fixed (not learned) observables in the lift besides the state (thrust features)."""
        return N_THRUST_FEATURES if self.thrust_features else 0

    @property
    def feature_dim(self) -> int:
        """Output width of the encoder MLP."""
        if not self.state_inclusive:
            return self.latent_dim
        return self.latent_dim - self.state_dim - self.n_fixed_features

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict of every field."""
        return _to_dict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ModelConfig:
        """Build from a dict; unknown keys raise ConfigError."""
        return _from_dict(cls, d, "model config")


_MODEL_FIELDS = tuple(f.name for f in dataclasses.fields(ModelConfig))
_TRAIN_FIELDS = tuple(f.name for f in dataclasses.fields(TrainConfig))


@dataclass(frozen=True)
class KoopmanConfig:
    """A model configuration and its training configuration (``KoopmanConfig()``: the dataclass defaults).

    Raises:
        ConfigError: the two do not fit (prediction weights for another state
            size, a frame jitter without a heading frame).
    """

    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def __post_init__(self) -> None:
        w = self.train.prediction_channel_weights
        if w is not None and len(w) != self.model.state_dim:
            raise ConfigError(
                f"prediction_channel_weights has {len(w)} weights; this model has {self.model.state_dim} states"
            )
        if (self.train.frame_jitter_rad > 0 or self.train.frame_jitter_m > 0) and not self.model.heading_frame:
            raise ConfigError("frame_jitter_rad/frame_jitter_m need heading_frame (set them to 0)")
        if self.model.kinematics_fitted and self.train.init != "lstsq":
            raise ConfigError("kinematics_fitted needs init 'lstsq' (its rows are the least-squares fit, then held)")
        if self.train.select_kinematics:
            m, t = self.model, self.train
            if not m.kinematic_rows or m.kinematics_fitted or t.init != "lstsq" or t.val_fraction <= 0:
                raise ConfigError(
                    "select_kinematics needs kinematic_rows, init 'lstsq', kinematics_fitted false (it tries both) "
                    "and val_fraction > 0 (the validation flights choose)"
                )

    def replace(self, **changes: Any) -> KoopmanConfig:
        """A copy with ``changes`` applied, each routed to the model or training section by its name.

        Raises:
            ConfigError: a name that is in neither section, or invalid values.
        """
        unknown = sorted(set(changes) - set(_MODEL_FIELDS) - set(_TRAIN_FIELDS))
        if unknown:
            raise ConfigError(
                f"unknown config keys {unknown}; expected model keys {list(_MODEL_FIELDS)} "
                f"or training keys {list(_TRAIN_FIELDS)}"
            )
        m = {k: v for k, v in changes.items() if k in _MODEL_FIELDS}
        t = {k: v for k, v in changes.items() if k in _TRAIN_FIELDS}
        try:
            return KoopmanConfig(dataclasses.replace(self.model, **m), dataclasses.replace(self.train, **t))
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"invalid config: {exc}") from None

    def to_dict(self) -> dict[str, Any]:
        """``{"model": {...}, "train": {...}}``."""
        return {"model": self.model.to_dict(), "train": self.train.to_dict()}

    @classmethod
    def from_dict(cls, d: dict[str, Any], base: KoopmanConfig | None = None) -> KoopmanConfig:
        """From ``{"model": {...}, "train": {...}}`` (either may be missing) or a flat mapping of field
        names, applied on top of ``base`` (default :class:`KoopmanConfig`); unknown keys raise ConfigError."""
        if not isinstance(d, dict):
            raise ConfigError(f"a config must be a JSON object; found {type(d).__name__}")
        flat = dict(d)
        nested = {k: flat.pop(k) for k in ("model", "train") if isinstance(flat.get(k), dict)}
        for section in nested.values():
            flat.update(section)
        return (base or cls()).replace(**flat)


PAPER = KoopmanConfig(
    ModelConfig(
        latent_dim=8,
        hidden=(128, 128),
        state_inclusive=False,
        rotor_states=False,
        trig_inputs=False,
        thrust_features=False,
        hover_origin=False,
        kinematic_rows=False,
        heading_frame=False,
    ),
    TrainConfig(
        lr=1e-4,
        lr_schedule="constant",
        batch_size=32,
        epochs=50,
        recon_weight=1.0,
        linear_weight=50.0,
        stability_weight=1.0,
        weight_decay=1e-4,
        prediction_weight=0.0,
        prediction_channel_weights=None,
        multistep_len=1,
        window_stride=1,
        init="random",
        grad_clip=None,
        frame_jitter_rad=0.0,
        frame_jitter_m=0.0,
    ),
)

FAST = KoopmanConfig(
    ModelConfig(latent_dim=36, hidden=(64, 64)),
    TrainConfig(lr=2e-3, window_stride=4, frame_jitter_rad=0.5, frame_jitter_m=1.0),
)

#: The ``default`` preset's additions to the dataclass defaults (which stay what a model file without
#: these keys was trained with), chosen on the Crazyflie logs and checked on the simulated Pelican
#: (docs/MODEL.md, docs/REAL_FLIGHTS.md).
DEFAULT_MODEL_CHANGES: dict[str, Any] = {"kinematic_attitude": True, "rate_rows": "rotors", "rotor_source": "commands"}
#: ... and to the training defaults: per-motor hover, position and velocity weights of a physical
#: error (on the Pelican set they are the earlier 300 and 3 of its +-5.4 m, +-3.0 m/s ranges).
DEFAULT_TRAIN_CHANGES: dict[str, Any] = {
    "hover_per_motor": True,
    "position_error_m": 0.3131,
    "velocity_error_m_s": 1.7205,
}

DEFAULT = KoopmanConfig(
    dataclasses.replace(ModelConfig(), **DEFAULT_MODEL_CHANGES),
    dataclasses.replace(TrainConfig(), **DEFAULT_TRAIN_CHANGES),
)

#: ``default`` with the input paths a controller inverts taken from the vehicle's physics
#: (``motor_rows``, ``physics_rows``): for flying a model learned from logs recorded under feedback.
PHYSICS = DEFAULT.replace(motor_rows=True, physics_rows=True, physics_translation=True)

PLAIN = KoopmanConfig(
    ModelConfig(thrust_features=False, kinematic_rows=False, heading_frame=False),
    TrainConfig(prediction_channel_weights=None, frame_jitter_rad=0.0, frame_jitter_m=0.0),
)

#: Named configurations.
PRESETS: dict[str, KoopmanConfig] = {
    "paper": PAPER,
    "fast": FAST,
    "default": DEFAULT,
    "physics": PHYSICS,
    "plain": PLAIN,
}


def preset(name: str) -> KoopmanConfig:
    """The preset called ``name`` (ConfigError if there is none)."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; expected one of {sorted(PRESETS)}")
    return PRESETS[name]
