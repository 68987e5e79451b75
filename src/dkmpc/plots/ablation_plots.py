"""The figure of ``dkmpc ablation``: open-loop error and closed-loop RMSE along the ladder of steps.

Input: the experiment's metrics (``steps`` in ladder order, each with ``position_rmse_m`` and
``attitude_rmse_rad`` at ``prediction_horizons`` and ``autoencoder_floor_m``; ``baselines``
``{name: {...}}`` alike; ``flights``: rows with ``step``, ``horizon``, ``rmse_position_m``, ``crashed``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.figure import Figure


def _values(entries: list[dict], key: str, i: int, scale: float) -> np.ndarray:
    return np.array([np.nan if e[key][i] is None else scale * e[key][i] for e in entries], dtype=float)


def ablation_figure(metrics: dict[str, Any]) -> Figure:
    """Three panels against the step: position error [mm], attitude error [mrad] at each prediction horizon
    (the autoencoder's floor dashed, the best baseline dotted), and the closed-loop RMSE [cm] per MPC
    horizon (a cross along the top where the flight crashed)."""
    steps, horizons = metrics["steps"], metrics["prediction_horizons"]
    keys = [s["step"] for s in steps]
    x = np.arange(len(keys))
    fig = Figure(figsize=(max(9.0, 1.1 * len(keys)), 8.4), layout="constrained")
    ax_p, ax_a, ax_c = fig.subplots(3, 1, sharex=True)
    for ax, key, scale, unit in (
        (ax_p, "position_rmse_m", 1e3, "position error [mm]"),
        (ax_a, "attitude_rmse_rad", 1e3, "attitude error [mrad]"),
    ):
        for i, h in enumerate(horizons):
            ax.plot(x, _values(steps, key, i, scale), marker="o", color=f"C{i}", label=f"{h} steps")
            best = min((b[key][i] for b in metrics["baselines"].values() if b[key][i] is not None), default=None)
            if best is not None:
                ax.axhline(scale * best, color=f"C{i}", ls=":", lw=1)
        if key == "position_rmse_m":
            floor = np.array([1e3 * s["autoencoder_floor_m"] for s in steps])
            # a lift that contains the state gives it back to rounding: no floor to draw
            ax.plot(
                x, np.where(floor > 1e-3, floor, np.nan), "k--", lw=1, label="autoencoder floor (none drawn: < 1 um)"
            )
        ax.set_yscale("log")
        ax.set_ylabel(unit)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, title="dotted: best linear fit / nominal", title_fontsize=7)
    crash_y = 1e3  # crashed flights are marked along the top: their RMSE up to the crash means little
    for j, h in enumerate(sorted({f["horizon"] for f in metrics["flights"]})):
        rows = {f["step"]: f for f in metrics["flights"] if f["horizon"] == h}
        y = np.array([100.0 * rows[k]["rmse_position_m"] if k in rows else np.nan for k in keys])
        crashed = np.array([bool(rows[k]["crashed"]) if k in rows else False for k in keys])
        ax_c.plot(x, np.where(crashed, np.nan, y), marker="o", color=f"C{j}", label=f"H = {h}")
        if crashed.any():
            ax_c.plot(
                x[crashed],
                np.full(int(crashed.sum()), crash_y * 1.3**j),
                "x",
                ms=9,
                color=f"C{j}",
                label=f"H = {h}: crashed",
            )
    ax_c.set_yscale("log")
    ax_c.set_ylabel("closed-loop RMSE [cm]")
    ax_c.grid(True, which="both", alpha=0.3)
    ax_c.legend(fontsize=7)
    ax_c.set_xticks(x, keys, rotation=30, ha="right")
    fig.suptitle("From the paper's recipe to default, one change at a time")
    return fig
