"""The result files behind docs/RESULTS.md: one JSON file per measurement, with its machine and command.

A result file (``docs/results/<name>.json``) is what one command measured, slimmed to its summary
numbers (:func:`slim`: no per-step arrays or figures), with what produced it and where::

    {"format": "dkmpc-results", "version": 1, "kind": "demo", "title": "...",
     "command": "dkmpc demo --out /tmp/res-demo --force", "wall_s": 95.2,
     "machine": {"date": "2026-12-25T04:30:27Z", "cpu": "AMD EPYC", "vector_extensions": [...],
                 "cores": 2, "load_average": [0.71, 0.75, 0.93], "python": "3.11.7", ...},
     "results": {...}}

``machine`` is :func:`dkmpc.machine.machine_facts` as the producing command took it when it started
(the benchmarks, ``dkmpc demo`` and ``dkmpc export --verify`` record it themselves).
``benchmarks/measure_results.py`` writes these files; :mod:`dkmpc.experiments.results_doc` renders them.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from dkmpc.errors import DkmpcError

FORMAT = "dkmpc-results"
VERSION = 1
#: The kinds of result, in the order of the page, with the title a file of that kind gets by default.
KINDS = {
    "demo": "Headline: dkmpc demo",
    "learning": "Learning on vehicles unlike their profile: dkmpc learning",
    "evaluate": "Open-loop prediction",
    "control_step": "Time per control step",
    "closed_loop_step": "Step time in the closed loop",
    "export_verify": "C export",
    "export_verify_obstacles": "C export with keep-out spheres",
    "batch_plant_step": "Batched plant",
    "plant_step": "Plant step",
    "datagen": "Data generation",
    "train_throughput": "Training throughput",
}
#: Keys :func:`slim` drops wherever they are: figures, per-channel breakdowns, spectra, file lists.
DROP = frozenset(
    {"figures", "eigenvalues", "range_excess", "files", "r2", "rmse", "steady_offset_xyz_m", "statuses", "redrawn"}
)
#: Lists of numbers longer than this are per-step data, not summary numbers: :func:`slim` drops them.
MAX_LIST = 64
#: Significant digits :func:`slim` keeps of a float.
DIGITS = 6


class ResultsError(DkmpcError):
    """A result file is missing, not JSON, or lacks what its kind needs."""


@dataclass(frozen=True)
class Result:
    """One result file: its path, and its parsed content."""

    path: Path
    data: dict

    @property
    def kind(self) -> str:
        return self.data["kind"]

    @property
    def title(self) -> str:
        return self.data.get("title") or KINDS[self.kind]

    @property
    def machine(self) -> dict:
        return self.data["machine"]

    @property
    def results(self) -> dict:
        return self.data["results"]


def _round(v: float) -> float | None:
    if not math.isfinite(v):
        return None
    return float(f"{v:.{DIGITS}g}")


def slim(obj, key: str = ""):
    """``obj`` without :data:`DROP` keys and lists over :data:`MAX_LIST` items, floats to :data:`DIGITS` digits."""
    if isinstance(obj, dict):
        return {str(k): slim(v, str(k)) for k, v in obj.items() if k not in DROP and not _long(v)}
    if isinstance(obj, (list, tuple)):
        return [slim(v, key) for v in obj]
    if isinstance(obj, bool) or obj is None or isinstance(obj, (int, str)):
        return obj
    if isinstance(obj, float):
        return _round(obj)
    return str(obj)


def _long(v) -> bool:
    """A per-step series: a list of over :data:`MAX_LIST` numbers or lists (a list of rows is kept)."""
    return isinstance(v, (list, tuple)) and len(v) > MAX_LIST and not all(isinstance(x, dict) for x in v)


def make_result(
    kind: str,
    produced: dict,
    command: str,
    *,
    machine: dict | None = None,
    wall_s: float | None = None,
    title: str | None = None,
    source: dict | None = None,
) -> dict:
    """The result file of ``produced`` (a command's JSON output), slimmed.

    Args:
        kind: one of :data:`KINDS`.
        produced: the command's JSON; its ``"machine"`` (where it has one) is the file's machine.
        command: the command line that reproduces it.
        machine: the facts to record where ``produced`` has none (taken before the command started).
        wall_s: the command's wall time [s].
        title: the section's heading (default: the kind's).
        source: the code measured: ``{"commit": "<git hash>", "dirty": <uncommitted changes?>}``.

    Raises:
        ResultsError: an unknown kind, or no machine facts.
    """
    if kind not in KINDS:
        raise ResultsError(f"unknown result kind {kind!r}; expected one of {', '.join(KINDS)}")
    facts = produced.get("machine") or machine
    if not facts:
        raise ResultsError(f"{kind}: no machine facts (the command's JSON has no 'machine' and none was given)")
    out = {"format": FORMAT, "version": VERSION, "kind": kind, "title": title or KINDS[kind], "command": command}
    out["wall_s"] = None if wall_s is None else round(wall_s, 1)
    if source:
        out["source"] = source
    out["machine"] = slim(facts)
    out["results"] = slim({k: v for k, v in produced.items() if k != "machine"})
    return out


def dumps(result: dict) -> str:
    """A result file's text: indented, keys in the order given, one final newline."""
    return json.dumps(result, indent=1, ensure_ascii=False) + "\n"


def _check(path: Path, data) -> Result:
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ResultsError(f'{path}: not a dkmpc result file (expected an object with "format": "{FORMAT}")')
    if data.get("version") != VERSION:
        raise ResultsError(f"{path}: result file version {data.get('version')!r}; this dkmpc reads {VERSION}")
    if data.get("kind") not in KINDS:
        raise ResultsError(f"{path}: unknown kind {data.get('kind')!r}; expected one of {', '.join(KINDS)}")
    m = data.get("machine")
    if not isinstance(m, dict) or not m.get("date") or not m.get("cpu"):
        raise ResultsError(f'{path}: "machine" must name at least the date and the CPU')
    if not isinstance(data.get("command"), str) or not data["command"]:
        raise ResultsError(f'{path}: "command" must be the command line that produced it')
    if not isinstance(data.get("results"), dict):
        raise ResultsError(f'{path}: "results" must be an object')
    return Result(path, data)


def load_result(path: str | Path) -> Result:
    """One result file, checked (:class:`ResultsError` with its name and the reason otherwise)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ResultsError(f"{path}: cannot be read ({exc})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ResultsError(f"{path}: not JSON ({exc.msg} at line {exc.lineno}, column {exc.colno})") from None
    return _check(path, data)


def load_results(folder: str | Path) -> list[Result]:
    """Every ``*.json`` of ``folder``, checked, in the page's order: by kind (:data:`KINDS`), then file name.

    Raises:
        ResultsError: no such folder, no result file in it, or a file that is not a result file.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ResultsError(f"{folder}: no such folder of result files")
    paths = sorted(folder.glob("*.json"))
    if not paths:
        raise ResultsError(f"{folder}: holds no result file (*.json)")
    order = {k: i for i, k in enumerate(KINDS)}
    results = [load_result(p) for p in paths]
    return sorted(results, key=lambda r: (order[r.kind], r.path.name))
