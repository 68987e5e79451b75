"""Training: :func:`train` (Adam, checkpoints, history) on windows, on the CPU or a CUDA GPU.

Deterministic on CPU: weights come from the training seed (see
:class:`~dkmpc.koopman.model.DeepKoopman`), batches from a ``torch.Generator``
seeded with it, and the learning rate is a pure function of the step
count, so a run resumed from its checkpoint is bit-identical to an
uninterrupted one. Checkpoints are written atomically (temporary file, then
``os.replace``) after every epoch and load with ``torch.load(weights_only=True)``
onto the CPU, whatever device wrote them (and resume on any device).

On a GPU (``device="cuda"``, or ``"auto"`` where ``torch.cuda.is_available()``)
the model and the scaled windows live on the GPU during training; the batches
and the frame jitter are still drawn on the CPU from the same generator, so a
GPU run sees the same batches as a CPU run, but its sums are not bit-identical
to the CPU's (nor, in general, from run to run). The model is handed back on the
CPU, so what is saved and exported is what a CPU run gives.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dkmpc.errors import ConfigError, ModelFileError
from dkmpc.fileio import atomic_output
from dkmpc.koopman.batches import ScaledWindows, evaluate_terms, init_dynamics_lstsq, init_dynamics_near_stable
from dkmpc.koopman.config import TrainConfig
from dkmpc.koopman.losses import TERMS, loss_terms
from dkmpc.koopman.model import DeepKoopman
from dkmpc.koopman.physics_rows import fitted_rows
from dkmpc.koopman.polish import polish_dynamics
from dkmpc.progress import progress_bar

CHECKPOINT_FORMAT = "dkmpc-koopman-checkpoint-1"
#: What ``device`` may name: the CPU, a CUDA GPU, or CUDA where there is one.
DEVICES = ("cpu", "cuda", "auto")


def resolve_device(device: str | torch.device = "cpu") -> torch.device:
    """The torch device training runs on.

    Args:
        device: ``"cpu"``, ``"cuda"`` (or ``"cuda:N"``), ``"auto"`` (CUDA when
            ``torch.cuda.is_available()``, else the CPU), or a ``torch.device``.

    Raises:
        ConfigError: an unknown name, or CUDA asked for where there is none.
    """
    name = str(device)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name != "cpu" and name != "cuda" and not (name.startswith("cuda:") and name[5:].isdigit()):
        raise ConfigError(f"device {name!r}; expected one of {', '.join(DEVICES)} (or cuda:N)")
    if name.startswith("cuda"):
        if not torch.cuda.is_available():
            why = "this torch is built without CUDA" if torch.version.cuda is None else "no CUDA GPU is visible"
            raise ConfigError(f"device {name!r}: CUDA is not available ({why}); use 'cpu' or 'auto'")
        index = int(name[5:]) if ":" in name else 0
        if index >= torch.cuda.device_count():
            raise ConfigError(f"device {name!r}: only {torch.cuda.device_count()} CUDA device(s) visible")
    return torch.device(name)


@dataclass
class TrainResult:
    """What a training run did.

    Attributes:
        history: ``{"train_<term>" | "val_<term>": [value per epoch]}`` for every
            term of :data:`~dkmpc.koopman.losses.TERMS`.
        best_epoch: 1-based epoch whose validation loss was lowest (the model
            returned by :func:`train` holds those weights).
        best_val: that validation loss (``total`` without the weight penalty).
        epochs_run: epochs completed (including ones before a resume).
        train_time_s: wall time of the epochs of this call [s].
        samples_per_s: training windows processed per second in this call.
        device: the device the epochs ran on (``"cpu"``, ``"cuda:0"``, ...).
        resumed_from_epoch: the epochs a resumed checkpoint had done (0: a fresh run).
        polish: what the ``A, B`` polish did (empty without one): iterations,
            loss evaluations, prediction loss before and after on its training
            windows, validation score before and after, ``kept``, ``time_s``.
    """

    history: dict[str, list[float]] = field(default_factory=dict)
    best_epoch: int = 0
    best_val: float = math.inf
    epochs_run: int = 0
    train_time_s: float = 0.0
    samples_per_s: float = 0.0
    device: str = "cpu"
    resumed_from_epoch: int = 0
    polish: dict[str, Any] = field(default_factory=dict)


def _lr_at(cfg: TrainConfig, step: int, total_steps: int) -> float:
    if cfg.lr_schedule == "constant":
        return cfg.lr
    frac = min(step / max(total_steps, 1), 1.0)
    return cfg.lr * (0.05 + 0.95 * 0.5 * (1.0 + math.cos(math.pi * frac)))


def _val_score(terms: dict[str, float], cfg: TrainConfig) -> float:
    return terms["total"] - cfg.weight_decay * terms["weights"]


def _save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    with atomic_output(path) as tmp:
        torch.save(state, tmp)


def _load_checkpoint(path: Path, cfg: dict[str, Any], data_id: str) -> dict[str, Any]:
    try:
        state = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as exc:  # truncated / foreign file, or a pickle that is more than tensors and plain data
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if "weights_only" in str(exc) or "Unsupported global" in str(exc):
            first = "it holds pickled objects beyond tensors and plain data, which are not loaded"
        raise ModelFileError(f"{path}: not a readable training checkpoint ({first[:200]})") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise ModelFileError(f"{path}: not a dkmpc training checkpoint")
    if state.get("cfg") != cfg:
        raise ConfigError(f"{path}: checkpoint was written with another config; refusing to resume")
    if state.get("data") != data_id:
        raise ConfigError(f"{path}: checkpoint was written while training on other data; refusing to resume")
    return state


def windows_id(windows) -> str:
    """A short SHA-256 of training windows (their samples and start indices): what a checkpoint was trained on."""
    import hashlib

    h = hashlib.sha256()
    for arr in (windows.states, windows.inputs, windows.index):
        h.update(np.ascontiguousarray(arr).tobytes())
    h.update(str(int(windows.length)).encode())
    return h.hexdigest()[:16]


def train(
    model: DeepKoopman,
    windows_train,
    windows_val,
    cfg: TrainConfig,
    *,
    checkpoint: str | os.PathLike | None = None,
    resume: bool = False,
    progress: bool = True,
    threads: int | None = None,
    device: str | torch.device = "cpu",
) -> TrainResult:
    """Train ``model`` in place on windows; on return it holds the best-validation weights, on the CPU.

    Args:
        model: a fresh (or resumed) :class:`DeepKoopman`; its scaler is used.
        windows_train, windows_val: :class:`dkmpc.data.windows.Windows` in
            physical units with ``length == cfg.multistep_len`` and the
            model's ``rotor_states``. ``windows_val`` may be None (then the
            best epoch is chosen on the training loss).
        cfg: the training configuration.
        checkpoint: file to write after every epoch (atomic).
        resume: continue from ``checkpoint`` (which must exist and hold a run of the same
            configuration on the same windows).
        progress: report progress on stderr (a bar with the loss terms on a terminal).
        threads: torch CPU threads (default 1: a second thread made the small
            matrix products of a step slower, docs/MODEL.md).
        device: where the epochs run: ``"cpu"`` (the default), ``"cuda"``, or ``"auto"``
            (:func:`resolve_device`; module docstring).

    Returns:
        The :class:`TrainResult` (history of every term on train and val).

    Raises:
        ConfigError: bad windows or settings, CUDA asked for where there is none, or a diverged run.
    """
    dev = resolve_device(device)
    held = fitted_rows(model.cfg)  # kinematics_fitted: the least-squares start's rows, held while the rest trains
    if held and cfg.init != "lstsq":
        raise ConfigError("kinematics_fitted needs init 'lstsq' (its rows are the least-squares fit, then held)")
    prev_threads = torch.get_num_threads()
    torch.set_num_threads(threads or 1)
    hooks = []
    try:
        model.to(dev)
        if held:  # no gradient reaches them (Adam then leaves them as they are)
            keep = torch.ones(model.latent_dim, 1, dtype=model.A.weight.dtype, device=dev)
            keep[held] = 0.0
            hooks = [w.register_hook(lambda g, k=keep: g * k) for w in (model.A.weight, model.B.weight)]
        result = _train(model, windows_train, windows_val, cfg, checkpoint, resume, progress)
        result.device = str(dev)
        return result
    finally:
        for h in hooks:
            h.remove()
        model.to("cpu")
        torch.set_num_threads(prev_threads)


def _train(model, windows_train, windows_val, cfg, checkpoint, resume, progress) -> TrainResult:
    tr = ScaledWindows(model, windows_train)
    if tr.length != cfg.multistep_len:
        raise ConfigError(f"training windows have length {tr.length}; cfg.multistep_len is {cfg.multistep_len}")
    if len(tr) == 0:
        raise ConfigError("no training windows: the training flights are shorter than the window")
    val = ScaledWindows(model, windows_val) if windows_val is not None and len(windows_val) else None
    n = len(tr)
    steps_per_epoch = math.ceil(n / cfg.batch_size)
    total_steps = steps_per_epoch * cfg.epochs
    dyn = [model.A.weight, model.B.weight]
    nets = [p for name, p in model.named_parameters() if name not in ("A.weight", "B.weight")]
    opt = torch.optim.Adam([{"params": nets, "scale": 1.0}, {"params": dyn, "scale": cfg.dynamics_lr_scale}], lr=cfg.lr)
    gen = torch.Generator().manual_seed(cfg.seed)
    result = TrainResult(history={f"{p}_{t}": [] for p in ("train", "val") for t in TERMS})
    best_state = None
    start_epoch = 0
    ckpt = Path(checkpoint) if checkpoint is not None else None
    ckpt_cfg = {"model": model.cfg.to_dict(), "train": cfg.to_dict()}
    data_id = windows_id(windows_train)
    if resume and ckpt is None:
        raise ConfigError("resume needs a checkpoint file to resume from")
    if resume and ckpt is not None and not ckpt.is_file():
        raise ConfigError(f"{ckpt}: no checkpoint to resume from")
    if resume and ckpt is not None:
        st = _load_checkpoint(ckpt, ckpt_cfg, data_id)
        model.load_state_dict(st["model"])
        opt.load_state_dict(st["optimizer"])
        gen.set_state(st["generator"])
        result.history = {k: list(v) for k, v in st["history"].items()}
        result.best_epoch, result.best_val = int(st["best_epoch"]), float(st["best_val"])
        best_state = st["best_model"]
        start_epoch = result.resumed_from_epoch = int(st["epoch"])
    elif cfg.init == "lstsq":
        init_dynamics_lstsq(model, tr, cfg.ridge)
        model.sync_dynamics()
    elif cfg.init == "near_stable":
        init_dynamics_near_stable(model, cfg.seed)

    bar = progress_bar(total_steps, "train", unit="batch", enabled=progress, initial=start_epoch * steps_per_epoch)
    t0 = time.perf_counter()
    processed = 0
    for epoch in range(start_epoch, cfg.epochs):
        model.train()
        perm = torch.randperm(n, generator=gen)
        acc = torch.zeros(len(TERMS), dtype=torch.float64, device=tr.device)  # the epoch's sums, synced once
        for b in range(steps_per_epoch):
            idx = perm[b * cfg.batch_size : (b + 1) * cfg.batch_size]
            for g in opt.param_groups:
                g["lr"] = g["scale"] * _lr_at(cfg, epoch * steps_per_epoch + b, total_steps)
            terms = loss_terms(model, *tr.batch(idx, gen, (cfg.frame_jitter_rad, cfg.frame_jitter_m)), cfg)
            opt.zero_grad(set_to_none=True)
            terms["total"].backward()
            if cfg.grad_clip is not None:
                torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            acc += torch.stack([terms[k].detach() for k in TERMS]).double() * (idx.shape[0] / n)
            processed += idx.shape[0]
            bar.update(1)
            if b % 20 == 0:
                t = {k: f"{float(terms[k].detach()):.2e}" for k in ("recon", "linear", "pred")}
                bar.set_postfix(ep=epoch + 1, recon=t["recon"], linear=t["linear"], pred=t["pred"])
        model.eval()
        sums: dict[str, float] = dict(zip(TERMS, acc.tolist()))
        vterms: dict[str, float] = evaluate_terms(model, val, cfg) if val is not None else dict(sums)
        for k in TERMS:
            result.history[f"train_{k}"].append(sums[k])
            result.history[f"val_{k}"].append(vterms[k])
        score = _val_score(vterms, cfg)
        if not math.isfinite(score):
            raise ConfigError(f"training diverged at epoch {epoch + 1} (loss {score}); lower lr")
        if score < result.best_val:
            result.best_val, result.best_epoch = score, epoch + 1
            best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        bar.set_postfix(ep=epoch + 1, val=f"{score:.3e}", best=result.best_epoch)
        if ckpt is not None:
            _save_checkpoint(
                ckpt,
                {
                    "format": CHECKPOINT_FORMAT,
                    "cfg": ckpt_cfg,
                    "data": data_id,
                    "epoch": epoch + 1,
                    "model": model.state_dict(),
                    "optimizer": opt.state_dict(),
                    "generator": gen.get_state(),
                    "history": result.history,
                    "best_epoch": result.best_epoch,
                    "best_val": result.best_val,
                    "best_model": best_state,
                },
            )
    bar.close()
    result.train_time_s = time.perf_counter() - t0
    result.samples_per_s = processed / result.train_time_s if result.train_time_s > 0 else 0.0
    result.epochs_run = cfg.epochs
    if best_state is not None:
        model.load_state_dict(best_state)
    model.sync_dynamics()
    model.eval()
    if cfg.polish_iters > 0:
        result.polish = polish_dynamics(model, tr, val, cfg)
    return result
