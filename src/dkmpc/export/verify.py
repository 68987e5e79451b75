"""``dkmpc export --verify``: build the exported controller and replay recorded flights through C and Python.

The flights (:mod:`dkmpc.export.replay`: raw steps and a fast circle, flown by
the exported preset on the nominal model) give the states and reference
windows; the exported controller (a shared library with the replay driver,
loaded through ctypes) and the Python pilot (``LatentMPC`` and its rotor
observer) each fly them from their own internal state (plan, previous
command, observer, DAQP's working set). Reported: the largest command
difference, both step times (C: the step alone; Python: estimator + compute
+ observer update, as the closed loop calls them), the solver's share and the
heap allocations the C steps made; times are wall clock, with the p99 of the
thread's CPU time beside them (on a shared machine the wall-clock tail is
mostly the time other processes took).
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dkmpc.control.base import Measurement, ObstacleWindow, Pilot
from dkmpc.export.daqp_source import ExportError
from dkmpc.export.replay import RecordedFlight

#: The scenarios ``--verify`` replays (:data:`dkmpc.export.replay.SCENARIOS`); an export with obstacle slots (the
#: ``obstacles`` preset) replays :data:`OBSTACLE_SCENARIOS` after them.
VERIFY_SCENARIOS = ("raw_steps", "fast_circle", "fast_figure_eight", "moving_target", "wind_circle")
OBSTACLE_SCENARIOS = ("avoid_crossing", "avoid_head_on")
#: Rounds of the timed replays (C and Python, in turn): each time the report gives is
#: the median over the rounds of that round's number, so a slow phase of a shared machine moves one
#: round, not the ratio.
VERIFY_ROUNDS = 5
#: The report's timing numbers (the rest, but for ``python_over_c``, is the same in every round: the
#: controllers are deterministic).
TIMING_KEYS = (
    "c_median_us",
    "c_p99_us",
    "c_max_us",
    "c_median_unconstrained_us",
    "c_median_qp_us",
    "python_median_us",
    "python_p99_us",
    "python_max_us",
    "c_cpu_p99_us",
    "python_cpu_p99_us",
)
#: The C controller's statuses, as the Python ones.
C_STATUS = {0: "ok", 1: "fallback_shifted_plan", 2: "fallback_hover"}


def compiler() -> str | None:
    """The C compiler a build uses: ``$CC``, else ``cc`` or ``gcc`` on the path (``None``: none found)."""
    cc = os.environ.get("CC")
    if cc and shutil.which(cc):
        return cc
    return shutil.which("cc") or shutil.which("gcc")


#: The flags of a build tuned for the machine it runs on (``build(host_tuned=True)``): the exported
#: Makefile's own flags stay portable, for the target.
HOST_CFLAGS = "-std=c99 -O3 -march=native -ffp-contract=fast -Wall"
#: Tried first: x86 compilers keep to 256-bit vectors on AVX-512 machines unless asked (the C step's panels
#: are 512-bit vectors; docs/CONTROL.md, 8).
HOST_CFLAGS_WIDE = HOST_CFLAGS + " -mprefer-vector-width=512"


def host_cflags() -> str | None:
    """The first of :data:`HOST_CFLAGS_WIDE`, :data:`HOST_CFLAGS` the compiler takes, else ``None``;
    ``$CFLAGS`` wins where it is set."""
    if os.environ.get("CFLAGS"):
        return os.environ["CFLAGS"]
    cc = compiler()
    if cc is None:
        return None
    for flags in (HOST_CFLAGS_WIDE, HOST_CFLAGS):
        try:
            probe = subprocess.run(
                [cc, *flags.split(), "-Werror", "-c", "-x", "c", "-o", os.devnull, "-"],
                input=b"int dkmpc_probe;\n",
                capture_output=True,
                timeout=30,
            )
        except (OSError, subprocess.TimeoutExpired):
            return None
        if probe.returncode == 0:
            return flags
    return None


def make_cflags(out_dir: str | Path) -> str | None:
    """The C flags the export's Makefile builds with here (its host-tuned default, or ``$CFLAGS``)."""
    make = shutil.which("make")
    if make is None:
        return None
    cmd = [make, "-s", "-C", str(out_dir), f"CC={compiler() or 'cc'}", "flags"]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    return run.stdout.strip() if run.returncode == 0 else None


def build(
    out_dir: str | Path,
    target: str = "replay",
    timeout_s: float = 600.0,
    host_tuned: bool = False,
    cflags: str | None = None,
) -> Path:
    """``make <target>`` in an export folder (``replay``: ``libdkmpc_replay.so``); returns what it built.

    With ``host_tuned`` the controller is compiled with :func:`host_cflags` (for timing it on this machine,
    as ``dkmpc export --verify`` and the benchmark do), with ``cflags`` with those (probed already);
    otherwise with the Makefile's portable flags.

    Raises:
        ExportError: no compiler or make, or the build failed (its last lines in the message).
    """
    cc, make = compiler(), shutil.which("make")
    if cc is None or make is None:
        raise ExportError(f"building the export needs a C compiler and make; found cc={cc}, make={make}")
    out = Path(out_dir)
    jobs = str(max(1, min(4, os.cpu_count() or 1)))
    flags = cflags or (host_cflags() if host_tuned else None)
    extra = [f"CFLAGS={flags}"] if flags else []
    run_make([make, "-C", str(out), "-j", jobs, f"CC={cc}", *extra, target], f"building {out}", timeout_s)
    return out / ("libdkmpc_replay.so" if target == "replay" else target)


def run_make(cmd: list[str], what: str, timeout_s: float) -> None:
    """Run a ``make`` command line.

    Raises:
        ExportError: it failed: ``"<what> failed: "`` and its last three lines of output.
    """
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    if run.returncode != 0:
        tail = " | ".join((run.stderr or run.stdout).strip().splitlines()[-3:])
        raise ExportError(f"{what} failed: {tail}")


def stack_flights(flights: list[RecordedFlight], horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """``(xs (T, 12), refs (T, H+1, 12))``: the flights' steps back to back, their windows cut to ``horizon``."""
    xs = np.concatenate([f.x for f in flights])
    refs = np.concatenate([f.refs[:, : horizon + 1] for f in flights])
    return np.ascontiguousarray(xs), np.ascontiguousarray(refs)


def verify_scenarios(obstacle_slots: int) -> tuple[str, ...]:
    """The scenarios ``--verify`` replays for an export with ``obstacle_slots`` keep-out slots."""
    return VERIFY_SCENARIOS + (OBSTACLE_SCENARIOS if obstacle_slots > 0 else ())


@dataclass(frozen=True)
class StepObstacles:
    """The keep-out spheres of stacked replay steps, padded to ``S`` slots.

    Attributes:
        counts: ``(T,)`` the spheres of each step (0: none).
        centers_m: ``(T, H+1, S, 3)`` their centres [m] (a step's first ``counts[k]`` slots).
        radii_m: ``(T, S)`` their radii [m].
    """

    counts: np.ndarray
    centers_m: np.ndarray
    radii_m: np.ndarray

    def window(self, k: int) -> ObstacleWindow | None:
        """Step ``k``'s obstacle window, or ``None`` without spheres."""
        m = int(self.counts[k])
        return ObstacleWindow(self.centers_m[k, :, :m], self.radii_m[k, :m]) if m else None


def stack_obstacles(flights: list[RecordedFlight], horizon: int) -> StepObstacles | None:
    """The obstacles of :func:`stack_flights`'s steps (``None`` where no flight has any)."""
    if all(f.centers_m is None for f in flights):
        return None
    slots = max(1, *(0 if f.radii_m is None else f.radii_m.size for f in flights))
    T = sum(f.steps for f in flights)
    counts, centers, radii = np.zeros(T, np.intc), np.zeros((T, horizon + 1, slots, 3)), np.zeros((T, slots))
    k = 0
    for f in flights:
        if f.centers_m is not None and f.radii_m is not None:
            m = f.radii_m.size
            counts[k : k + f.steps] = m
            centers[k : k + f.steps, :, :m] = f.centers_m[:, : horizon + 1]
            radii[k : k + f.steps, :m] = f.radii_m
        k += f.steps
    return StepObstacles(counts, centers, radii)


def replay_c(
    library: str | Path, xs: np.ndarray, refs: np.ndarray, obstacles: StepObstacles | None = None
) -> dict[str, np.ndarray | int]:
    """Fly ``xs (T, 12)``, ``refs (T, H+1, 12)`` (and ``obstacles``) through the built controller; commands,
    statuses, times, iterations.

    The flights are replayed back to back through one controller (one plan, one observer), as Python does.

    Raises:
        ExportError: a library of another horizon, a failed set-up, or more spheres than its slots.
    """
    lib = ctypes.CDLL(str(Path(library).resolve()))
    H = int(lib.dkmpc_horizon())
    if refs.shape[1] != H + 1:
        raise ExportError(f"the library was built for H = {H}; the windows have {refs.shape[1]} rows")
    T = xs.shape[0]
    us, times, cpu = np.zeros((T, 4)), np.zeros(T), np.zeros(T)
    status, iters = np.zeros(T, dtype=np.intc), np.zeros(T, dtype=np.intc)
    allocs = ctypes.c_long(0)
    dp, ip = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)
    lib.dkmpc_replay.argtypes = [ctypes.c_int, dp, dp, ip, dp, dp, dp, ip, dp, dp, ip, ctypes.POINTER(ctypes.c_long)]
    counts = centers = radii = None
    if obstacles is not None:
        lib.dkmpc_obstacle_slots.restype = ctypes.c_int
        slots = max(1, int(lib.dkmpc_obstacle_slots()))
        if int(obstacles.counts.max()) > int(lib.dkmpc_obstacle_slots()):
            raise ExportError(f"the replay has up to {int(obstacles.counts.max())} obstacles; the export takes {slots}")
        counts = np.ascontiguousarray(obstacles.counts, dtype=np.intc)
        centers, radii = np.zeros((T, (H + 1) * slots * 3)), np.zeros((T, slots))
        for k in np.flatnonzero(counts):  # each step's spheres packed: (H+1) x m x 3 at the start of its stride
            m = int(counts[k])
            centers[k, : (H + 1) * m * 3] = obstacles.centers_m[k, : H + 1, :m].reshape(-1)
            radii[k, :m] = obstacles.radii_m[k, :m]
    flag = lib.dkmpc_replay(
        T,
        xs.ctypes.data_as(dp),
        refs.ctypes.data_as(dp),
        None if counts is None else counts.ctypes.data_as(ip),
        None if centers is None else centers.ctypes.data_as(dp),
        None if radii is None else radii.ctypes.data_as(dp),
        us.ctypes.data_as(dp),
        status.ctypes.data_as(ip),
        times.ctypes.data_as(dp),
        cpu.ctypes.data_as(dp),
        iters.ctypes.data_as(ip),
        ctypes.byref(allocs),
    )
    if flag < 0:
        raise ExportError(f"the exported controller's set-up failed (DAQP exit flag {flag})")
    return {
        "u": us,
        "status": status,
        "times_s": times,
        "cpu_s": cpu,
        "iterations": iters,
        "allocations": int(allocs.value),
    }


def write_replay_steps(path: str | Path, xs: np.ndarray, refs: np.ndarray, obstacles: StepObstacles | None) -> Path:
    """Write the steps for ``replay_main`` (an export's program that replays them on the target; the format in
    ``csrc/replay_main.c``), little-endian."""
    T, H1 = xs.shape[0], refs.shape[1]
    slots = 1 if obstacles is None else max(1, obstacles.radii_m.shape[1])
    le = np.dtype("<f8")
    with open(path, "wb") as f:
        f.write(np.array([T, H1 - 1, slots], dtype="<i4").tobytes())
        for k in range(T):
            m = 0 if obstacles is None else int(obstacles.counts[k])
            centers, radii = np.zeros(H1 * slots * 3), np.zeros(slots)
            if m and obstacles is not None:
                centers[: H1 * m * 3] = obstacles.centers_m[k, :H1, :m].reshape(-1)
                radii[:m] = obstacles.radii_m[k, :m]
            f.write(np.asarray(xs[k], le).tobytes() + np.asarray(refs[k], le).tobytes())
            f.write(np.array([m], "<i4").tobytes() + centers.astype(le).tobytes() + radii.astype(le).tobytes())
    return Path(path)


def read_replay_commands(path: str | Path, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """``(commands (T, 4) [rad/s], statuses (T,))`` that ``replay_main`` wrote.

    Raises:
        ExportError: a file of another length.
    """
    raw = Path(path).read_bytes()
    rec = np.dtype([("u", "<f8", (4,)), ("status", "<i4")])
    if len(raw) != steps * rec.itemsize:
        raise ExportError(f"{path}: {len(raw)} bytes; expected {steps} steps of {rec.itemsize}")
    out = np.frombuffer(raw, dtype=rec)
    return out["u"].astype(float), out["status"].astype(int)


def replay_python(
    pilot: Pilot, xs: np.ndarray, refs: np.ndarray, obstacles: StepObstacles | None = None
) -> dict[str, np.ndarray | list]:
    """The same replay through the Python pilot: commands, statuses and times (estimator + compute + update)."""
    ctrl, est = pilot.controller, pilot.estimator
    ctrl.reset()
    est.reset()
    us, times, cpu, status = np.zeros((xs.shape[0], 4)), np.zeros(xs.shape[0]), np.zeros(xs.shape[0]), []
    for k in range(xs.shape[0]):
        win = None if obstacles is None else obstacles.window(k)
        c0 = time.thread_time()
        t0 = time.perf_counter()
        res = ctrl.compute(est.estimate(Measurement(xs[k])), refs[k], win)
        est.update(res.u)
        times[k] = time.perf_counter() - t0
        cpu[k] = time.thread_time() - c0
        us[k] = res.u
        status.append(str(res.status))
    return {"u": us, "status": status, "times_s": times, "cpu_s": cpu}


def compare(c: dict, py: dict, u_min: np.ndarray, u_max: np.ndarray, warmup: int = 20) -> dict:
    """The verify report of two replays of the same steps (times without the first ``warmup`` steps)."""
    diff = np.abs(np.asarray(c["u"]) - np.asarray(py["u"]))
    span = float(np.max(np.asarray(u_max) - np.asarray(u_min)))
    tc, tp = np.asarray(c["times_s"])[warmup:] * 1e6, np.asarray(py["times_s"])[warmup:] * 1e6
    c_status = [C_STATUS.get(int(s), str(s)) for s in c["status"]]
    iters = np.asarray(c["iterations"])
    qp = iters[warmup:] > 0
    tcu, tcq = tc[~qp], tc[qp]
    return {
        "states": int(diff.shape[0]),
        "max_abs_diff_rad_s": float(diff.max()),
        "max_rel_diff": float(diff.max() / span),
        "command_range_rad_s": span,
        "status_mismatches": int(sum(a != b for a, b in zip(c_status, py["status"]))),
        "qp_steps": int((iters > 0).sum()),
        "qp_iterations_max": int(iters.max()) if iters.size else 0,
        "fallback_steps": int(sum(s != "ok" for s in c_status)),
        "c_median_us": float(np.median(tc)),
        "c_p99_us": float(np.percentile(tc, 99)),
        "c_max_us": float(tc.max()),
        "c_median_unconstrained_us": float(np.median(tcu)) if tcu.size else None,
        "c_median_qp_us": float(np.median(tcq)) if tcq.size else None,
        "python_median_us": float(np.median(tp)),
        "python_p99_us": float(np.percentile(tp, 99)),
        "python_max_us": float(tp.max()),
        "python_over_c": float(np.median(tp) / np.median(tc)),
        "c_cpu_p99_us": float(np.percentile(np.asarray(c["cpu_s"])[warmup:] * 1e6, 99)),
        "python_cpu_p99_us": float(np.percentile(np.asarray(py["cpu_s"])[warmup:] * 1e6, 99)),
        "step_heap_allocations": int(c["allocations"]),
    }


#: The largest command difference between the C step and the Python pilot ``--verify`` accepts [rad/s].
MAX_DIFF_RAD_S = 1e-6


def disagreements(report: dict) -> list[str]:
    """What a verify report (:func:`over_rounds`) says the C step got wrong: one line per breach of
    :data:`MAX_DIFF_RAD_S` or of the statuses; empty when C and Python agree."""
    lines = []
    if report["max_abs_diff_rad_s"] > MAX_DIFF_RAD_S:
        lines.append(
            f"the C step's commands differ from the Python pilot's by up to {report['max_abs_diff_rad_s']:.3g} rad/s "
            f"(at most {MAX_DIFF_RAD_S:g} accepted) over {report['states']} states"
        )
    if report.get("status_mismatches"):
        lines.append(f"the C step's status differs from the Python pilot's on {report['status_mismatches']} states")
    return lines


def over_rounds(reports: list[dict]) -> dict:
    """One report of several :func:`compare` rounds of the same steps: each timing the median over the rounds
    (``python_over_c`` the ratio of the two medians).

    The rest (differences, statuses, iterations, allocations) must agree between the rounds, or the
    replays were not deterministic: :class:`ExportError`.
    """
    if not reports:
        raise ExportError("no verify rounds to report")
    first = reports[0]
    for r in reports[1:]:
        changed = [k for k in first if k not in (*TIMING_KEYS, "python_over_c") and r[k] != first[k]]
        if changed:
            raise ExportError(f"the verify replays differ between rounds in {changed}: not deterministic")
    out = dict(first)
    for k in TIMING_KEYS:
        vals = [r[k] for r in reports if r[k] is not None]
        out[k] = float(np.median(vals)) if vals else None
    out["python_over_c"] = out["python_median_us"] / out["c_median_us"]
    out["rounds"] = len(reports)
    return out
