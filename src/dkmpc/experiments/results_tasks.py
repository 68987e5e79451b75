"""docs/RESULTS.md's sections of the experiments: ``dkmpc demo`` (every task, closed loop) and ``dkmpc evaluate``.

Each renderer takes one :class:`~dkmpc.experiments.results_data.Result` and the page's
:class:`~dkmpc.experiments.results_cells.Shortfalls`, and returns the section's Markdown lines below its
heading. Rows compare the controllers (or models) of one case and quantity, best in bold.
"""

from __future__ import annotations

from collections.abc import Callable

from dkmpc.experiments.results_cells import DASH, Shortfalls, head, num, ours, ranked_row, table, us
from dkmpc.experiments.results_data import Result


def _cm(key: str) -> Callable[[dict], float | None]:
    return lambda m: None if m.get(key) is None else 100 * m[key]


def _step(stat: str) -> Callable[[dict], float | None]:
    return lambda m: (m.get("step_time_us") or {}).get(stat)


def _settle(m: dict) -> float | None:
    return (m.get("settling_time_s") or {}).get("band_abs_max")


_2 = lambda v: num(v, 2)
#: (quantity, value of a run's metrics, format, better)
RMSE = ("RMSE [cm]", _cm("rmse_position_m"), _2, "low")
MAX_ERR = ("max error [cm]", _cm("max_error_m"), _2, "low")
R2 = ("R² position", lambda m: m.get("r2_position"), lambda v: num(v, 5), "high")
SETTLE = ("settling into 5 cm, max [s]", _settle, _2, "low")
OVERSHOOT = ("overshoot, max [%]", lambda m: m.get("overshoot_pct_max"), lambda v: num(v, 1), "low")
STEP_MED = ("step median [µs]", _step("median"), us, "low")
STEP_P99 = ("step p99 [µs]", _step("p99"), us, "low")
COLLISIONS = ("collisions", lambda m: m.get("collisions"), lambda v: num(v, 0), "low")
CLEARANCE = ("min clearance [m]", lambda m: m.get("min_clearance_m"), _2, "high")
GOAL = ("goal reached", lambda m: m.get("reached_goal"), num, "high")
RMSE_UNRANKED = ("RMSE [cm] (not ranked: avoiding leaves the path)", _cm("rmse_position_m"), _2, None)

TASKS = {
    "stabilize": ("Raw set-point steps", (RMSE, R2, SETTLE, OVERSHOOT, STEP_MED, STEP_P99)),
    "track": ("Tracking", (RMSE, MAX_ERR, STEP_MED)),
    "moving_target": ("Moving target", (RMSE, MAX_ERR, STEP_MED)),
    "avoid": ("Avoiding moving obstacles", (COLLISIONS, CLEARANCE, GOAL, RMSE_UNRANKED, STEP_MED)),
    "sweep": ("Horizon sweep", (RMSE, STEP_MED)),
}


def _cases(task: str, metrics: dict) -> list[tuple[str, dict[str, dict]]]:
    """``[(case, {controller: its metrics})]`` of one task's metrics."""
    if task == "track":
        return list(metrics["paths"].items())
    if task == "avoid":
        return list(metrics["scenarios"].items())
    if task == "sweep":
        rows = metrics["rows"]
        hs = sorted({r["horizon"] for r in rows if r.get("horizon") is not None})
        at = lambda h: {r["controller"]: r for r in rows if r.get("horizon") in (h, None)}  # in the rows' order
        return [(f"H = {h}", at(h)) for h in hs]
    per = metrics["controllers"]
    case = str(next(iter(per.values())).get("reference", "")).split(":")[-1] or task
    return [("raw steps" if task == "stabilize" else case, per)]


def _columns(cases: list[tuple[str, dict[str, dict]]]) -> list[str]:
    cols: list[str] = []
    for _, per in cases:
        cols += [c for c in per if c not in cols]
    return cols


def task_table(task: str, metrics: dict, section: str, sf: Shortfalls, labels: dict[str, str]) -> list[str]:
    """One task's table: a row per case and quantity, a column per controller, the best in bold."""
    title, quantities = TASKS[task]
    cases = _cases(task, metrics)
    cols = _columns(cases)
    rows = []
    for case, per in cases:
        crashed = [c for c in cols if c in per and per[c].get("crashed")]
        for label, get, fmt, better in quantities:
            values = {c: get(per[c]) if c in per else None for c in cols}
            where = (
                section,
                f"{title.lower()}, {label}" if task == "stabilize" else f"{title.lower()}, {case}, {label}",
            )
            rows.append(ranked_row([case, label], cols, values, better, fmt, skip=crashed, shortfalls=sf, where=where))
        if crashed:
            texts = {c: "no" if c not in crashed else f"yes ({per[c].get('crash_reason') or 'crashed'})" for c in per}
            rows.append(ranked_row([case, "crashed"], cols, {c: c in crashed for c in per}, None, texts=texts))
            for c in crashed:
                if ours(c):
                    sf.add(section, f"{title.lower()}, {case}: `{c}` crashed ({per[c].get('crash_reason')})")
    notes = {
        "sweep": f" on the {metrics.get('path', '')} path at {metrics.get('speed_m_s', '')} m/s, "
        f"{metrics.get('duration_s', '')} s per run; a controller without a horizon (`se3`) flies once, "
        "and its run stands in every row",
        "avoid": f" ({metrics.get('prediction', '')} obstacle motion, vehicle radius "
        f"{num(metrics.get('vehicle_radius_m'), 2)} m; clearance is the least distance between the surfaces)",
    }
    horizon = f", H = {metrics['horizon']}" if metrics.get("horizon") is not None else ""
    lines = [f"**{title}**{horizon}{notes.get(task, '')}:", ""]
    header = ["case", "quantity", *(head(c, labels) for c in cols), "best"]
    return lines + table(header, rows) + [""]


def evaluation_table(ev: dict, section: str, sf: Shortfalls) -> list[str]:
    """Open-loop RMSE of position [mm] and attitude [mrad] per horizon (rows) and model (columns)."""
    hs = ev["horizons"]
    models = list(ev["models"])
    rows = []
    for name, key, digits, unit in (
        ("position", "position_rmse_m", 2, "mm"),
        ("attitude", "attitude_rmse_rad", 1, "mrad"),
    ):
        for i, h in enumerate(hs):
            vals = {m: (None if ev["models"][m][key][i] is None else 1000 * ev["models"][m][key][i]) for m in models}
            where = (section, f"open-loop {name} RMSE at {h} step{'s' if h != 1 else ''}")
            fmt = lambda v, d=digits: num(v, d)
            rows.append(ranked_row([f"{name} [{unit}]", str(h)], models, vals, "low", fmt, shortfalls=sf, where=where))
    lines = [
        f"Open-loop prediction from {ev.get('windows', DASH)} start points ({ev.get('test_set', '')}; the baselines "
        f"fitted on {ev.get('baseline_set', 'the same training flights')}), every {ev.get('stride', DASH)} steps; "
        f"spectral radius of A {num(ev.get('spectral_radius'), 4)}. RMSE per horizon [steps of 10 ms]:",
        "",
    ]
    header = ["quantity", "horizon", *(head(m) for m in models), "best"]
    lines += table(header, rows) + [""]
    lines += [f"Warning of the run: {w}" for w in ev.get("warnings", [])]
    return lines + ([""] if ev.get("warnings") else [])


def demo(r: Result, sf: Shortfalls) -> list[str]:
    """The demo's section: the data and model, every task's table, the open-loop evaluation, the stages' times."""
    res = r.results
    cfg = res.get("config", {})
    data = res.get("data", {})
    t = res.get("timings_s", {})
    labels: dict[str, str] = {}
    trained = [] if cfg.get("shipped_model") else list(cfg.get("presets") or [])
    if trained:
        labels["dkmpc"] = f"DK-MPC, `{trained[0]}` model of the run"
        fly = (
            f"trained the `{trained[0]}` preset; `dkmpc` flies that model and `dkmpc_shipped` the model shipped "
            "in the package"
        )
    else:
        fly = "fed the evaluation; `dkmpc` flies the model shipped in the package"
    stages = ", ".join(f"{k} {v:.0f} s" for k, v in t.items() if k != "total")
    lines = [
        f"{data.get('flights', DASH)} flights of {num(cfg.get('flight_s'), 0)} s simulated on RotorPy "
        f"({num(data.get('minutes'), 1)} min of flight) {fly}. Every task flies the true plant, seed "
        f"{res.get('seed', DASH)}. The whole run took {num(t.get('total'), 0)} s ({stages}). Step times are the "
        "wall clock of the whole pilot call (estimator, wrappers and solve) in the closed loop.",
        "",
    ]
    for task, metrics in res.get("tasks", {}).items():
        if task in TASKS:
            lines += task_table(task, metrics, r.title, sf, labels)
    for name, ev in res.get("evaluation", {}).items():
        lines += [f"**Open-loop prediction of the `{name}` model**:", ""]
        lines += evaluation_table(ev, r.title, sf)
    return lines


def evaluate(r: Result, sf: Shortfalls) -> list[str]:
    """``dkmpc evaluate --json``: the open-loop table of one model against the baselines."""
    return evaluation_table(r.results, r.title, sf)


def learning(r: Result, sf: Shortfalls) -> list[str]:
    """``dkmpc learning``: the drawn vehicles, then per path, condition and horizon the median RMSE over the
    vehicles by peak speed; DK-MPC and NMPC's residual per data size and nominal NMPC ranked, the oracle
    (NMPC told the true vehicle, which no user has) beside them, unranked."""
    res = r.results
    plan = res.get("plan", {})
    summary = res.get("summary", [])
    ranges = plan.get("ranges", {})
    lines = [
        f"{len(res.get('vehicles', []))} vehicles drawn around the `{plan.get('profile', DASH)}` profile (uniform in "
        + ", ".join(f"{k.removesuffix('_scale')} {lo:g}-{hi:g}x" for k, (lo, hi) in ranges.items())
        + f"), each with its own flights of {num(plan.get('flight_s'), 0)} s; DK-MPC (`default`) and NMPC's "
        f"acceleration residual trained on {', '.join(f'{m:g}' for m in plan.get('minutes', []))} min of them; every "
        f"run {num(plan.get('run_s'), 0)} s on the vehicle's true plant, all controllers in one tilt envelope (the "
        "tighter of the drawn vehicle's and the profile's). Median position RMSE [cm] over the vehicles; a crash "
        "is said beside it.",
        "",
        table(
            ["seed", *(k.removesuffix("_scale") for k in ranges), "thrust-to-weight"],
            [
                [
                    str(v.get("seed")),
                    *(num(v.get("scales", {}).get(k), 2) for k in ranges),
                    num(v.get("thrust_to_weight"), 2),
                ]
                for v in res.get("vehicles", [])
            ],
        ),
    ]
    lines = [*lines[:2], *lines[2], ""]
    minutes = sorted({e["minutes"] for e in summary if e.get("minutes") is not None})
    #: column -> (controller, minutes of data)
    runs = {f"{n}, {m:g} min": (n, m) for n in ("dkmpc", "nmpc_residual") for m in minutes}
    runs.update(nmpc_fast=("nmpc_fast", None), nmpc_oracle=("nmpc_oracle", None))
    cols = [c for c in runs if c != "nmpc_oracle"]
    index = {
        (e["controller"], e.get("minutes"), e["path"], e["peak_speed_m_s"], e["condition"], e["horizon"]): e
        for e in summary
    }

    def entry(col: str, *case) -> dict | None:
        return index.get((*runs[col], *case))

    for path in plan.get("paths", []):
        for cond in plan.get("conditions", []):
            for h in plan.get("horizons", []):
                rows = []
                for speed in plan.get("speeds_m_s", []):
                    case = (path, speed, cond, h)
                    es = {c: entry(c, *case) for c in cols}
                    vals = {c: (e or {}).get("rmse_cm", {}).get("median") for c, e in es.items()}
                    texts = {
                        c: f"{num(vals[c], 2)} ({e['crashes']}/{e['runs']} crashed)"
                        for c, e in es.items()
                        if e is not None and e.get("crashes")
                    }
                    crashed = list(texts)
                    oracle = entry("nmpc_oracle", *case)
                    o_val = (oracle or {}).get("rmse_cm", {}).get("median")
                    where = (r.title, f"{path}, {cond}, H = {h}, {speed:g} m/s")
                    rows.append(
                        ranked_row(
                            [f"{speed:g}", num(o_val, 2)],
                            cols,
                            vals,
                            "low",
                            lambda v: num(v, 2),
                            texts=texts,
                            skip=crashed,
                            shortfalls=sf,
                            where=where,
                        )
                    )
                lines += [f"**{path}, {cond}, H = {h}**:", ""]
                lines += table(
                    [
                        "peak speed [m/s]",
                        "`nmpc_oracle` (told the true vehicle, not ranked)",
                        *(head(c) for c in cols),
                        "best",
                    ],
                    rows,
                )
                lines += [""]
    return lines
