"""The summary, figures and report of ``dkmpc learning`` (:mod:`dkmpc.experiments.learning`)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from dkmpc.plots.learning_plots import rmse_vs_speed, sample_efficiency

GROUP_KEYS = ("controller", "minutes", "path", "peak_speed_m_s", "condition", "horizon")


def summarize(rows: Sequence[dict]) -> list[dict]:
    """Per controller, data size, path, peak speed, condition and horizon: the runs, the crashes and the
    position RMSE [cm] over the vehicles that did not crash (median, min, max; ``None`` if all crashed)."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in GROUP_KEYS), []).append(r)
    out = []
    for key, rs in groups.items():
        flown = [100.0 * r["rmse_position_m"] for r in rs if not r["crashed"]]
        stats = (
            {"median": float(np.median(flown)), "min": float(np.min(flown)), "max": float(np.max(flown))}
            if flown
            else {"median": None, "min": None, "max": None}
        )
        out.append({**dict(zip(GROUP_KEYS, key)), "runs": len(rs), "crashes": len(rs) - len(flown), "rmse_cm": stats})
    return out


def _best_minutes(summary: Sequence[dict]) -> float | None:
    minutes = [e["minutes"] for e in summary if e["minutes"] is not None]
    return max(minutes) if minutes else None


def learning_figures(rows: Sequence[dict], summary: Sequence[dict], plan: Any) -> list[tuple[str, Figure]]:
    """``(file stem, figure)``: RMSE against peak speed per controller (the learned ones on the most data),
    and the sample efficiency."""
    most = _best_minutes(summary)
    figs = []
    for name in ("dkmpc", "nmpc_residual", "nmpc_fast", "nmpc_oracle"):
        minutes = most if name in ("dkmpc", "nmpc_residual") else None
        if any(e["controller"] == name for e in summary):
            what = f"{name}, {minutes:g} min of data" if minutes is not None else name
            figs.append((f"learning_rmse_{name}", rmse_vs_speed(summary, name, minutes, f"{what}: RMSE vs peak speed")))
    figs.append(
        (
            "learning_sample_efficiency",
            sample_efficiency(summary, ("dkmpc", "nmpc_residual"), ("nmpc_fast", "nmpc_oracle"), "Sample efficiency"),
        )
    )
    return figs


def _cell(e: dict | None) -> str:
    if e is None:
        return "-"
    med = e["rmse_cm"]["median"]
    crashes = f" ({e['crashes']}/{e['runs']} crashed)" if e["crashes"] else ""
    return ("crashed" if med is None else f"{med:.2f}") + crashes


def learning_markdown(metrics: dict) -> str:
    """The report: the drawn vehicles, then per condition and horizon a table of median RMSE [cm] by peak
    speed and controller (the learned ones on the most data; the best of each row in bold; the gain of the
    best learned controller over nominal NMPC), then the sample efficiency."""
    summary = metrics["summary"]
    plan = metrics["plan"]
    most = _best_minutes(summary)
    lines = ["# Learning on vehicles unlike their profile", ""]
    lines += [
        f"Profile {plan['profile']}; {len(metrics['vehicles'])} drawn vehicles; flights of {plan['flight_s']:g} s; "
        f"runs of {plan['run_s']:g} s; paths {', '.join(plan['paths'])} (sizes {plan['path_sizes_m']} m).",
        "",
    ]
    lines += [
        "| seed | " + " | ".join(plan["ranges"]) + " | thrust-to-weight |",
        "|---" * (len(plan["ranges"]) + 2) + "|",
    ]
    for v in metrics["vehicles"]:
        lines.append(
            f"| {v['seed']} | "
            + " | ".join(f"{v['scales'][k]:.2f}" for k in plan["ranges"])
            + f" | {v['thrust_to_weight']:.2f} |"
        )
    names = ["dkmpc", "nmpc_residual", "nmpc_fast", "nmpc_oracle"]
    index = {
        tuple(e[k] for k in ("controller", "minutes", "path", "peak_speed_m_s", "condition", "horizon")): e
        for e in summary
    }
    for cond in plan["conditions"]:
        for h in plan["horizons"]:
            for path in plan["paths"]:
                lines += ["", f"## {path}, {cond}, H = {h}: median position RMSE [cm] over the vehicles", ""]
                learned = f"{most:g} min" if most is not None else ""
                lines += [
                    "| peak speed [m/s] | "
                    + " | ".join(f"{n} ({learned})" if n in ("dkmpc", "nmpc_residual") else n for n in names)
                    + " | best learned vs nmpc_fast |",
                    "|---" * (len(names) + 2) + "|",
                ]
                for s in plan["speeds_m_s"]:
                    es = [
                        index.get((n, most if n in ("dkmpc", "nmpc_residual") else None, path, s, cond, h))
                        for n in names
                    ]
                    meds = [e["rmse_cm"]["median"] if e and not e["crashes"] else None for e in es]
                    best = min((m for m in meds if m is not None), default=None)
                    cells = [f"**{_cell(e)}**" if m is not None and m == best else _cell(e) for e, m in zip(es, meds)]
                    gain = "-"
                    learned_meds = [m for m in meds[:2] if m is not None]
                    if learned_meds and meds[2] is not None and meds[2] > 0:
                        gain = f"{100.0 * (meds[2] - min(learned_meds)) / meds[2]:+.0f} %"
                    lines.append(f"| {s:g} | " + " | ".join(cells) + f" | {gain} |")
    lines += ["", "## Sample efficiency: median over paths and speeds of the median RMSE [cm]", ""]
    minutes = sorted({e["minutes"] for e in summary if e["minutes"] is not None})
    lines += [
        "| condition, H | "
        + " | ".join(f"dkmpc {m:g} min" for m in minutes)
        + " | "
        + " | ".join(f"nmpc_residual {m:g} min" for m in minutes)
        + " | nmpc_fast | nmpc_oracle |",
        "|---" * (2 * len(minutes) + 3) + "|",
    ]
    for cond in plan["conditions"]:
        for h in plan["horizons"]:
            cells = []
            for name, ms in (
                ("dkmpc", minutes),
                ("nmpc_residual", minutes),
                ("nmpc_fast", [None]),
                ("nmpc_oracle", [None]),
            ):
                for m in ms:
                    v = [
                        e["rmse_cm"]["median"]
                        for e in summary
                        if e["controller"] == name
                        and e["minutes"] == m
                        and e["condition"] == cond
                        and e["horizon"] == h
                        and e["rmse_cm"]["median"] is not None
                    ]
                    cells.append(f"{float(np.median(v)):.2f}" if v else "-")
            lines.append(f"| {cond}, {h} | " + " | ".join(cells) + " |")
    crashes = sum(e["crashes"] for e in summary)
    lines += ["", f"Crashed runs: {crashes} of {sum(e['runs'] for e in summary)}.", ""]
    return "\n".join(lines)
