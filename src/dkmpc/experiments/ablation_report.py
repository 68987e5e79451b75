"""The report of ``dkmpc ablation`` (:mod:`dkmpc.experiments.ablation`): one table row per step."""

from __future__ import annotations

from typing import Any


def _mm(v: float | None) -> str:
    return "diverged" if v is None else f"{1e3 * v:.1f}"


def _flight(row: dict | None) -> str:
    if row is None:
        return "-"
    if row["crashed"]:
        return f"crashed at {row['duration_s']:.1f} s"
    return f"{row['r2_position']:.4f} / {100.0 * row['rmse_position_m']:.2f} cm"


def ablation_markdown(metrics: dict[str, Any]) -> str:
    """The table: per step its change, the autoencoder floor, open-loop position [mm] and attitude [mrad]
    error at each prediction horizon, and R^2 / RMSE (or the crash) of each closed-loop flight."""
    plan, horizons = metrics["plan"], metrics["prediction_horizons"]
    mpc = sorted({f["horizon"] for f in metrics["flights"]})
    flights = {(f["step"], f["horizon"]): f for f in metrics["flights"]}
    hs = " / ".join(str(h) for h in horizons)
    head = (
        f"| step | change | floor [mm] | position {hs} [mm] | attitude {hs} [mrad] | "
        + " | ".join(f"{plan['path']} H = {h}: R^2 / RMSE" for h in mpc)
        + " | best epoch | train [s] |"
    )
    lines = [
        "# From `paper` to `default`, one change at a time",
        "",
        f"Trained on {plan['flights']} simulated Pelican flights of {plan['flight_s']:g} s (seed {plan['seed']}), "
        f"judged open loop on {plan['test_flights']} other flights (seed {plan['seed'] + 1}); DK-MPC on each model "
        f"flies the {plan['path']} at {plan['speed_m_s']:g} m/s for {plan['run_s']:g} s on the true plant. Each step "
        "is the one above with its change. Floor: the position error of decode(encode(s)).",
        "",
        head,
        "|" + "---|" * (head.count("|") - 1),
    ]
    for s in metrics["steps"]:
        pos = " / ".join(_mm(v) for v in s["position_rmse_m"])
        att = " / ".join(_mm(v) for v in s["attitude_rmse_rad"])
        fl = " | ".join(_flight(flights.get((s["step"], h))) for h in mpc)
        lines.append(
            f"| `{s['step']}` | {s['change']} | {1e3 * s['autoencoder_floor_m']:.1f} | {pos} | {att} | {fl} | "
            f"{s['best_epoch']} of {s['epochs']} | {s['train_time_s']:.0f} |"
        )
    for name, b in metrics["baselines"].items():
        pos = " / ".join(_mm(v) for v in b["position_rmse_m"])
        att = " / ".join(_mm(v) for v in b["attitude_rmse_rad"])
        lines.append(f"| {name} | baseline, same training flights | - | {pos} | {att} |" + " - |" * (len(mpc) + 2))
    overrides = plan.get("overrides") or {}
    if overrides:
        lines += ["", f"Every step trained with {overrides} (not the presets' own values)."]
    return "\n".join(lines) + "\n"
