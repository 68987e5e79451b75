"""The model file: one safetensors file, no pickle, nothing executed on load.

Tensors: the model's ``state_dict`` (encoder/decoder layers, ``A.weight``,
``B.weight``, scaler and hover buffers), float32. The safetensors header
metadata (string -> string) holds:

* ``format`` = ``dkmpc-koopman-model``, ``format_version`` = ``3``;
* ``weights_sha256``: the SHA-256 of the weights (:func:`weights_sha256`), checked on load: a file whose
  weights changed after it was written (a flipped bit, a careless edit) is refused;
* ``spec``: the :class:`~dkmpc.koopman.spec.ModelSpec` as JSON: everything
  loading needs (architecture, names and units, ``dt_s``, the vehicle facts);
* ``training``: the :class:`~dkmpc.koopman.config.TrainConfig` as JSON, for
  provenance only (never read to load, so training options can change freely);
* ``info``: JSON with ``package_version``, ``scaler`` (centre and half of
  states and inputs, physical units), ``meta`` (training data fingerprint,
  split, timings) and optionally the training ``history``.

Files of format version 2 (the same, without the checksum) still load; files of version 1 (one flat
``config``) too: their model fields
become the spec, the vehicle is the Pelican (every version-1 model was trained
on it) with the hover input the file recorded.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import save_file

from dkmpc.errors import ConfigError, ModelFileError
from dkmpc.fileio import atomic_output
from dkmpc.koopman.config import ModelConfig, TrainConfig
from dkmpc.koopman.identifiability import model_moment_gains, model_moment_warning
from dkmpc.koopman.model import DeepKoopman
from dkmpc.koopman.numpy_model import NumpyKoopman
from dkmpc.koopman.spec import ModelSpec, VehicleFacts
from dkmpc.plant.profiles import PELICAN
from dkmpc.tensor_files import read_safetensors
from dkmpc.version import __version__

FORMAT_NAME = "dkmpc-koopman-model"
FORMAT_VERSION = 3
#: The first format version whose files carry ``weights_sha256``.
CHECKSUM_SINCE = 3
#: Model fields added after version 1 (their defaults are what a version-1 model did).
_AFTER_V1 = {"kinematic_attitude", "kinematics_fitted", "motor_rows", "physics_rows", "rate_rows", "rotor_source"}
#: Version-1 names of training fields, by their current names (for provenance of old files).
_V1_TRAIN_NAMES = {
    "l1_recon": "recon_weight",
    "l2_linear": "linear_weight",
    "l3_stab": "stability_weight",
    "l4_weights": "weight_decay",
    "multistep_weight": "prediction_weight",
    "pred_weights": "prediction_channel_weights",
}


@dataclass(frozen=True)
class ModelFile:
    """What a model file holds, checked.

    Attributes:
        spec: the model contract. training: the training configuration (as
            stored: provenance, possibly of an older version). info: package
            version, scaler, meta, history. tensors: the weights. version: the format version read.
    """

    spec: ModelSpec
    training: dict[str, Any]
    info: dict[str, Any]
    tensors: dict[str, torch.Tensor]
    version: int


def weights_sha256(tensors: dict[str, torch.Tensor]) -> str:
    """The SHA-256 of the weights: every tensor's name, dtype, shape and bytes, in the order of the names."""
    h = hashlib.sha256()
    for name in sorted(tensors):
        t = tensors[name].detach().contiguous().cpu()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def save_model(
    path: str | os.PathLike,
    model: DeepKoopman,
    *,
    training: TrainConfig | None = None,
    history: dict[str, list[float]] | None = None,
    extra_meta: dict[str, Any] | None = None,
) -> Path:
    """Write ``model`` to ``path`` atomically (a temporary file beside it, then ``os.replace``).

    Args:
        path: destination (conventionally ``*.safetensors``).
        model: the trained model.
        training: the training configuration, kept for provenance.
        history: optional per-epoch loss history (kept for plots).
        extra_meta: merged into the model's ``meta``.

    Raises:
        OutputError: the destination cannot be written (a folder, say); nothing is left behind.
    """
    path = Path(path)
    meta = dict(model.meta)
    meta.update(extra_meta or {})
    info: dict[str, Any] = {
        "package_version": __version__,
        "scaler": {k: getattr(model, k).double().tolist() for k in ("s_center", "s_half", "u_center", "u_half")},
        "meta": meta,
    }
    if history is not None:
        info["history"] = history
    header = {
        "format": FORMAT_NAME,
        "format_version": str(FORMAT_VERSION),
        "spec": json.dumps(model.spec.to_dict()),
        "training": json.dumps(training.to_dict() if training is not None else {}),
        "info": json.dumps(info),
    }
    tensors = {k: v.detach().float().contiguous() for k, v in model.state_dict().items()}
    header["weights_sha256"] = weights_sha256(tensors)
    with atomic_output(path) as tmp:
        save_file(tensors, str(tmp), metadata=header)
    return path


def _spec_v1(path: Path, config: dict[str, Any], info: dict[str, Any], tensors: dict) -> tuple[ModelSpec, dict]:
    """The spec and provenance of a version-1 file (one flat config of model and training fields)."""
    model_keys = set(ModelConfig.__dataclass_fields__) - _AFTER_V1
    missing = sorted(model_keys - set(config))
    if missing:
        raise ConfigError(f"a version-1 file without the model fields {missing}")
    mc = ModelConfig.from_dict({k: config[k] for k in model_keys})
    hover = info.get("meta", {}).get("hover_input_rad_s")
    if hover is None:
        hover = tensors["u_center"].double().numpy()
    spec = ModelSpec.build(mc, float(info["dt_s"]), VehicleFacts.of(PELICAN, np.broadcast_to(hover, (4,))))
    training = {_V1_TRAIN_NAMES.get(k, k): v for k, v in config.items() if k not in model_keys}
    return spec, training


def read_model_file(path: str | os.PathLike) -> ModelFile:
    """The contents of a model file, checked.

    Raises:
        ModelFileError: missing, truncated, foreign, a newer format version, or inconsistent metadata.
    """
    path = Path(path)
    header, tensors = read_safetensors(path, "pt", "model file")
    if header.get("format") != FORMAT_NAME:
        raise ModelFileError(f"{path}: format {header.get('format')!r}; expected {FORMAT_NAME!r}")
    try:
        version = int(header.get("format_version", "0"))
    except ValueError:
        raise ModelFileError(f"{path}: format_version {header.get('format_version')!r} is not an integer") from None
    if version < 1 or version > FORMAT_VERSION:
        raise ModelFileError(f"{path}: format version {version}; this dkmpc reads 1..{FORMAT_VERSION}")
    try:
        info = json.loads(header["info"])
        if not isinstance(info, dict):
            raise TypeError(f"info is a JSON {type(info).__name__}; expected an object")
        if not isinstance(info.get("meta", {}), dict):
            raise TypeError(f"info's meta is a JSON {type(info['meta']).__name__}; expected an object")
        if version == 1:
            spec, training = _spec_v1(path, json.loads(header["config"]), info, tensors)
        else:
            spec = ModelSpec.from_dict(json.loads(header["spec"]))
            training = json.loads(header.get("training", "{}"))
    except (KeyError, TypeError, ValueError, ConfigError) as exc:
        raise ModelFileError(f"{path}: broken metadata ({exc})") from None
    for name, t in tensors.items():
        if not bool(torch.isfinite(t).all()):
            raise ModelFileError(f"{path}: the weights {name!r} hold NaN or inf values")
    if version >= CHECKSUM_SINCE:  # after the finite check: a NaN says more than a checksum
        stored = header.get("weights_sha256")
        if stored is None:
            raise ModelFileError(f"{path}: no weights_sha256 in a version-{version} file; it was not written by dkmpc")
        if stored != weights_sha256(tensors):
            raise ModelFileError(
                f"{path}: the weights do not match their SHA-256 (the file changed after it was written); "
                "retrain or restore the file"
            )
    return ModelFile(spec, training if isinstance(training, dict) else {}, info, tensors, version)


def load_model(path: str | os.PathLike) -> DeepKoopman:
    """Load a :class:`DeepKoopman` (eval mode) written by :func:`save_model`.

    Raises:
        ModelFileError: the file is missing, truncated, foreign or inconsistent.
    """
    mf = read_model_file(path)
    t = mf.tensors
    try:
        model = DeepKoopman(
            mf.spec.model,
            s_center=t["s_center"].double().numpy(),
            s_half=t["s_half"].double().numpy(),
            u_center=t["u_center"].double().numpy(),
            u_half=t["u_half"].double().numpy(),
            hover_state=t["hover_state"].double().numpy(),
            dt_s=mf.spec.dt_s,
            vehicle=mf.spec.vehicle,
            meta=mf.info.get("meta", {}),
        )
        model.load_state_dict(t, strict=True)
    except (KeyError, RuntimeError, ConfigError) as exc:
        raise ModelFileError(f"{path}: weights do not match the stored spec ({exc})") from None
    model.eval()
    return model


def load_numpy_model(path: str | os.PathLike) -> NumpyKoopman:
    """Load a model file straight into the controllers' :class:`NumpyKoopman`."""
    return load_model(path).to_numpy()


def model_info(path: str | os.PathLike) -> dict[str, Any]:
    """A JSON-able summary of a model file: the spec, the vehicle facts, sizes, spectral radius, provenance, and the
    model's own moments against its vehicle's (:func:`~dkmpc.koopman.identifiability.model_moment_gains`, with
    the warning where they disagree)."""
    mf = read_model_file(path)
    model = load_model(path)
    eig = model.eigenvalues()
    n_params = int(sum(p.numel() for p in model.parameters()))
    spec = mf.spec
    gains = model_moment_gains(model.to_numpy())
    return {
        "path": str(path),
        "format": FORMAT_NAME,
        "format_version": mf.version,
        "package_version": mf.info.get("package_version"),
        "latent_dim": spec.model.latent_dim,
        "state_dim": spec.model.state_dim,
        "state_names": list(spec.state_names),
        "state_units": list(spec.state_units),
        "input_names": list(spec.input_names),
        "input_units": list(spec.input_units),
        "dt_s": spec.dt_s,
        "vehicle": {k: v for k, v in spec.vehicle.to_dict().items() if k != "vehicle"},
        "parameters": n_params,
        "spectral_radius": float(np.max(np.abs(eig))),
        "config": {"model": spec.model.to_dict(), "train": mf.training},
        "meta": mf.info.get("meta", {}),
        "scaler": mf.info.get("scaler"),
        "moment_gains": None if gains is None else [float(g) for g in gains],
        "moment_warnings": model_moment_warning(gains, spec.vehicle.vehicle.name, str(path)),
    }
