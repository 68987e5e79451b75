"""docs/RESULTS.md's sections of the benchmarks (``benchmarks/*.py --json``) and of ``dkmpc export --verify``.

Each renderer takes one :class:`~dkmpc.experiments.results_data.Result` and the page's
:class:`~dkmpc.experiments.results_cells.Shortfalls` and returns its Markdown lines. Times are in µs
unless the heading says otherwise.
"""

from __future__ import annotations

import json

from dkmpc.experiments.results_cells import (
    DASH,
    Shortfalls,
    head,
    num,
    ranked_row,
    ratio,
    sci,
    table,
    triple,
    us,
)
from dkmpc.experiments.results_data import Result

#: control_step's columns of the 1 m/s circle, in the table's order.
CIRCLE = ("dkmpc_c", "dkmpc_c_ctypes", "dkmpc", "dkmpc_flown", "nmpc_fast", "nmpc_ipopt")
#: its ratio columns: (numerator, denominator).
RATIOS = (("nmpc_fast", "dkmpc_c"), ("nmpc_ipopt", "dkmpc_c"), ("nmpc_fast", "dkmpc"), ("nmpc_ipopt", "dkmpc"))


def _load(res: dict, key: str) -> str:
    """A benchmark's own load average (``"1.19 1.05 1.03"``) as the page writes it: ``1.19 / 1.05 / 1.03``."""
    return DASH if not res.get(key) else " / ".join(str(res[key]).split())


def _goals(goals: list[dict], section: str, sf: Shortfalls) -> list[str]:
    lines = []
    for g in goals:
        lines.append(f"- {g['goal']}: {'met' if g['met'] else '**NOT met**'}")
        if not g["met"]:
            sf.add(section, f"goal not met: {g['goal']}")
    return (["Goals:", "", *lines, ""]) if lines else []


def control_step(r: Result, sf: Shortfalls) -> list[str]:
    """Replayed step times: the 1 m/s circle per H and controller, the constrained scenarios, the goals."""
    res = r.results
    rows = res["results"]
    by = {(x["controller"], x["scenario"], x["horizon"]): x for x in rows}
    hs = sorted({x["horizon"] for x in rows})
    cols = [c for c in CIRCLE if any((c, "circle", h) in by for h in hs)]
    ratios = [(a, b) for a, b in RATIOS if a in cols and b in cols]
    out = []
    for h in hs:
        vals = {c: (by.get((c, "circle", h)) or {}).get("median_us") for c in cols}
        texts = {c: triple(by.get((c, "circle", h))) for c in cols}
        row = ranked_row([str(h)], cols, vals, "low", us, texts=texts)
        med = lambda c, h=h: by[(c, "circle", h)]["median_us"]
        out.append(row + [ratio(med(a) / med(b)) for a, b in ratios])
    cflags = res.get("cflags") or "(no C build)"
    lines = [
        f"The shipped model (`{res.get('model', '')}`), preset `default`; every controller replays the same "
        f"recorded closed-loop states and references, up to {res.get('steps', DASH)} steps per run, one BLAS thread, "
        f"warm-up dropped. The C step is the `dkmpc export` controller built with `{cflags}` and timed in C.",
        "",
        "**1 m/s circle**, wall median / p99 / max [µs] (bold: the lowest median):",
        "",
    ]
    header = ["H", *(head(c) for c in cols), "best", *(f"`{a}` / `{b}`" for a, b in ratios)]
    lines += table(header, out) + [""]
    scen = [s for s in dict.fromkeys(x["scenario"] for x in rows) if s != "circle"]
    crow = []
    for s in scen:
        for h in hs:
            p, b, c = by.get(("dkmpc", s, h)), by.get(("dkmpc_baseline", s, h)), by.get(("dkmpc_c", s, h))
            if p is None:
                continue
            cpu = lambda x: triple(x, ("cpu_p99_us", "cpu_max_us"))
            pair = {"dkmpc": p.get("cpu_p99_us"), "dkmpc_baseline": None if b is None else b.get("cpu_p99_us")}
            lower = ranked_row([], list(pair), pair, "low", us)[-1]
            q = None if b is None else ratio(p["cpu_p99_us"] / b["cpu_p99_us"])
            share = DASH if p.get("qp_share") is None else f"{100 * p['qp_share']:.0f} %"
            crow.append([s, str(h), triple(p), cpu(p), triple(b), cpu(b), q or DASH, lower, share, triple(c)])
    if crow:
        lines += [
            "**Constrained steps**: `dkmpc` is the experiments' preset, `dkmpc_baseline` the same with its step-time "
            "settings off; wall median / p99 / max and CPU p99 / max [µs]:",
            "",
        ]
        header = ["scenario", "H", "`dkmpc` wall", "`dkmpc` CPU", "`dkmpc_baseline` wall", "`dkmpc_baseline` CPU"]
        header += ["CPU p99 preset / baseline", "lower CPU p99", "QP share", "`dkmpc_c` wall"]
        lines += table(header, crow) + [""]
    if res.get("c_note"):
        lines += [str(res["c_note"]), ""]
    return lines + _goals(res.get("goals", []), r.title, sf)


def closed_loop_step(r: Result, sf: Shortfalls) -> list[str]:
    """DK-MPC's step time in the tasks' closed loops, preset and baseline, with the runs' accuracy."""
    rows = r.results["results"]
    out = []
    for x in rows:
        meets = lambda k, x=x: x[k]["p99"] <= 500 and x[k]["max"] <= 1000
        ok, cpu_ok = meets("wall_us"), meets("cpu_us")
        extra = []
        if "settle_5cm_max_s" in x:
            extra.append(f"settle {num(x['settle_5cm_max_s'], 2)} s, overshoot {num(x['overshoot_max_pct'], 1)} %")
        if "reached_goal" in x:
            extra.append(
                f"{x['collisions']} collisions, clearance {num(x['clearance_m'], 2)} m, goal {num(x['reached_goal'])}"
            )
        stat = lambda s: " / ".join(us(s[k]) for k in ("median", "p99", "max"))
        out.append(
            [x["scenario"], str(x["horizon"]), f"`{x['run']}`", stat(x["wall_us"]), stat(x["cpu_us"])]
            + [f"{x['qp_steps']} / {x['steps']}", num(x["rmse_cm"], 2), num(x["crashed"]), "; ".join(extra) or DASH]
            + ["met" if ok else "**NOT met**", "met" if cpu_ok else "**NOT met**"]
        )
        if x["run"] == "preset" and not (ok and cpu_ok):
            w, c = x["wall_us"], x["cpu_us"]
            sf.add(r.title, f"`dkmpc` on {x['scenario']} at H = {x['horizon']}: p99 / max {us(w['p99'])} / "
                   f"{us(w['max'])} µs wall, {us(c['p99'])} / {us(c['max'])} µs CPU (goal: 500 / 1000)")  # fmt: skip
    base = r.results.get("baseline")
    lines = [
        "DK-MPC flown as the tasks fly it (the shipped model, RotorPy, seed 0), the preset and a baseline "
        f"(the preset with the overrides `{json.dumps(base)}`) right after it; the controller's step wall clock and "
        "CPU time, "
        "median / p99 / max [µs], over every step:",
        "",
    ]
    header = ["scenario", "H", "run", "wall", "CPU", "QP steps", "RMSE [cm]", "crashed", "accuracy"]
    goal = "p99 <= 0.5 ms, max <= 1 ms"
    return lines + table(header + [f"{goal} (wall)", f"{goal} (CPU)"], out) + [""]


def _pair(v: dict, a: str, b: str) -> str:
    return f"{us(v.get(a))} / {us(v.get(b))}"


def export_verify(r: Result, sf: Shortfalls) -> list[str]:
    """``dkmpc export --verify --json``: C against Python on the recorded states."""
    v = r.results
    pairs = [
        ("horizon / preset", f"{v.get('horizon')} / `{v.get('preset')}`"),
        ("recorded states (scenarios)", f"{v.get('states')} ({', '.join(v.get('scenarios', []))})"),
        ("largest command difference C - Python [rad/s]", sci(v.get("max_abs_diff_rad_s"))),
        ("the same over the command range", sci(v.get("max_rel_diff"))),
        ("status mismatches / fallback steps", f"{v.get('status_mismatches')} / {v.get('fallback_steps')}"),
        ("steps solved by the QP (most iterations)", f"{v.get('qp_steps')} ({v.get('qp_iterations_max')})"),
        ("C step median / p99 / max [µs]", triple(v, ("c_median_us", "c_p99_us", "c_max_us"))),
        ("C median without / with the QP [µs]", _pair(v, "c_median_unconstrained_us", "c_median_qp_us")),
        ("Python step median / p99 / max [µs]", triple(v, ("python_median_us", "python_p99_us", "python_max_us"))),
        ("CPU p99, C / Python [µs]", _pair(v, "c_cpu_p99_us", "python_cpu_p99_us")),
        ("Python / C (medians)", ratio(v.get("python_over_c"))),
        ("heap allocations in the C steps", num(v.get("step_heap_allocations"), 0)),
        ("compiler, flags", f"{v.get('compiler')}, `{v.get('cflags')}`"),
        ("timed rounds (medians over them)", num(v.get("rounds"), 0)),
        ("DAQP", str(v.get("daqp_version"))),
    ]  # fmt: skip
    lines = [
        "The exported controller (a shared library with the replay driver) and the Python pilot each fly the "
        "recorded states from their own internal state; the times are medians over the rounds, taken in turn.",
        "",
    ]
    lines += table(["quantity", "value"], [[a, b] for a, b in pairs]) + [""]
    if v.get("covers"):
        lines += [f"The export covers: {v['covers']}", ""]
    return lines


def batch_plant_step(r: Result, sf: Shortfalls) -> list[str]:
    """Sequential RotorPy + SE3 against the batched plant and SE3, per batch size."""
    res = r.results
    out = [
        [x["path"], str(x["batch"]), us(x["us_per_batch_step"]), us(x["us_per_vehicle_step"])]
        + [us(x["plant_us_per_vehicle_step"]), us(x["controller_us_per_vehicle_step"])]
        + [num(x["s_per_flight_hour"], 1), ratio(x["speedup"])]
        for x in res["results"]
    ]
    lines = [
        f"The SE3 controller on a 1 m / 1 rad set-point, aerodynamics on, 2 m/s wind, {res.get('steps')} steps per "
        f"configuration, the fastest of {res.get('repeats')}; one BLAS thread; load "
        f"{_load(res, 'load_before')} before, {_load(res, 'load_after')} after.",
        "",
    ]
    header = ["path", "B", "µs / batch step", "µs / vehicle step", "plant µs", "controller µs", "s per flight-hour"]
    return lines + table(header + ["speed-up"], out) + [""]


def plant_step(r: Result, sf: Shortfalls) -> list[str]:
    """One plant step per integrator, and its error against a tight DOP853."""
    res = r.results
    out = [
        [x["integrator"], us(x["median_us"]), us(x["p99_us"]), ratio(x["speedup"])]
        + [sci(x["max_pos_err_m"]), sci(x["max_att_err_rad"])]
        for x in res["results"]
    ]
    se3 = res.get("se3") or {}
    lines = [f"SE3 on a 1 m / 1 rad set-point from rest, aerodynamics on, {res.get('steps')} steps:", ""]
    header = ["integrator", "median µs", "p99 µs", "speed-up over RK45", "max position error [m]"]
    lines += table(header + ["max attitude error [rad]"], out) + [""]
    return lines + [
        f"`SE3Controller.compute`: median {us(se3.get('median_us'))} µs, p99 {us(se3.get('p99_us'))} µs.",
        "",
    ]


def datagen(r: Result, sf: Shortfalls) -> list[str]:
    """``dkmpc.sim.datagen.simulate_flights`` sequential against batched."""
    res = r.results
    paths = res["paths"]
    seq = paths["sequential"]["wall_s"]
    out = [
        [name, num(p["wall_s"], 1), num(p["s_per_flight_h"], 1), num(p["real_time_x"], 1), ratio(seq / p["wall_s"])]
        for name, p in paths.items()
    ]
    lines = [
        f"{res.get('flights')} flights of {num(res.get('duration_s'), 0)} s, {res.get('workers')} worker(s); "
        f"largest |batched - sequential| {sci(res.get('max_abs_difference'))}; load "
        f"{_load(res, 'load_before')} before, {_load(res, 'load_after')} after.",
        "",
    ]
    return lines + table(["path", "wall [s]", "s per flight-hour", "x real time", "speed-up"], out) + [""]


def train_throughput(r: Result, sf: Shortfalls) -> list[str]:
    """Training windows per second per preset and device."""
    res = r.results
    out = [
        [f"`{x['preset']}`", x["device"], str(x["L"]), str(x["batch"]), str(x["latent"]), str(x["windows"])]
        + [num(x["seconds"], 1), num(x["windows_per_s"], 0), num(x["transitions_per_s"], 0)]
        + [ratio(x.get("over_paper")), ratio(x.get("over_cpu"))]
        for x in res["results"]
    ]
    lines = [
        f"One epoch of up to {res.get('windows', DASH)} windows per preset ({res.get('data') or 'synthetic flights'}), "
        f"{res.get('threads', DASH)} CPU thread(s), the fastest of {res.get('repeats', DASH)}; load "
        f"{_load(res, 'load_before')} before, {_load(res, 'load_after')} after.",
        "",
    ]
    header = ["preset", "device", "L", "batch", "latent", "windows", "s", "windows / s", "transitions / s"]
    return lines + table(header + ["/ `paper`", "/ CPU"], out) + [""]
