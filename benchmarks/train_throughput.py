"""Training throughput per preset and device, side by side, same data.

Prints windows per second (one gradient sample = one window) and predicted
transitions per second (windows x L) for each preset (``paper``, ``fast``,
``default``) on each device (the CPU, and CUDA when ``torch.cuda.is_available()``),
with two ratios: against the ``paper`` preset on the same device, and against the
same preset on the CPU. One epoch of ``--windows`` windows per run; the fastest of
``--repeats`` runs is kept. Uses ``--data FILE`` if given, else synthetic flights
(a damped random walk of the 16-state; content does not change the cost of a step).

    python benchmarks/train_throughput.py [--data FILE.npz] [--windows 20000] [--presets ...]
        [--devices cpu cuda] [--repeats 1] [--json]
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np
import torch

from dkmpc.data.flight import Flight, FlightSet
from dkmpc.data.windows import make_windows
from dkmpc.koopman.config import preset
from dkmpc.koopman.fit import build_model
from dkmpc.koopman.train import train
from dkmpc.machine import header, machine_facts
from dkmpc.plant.profiles import PELICAN


def synthetic_flights(n: int = 8, steps: int = 4000, seed: int = 0) -> FlightSet:
    rng = np.random.default_rng(seed)
    flights = []
    for i in range(n):
        x = np.cumsum(rng.normal(size=(steps, 12)) * 0.01, axis=0) * 0.5
        u = 500 + np.cumsum(rng.normal(size=(steps, 4)), axis=0) * 0.5
        flights.append(Flight(np.arange(steps) * 0.01, x, u, u + rng.normal(size=u.shape), {"name": f"syn{i}"}))
    return FlightSet(flights, {"source": "synthetic"})


def measure(name: str, fs: FlightSet, n_windows: int, threads: int, device: str, repeats: int) -> dict:
    cfg = preset(name).replace(epochs=1, polish_iters=0)
    w = make_windows(fs, cfg.train.multistep_len, rotor_states=cfg.model.rotor_states, stride=1)
    keep = np.linspace(0, len(w) - 1, min(n_windows, len(w))).astype(int)
    w.index, w.flight, w.start = w.index[keep], w.flight[keep], w.start[keep]
    best = None
    for _ in range(repeats):
        model = build_model(cfg, fs, PELICAN)
        r = train(model, w, None, cfg.train, progress=False, threads=threads, device=device)
        if best is None or r.samples_per_s > best.samples_per_s:
            best = r
    r = best
    if r is None:
        raise SystemExit("--repeats must be >= 1")
    return {
        "preset": name,
        "device": r.device,
        "windows": len(w),
        "L": cfg.train.multistep_len,
        "batch": cfg.train.batch_size,
        "latent": cfg.model.latent_dim,
        "seconds": r.train_time_s,
        "windows_per_s": r.samples_per_s,
        "transitions_per_s": r.samples_per_s * cfg.train.multistep_len,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", help="flight logs (.npz); default: synthetic")
    ap.add_argument("--windows", type=int, default=20000, help="training windows per preset")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--presets", nargs="+", default=["paper", "fast", "default"])
    default_devices = ["cpu", "cuda"] if torch.cuda.is_available() else ["cpu"]
    ap.add_argument("--devices", nargs="+", default=default_devices, help="default: cpu, and cuda where present")
    ap.add_argument("--repeats", type=int, default=1, help="runs per preset and device; the fastest is kept")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    facts = machine_facts()
    load_before = " ".join(f"{v:.2f}" for v in os.getloadavg())
    if args.data:
        from dkmpc.data.loaders import load_flights

        fs = load_flights(args.data)
    else:
        fs = synthetic_flights()
    rows = [measure(n, fs, args.windows, args.threads, dev, args.repeats) for dev in args.devices for n in args.presets]
    rate = {(r["device"], r["preset"]): r["windows_per_s"] for r in rows}
    cpu = next((r["device"] for r in rows if r["device"] == "cpu"), None)
    for r in rows:
        base = rate.get((r["device"], "paper"))
        r["over_paper"] = r["windows_per_s"] / base if base else None
        on_cpu = rate.get((cpu, r["preset"])) if cpu else None
        r["over_cpu"] = r["windows_per_s"] / on_cpu if on_cpu else None
    load_after = " ".join(f"{v:.2f}" for v in os.getloadavg())
    if args.json:
        settings = {"windows": args.windows, "threads": args.threads, "repeats": args.repeats, "data": args.data}
        out = {"machine": facts, **settings, "results": rows, "load_before": load_before, "load_after": load_after}
        print(json.dumps(out))
        return
    print(header(facts))
    print(f"load average before: {load_before}; torch {torch.__version__}, {args.threads} CPU thread(s)")
    print(
        f"{'preset':<9}{'device':<8}{'L':>4}{'batch':>7}{'latent':>8}{'windows':>9}{'s':>8}{'windows/s':>12}"
        f"{'transitions/s':>15}{'/ paper':>9}{'/ cpu':>8}"
    )
    for r in rows:
        pairs = ((r["over_paper"], 9), (r["over_cpu"], 8))
        ratios = "".join(f"{'-' if v is None else f'{v:.2f}':>{w}}" for v, w in pairs)
        print(
            f"{r['preset']:<9}{r['device']:<8}{r['L']:>4}{r['batch']:>7}{r['latent']:>8}{r['windows']:>9}"
            f"{r['seconds']:>8.1f}{r['windows_per_s']:>12.0f}{r['transitions_per_s']:>15.0f}{ratios}"
        )
    print(f"load average after: {load_after}")


if __name__ == "__main__":
    main()
