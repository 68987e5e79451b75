"""Time one plant step (RotorPy RK45 vs fixed-step RK4) and one SE3 step; accuracy vs a tight DOP853.

Usage: python benchmarks/plant_step.py [--steps N]
Flies the SE3 controller on a 1 m / 1 rad set-point from rest (aero on) and
prints microseconds per step and the max position/attitude deviation of each
integrator from DOP853 at rtol = atol = 1e-11, side by side.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from dkmpc.control.classic.se3 import SE3Controller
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
    args = ap.parse_args()
    truth_plant = RotorPyPlant()
    truth_plant._multirotor.integrator_kwargs = {"method": "DOP853", "rtol": 1e-11, "atol": 1e-11}
    truth, _, _ = fly(truth_plant, args.steps)
    print(f"{'integrator':<14}{'median us':>10}{'p99 us':>10}{'ratio':>8}{'max pos err m':>15}{'max att err rad':>17}")
    base = None
    for name, kw in (
        ("RK45", {"integrator": "RK45"}),
        ("rk4 x1", {"integrator": "rk4", "rk4_substeps": 1}),
        ("rk4 x2", {"integrator": "rk4", "rk4_substeps": 2}),
    ):
        xs, tp, tc = fly(RotorPyPlant(**kw), args.steps)
        med = np.median(tp) * 1e6
        base = base or med
        print(
            f"{name:<14}{med:>10.0f}{np.percentile(tp, 99) * 1e6:>10.0f}{base / med:>8.2f}"
            f"{np.abs(xs[:, :3] - truth[:, :3]).max():>15.2e}{np.abs(xs[:, 3:6] - truth[:, 3:6]).max():>17.2e}"
        )
    print(f"SE3Controller.compute: median {np.median(tc) * 1e6:.0f} us, p99 {np.percentile(tc, 99) * 1e6:.0f} us")


if __name__ == "__main__":
    main()
