"""docs/RESULTS.md, rendered from the result files of docs/results/ (``make results``).

    python -m dkmpc.experiments.results_doc [RESULTS_DIR [OUT.md]]    # default docs/results docs/RESULTS.md

The page holds nothing but what the files hold: a section per file (in the order of
:data:`~dkmpc.experiments.results_data.KINDS`, then by name), headed with the date, the CPU, its cores and
load and the command that reproduces it, and at its end every row where a baseline was ahead, every crash
of ours and every goal not met. The render is deterministic (no clock, sorted input), so that the
committed page can be checked against the committed files; it is written atomically.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

from dkmpc.errors import DkmpcError
from dkmpc.experiments import results_bench, results_tasks
from dkmpc.experiments.results_cells import Shortfalls
from dkmpc.experiments.results_data import Result, ResultsError, load_results
from dkmpc.fileio import write_text
from dkmpc.machine import describe, versions

RESULTS_DIR = Path("docs/results")
OUT = Path("docs/RESULTS.md")
RENDER: dict[str, Callable[[Result, Shortfalls], list[str]]] = {
    "demo": results_tasks.demo,
    "learning": results_tasks.learning,
    "evaluate": results_tasks.evaluate,
    "control_step": results_bench.control_step,
    "closed_loop_step": results_bench.closed_loop_step,
    "export_verify": results_bench.export_verify,
    "export_verify_obstacles": results_bench.export_verify,
    "batch_plant_step": results_bench.batch_plant_step,
    "plant_step": results_bench.plant_step,
    "datagen": results_bench.datagen,
    "train_throughput": results_bench.train_throughput,
}

INTRO = """\
# Results

<!-- Rendered by `make results` from the JSON files of docs/results/; edit or remeasure those, not this page. -->

What dkmpc measured. Every section below is one file of [docs/results/](results/), rendered by `make results`
(`python -m dkmpc.experiments.results_doc docs/results docs/RESULTS.md`); `make results-measure` runs the
measurements again on the machine at hand and renders the page from what they wrote. Each section opens
with when and where it was measured: the date (UTC), the CPU with its widest vector extension (AVX-512,
AVX2, NEON), its logical cores, the load average (1 / 5 / 15 min) when the command started, the versions,
and the command that reproduces it. A load near the core count means other work shared the machine: its
step times then include time other processes took, while the closed-loop and prediction numbers are
seeded and come out the same.

- **Closed loop** (the demo's tasks, the closed-loop step times): every run flies the true plant (RotorPy,
  the Pelican's parameters, aerodynamics on), never the learned model; DK-MPC plans on the learned model,
  NMPC on the nominal first-principles model, SE3 has no model.
- **Open-loop prediction**: models scored on flights held out from their training, against DMDc, EDMDc
  and the nominal physics.
- **Step times** (`benchmarks/`): replays of recorded closed-loop states through each controller, one BLAS
  thread, warm-up dropped; wall clock and the thread's CPU time.

In the comparison tables a row is one quantity of one case and a column one controller (or model); the
best of the row, by the number as printed and among the runs that did not crash, is **bold** and named in
the last column, so a row where a baseline is ahead says so. [What falls short](#what-falls-short) lists
every such row. The names are the JSON's, a label beside: `dkmpc` (DK-MPC; in the demo on the model the
run trained), `dkmpc_shipped` (DK-MPC on the model shipped in the package), `nmpc_fast` (NMPC, one SQP
iteration per step with HPIPM: RTI), `nmpc_ipopt` (NMPC solved by IPOPT), `se3` (the geometric SE(3)
controller).
"""


def provenance(r: Result) -> list[str]:
    """The lines under a section's heading: where and when it was measured, and the command."""
    m = r.machine
    usable = m.get("cores_usable")
    cores = f" ({usable} usable)" if usable and usable != m.get("cores") else ""
    wall = r.data.get("wall_s")
    took = f", {wall:.0f} s" if isinstance(wall, (int, float)) else ""
    src = r.data.get("source") or {}
    code = f"; dkmpc {m['dkmpc']}" if m.get("dkmpc") else ""
    if src.get("commit"):
        code += f" at commit {src['commit']}" + (" with uncommitted changes" if src.get("dirty") else "")
    return [
        f"> Measured {describe(m)}{cores} at the start; {versions(m)}; {m.get('os', 'OS unknown')}{code}.",
        f"> Reproduce{took}: `{r.data['command']}` (file `{r.path.name}`).",
        "",
    ]


def section(r: Result, sf: Shortfalls) -> list[str]:
    """One result file's section: heading, provenance, its tables."""
    try:
        body = RENDER[r.kind](r, sf)
    except (KeyError, TypeError, ValueError, IndexError, AttributeError, ZeroDivisionError) as exc:
        what = f"key {exc}" if isinstance(exc, KeyError) else f"{type(exc).__name__}: {exc}"
        raise ResultsError(f"{r.path}: the {r.kind} results are not what the page needs ({what})") from None
    return [f"## {r.title}", "", *provenance(r), *body]


def render(results: list[Result]) -> str:
    """The page of ``results`` (in the order given)."""
    sf = Shortfalls()
    lines = [INTRO]
    for r in results:
        lines += section(r, sf)
    lines += ["## What falls short", ""]
    if sf.items:
        lines += [
            "Every row above where a baseline was ahead of all of ours, every crash of ours and every goal not met, "
            "by section:",
            "",
        ]
        for where in dict.fromkeys(w for w, _ in sf.items):
            lines += [f"- **{where}**", *(f"  - {text}" for w, text in sf.items if w == where)]
    else:
        lines.append("Nothing in the tables above: no baseline ahead, no crash of ours, no goal missed.")
    text = "\n".join(lines).rstrip("\n") + "\n"
    while "\n\n\n" in text:
        text = text.replace("\n\n\n", "\n\n")
    return text


def render_folder(folder: str | Path = RESULTS_DIR) -> str:
    """The page of every result file in ``folder`` (:func:`~dkmpc.experiments.results_data.load_results`)."""
    return render(load_results(folder))


def write_page(folder: str | Path = RESULTS_DIR, out: str | Path = OUT) -> Path:
    """Render ``folder`` into ``out`` atomically; returns ``out``."""
    return write_text(out, render_folder(folder))


USAGE = "usage: python -m dkmpc.experiments.results_doc [RESULTS_DIR [OUT.md]]"


def main(argv: list[str] | None = None) -> int:
    """``python -m dkmpc.experiments.results_doc``: exit 0, or 2 with one line on stderr."""
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) > 2 or any(a.startswith("-") for a in args):
        print(USAGE, file=sys.stderr)
        return 0 if args in (["-h"], ["--help"]) else 2
    folder = Path(args[0]) if args else RESULTS_DIR
    out = Path(args[1]) if len(args) > 1 else OUT
    try:
        path = write_page(folder, out)
    except DkmpcError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {path} from {folder}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
