"""Time per control step: DK-MPC (Python and the exported C) vs NMPC (IPOPT) vs NMPC (RTI), H = 5..25.

Every controller replays the same states and references, recorded closed-loop
(:mod:`dkmpc.export.replay`: DK-MPC at H = 25 on the nominal model with the
motors' lag): the 1 m/s circle for the comparison with NMPC, and the raw steps,
a 3 m/s circle and figure-eight and the two avoid scenarios for DK-MPC's
constrained steps. DK-MPC flies the shipped model with the experiments' preset
(``default``, ``obstacles`` with obstacles), its step-time settings included
(``limit_steps``, ``qp_iter_limit``, ``max_obstacles``: docs/CONTROL.md);
``baseline`` is the same preset with them off (:data:`BASELINE`), replayed on the
same states right after it, and the table gives preset/baseline ratios; ``dkmpc_flown``
(Python) and ``dkmpc_flown_c`` (the same pilot through the C backend, :mod:`dkmpc.export.backend`: what the
commands fly where a compiler is there) are the whole pilot the experiments fly on the circle
(:func:`~dkmpc.control.presets.preset_pilot`:
the rotor feed-forward, the disturbance observer and the integral action around the same step),
replayed on a circle recorded with that pilot itself (the observer compares each state with its own
last plan; on another pilot's flight it would see the difference between the two). A Python time is the pilot's step
(estimator + compute + observer update) with one BLAS thread, a C time the
exported step (``dkmpc export``, built with its Makefile and the host's flags,
:data:`~dkmpc.export.verify.HOST_CFLAGS`) timed in C by its
replay driver, and "C via ctypes" the same step called from Python as a pilot
(:class:`~dkmpc.export.c_controller.CController`, timed like the Python one); the
first steps of each run (warm-up) are dropped. Beside the wall clock the table
gives the thread's CPU time (on a shared machine the wall-clock tail is mostly
time other processes took) and, with ``--repeats R``, the p99 and max over the
steps of each step's least CPU time in R replays (the controller's own cost,
with the machine's noise filtered out).

    python benchmarks/control_step.py [--steps N] [--nmpc-steps N] [--model FILE] [--no-c] [--no-nmpc]
        [--repeats R] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from dkmpc.control.base import Measurement, Pilot
from dkmpc.control.dkmpc.latent_mpc import LatentMPC
from dkmpc.control.nmpc import NMPC, NMPCConfig
from dkmpc.control.presets import dkmpc_config, dkmpc_pilot, preset_pilot
from dkmpc.errors import DkmpcError
from dkmpc.experiments.setup import shipped_model_path
from dkmpc.export.backend import compiled_pilot
from dkmpc.export.c_controller import load as load_c
from dkmpc.export.c_export import export_c
from dkmpc.export.daqp_source import daqp_sources
from dkmpc.export.replay import SCENARIO_PRESET, RecordedFlight, record_flight
from dkmpc.export.verify import build, host_cflags, replay_c
from dkmpc.koopman.io import load_numpy_model
from dkmpc.machine import header, machine_facts
from dkmpc.plant.profiles import PELICAN

HORIZONS = (5, 10, 15, 20, 25)
CONSTRAINED = ("raw_steps", "fast_circle", "fast_figure_eight", "avoid_crossing", "avoid_head_on")
#: The preset with its step-time settings off.
BASELINE = {"limit_steps": None, "qp_iter_limit": 10000, "max_obstacles": 0}
WARMUP = 20


def stats(t_us: np.ndarray) -> dict:
    """Wall-clock and CPU median / p99 / max of ``(2, T)`` or ``(3, T)`` [us] (the third row: least CPU times)."""
    t = np.asarray(t_us)[:, WARMUP:]
    out = {
        "median_us": float(np.median(t[0])),
        "p99_us": float(np.percentile(t[0], 99)),
        "max_us": float(t[0].max()),
        "cpu_median_us": float(np.median(t[1])),
        "cpu_p99_us": float(np.percentile(t[1], 99)),
        "cpu_max_us": float(t[1].max()),
    }
    if t.shape[0] > 2:
        out |= {
            "cpu_least_median_us": float(np.median(t[2])),
            "cpu_least_p99_us": float(np.percentile(t[2], 99)),
            "cpu_least_max_us": float(t[2].max()),
        }
    return out


def time_pilot(pilot: Pilot, flight: RecordedFlight, horizon: int, steps: int) -> np.ndarray:
    """``(2, T)`` per-step wall and CPU times [us] of the estimator, ``compute`` and the observer update."""
    ctrl, est = pilot.controller, pilot.estimator
    ctrl.reset()
    est.reset()
    n = min(steps, flight.steps)
    out = np.empty((2, n))
    for k in range(n):
        ref, obs = flight.window(k, horizon), flight.obstacles(k, horizon)
        c0 = time.thread_time()
        t0 = time.perf_counter()
        u = ctrl.compute(est.estimate(Measurement(flight.x[k])), ref, obs).u
        est.update(u)
        out[0, k] = time.perf_counter() - t0
        out[1, k] = time.thread_time() - c0
    return out * 1e6


def time_repeated(pilot: Pilot, flight: RecordedFlight, horizon: int, steps: int, repeats: int) -> np.ndarray:
    """:func:`time_pilot` of the first replay, and with ``repeats > 1`` a third row: each step's least CPU
    time over the replays."""
    reps = [time_pilot(pilot, flight, horizon, steps) for _ in range(max(1, repeats))]
    return np.vstack([reps[0], np.min([r[1] for r in reps], axis=0)]) if len(reps) > 1 else reps[0]


def c_library(model, horizon: int, work: Path) -> tuple[Path, Pilot]:
    """Export DK-MPC (``default`` preset at ``horizon``) into ``work``; its replay library, and the export as a
    Python pilot through ctypes (:class:`~dkmpc.export.c_controller.CController`)."""
    out = work / f"h{horizon}"
    export_c(LatentMPC(model, dkmpc_config(model, horizon, "default")), PELICAN.motor_tau_s, out, daqp_sources())
    return build(out, "replay", host_tuned=True), Pilot(load_c(out, model.dt_s, host_tuned=True))


def time_c(lib: Path, flight: RecordedFlight, horizon: int, steps: int) -> np.ndarray:
    n = min(steps, flight.steps)
    xs, refs = np.ascontiguousarray(flight.x[:n]), np.ascontiguousarray(flight.refs[:n, : horizon + 1])
    r = replay_c(lib, xs, refs)
    return np.stack([np.asarray(r["times_s"]), np.asarray(r["cpu_s"])]) * 1e6


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1250, help="recorded steps replayed per DK-MPC run (at most)")
    ap.add_argument("--nmpc-steps", type=int, default=400, help="recorded circle steps replayed per NMPC run")
    ap.add_argument("--model", help="a model file (default: the shipped model)")
    ap.add_argument("--no-c", action="store_true", help="skip the exported C controller")
    ap.add_argument("--no-nmpc", action="store_true", help="skip NMPC (IPOPT and RTI)")
    ap.add_argument("--repeats", type=int, default=1, help="replays of each constrained run (least CPU time per step)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    facts = machine_facts(None if argv is None else [sys.argv[0], *argv])  # the load before the run
    cflags = None if args.no_c else host_cflags()
    path = args.model or os.path.relpath(shipped_model_path())
    model = load_numpy_model(path)
    rows: list[dict] = []
    c_note = None

    def add(controller: str, scenario: str, H: int, t: np.ndarray, **extra) -> None:
        rows.append({"controller": controller, "scenario": scenario, "horizon": H, **stats(t), **extra})
        print(f"{scenario:15s} H={H:2d} {controller:16s} median {np.median(t[0, WARMUP:]):8.1f} us", file=sys.stderr)

    with threadpool_limits(limits=1), tempfile.TemporaryDirectory() as tmp:
        flights = {}
        for s in ("circle", *CONSTRAINED):
            rec = dkmpc_pilot(model, dkmpc_config(model, max(HORIZONS), SCENARIO_PRESET[s]), PELICAN.motor_tau_s)
            flights[s] = record_flight(s, rec, PELICAN, max_steps=args.steps)
        # the pilot as flown replays a circle it flew itself: its observer compares its own plans with the states
        flown_rec = preset_pilot(model, max(HORIZONS), "default", PELICAN, motor_tau_s=PELICAN.motor_tau_s)
        flights["circle_flown"] = record_flight("circle", flown_rec, PELICAN, max_steps=args.steps)
        for H in HORIZONS:
            lib = c_pilot = None
            if not args.no_c and c_note is None:
                try:
                    lib, c_pilot = c_library(model, H, Path(tmp))
                except DkmpcError as exc:
                    c_note = f"C column skipped: {exc}"
            for s in ("circle", *CONSTRAINED):
                for label, over in (("dkmpc", {}), ("dkmpc_baseline", BASELINE)):
                    cfg = dkmpc_config(model, H, SCENARIO_PRESET[s], overrides=over)
                    pilot = dkmpc_pilot(model, cfg, PELICAN.motor_tau_s)
                    t = time_repeated(pilot, flights[s], H, args.steps, args.repeats)
                    counts = pilot.controller.solve_counts  # type: ignore[attr-defined]
                    n_qp, n_all = counts["qp"], counts["qp"] + counts["unconstrained"]
                    add(label, s, H, t, qp_share=n_qp / max(1, n_all))
                if s == "circle":  # as flown: the rotor feed-forward and the integral action around it
                    flown = preset_pilot(model, H, "default", PELICAN, motor_tau_s=PELICAN.motor_tau_s)
                    add("dkmpc_flown", s, H, time_repeated(flown, flights["circle_flown"], H, args.steps, args.repeats))
                    if not args.no_c and c_note is None:  # the same pilot through the C backend (what commands fly)
                        try:
                            flown_c, _ = compiled_pilot(flown, PELICAN.motor_tau_s, "c")
                        except DkmpcError as exc:
                            c_note = f"C column skipped: {exc}"
                        else:
                            t = time_repeated(flown_c, flights["circle_flown"], H, args.steps, args.repeats)
                            add("dkmpc_flown_c", s, H, t)
                if lib is not None and c_pilot is not None and SCENARIO_PRESET[s] == "default":
                    add("dkmpc_c", s, H, time_c(lib, flights[s], H, args.steps))
                    if s == "circle":
                        add("dkmpc_c_ctypes", s, H, time_pilot(c_pilot, flights[s], H, args.steps))
            if not args.no_nmpc:
                bounds = dict(u_min_rad_s=PELICAN.rotor_speed_min_rad_s, u_max_rad_s=PELICAN.rotor_speed_max_rad_s)
                for name, solver in (("nmpc_ipopt", "ipopt"), ("nmpc_fast", "fast")):
                    nmpc = Pilot(NMPC(PELICAN, NMPCConfig(horizon=H, solver=solver, **bounds)))
                    add(name, "circle", H, time_pilot(nmpc, flights["circle"], H, args.nmpc_steps))
    if args.json:
        out = {"machine": facts, "cflags": cflags, "model": path, "steps": args.steps, "c_note": c_note}
        print(json.dumps(out | {"results": rows, "goals": goals(rows)}))
        return 0
    print(header(facts, cflags))
    report(rows, path, args.steps, c_note)
    return 0


def goals(rows: list[dict]) -> list[dict]:
    """``[{"goal", "met"}]``: the step-time goals (docs/CONTROL.md) checked on ``rows`` (those it has)."""
    by = {(r["controller"], r["scenario"], r["horizon"]): r for r in rows}
    med = lambda c, H: by[c, "circle", H]["median_us"] if (c, "circle", H) in by else float("nan")
    out = []
    for who, label in (("dkmpc", "the Python step"), ("dkmpc_flown", "as flown"), ("dkmpc_c_ctypes", "C via ctypes")):
        r = by.get((who, "circle", 25))
        if r is not None:
            met = r["median_us"] <= 60 and r["p99_us"] <= 200
            out.append({"goal": f"H=25 median <= 60 us and p99 <= 200 us (wall), {label} (`{who}`)", "met": met})
    r = by.get(("dkmpc_flown_c", "circle", 25))
    if r is not None:  # issue 25: the pilot as flown through the C backend
        met = r["median_us"] <= 25 and r["p99_us"] <= 60
        goal = "H=25 median <= 25 us and p99 <= 60 us (wall), as flown in C (`dkmpc_flown_c`)"
        out.append({"goal": goal, "met": met})
    nmpc = any(k[0].startswith("nmpc") for k in by)
    for who, label in (("dkmpc_c", "C"), ("dkmpc_c_ctypes", "C via ctypes"), ("dkmpc", "Python")):
        if nmpc and any(k[0] == who for k in by):
            met = all(
                med("nmpc_ipopt", H) >= 100 * med(who, H) and med("nmpc_fast", H) >= 20 * med(who, H) for H in HORIZONS
            )
            out.append({"goal": f">= 100x NMPC-IPOPT and >= 20x NMPC-RTI at every H, {label} (`{who}`)", "met": met})
    constrained = [r for k, r in by.items() if k[0] == "dkmpc" and k[1] in CONSTRAINED]
    if constrained:
        for clock, p99, mx in (("wall", "p99_us", "max_us"), ("CPU", "cpu_p99_us", "cpu_max_us")):
            met = all(r[p99] <= 500 and r[mx] <= 1000 for r in constrained)
            goal = f"the preset's p99 <= 0.5 ms and max <= 1 ms on every constrained scenario and H ({clock})"
            out.append({"goal": goal, "met": met})
    return out


def report(rows: list[dict], model: str, steps: int, c_note: str | None) -> None:
    by = {(r["controller"], r["scenario"], r["horizon"]): r for r in rows}
    fmt = lambda r: "n/a" if r is None else f"{r['median_us']:.0f} / {r['p99_us']:.0f} / {r['max_us']:.0f}"
    med = lambda c, H: by[c, "circle", H]["median_us"] if (c, "circle", H) in by else float("nan")
    print(f"model {model}, preset default; up to {steps} steps per run, 1 BLAS thread; median / p99 / max in us\n")
    print("1 m/s circle:")
    print(
        f"{'H':>3} | {'C':>15} | {'C via ctypes':>15} | {'Python':>15} | {'NMPC-RTI':>19} | {'NMPC-IPOPT':>21} | "
        f"{'Py/C':>5} | {'RTI/C':>6} | {'RTI/ct':>6} | {'RTI/Py':>6} | {'IPOPT/C':>7} | {'IPOPT/Py':>8}"
    )
    for H in HORIZONS:
        c, ct, p = med("dkmpc_c", H), med("dkmpc_c_ctypes", H), med("dkmpc", H)
        rti, ip = med("nmpc_fast", H), med("nmpc_ipopt", H)
        cell = lambda name, H=H: fmt(by.get((name, "circle", H)))
        print(
            f"{H:>3} | {cell('dkmpc_c'):>15} | {cell('dkmpc_c_ctypes'):>15} | {cell('dkmpc'):>15} | "
            f"{cell('nmpc_fast'):>19} | {cell('nmpc_ipopt'):>21} | {p / c:5.1f} | {rti / c:6.0f} | {rti / ct:6.0f} | "
            f"{rti / p:6.1f} | {ip / c:7.0f} | {ip / p:8.0f}"
        )
    print(
        "\nDK-MPC as the experiments fly it (feed-forward, observer, integral action around the Python step); "
        "with --repeats, the least CPU time per step over the replays: median / p99:"
    )
    for H in HORIZONS:
        f, p = by.get(("dkmpc_flown", "circle", H)), by.get(("dkmpc", "circle", H))
        extra = "" if f is None or p is None else f"  (+{f['median_us'] - p['median_us']:.0f} us median)"
        if f is not None and "cpu_least_median_us" in f:
            extra += f"  least CPU {f['cpu_least_median_us']:.0f} / {f['cpu_least_p99_us']:.0f}"
        fc = by.get(("dkmpc_flown_c", "circle", H))
        extra += "" if fc is None else f"  | through the C backend {fmt(fc)}"
        print(f"{H:>3} | {fmt(f):>15}{extra}")
    cpu = lambda r: "n/a" if r is None else f"{r['cpu_median_us']:.0f} / {r['cpu_p99_us']:.0f} / {r['cpu_max_us']:.0f}"
    least = lambda r: (
        ""
        if r is None or "cpu_least_p99_us" not in r
        else (f" least {r['cpu_least_p99_us']:.0f} / {r['cpu_least_max_us']:.0f}")
    )
    ratio = lambda a, b, k: "  n/a" if a is None or b is None else f"{a[k] / b[k]:5.2f}"
    print(
        "\nconstrained steps, DK-MPC Python (the preset as flown, and the baseline: its step-time settings off) and "
        "C (the preset): wall median / p99 / max, CPU median / p99 / max [and the least CPU time per step over the "
        "replays: p99 / max] [us]; preset/baseline ratios of the CPU p99 and max and the wall p99; QP share:"
    )
    for s in CONSTRAINED:
        print(f"  {s}")
        for H in HORIZONS:
            d, b, c = by.get(("dkmpc", s, H)), by.get(("dkmpc_baseline", s, H)), by.get(("dkmpc_c", s, H))
            share = "" if d is None else f"{d['qp_share']:.0%}"
            print(
                f"    H={H:2d}  preset {fmt(d):>18} (CPU {cpu(d)}{least(d)})  baseline {fmt(b):>18} "
                f"(CPU {cpu(b)}{least(b)})  ratio {ratio(d, b, 'cpu_p99_us')} {ratio(d, b, 'cpu_max_us')} "
                f"{ratio(d, b, 'p99_us')}  C {fmt(c):>16} (CPU {cpu(c)})  QP {share}"
            )
    if c_note:
        print(f"\n{c_note}")
    print("\ngoals:")
    for g in goals(rows):
        print(f"  {g['goal']}: {'met' if g['met'] else 'NOT met'}")


if __name__ == "__main__":
    sys.exit(main())
