"""DK-MPC's step time in the closed loops of the tasks, the preset as flown against a baseline, side by side.

Flies what ``dkmpc stabilize|track|avoid --controllers dkmpc --horizon H --json`` fly (the shipped model,
the experiments' preset with its integral action, RotorPy with Pelican parameters and aerodynamics on, seed
0): the raw steps, the 1 m/s circle, the 3 m/s circle and figure-eight (``track --speed-m-s 3``) and both
avoid scenarios. Per run it reports the controller's step time as ``step_time_us`` does (the wall time of
``LatentMPC.compute``: median / p99 / max over every step, the first included) and the thread's CPU time of
the same call, and the closed-loop accuracy (position RMSE; the raw steps' settling into 5 cm and overshoot;
avoid: collisions, clearance, goal reached). The baseline is the same preset with the overrides of
``--baseline`` (default: the step-time settings off, :data:`BASELINE`), flown right after each preset run so
both meet the same load. On a shared machine the wall-clock tail is mostly other processes' time: the CPU
columns are the controller's own.

    python benchmarks/closed_loop_step.py [--horizons 5,10,25] [--scenarios steps,avoid_crossing] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
from threadpoolctl import threadpool_limits

from dkmpc.control.base import ControlResult, Pilot
from dkmpc.experiments.avoid import GOAL, GOAL_TOL_M, build_scenario
from dkmpc.experiments.common import fly_all, hover_at, per_controller_metrics
from dkmpc.experiments.setup import DkmpcFactory, PlantSpec
from dkmpc.experiments.stabilize import DEFAULT_TARGETS
from dkmpc.experiments.track import build_path
from dkmpc.machine import header, machine_facts
from dkmpc.sim.references import step_sequence

HORIZONS = (5, 10, 15, 20, 25)
SCENARIOS = ("steps", "circle", "fast_circle", "fast_figure_eight", "avoid_crossing", "avoid_head_on")
#: The preset with its step-time settings off (docs/CONTROL.md, 2.4).
BASELINE = {"limit_steps": None, "qp_iter_limit": 10000, "max_obstacles": 0}
DT_S = 0.01


class Timed:
    """A controller that records the wall time each step reports and the thread's CPU time of the call [us]."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.dt_s, self.horizon, self.state_dim = inner.dt_s, inner.horizon, inner.state_dim
        self.wall_us: list[float] = []
        self.cpu_us: list[float] = []

    def __getattr__(self, name: str):
        """The wrapped controller's attributes (the wrappers around it read its bounds, hover input, ...)."""
        return getattr(self.__dict__["inner"], name)

    def reset(self) -> None:
        self.inner.reset()

    def compute(self, x, ref, obstacles=None) -> ControlResult:
        c0 = time.thread_time_ns()
        res = self.inner.compute(x, ref, obstacles)
        self.cpu_us.append((time.thread_time_ns() - c0) / 1e3)
        self.wall_us.append(res.solve_time_s * 1e6)
        return res


class TimedFactory:
    """A :class:`DkmpcFactory` whose pilot's DK-MPC (inside its wrappers) is :class:`Timed`."""

    uses_horizon = True

    def __init__(self, base: DkmpcFactory) -> None:
        self.base = base
        self.timed: Timed | None = None
        self.mpc = None

    def __call__(self, horizon: int) -> Pilot:
        pilot = self.base(horizon)
        parent, mpc = None, pilot.controller
        while hasattr(mpc, "inner"):  # the wrappers (integral action, observer, feed-forward) down to LatentMPC
            parent, mpc = mpc, mpc.inner  # type: ignore[attr-defined]
        self.mpc = mpc
        self.timed = Timed(mpc)
        if parent is None:
            return Pilot(self.timed, pilot.estimator)
        parent.inner = self.timed  # type: ignore[attr-defined]
        return pilot


def scenario(name: str):
    """``(reference, obstacles or None)`` of a scenario, as the tasks build it."""
    if name == "steps":
        return step_sequence(np.asarray(DEFAULT_TARGETS, float), 4.0, DT_S, 0.0), None
    if name.startswith("avoid_"):
        return build_scenario(name.removeprefix("avoid_"), 10.0, DT_S, "known")
    path, speed = {
        "circle": ("circle", 1.0),
        "fast_circle": ("circle", 3.0),
        "fast_figure_eight": ("figure_eight", 3.0),
    }[name]
    return build_path(path, 12.0, DT_S, speed), None


def stats(a) -> dict:
    a = np.asarray(a, float)
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}


def fly(name: str, horizon: int, overrides: dict) -> dict:
    """One closed-loop run of DK-MPC on scenario ``name``: step times and accuracy."""
    ref, obstacles = scenario(name)
    world = PlantSpec().factory()
    fac = TimedFactory(DkmpcFactory(None, overrides, obstacles=obstacles is not None))
    res = fly_all(
        {"dkmpc": fac},
        world,
        ref,
        hover_at(ref),
        horizon=horizon,
        duration_s=ref.duration_s,
        seed=0,
        obstacles=obstacles,
        vehicle_radius_m=world().vehicle.radius_m,
    )["dkmpc"]
    m = per_controller_metrics({"dkmpc": res})["dkmpc"]
    assert fac.timed is not None and fac.mpc is not None
    row = {
        "wall_us": stats(fac.timed.wall_us),
        "cpu_us": stats(fac.timed.cpu_us),
        "step_time_us": m["step_time_us"],
        "qp_steps": fac.mpc.solve_counts["qp"],  # type: ignore[attr-defined]
        "steps": len(fac.timed.cpu_us),
        "fallbacks": m["solver_failures"],
        "rmse_cm": 100 * m["rmse_position_m"],
        "crashed": bool(m["crashed"]),
    }
    if "steps" in m:
        settle = [s["settling_abs_s"] for s in m["steps"]]
        row["settle_5cm_max_s"] = None if None in settle else max(settle)
        row["overshoot_max_pct"] = m["overshoot_pct_max"]
    if obstacles is not None:
        row["collisions"], row["clearance_m"] = m["collisions"], m["min_clearance_m"]
        row["reached_goal"] = bool(np.linalg.norm(res.x[-1, :3] - np.asarray(GOAL)) < GOAL_TOL_M and not res.crashed)
    return row


def _cell(r: dict, key: str) -> str:
    s = r[key]
    return f"{s['median']:4.0f} / {s['p99']:4.0f} / {s['max']:5.0f}"


def _acc(r: dict) -> str:
    out = f"rmse {r['rmse_cm']:6.2f} cm" + (" CRASHED" if r["crashed"] else "")
    if "settle_5cm_max_s" in r:
        st = r["settle_5cm_max_s"]
        out += f", settle {'-' if st is None else f'{st:.2f}'} s, overshoot {r['overshoot_max_pct']:.2f} %"
    if "reached_goal" in r:
        goal = "yes" if r["reached_goal"] else "no"
        out += f", {r['collisions']} coll., clear. {r['clearance_m']:.2f} m, goal {goal}"
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--horizons", default=",".join(map(str, HORIZONS)), help="comma-separated horizons")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS), help=f"comma-separated subset of {SCENARIOS}")
    ap.add_argument("--baseline", default=json.dumps(BASELINE), help="LatentMPCConfig overrides of the baseline")
    ap.add_argument("--no-baseline", action="store_true", help="fly the preset only")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    facts = machine_facts(None if argv is None else [sys.argv[0], *argv])  # the load before the run
    horizons = [int(h) for h in args.horizons.split(",")]
    names = args.scenarios.split(",")
    bad = sorted(set(names) - set(SCENARIOS))
    if bad:
        ap.error(f"unknown scenarios {bad}; expected some of {list(SCENARIOS)}")
    runs = [("preset", {})] + ([] if args.no_baseline else [("baseline", json.loads(args.baseline))])
    rows = []
    with threadpool_limits(limits=1):
        for H in horizons:
            for name in names:
                for label, over in runs:
                    rows.append({"run": label, "scenario": name, "horizon": H, **fly(name, H, over)})
                    r = rows[-1]
                    print(f"{name:18s} H={H:2d} {label:8s} wall {_cell(r, 'wall_us')}", file=sys.stderr)
    if args.json:
        baseline = None if args.no_baseline else json.loads(args.baseline)
        print(json.dumps({"machine": facts, "baseline": baseline, "results": rows}))
        return 0
    print(header(facts))
    report(rows)
    return 0


def report(rows: list[dict]) -> None:
    by = {(r["run"], r["scenario"], r["horizon"]): r for r in rows}
    print("DK-MPC step time in closed loop [us]: wall (step_time_us) and CPU median / p99 / max; preset/baseline")
    print("ratios of p99 and max (wall, CPU); QP steps; accuracy\n")
    for (run, s, H), r in by.items():
        if run != "preset":
            continue
        b = by.get(("baseline", s, H))
        ratio = ""
        if b is not None:
            q = lambda k, f, r=r, b=b: r[k][f] / b[k][f]
            ratio = (
                f" | /base p99 {q('wall_us', 'p99'):4.2f} {q('cpu_us', 'p99'):4.2f}"
                f" max {q('wall_us', 'max'):4.2f} {q('cpu_us', 'max'):4.2f}"
            )
        print(
            f"{s:18s} H={H:2d} preset   wall {_cell(r, 'wall_us')}  cpu {_cell(r, 'cpu_us')}  "
            f"QP {r['qp_steps']:4d}/{r['steps']}, {r['fallbacks']} capped{ratio}  {_acc(r)}"
        )
        if b is not None:
            print(
                f"{'':18s}       baseline wall {_cell(b, 'wall_us')}  cpu {_cell(b, 'cpu_us')}  "
                f"QP {b['qp_steps']:4d}/{b['steps']}, {b['fallbacks']} capped{'':34s}  {_acc(b)}"
            )
    pre = [r for r in rows if r["run"] == "preset"]
    ok = lambda k: all(r[k]["p99"] <= 500 and r[k]["max"] <= 1000 for r in pre)
    verdict = lambda k: "met" if ok(k) else "NOT met"
    goal = "goal p99 <= 0.5 ms and max <= 1 ms on every run of the preset"
    print(f"\n{goal}: wall {verdict('wall_us')}, CPU {verdict('cpu_us')}")


if __name__ == "__main__":
    sys.exit(main())
