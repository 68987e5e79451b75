"""Figures of ``dkmpc learning``: RMSE against peak speed per controller, and RMSE against data size.

Inputs are the experiment's summary entries (dicts with ``controller``, ``minutes``, ``path``,
``peak_speed_m_s``, ``condition``, ``horizon`` and ``rmse_cm`` statistics over the drawn vehicles:
``median``, ``min``, ``max``); the band is the spread over the vehicles.
"""

from __future__ import annotations

from collections.abc import Sequence

from matplotlib.figure import Figure


def _series(entries: Sequence[dict], **match) -> list[dict]:
    return sorted(
        (e for e in entries if all(e.get(k) == v for k, v in match.items()) and e["rmse_cm"]["median"] is not None),
        key=lambda e: (e["peak_speed_m_s"], e["minutes"] or 0),
    )


def rmse_vs_speed(summary: Sequence[dict], controller: str, minutes: float | None, title: str) -> Figure:
    """One panel per horizon: RMSE [cm] against peak speed, a line per path and condition."""
    horizons = sorted({e["horizon"] for e in summary})
    fig = Figure(figsize=(5.2 * len(horizons), 3.6), layout="constrained")
    axes = fig.subplots(1, len(horizons), squeeze=False)[0]
    paths = sorted({e["path"] for e in summary})
    conditions = sorted({e["condition"] for e in summary})
    for ax, h in zip(axes, horizons):
        for i, path in enumerate(paths):
            for j, cond in enumerate(conditions):
                s = _series(summary, controller=controller, minutes=minutes, horizon=h, path=path, condition=cond)
                if not s:
                    continue
                x = [e["peak_speed_m_s"] for e in s]
                med = [e["rmse_cm"]["median"] for e in s]
                style = "-" if j == 0 else "--"
                ax.plot(x, med, style, marker="o", ms=3, color=f"C{i}", label=f"{path}, {cond}")
                ax.fill_between(
                    x, [e["rmse_cm"]["min"] for e in s], [e["rmse_cm"]["max"] for e in s], color=f"C{i}", alpha=0.12
                )
        ax.set_yscale("log")
        ax.set_xlabel("peak speed [m/s]")
        ax.set_ylabel("position RMSE [cm]")
        ax.set_title(f"H = {h}")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(title)
    return fig


def sample_efficiency(summary: Sequence[dict], learned: Sequence[str], fixed: Sequence[str], title: str) -> Figure:
    """RMSE [cm] (median over paths, speeds and vehicles of the medians) against minutes of data for the
    learned controllers, the fixed ones as horizontal lines; one panel per condition and horizon."""
    keys = sorted({(e["condition"], e["horizon"]) for e in summary})
    fig = Figure(figsize=(4.6 * len(keys), 3.6), layout="constrained")
    axes = fig.subplots(1, len(keys), squeeze=False)[0]
    for ax, (cond, h) in zip(axes, keys):
        for i, name in enumerate([*learned, *fixed]):
            es = [e for e in summary if e["controller"] == name and e["condition"] == cond and e["horizon"] == h]
            es = [e for e in es if e["rmse_cm"]["median"] is not None]
            if not es:
                continue
            if name in learned:
                minutes = sorted({e["minutes"] for e in es})
                med = [_median([e["rmse_cm"]["median"] for e in es if e["minutes"] == m]) for m in minutes]
                ax.plot(minutes, med, "-o", color=f"C{i}", label=name)
            else:
                ax.axhline(_median([e["rmse_cm"]["median"] for e in es]), color=f"C{i}", ls="--", label=name)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("minutes of the vehicle's flights")
        ax.set_ylabel("position RMSE [cm], median")
        ax.set_title(f"{cond}, H = {h}")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(title)
    return fig


def _median(values: Sequence[float]) -> float:
    v = sorted(values)
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])
