"""Seconds of wall time per hour of simulated training flight: the sequential data generation against the batched.

Usage: python benchmarks/datagen.py [--flights 20] [--duration-s 30] [--workers 2] [--repeats 1] [--split] [--json]

Both paths are :func:`dkmpc.sim.datagen.simulate_flights` on the same seed, run
side by side: ``batched=False`` (one ``RotorPyPlant`` and one ``SE3Controller``
per flight, the reference) and ``batched=True`` (one ``BatchPlantFleet`` and one
``BatchSE3`` per batch), alternating. Printed per path: wall seconds (fastest of
``--repeats``), seconds per hour of flight, real-time factor (flight time /
wall time), and the batched path's speed-up over the sequential one; then the
largest difference between the two data sets (they must agree to round-off).
Process start-up and imports are not included (see the ``time dkmpc data
simulate`` line in the report for the command as a whole).

``--split`` also flies one worker's batch of the batched path inline and splits
its step into the plant, the controller (SE3 + dither) and the rest: the closed
loop's own Python per step (reference windows, measurements, the bug guard and
the crash check per vehicle) in ``dkmpc.sim.closed_loop.run_fleet``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from unittest import mock

import numpy as np
from threadpoolctl import threadpool_limits

import dkmpc.sim.datagen as dg
from dkmpc.machine import header, machine_facts
from dkmpc.plant.profiles import PELICAN
from dkmpc.sim.batch_fleet import BatchPlantFleet


def _load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def time_path(batched: bool, args: argparse.Namespace) -> tuple[float, object]:
    """Wall time [s] of one run of one path, and its flights."""
    t0 = time.perf_counter()
    a = args
    fs = dg.simulate_flights(a.flights, a.duration_s, a.seed, progress=False, workers=a.workers, batched=batched)
    return time.perf_counter() - t0, fs


def split_batched(b: int, duration_s: float, seed: int) -> dict[str, float]:
    """Microseconds per batch step of one batch of ``b`` flights flown inline: plant, controller, loop."""
    s = dg.DataSettings(duration_s=duration_s)
    draws = [dg.draw_flight(seed, i, 0, PELICAN, s) for i in range(b)]
    acc = {"plant": 0.0, "controller": 0.0}
    orig = {"plant": BatchPlantFleet.step, "controller": dg.DitheredSE3.compute}

    def timed(key):
        f = orig[key]

        def g(self, *a, **k):
            t0 = time.perf_counter()
            out = f(self, *a, **k)
            acc[key] += time.perf_counter() - t0
            return out

        return g

    with (
        mock.patch.object(BatchPlantFleet, "step", timed("plant")),
        mock.patch.object(dg.DitheredSE3, "compute", timed("controller")),
        threadpool_limits(1),
    ):
        t0 = time.perf_counter()
        dg._fly(draws, PELICAN, s, dg.Arena(), True)
        total = time.perf_counter() - t0
    n = round(duration_s / s.dt_s)
    out = {k: v / n * 1e6 for k, v in acc.items()}
    out["loop"] = total / n * 1e6 - out["plant"] - out["controller"]
    out["total"] = total / n * 1e6
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--flights", type=int, default=20)
    ap.add_argument("--duration-s", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=None, help="worker processes (default min(2, CPUs))")
    ap.add_argument("--repeats", type=int, default=1, help="runs per path; the fastest is kept")
    ap.add_argument("--split", action="store_true", help="split the batched step into plant, controller and loop")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    facts = machine_facts()
    load_before = _load()
    flight_h = args.flights * args.duration_s / 3600.0
    best = {"sequential": math.inf, "batched": math.inf}
    sets = {}
    for _ in range(args.repeats):  # the two paths alternate, so that both see the same machine
        for name, batched in (("sequential", False), ("batched", True)):
            wall, sets[name] = time_path(batched, args)
            best[name] = min(best[name], wall)
    rows = {
        name: {"wall_s": wall, "s_per_flight_h": wall / flight_h, "real_time_x": flight_h * 3600.0 / wall}
        for name, wall in best.items()
    }
    seq, bat = sets["sequential"], sets["batched"]
    diff = max(
        float(np.abs(getattr(a, k) - getattr(b, k)).max())
        for a, b in zip(seq, bat)  # pyright: ignore[reportArgumentType]
        for k in ("x", "u", "rotor_speeds")
    )
    speedup = rows["sequential"]["wall_s"] / rows["batched"]["wall_s"]
    result = {
        "machine": facts,
        "flights": args.flights,
        "duration_s": args.duration_s,
        "workers": args.workers or min(2, os.cpu_count() or 1),
        "paths": rows,
        "batched_speedup": speedup,
        "max_abs_difference": diff,
        "load_before": load_before,
    }
    if args.split:
        b = math.ceil(args.flights / result["workers"])
        result["batched_step_us"] = {"batch": b, **split_batched(b, args.duration_s, args.seed)}
    result["load_after"] = _load()
    if args.json:
        print(json.dumps(result))
        return
    print(header(facts))
    print(f"load average before: {load_before}")
    print(
        f"{args.flights} flights x {args.duration_s:g} s = {flight_h * 60:.1f} min of flight, "
        f"{result['workers']} worker(s)"
    )
    print(f"{'path':<12}{'wall s':>9}{'s per flight-h':>16}{'x real time':>13}{'speed-up':>10}")
    for name, r in rows.items():
        print(
            f"{name:<12}{r['wall_s']:>9.1f}{r['s_per_flight_h']:>16.1f}{r['real_time_x']:>13.1f}"
            f"{rows['sequential']['wall_s'] / r['wall_s']:>10.1f}"
        )
    print(f"largest |batched - sequential| over x, u, rotor speeds: {diff:.1e}")
    if args.split:
        sp = result["batched_step_us"]
        print(
            f"batched step, one batch of {sp['batch']} inline: {sp['total']:.0f} us = plant {sp['plant']:.0f} "
            f"+ controller {sp['controller']:.0f} + closed loop's own Python {sp['loop']:.0f} "
            f"({sp['loop'] / sp['batch']:.0f} us per vehicle)"
        )
    print(f"load average after: {result['load_after']}")


if __name__ == "__main__":
    main()
