"""Figures of the deep Koopman model: loss convergence, prediction, error vs horizon.

Pure functions: data in, :class:`matplotlib.figure.Figure` out (Agg, no pyplot).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from matplotlib.figure import Figure

TERM_LABELS = {
    "recon": "reconstruction",
    "linear": "linear dynamics",
    "stab": "stability",
    "weights": "L2 weights",
    "pred": "multi-step prediction",
    "total": "total",
}


def loss_convergence(history: Mapping[str, list[float]]) -> Figure:
    """Each loss term over epochs, training (solid) and validation (dashed), log y.

    Args:
        history: ``TrainResult.history`` (``train_<term>``, ``val_<term>`` lists).
    """
    fig = Figure(figsize=(8, 5), layout="constrained")
    ax = fig.add_subplot()
    colors = dict(zip(TERM_LABELS, ("C0", "C1", "C2", "C3", "C4", "k")))
    for term, label in TERM_LABELS.items():
        for split, style in (("train", "-"), ("val", "--")):
            vals = np.asarray(history.get(f"{split}_{term}", []), dtype=float)
            if vals.size == 0 or not np.any(vals > 0):
                continue  # a term that is identically zero has nothing to show on a log axis
            epochs = np.arange(1, vals.size + 1)
            ax.plot(epochs, np.where(vals > 0, vals, np.nan), style, color=colors[term], label=f"{label} ({split})")
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss (mean squared, scaled units)")
    ax.set_title("Training loss convergence")
    ax.grid(True, which="both", alpha=0.3)
    if ax.lines:
        ax.legend(fontsize=8, ncol=2)
    return fig


def prediction_plot(
    t_s: np.ndarray,
    true: np.ndarray,
    preds: Mapping[str, np.ndarray],
    *,
    title: str = "Open-loop prediction on a held-out flight",
) -> Figure:
    """True vs predicted x, y, z and roll over time.

    Args:
        t_s: ``(T,)`` time since the prediction started [s].
        true: ``(T, 12)`` measured states.
        preds: ``{model name: (T, 12) predicted states}``.
    """
    fig = Figure(figsize=(10, 7), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True)
    channels = ((0, "x [m]"), (1, "y [m]"), (2, "z [m]"), (3, "roll [rad]"))
    for ax, (i, label) in zip(axes.flat, channels):
        ax.plot(t_s, true[:, i], "k-", lw=2, label="measured")
        for j, (name, p) in enumerate(preds.items()):
            ax.plot(t_s, p[:, i], "--", color=f"C{j}", label=name)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time since prediction start [s]")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(title)
    return fig


def error_vs_horizon(metrics: Mapping[str, Any], dt_s: float = 0.01) -> Figure:
    """Position and attitude RMSE vs prediction horizon for every model (log y).

    Args:
        metrics: the object :func:`dkmpc.koopman.prediction.evaluate` returns.
        dt_s: sample time, for the secondary time axis [s].
    """
    horizons = np.asarray(metrics["horizons"], dtype=float)
    fig = Figure(figsize=(11, 4.5), layout="constrained")
    axes = fig.subplots(1, 2)
    for ax, key, label in (
        (axes[0], "position_rmse_m", "position RMSE [m]"),
        (axes[1], "attitude_rmse_rad", "attitude RMSE [rad]"),
    ):
        for j, (name, m) in enumerate(metrics["models"].items()):
            vals = np.array([np.nan if v is None else v for v in m[key]], dtype=float)
            ax.plot(horizons, vals, "o-", color=f"C{j}", label=name)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(f"horizon [steps of {dt_s * 1000:g} ms]")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Open-loop prediction error vs horizon (held-out flights)")
    return fig


FAN_CHANNELS = (
    (0, "x [m]", 1.0),
    (1, "y [m]", 1.0),
    (2, "z [m]", 1.0),
    (3, "roll [deg]", 57.2958),
    (4, "pitch [deg]", 57.2958),
    (5, "yaw [deg]", 57.2958),
)


def prediction_fan(
    t_s: np.ndarray,
    true: np.ndarray,
    starts: np.ndarray,
    preds: Mapping[str, np.ndarray],
    flight_name: str = "",
    *,
    dt_s: float = 0.01,
) -> Figure:
    """Measured states against open-loop predictions restarted along a flight (x, y, z, roll, pitch, yaw).

    The axes span the measured range and half as much again on each side: a prediction that
    diverges leaves them.

    Args:
        t_s: ``(T,)`` time along the flight [s].
        true: ``(T, 12)`` measured states.
        starts: ``(S,)`` sample index where each prediction starts.
        preds: ``{model name: (S, H+1, 12)}`` predictions from those starts.
        flight_name: shown in the title.
        dt_s: sample time [s].
    """
    fig = Figure(figsize=(12, 8), layout="constrained")
    axes = fig.subplots(3, 2, sharex=True)
    for ax, (i, label, k) in zip(axes.T.flat, FAN_CHANNELS):
        ax.plot(t_s, true[:, i] * k, "k-", lw=1.6, label="measured")
        for j, (name, p) in enumerate(preds.items()):
            h = p.shape[1]
            for n, s0 in enumerate(starts):
                tt = t_s[s0] + dt_s * np.arange(h)
                ax.plot(tt, p[n, :, i] * k, "-", color=f"C{j}", lw=1.0, alpha=0.85, label=name if n == 0 else None)
                ax.plot(tt[:1], p[n, :1, i] * k, ".", color=f"C{j}", ms=3)
        lo, hi = float(np.min(true[:, i])) * k, float(np.max(true[:, i])) * k
        pad = max(0.5 * (hi - lo), 0.05 * k if k > 1 else 0.05)  # diverging predictions leave the axes
        ax.set_ylim(lo - pad, hi + pad)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time along the flight [s]")
    axes[0, 0].legend(fontsize=8, ncol=2)
    h = next(iter(preds.values())).shape[1] - 1 if preds else 0
    fig.suptitle(f"Measured and {h}-step open-loop predictions, restarted every {h} steps ({flight_name})")
    return fig
