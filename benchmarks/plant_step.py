"""Time one plant step (RotorPy RK45 vs fixed-step RK4) and one SE3 step; accuracy vs a tight DOP853.

Usage: python benchmarks/plant_step.py [--steps N] [--json]
Flies the SE3 controller on a 1 m / 1 rad set-point from rest (aero on) and
prints microseconds per step and the max position/attitude deviation of each
integrator from DOP853 at rtol = atol = 1e-11, side by side.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from dkmpc.control.classic.se3 import SE3Controller
from dkmpc.machine import header, machine_facts
from dkmpc.plant.rotorpy_plant import RotorPyPlant


def fly(plant: RotorPyPlant, n: int):
    ctrl = SE3Controller(plant.vehicle, plant.dt_s)
    x = plant.reset(np.zeros(12))
    ref = np.zeros((2, 12))
    ref[:, 0], ref[:, 2], ref[:, 5] = 1.0, 0.5, 1.0
    xs, t_plant, t_ctrl = [], [], []
    for _ in range(n):
        t0 = time.perf_counter()
        u = ctrl.compute(x, ref).u
        t1 = time.perf_counter()
        x = plant.step(u)
        t2 = time.perf_counter()
        xs.append(x)
        t_ctrl.append(t1 - t0)
        t_plant.append(t2 - t1)
    return np.array(xs), np.array(t_plant), np.array(t_ctrl)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    facts = machine_facts()
    truth_plant = RotorPyPlant()
    truth_plant._multirotor.integrator_kwargs = {"method": "DOP853", "rtol": 1e-11, "atol": 1e-11}
    truth, _, _ = fly(truth_plant, args.steps)
    rows, tc = [], np.zeros(1)
    for name, kw in (
        ("RK45", {"integrator": "RK45"}),
        ("rk4 x1", {"integrator": "rk4", "rk4_substeps": 1}),
        ("rk4 x2", {"integrator": "rk4", "rk4_substeps": 2}),
    ):
        xs, tp, tc = fly(RotorPyPlant(**kw), args.steps)
        rows.append(
            {
                "integrator": name,
                "median_us": float(np.median(tp) * 1e6),
                "p99_us": float(np.percentile(tp, 99) * 1e6),
                "max_pos_err_m": float(np.abs(xs[:, :3] - truth[:, :3]).max()),
                "max_att_err_rad": float(np.abs(xs[:, 3:6] - truth[:, 3:6]).max()),
            }
        )
    for r in rows:
        r["speedup"] = rows[0]["median_us"] / r["median_us"]
    se3 = {"median_us": float(np.median(tc) * 1e6), "p99_us": float(np.percentile(tc, 99) * 1e6)}
    if args.json:
        print(json.dumps({"machine": facts, "steps": args.steps, "results": rows, "se3": se3}))
        return
    print(header(facts))
    print(f"{'integrator':<14}{'median us':>10}{'p99 us':>10}{'ratio':>8}{'max pos err m':>15}{'max att err rad':>17}")
    for r in rows:
        print(
            f"{r['integrator']:<14}{r['median_us']:>10.0f}{r['p99_us']:>10.0f}{r['speedup']:>8.2f}"
            f"{r['max_pos_err_m']:>15.2e}{r['max_att_err_rad']:>17.2e}"
        )
    print(f"SE3Controller.compute: median {se3['median_us']:.0f} us, p99 {se3['p99_us']:.0f} us")


if __name__ == "__main__":
    main()
