"""``report.md`` and ``report.html`` from a pipeline summary (see :mod:`dkmpc.experiments.demo`).

The report only formats what the run measured: every number comes from the
summary's metrics, every figure from the run's output folder.
"""

from __future__ import annotations

import html
import os
from pathlib import Path
from typing import Any

from dkmpc.fileio import write_text
from dkmpc.machine import describe, versions

TASK_TITLES = {
    "stabilize": "Point stabilization (raw set-point steps)",
    "track": "Trajectory tracking",
    "moving_target": "Moving-target tracking",
    "avoid": "Dynamic obstacle avoidance",
    "sweep": "Horizon sweep",
    "robustness": "Robustness",
}


def _f(v: Any, fmt: str = ".3g") -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)):
        return format(v, fmt)
    return str(v)


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + ["| " + " | ".join(r) + " |" for r in rows]


def _run_row(label: str, m: dict) -> list[str]:
    st = m.get("step_time_us") or {}
    return [
        label,
        _f(m.get("r2_position"), ".4f"),
        _f(100 * m["rmse_position_m"], ".2f") if m.get("rmse_position_m") is not None else "–",
        _f(100 * m["max_error_m"], ".1f") if m.get("max_error_m") is not None else "–",
        _f(st.get("median"), ".0f"),
        _f(st.get("p99"), ".0f"),
        _f(m.get("solver_failures")),
        _f(m.get("crashed")),
    ]


RUN_HEADER = [
    "controller",
    "R² position",
    "RMSE [cm]",
    "max error [cm]",
    "step median [µs]",
    "step p99 [µs]",
    "solver failures",
    "crashed",
]


def task_rows(task: str, metrics: dict) -> list[tuple[str, list[str]]]:
    """``[(case, table row)]`` for one task's metrics."""
    out = []
    if task == "track":
        for path, per in metrics["paths"].items():
            out += [(path, _run_row(name, m)) for name, m in per.items()]
    elif task == "avoid":
        for scen, per in metrics["scenarios"].items():
            out += [
                (
                    scen,
                    _run_row(name, m)
                    + [_f(m.get("min_clearance_m"), ".2f"), _f(m.get("collisions")), _f(m.get("reached_goal"))],
                )
                for name, m in per.items()
            ]
    elif task == "robustness":
        out += [(f"{e['condition']} / {e['scenario']}", _summary_row(e)) for e in metrics["summary"]]
    elif task == "sweep":
        out += [
            (f"H={r['horizon']}" if r.get("horizon") is not None else "no horizon", _run_row(r["controller"], r))
            for r in metrics["rows"]
        ]
    else:
        for name, m in metrics["controllers"].items():
            row = _run_row(name, m)
            if task == "stabilize":
                s = m.get("settling_time_s") or {}
                row += [_f(s.get("band_abs_max"), ".2f"), _f(m.get("overshoot_pct_max"), ".1f")]
            out.append(("", row))
    return out


def _cm(stats: dict | None, with_range: bool = True) -> str:
    if not stats or stats.get("median") is None:
        return "–"
    text = f"{100 * stats['median']:.2f}"
    if with_range and stats["min"] != stats["max"]:
        text += f" ({100 * stats['min']:.2f}–{100 * stats['max']:.2f})"
    return text


def _median(stats: dict | None, fmt: str) -> str:
    return "–" if not stats or stats.get("median") is None else format(stats["median"], fmt)


def _summary_row(e: dict, steps: bool = False) -> list[str]:
    row = [
        e["controller"],
        _f(e["horizon"]),
        f"{e['crashes']}/{e['runs']}",
        _cm(e["rmse_position_m"]),
        _cm(e["steady_offset_m"]),
        _cm(e["max_error_m"], with_range=False),
    ]
    if steps:
        unsettled = f" ({e['unsettled']} unsettled)" if e.get("unsettled") else ""
        row += [_median(e.get("settling_abs_max_s"), ".2f") + unsettled, _median(e.get("overshoot_pct_max"), ".1f")]
    return row + [_f(e["step_time_us"], ".0f")]


ROBUSTNESS_HEADER = [
    "controller",
    "H",
    "crashed",
    "RMSE [cm] median (range)",
    "steady offset [cm] median (range)",
    "max error [cm] median",
    "step median [µs]",
]
STEPS_HEADER = ["settling (5 cm) max [s] median", "overshoot max [%] median"]


def robustness_markdown(metrics: dict) -> str:
    """The robustness sweep's summary (``report.md`` of ``dkmpc robustness``): one table per scenario."""
    seeds = metrics["seeds"]
    durations = ", ".join(f"{k} {v:g} s" for k, v in metrics["durations_s"].items())
    lines = [
        "# dkmpc robustness",
        "",
        f"Closed loop on the true plant (RotorPy, aerodynamics {'on' if metrics['base']['aero'] else 'off'}). "
        f"Conditions: {', '.join(metrics['conditions'])}. Seeds {seeds[0]}..{seeds[-1]} (a condition with nothing "
        f"random flies once). Scenarios: {durations}. RMSE, steady offset (the norm of the mean position error "
        "over the last second) and max error over the runs that did not crash. Crashed: runs that crashed / runs.",
        "",
    ]
    for scen in metrics["scenarios"]:
        entries = [e for e in metrics["summary"] if e["scenario"] == scen]
        steps = any(e.get("settling_abs_max_s", {}).get("median") is not None for e in entries)
        header = ROBUSTNESS_HEADER[:-1] + (STEPS_HEADER if steps else []) + ROBUSTNESS_HEADER[-1:]
        rows = [[e["condition"]] + _summary_row(e, steps) for e in entries]
        lines += [f"## {scen}", ""] + _table(["condition"] + header, rows) + [""]
        reasons = [f"{e['condition']} {_f(e['controller'])} H={_f(e['horizon'])}: {'; '.join(e['crash_reasons'][:3])}"
                   for e in entries if e["crash_reasons"]]  # fmt: skip
        if reasons:
            lines += ["Crashes: " + " | ".join(reasons), ""]
    lines += [f"![{Path(f).stem}]({f})" for f in metrics.get("figures", [])] + [""]
    return "\n".join(lines)


def _header_for(task: str) -> list[str]:
    if task == "robustness":
        return ["case"] + ROBUSTNESS_HEADER
    h = ["case"] + RUN_HEADER
    if task == "avoid":
        h += ["min clearance [m]", "collisions", "reached goal"]
    if task == "stabilize":
        h += ["settling (5 cm) max [s]", "overshoot max [%]"]
    return h


def _eval_rows(ev: dict) -> tuple[list[str], list[list[str]]]:
    hs = ev["horizons"]
    header = ["model"] + [f"pos@{h} [mm]" for h in hs] + [f"att@{h} [mrad]" for h in hs]
    rows = []
    for name, m in ev["models"].items():
        rows.append(
            [name]
            + [_f(None if v is None else 1000 * v, ".1f") for v in m["position_rmse_m"]]
            + [_f(None if v is None else 1000 * v, ".1f") for v in m["attitude_rmse_rad"]]
        )
    return header, rows


def build_markdown(out: Path, summary: dict) -> str:
    """The report as Markdown (figure links relative to ``out``)."""
    lines = ["# dkmpc report", ""]
    d = summary.get("data", {})
    t = summary.get("timings_s", {})
    lines += [
        f"Run in {t.get('total', 0):.0f} s. Data: {d.get('flights')} simulated flights on RotorPy "
        f"({d.get('minutes', 0):.1f} min of flight, {d.get('samples')} samples at 100 Hz). "
        f"DK-MPC flies the model `{os.path.relpath(summary.get('flown_model', ''), out)}` (and `dkmpc_shipped` "
        "the shipped default model, when the run trained one); every task is "
        "closed-loop on the true plant (RotorPy, Pelican parameters, aerodynamics on).",
        "",
    ]
    if summary.get("machine"):
        m = summary["machine"]
        lines += [f"Measured {describe(m)} ({versions(m)}): `{m.get('command', '')}`.", ""]
    lines += ["## Data", ""] + [f"![{p.stem}]({p.relative_to(out)})" for p in sorted((out / "data").glob("*.png"))]
    lines += ["", "## Model: open-loop prediction on held-out flights", ""]
    for name, ev in summary.get("evaluation", {}).items():
        header, rows = _eval_rows(ev)
        lines += (
            [
                f"### {name}",
                "",
                f"Spectral radius of A: {_f(ev.get('spectral_radius'), '.4f')}. "
                f"Test set: {ev.get('test_set', '')}. RMSE of position [mm] and attitude [mrad] per horizon "
                "[steps of 10 ms]:",
                "",
            ]
            + _table(header, rows)
            + [""]
        )
        lines += [f"![{p.stem}]({p.relative_to(out)})" for p in sorted((out / "evaluate" / name).glob("*.png"))]
        lines.append("")
    for task, metrics in summary.get("tasks", {}).items():
        lines += [f"## {TASK_TITLES.get(task, task)}", ""]
        if "horizon" in metrics:
            lines += [f"Horizon H = {metrics['horizon']} steps.", ""]
        rows = task_rows(task, metrics)
        lines += _table(_header_for(task), [[case] + r for case, r in rows]) + [""]
        lines += [f"![{Path(f).stem}](tasks/{task}/{f})" for f in metrics.get("figures", [])] + [""]
    lines += ["## Timings", ""] + _table(["stage", "seconds"], [[k, f"{v:.0f}"] for k, v in t.items()]) + [""]
    return "\n".join(lines)


def markdown_to_html(md: str, title: str = "dkmpc report") -> str:
    """A small, dependency-free rendering of the report's Markdown subset."""
    body, in_table = [], False
    for line in md.splitlines():
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if set("".join(cells)) <= set("-"):
                continue
            if not in_table:
                body.append("<table>")
                in_table = True
                body.append("<tr>" + "".join(f"<th>{html.escape(c)}</th>" for c in cells) + "</tr>")
            else:
                body.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>")
            continue
        if in_table:
            body.append("</table>")
            in_table = False
        if line.startswith("!["):
            alt, src = line[2:].split("](", 1)
            body.append(f'<figure><img src="{html.escape(src[:-1])}" alt="{html.escape(alt)}"></figure>')
        elif line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            body.append(f"<h{level}>{html.escape(line[level:].strip())}</h{level}>")
        elif line.strip():
            text = html.escape(line)
            while "`" in text and text.count("`") >= 2:
                text = text.replace("`", "<code>", 1).replace("`", "</code>", 1)
            body.append(f"<p>{text}</p>")
    if in_table:
        body.append("</table>")
    style = (
        "body{font-family:sans-serif;max-width:1100px;margin:auto;padding:1em}"
        "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:3px 8px;"
        "text-align:right}th{background:#eee}img{max-width:100%}"
    )
    return (
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
        f"<style>{style}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n"
    )


def write_report(out_dir: str | Path, summary: dict) -> tuple[Path, Path]:
    """Write ``report.md`` and ``report.html`` into ``out_dir``."""
    out = Path(out_dir)
    md = build_markdown(out, summary)
    write_text(out / "report.md", md)
    write_text(out / "report.html", markdown_to_html(md))
    return out / "report.md", out / "report.html"
