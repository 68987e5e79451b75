"""Seconds per simulated hour of flight: sequential RotorPy plant + SE3 against the batched pair.

Usage: python benchmarks/batch_plant_step.py [--steps N] [--repeats R] [--batch 1 10 20 60] [--torch] [--json]

Both paths fly the same closed loop (the SE3 controller on a 1 m / 1 rad set-point from hover, aero
on, a 2 m/s wind): the sequential one is ``RotorPyPlant(integrator="rk4")`` + ``SE3Controller``
stepped one vehicle at a time, the batched one ``BatchRotorPyPlant`` (its derivative compiled, one
vehicle per row) + ``BatchSE3`` (NumPy over the batch) stepping B vehicles at once. Printed per B:
microseconds per batch step and per vehicle-step (plant and controller), seconds of wall time per
simulated hour of flight (one vehicle for one hour at ``dt_s = 0.01`` is 360,000 vehicle-steps), and
the speed-up over the sequential path. Each configuration is timed ``--repeats`` times and the
fastest kept (the machine's speed drifts while it is shared). One BLAS/torch thread.

``--torch`` also times RotorPy's own batched plant (``BatchedMultirotor``, torch,
which needs ``roma`` and ``torchdiffeq``) against ``BatchRotorPyPlant`` at
B = 2, 10, 20, 100, plant only: as shipped (``integrator="rk4"``, torchdiffeq's
one 3/8-rule RK4 step per ``dt_s``) and with its derivative in the same 2-sub-step
classical RK4 as ours (the like-for-like cost).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
from threadpoolctl import threadpool_limits

from dkmpc.control.classic.se3 import SE3Controller
from dkmpc.control.classic.se3_batch import BatchSE3
from dkmpc.machine import header, machine_facts
from dkmpc.plant.batch_plant import BatchRotorPyPlant
from dkmpc.plant.profiles import PELICAN
from dkmpc.plant.rotorpy_plant import RotorPyPlant

DT_S = 0.01
STEPS_PER_HOUR = round(3600.0 / DT_S)
WIND_M_S = np.array([2.0, -1.0, 0.0])


def _x0() -> np.ndarray:
    x0 = np.zeros(12)
    x0[2] = 1.0
    return x0


def _ref() -> np.ndarray:
    ref = np.zeros((2, 12))
    ref[:, 0], ref[:, 2], ref[:, 5] = 1.0, 1.5, 1.0
    return ref


def time_sequential(steps: int) -> tuple[float, float]:
    """Seconds per vehicle-step of the sequential path: (plant, controller)."""
    plant = RotorPyPlant(PELICAN, dt_s=DT_S, aero=True, wind=WIND_M_S, integrator="rk4")
    ctrl = SE3Controller(PELICAN, dt_s=DT_S)
    x, ref = plant.reset(_x0()), _ref()
    t_plant = t_ctrl = 0.0
    for _ in range(steps):
        t0 = time.perf_counter()
        u = ctrl.compute(x, ref).u
        t1 = time.perf_counter()
        x = plant.step(u)
        t2 = time.perf_counter()
        t_ctrl += t1 - t0
        t_plant += t2 - t1
    return t_plant / steps, t_ctrl / steps


def time_batched(b: int, steps: int) -> tuple[float, float]:
    """Seconds per *batch* step of the batched path at batch size ``b``: (plant, controller)."""
    plant = BatchRotorPyPlant(PELICAN, b, dt_s=DT_S, aero=True)
    ctrl = BatchSE3(PELICAN, dt_s=DT_S)
    x = plant.reset(np.tile(_x0(), (b, 1)), wind_m_s=np.tile(WIND_M_S, (b, 1)))
    ref = np.tile(_ref(), (b, 1, 1))
    wind = np.tile(WIND_M_S, (b, 1))
    t_plant = t_ctrl = 0.0
    for _ in range(steps):
        t0 = time.perf_counter()
        u = ctrl.compute(x, ref)
        t1 = time.perf_counter()
        x = plant.step(u, wind_m_s=wind)
        t2 = time.perf_counter()
        t_ctrl += t1 - t0
        t_plant += t2 - t1
    return t_plant / steps, t_ctrl / steps


def time_torch(sizes: list[int], steps: int) -> None:
    """RotorPy's torch ``BatchedMultirotor`` against ``BatchRotorPyPlant``, plant only, us per batch step."""
    try:
        import roma  # noqa: F401  # pyright: ignore[reportMissingImports]  (BatchedMultirotor's rotations)
        import torch
        import torchdiffeq  # noqa: F401  # pyright: ignore[reportMissingImports]  (its step's integrator)
        from rotorpy.vehicles.multirotor import BatchedMultirotor, BatchedMultirotorParams
    except ImportError as exc:
        print(f"\n--torch skipped: {exc} (RotorPy's BatchedMultirotor needs roma and torchdiffeq)")
        return
    torch.set_num_threads(1)
    print(f"\nRotorPy BatchedMultirotor (torch {torch.__version__}, 1 thread) vs BatchRotorPyPlant, plant only")
    print(f"{'B':>5}{'torch shipped us':>18}{'torch rk4x2 us':>16}{'numpy rk4x2 us':>16}{'torch/numpy':>13}")
    dev = torch.device("cpu")
    for b in sizes:
        params = BatchedMultirotorParams([PELICAN.to_rotorpy_dict()] * b, b, dev)
        hover = torch.tensor(np.tile(PELICAN.hover_input, (b, 1)), dtype=torch.double)
        state = {
            "x": torch.zeros(b, 3, dtype=torch.double),
            "v": torch.zeros(b, 3, dtype=torch.double),
            "q": torch.tensor([[0.0, 0.0, 0.0, 1.0]] * b, dtype=torch.double),
            "w": torch.zeros(b, 3, dtype=torch.double),
            "wind": torch.tensor(np.tile(WIND_M_S, (b, 1)), dtype=torch.double),
            "rotor_speeds": hover.clone(),
        }
        model = BatchedMultirotor(params, b, state, dev, aero=True, integrator="rk4")
        cmd = {"cmd_motor_speeds": hover * 1.01}
        idxs = list(range(b))
        st = dict(state)
        t0 = time.perf_counter()
        for _ in range(steps):
            st = model.step(st, cmd, DT_S)
        t_shipped = (time.perf_counter() - t0) / steps
        s = BatchedMultirotor._pack_state(state, b, dev)
        u = cmd["cmd_motor_speeds"]
        h = DT_S / 2
        t0 = time.perf_counter()
        with torch.no_grad():
            for _ in range(steps):
                for _sub in range(2):
                    k1 = model._s_dot_fn(0.0, s, u, idxs)
                    k2 = model._s_dot_fn(0.0, s + 0.5 * h * k1, u, idxs)
                    k3 = model._s_dot_fn(0.0, s + 0.5 * h * k2, u, idxs)
                    k4 = model._s_dot_fn(0.0, s + h * k3, u, idxs)
                    s = s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
                s[:, 6:10] = s[:, 6:10] / torch.linalg.norm(s[:, 6:10], dim=-1, keepdim=True)
        t_rk4 = (time.perf_counter() - t0) / steps
        t_np, _ = time_batched(b, steps)
        print(f"{b:>5}{t_shipped * 1e6:>18.0f}{t_rk4 * 1e6:>16.0f}{t_np * 1e6:>16.0f}{t_rk4 / t_np:>13.1f}")


def _load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def _row(path: str, b: int, plant_s: float, ctrl_s: float, seq_s: float) -> dict:
    """One table row from seconds per batch step of the plant and the controller at batch size ``b``."""
    per = (plant_s + ctrl_s) / b
    return {
        "path": path,
        "batch": b,
        "us_per_batch_step": (plant_s + ctrl_s) * 1e6,
        "us_per_vehicle_step": per * 1e6,
        "plant_us_per_vehicle_step": plant_s / b * 1e6,
        "controller_us_per_vehicle_step": ctrl_s / b * 1e6,
        "s_per_flight_hour": per * STEPS_PER_HOUR,
        "speedup": seq_s / per,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=300, help="steps timed per configuration")
    ap.add_argument("--repeats", type=int, default=3, help="timings per configuration; the fastest is kept")
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 10, 20, 60], help="batch sizes B")
    ap.add_argument("--torch", action="store_true", help="also time RotorPy's torch BatchedMultirotor")
    ap.add_argument("--json", action="store_true", help="print one JSON object (without --torch's table)")
    args = ap.parse_args()
    facts = machine_facts()
    with threadpool_limits(1):
        load_before = _load()
        seq_plant, seq_ctrl = min((time_sequential(args.steps) for _ in range(args.repeats)), key=sum)
        seq = seq_plant + seq_ctrl
        rows = [_row("sequential RotorPy", 1, seq_plant, seq_ctrl, seq)]
        for b in args.batch:
            bp, bc = min((time_batched(b, args.steps) for _ in range(args.repeats)), key=sum)
            rows.append(_row("batched", b, bp, bc, seq))
        if args.json:
            out = {"machine": facts, "steps": args.steps, "repeats": args.repeats, "dt_s": DT_S, "results": rows}
            print(json.dumps(out | {"load_before": load_before, "load_after": _load()}))
            return
        print(header(facts))
        print(f"load average before: {load_before}")
        print(
            f"{'path':<22}{'B':>4}{'us/batch-step':>15}{'us/vehicle-step':>17}{'plant us':>10}{'ctrl us':>9}"
            f"{'s per flight-h':>16}{'speed-up':>10}"
        )
        for r in rows:
            print(
                f"{r['path']:<22}{r['batch']:>4}{r['us_per_batch_step']:>15.0f}{r['us_per_vehicle_step']:>17.1f}"
                f"{r['plant_us_per_vehicle_step']:>10.1f}{r['controller_us_per_vehicle_step']:>9.1f}"
                f"{r['s_per_flight_hour']:>16.1f}{r['speedup']:>10.1f}"
            )
        if args.torch:
            time_torch([2, 10, 20, 100], args.steps)
        print(f"load average after: {_load()}")


if __name__ == "__main__":
    main()
