"""Run the measurements behind docs/RESULTS.md and write their result files into docs/results/.

Usage: python benchmarks/measure_results.py [--only demo,control_step,...] [--out docs/results]
    [--work out/results] [--page docs/RESULTS.md] [--list] [--no-render]

Each measurement is one command (:data:`MEASUREMENTS`), run as a user would type it, one after the
other; its JSON (printed, or a file it writes) is slimmed to its summary numbers and written as
``<out>/<name>.json`` with the machine's facts (:func:`dkmpc.machine.machine_facts`: the command's own
where its JSON has them, else taken here right before it started), the command line and its wall time
(:func:`dkmpc.experiments.results_data.make_result`). Then docs/RESULTS.md is rendered from ``--out``
(``make results``). A measurement that fails is reported and leaves its earlier file as it was; the
exit status is then 1. ``make results-measure`` runs all of them: about 8-10 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from dkmpc.experiments.results_data import ResultsError, dumps, make_result
from dkmpc.experiments.results_doc import OUT, write_page
from dkmpc.fileio import write_text
from dkmpc.machine import machine_facts

MODEL = "src/dkmpc/assets/default_model.safetensors"


@dataclass(frozen=True)
class Measurement:
    """One command and where its JSON is: its stdout, or a file (``{work}`` is the work folder)."""

    kind: str
    title: str
    command: list[str]
    json_file: str | None = None
    setup: list[list[str]] = field(default_factory=list)


#: What ``make results-measure`` runs, in order (the name is the result file's).
MEASUREMENTS = {
    "demo": Measurement(
        "demo", "Headline: dkmpc demo", ["dkmpc", "demo", "--out", "{work}/demo", "--force"], "{work}/demo/summary.json"
    ),
    "learning": Measurement(
        "learning",
        "Learning on vehicles unlike their profile: dkmpc learning (a reduced plan)",
        ["dkmpc", "learning", "--seeds", "2", "--minutes", "5,15", "--speeds-m-s", "1,3", "--paths"]
        + ["circle,figure_eight", "--conditions", "calm,wind3+gusts1+noise", "--horizons", "10,25"]
        + ["--out", "{work}/learning", "--force"],
        "{work}/learning/metrics.json",
    ),
    "evaluate_shipped": Measurement(
        "evaluate",
        "Open-loop prediction of the shipped model",
        ["dkmpc", "evaluate", "--model", MODEL, "--data", "{work}/test-data.npz", "--baseline-data"]
        + ["{work}/default-data.npz", "--out", "{work}/evaluate", "--force", "--json"],
        setup=[  # the baselines fit on flights of the model's own recipe (seed 0), all score on unseen ones (seed 1)
            ["dkmpc", "data", "simulate", "--flights", "60", "--duration-s", "40", "--seed", "0"]
            + ["--out", "{work}/default-data.npz", "--force"],
            ["dkmpc", "data", "simulate", "--flights", "20", "--duration-s", "40", "--seed", "1"]
            + ["--out", "{work}/test-data.npz", "--force"],
        ],
    ),
    "control_step": Measurement(
        "control_step",
        "Time per control step",
        ["python", "benchmarks/control_step.py", "--steps", "600", "--repeats", "3", "--json"],
    ),
    "closed_loop_step": Measurement(
        "closed_loop_step",
        "Step time in the closed loop",
        ["python", "benchmarks/closed_loop_step.py", "--horizons", "10,25", "--json"],
    ),
    "export_verify": Measurement(
        "export_verify",
        "C export",
        ["dkmpc", "export", "--model", MODEL, "--horizon", "25", "--out", "{work}/export", "--verify", "--json"]
        + ["--force"],
    ),
    "export_verify_obstacles": Measurement(
        "export_verify_obstacles",
        "C export with keep-out spheres",
        ["dkmpc", "export", "--model", MODEL, "--horizon", "25", "--preset", "obstacles", "--out"]
        + ["{work}/export-obstacles", "--verify", "--json", "--force"],
    ),
    "batch_plant_step": Measurement(
        "batch_plant_step", "Batched plant", ["python", "benchmarks/batch_plant_step.py", "--json"]
    ),
    "plant_step": Measurement("plant_step", "Plant step", ["python", "benchmarks/plant_step.py", "--json"]),
    "datagen": Measurement("datagen", "Data generation", ["python", "benchmarks/datagen.py", "--json"]),
    "train_throughput": Measurement(
        "train_throughput",
        "Training throughput",
        ["python", "benchmarks/train_throughput.py", "--json"],
    ),
}


def _argv(cmd: list[str], work: str) -> list[str]:
    """The command to run: ``{work}`` filled in, ``dkmpc`` and ``python`` this interpreter's."""
    out = [a.replace("{work}", work) for a in cmd]
    if out[0] == "python":
        return [sys.executable, *out[1:]]
    if out[0] == "dkmpc":
        return [str(Path(sys.executable).with_name("dkmpc")), *out[1:]]
    return out


def _shown(cmd: list[str], work: str) -> str:
    return shlex.join(a.replace("{work}", work) for a in cmd)


def source(*outputs: str) -> dict | None:
    """The code being measured: ``{"commit", "dirty"}`` of the git checkout here (``None`` outside one); ``dirty``:
    tracked files changed but for ``outputs`` (the result files and the page this script writes itself)."""
    exclude = [f":(exclude){o}" for o in outputs]
    status_cmd = ["git", "status", "--porcelain", "--untracked-files=no", "--", ".", *exclude]
    try:
        head = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], capture_output=True, text=True, timeout=30)
        status = subprocess.run(status_cmd, capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return None
    if head.returncode != 0:
        return None
    return {"commit": head.stdout.strip(), "dirty": bool(status.stdout.strip())}


def measure(name: str, m: Measurement, out_dir: Path, work: str, page: str = str(OUT)) -> Path:
    """Run ``m``; write its result file ``out_dir/<name>.json``; returns that path.

    Raises:
        ResultsError: a command failed or printed no JSON.
    """
    command = " && ".join(_shown(c, work) for c in [*m.setup, m.command])
    code = source(str(out_dir), page)  # before the run: the code it runs
    print(f"[measure] {name}: {command}", file=sys.stderr, flush=True)
    facts = machine_facts(argv=[m.command[0], *m.command[1:]])
    facts["command"] = command
    t0 = time.perf_counter()
    for cmd in [*m.setup, m.command]:
        run = subprocess.run(_argv(cmd, work), stdout=subprocess.PIPE, text=True)
        if run.returncode != 0:
            raise ResultsError(f"{name}: `{_shown(cmd, work)}` exited {run.returncode}")
    wall = time.perf_counter() - t0
    try:
        if m.json_file:
            produced = json.loads(Path(m.json_file.replace("{work}", work)).read_text())
        else:
            produced = json.loads(run.stdout.strip().splitlines()[-1])
    except (OSError, IndexError, json.JSONDecodeError) as exc:
        raise ResultsError(f"{name}: no JSON from `{command}` ({exc})") from None
    result = make_result(m.kind, produced, command, machine=facts, wall_s=wall, title=m.title, source=code)
    path = write_text(out_dir / f"{name}.json", dumps(result))
    print(f"[measure] {name}: {wall:.0f} s, wrote {path}", file=sys.stderr, flush=True)
    return path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", help=f"comma-separated subset of {','.join(MEASUREMENTS)}")
    ap.add_argument("--out", default="docs/results", help="folder of the result files")
    ap.add_argument("--work", default="out/results", help="folder of the commands' own outputs")
    ap.add_argument("--list", action="store_true", help="print the commands and exit")
    ap.add_argument("--page", default=str(OUT), help="the page rendered from --out afterwards")
    ap.add_argument("--no-render", action="store_true", help="do not render the page afterwards")
    args = ap.parse_args()
    names = list(MEASUREMENTS) if not args.only else args.only.split(",")
    bad = [n for n in names if n not in MEASUREMENTS]
    if bad:
        ap.error(f"unknown measurements {bad}; expected some of {list(MEASUREMENTS)}")
    if args.list:
        for n in names:
            m = MEASUREMENTS[n]
            print(f"{n}: {' && '.join(_shown(c, args.work) for c in [*m.setup, m.command])}")
        return 0
    failed = []
    t0 = time.perf_counter()
    for n in names:
        try:
            measure(n, MEASUREMENTS[n], Path(args.out), args.work, args.page)
        except ResultsError as exc:
            print(f"[measure] error: {exc}", file=sys.stderr)
            failed.append(n)
    print(f"[measure] {len(names) - len(failed)} of {len(names)} in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    if not args.no_render:
        print(f"wrote {write_page(args.out, args.page)} from {args.out}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
