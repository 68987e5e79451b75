"""What a measurement ran on, in one place: the date, the CPU and its vector extensions, the load, the versions.

Every timing dkmpc reports (the benchmarks' JSON, ``dkmpc demo``'s ``summary.json``, ``dkmpc export
--verify``) carries :func:`machine_facts` under ``"machine"``, and docs/RESULTS.md heads each of its
tables with :func:`describe` of them: a number without its machine and date says little on CPUs whose
speed differs by 2x between two runs.
"""

from __future__ import annotations

import datetime
import os
import platform
import shlex
import sys
from importlib import metadata
from pathlib import Path

#: The vector extensions named in the facts, widest first (x86: ``/proc/cpuinfo`` flags; ARM: its features).
VECTOR_FLAGS = ("avx512f", "avx512bw", "avx512vl", "avx2", "fma", "sve", "asimd", "neon")
#: How :func:`describe` names the widest of them.
VECTOR_NAMES = {"avx512f": "AVX-512", "avx2": "AVX2", "sve": "SVE", "asimd": "NEON", "neon": "NEON"}


def _cpuinfo(path: str = "/proc/cpuinfo") -> tuple[str | None, list[str]]:
    """``(model name, flags)`` of the first processor in ``path``; ``(None, [])`` where there is none."""
    try:
        text = Path(path).read_text(errors="replace")
    except OSError:
        return None, []
    name, flags = None, []
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip().lower()
        if name is None and key in ("model name", "hardware", "processor") and not value.strip().isdigit():
            name = value.strip() or None
        elif not flags and key in ("flags", "features"):
            flags = value.split()
    return name, flags


def cpu_model(path: str = "/proc/cpuinfo") -> str:
    """The CPU's model name (``/proc/cpuinfo``; elsewhere what :mod:`platform` knows)."""
    name, _ = _cpuinfo(path)
    return name or platform.processor() or platform.machine() or "unknown CPU"


def cpu_identity(path: str = "/proc/cpuinfo") -> str:
    """The CPU as a build tuned for it (``-march=native``) depends on it: the architecture, the model name and
    every feature flag the system lists (two machines with the same identity run each other's native builds)."""
    name, flags = _cpuinfo(path)
    return f"{platform.machine()}|{name or platform.processor()}|{' '.join(sorted(flags))}"


def vector_extensions(path: str = "/proc/cpuinfo") -> list[str]:
    """Those of :data:`VECTOR_FLAGS` the CPU has, in that order (empty where the system does not say)."""
    _, flags = _cpuinfo(path)
    have = set(flags)
    if platform.machine().lower() in ("arm64", "aarch64") and not flags:
        have.add("asimd")  # every 64-bit ARM CPU has Advanced SIMD (macOS has no /proc/cpuinfo)
    return [f for f in VECTOR_FLAGS if f in have]


def _version(package: str) -> str | None:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


def command_line(argv: list[str] | None = None) -> str:
    """The command as typed: ``dkmpc ...`` for the CLI, ``python <script relative to here> ...`` for a script."""
    argv = list(sys.argv if argv is None else argv)
    if not argv:
        return ""
    head = argv[0]
    name = Path(head).name
    if name == "dkmpc" or (name == "__main__.py" and Path(head).parent.name == "dkmpc"):
        first = "dkmpc"
    elif name.endswith(".py"):
        try:
            rel = os.path.relpath(head)
        except ValueError:  # another drive (Windows)
            rel = head
        first = "python " + (rel if not rel.startswith("..") else head)
    else:
        first = head
    return " ".join([first, *(shlex.quote(a) for a in argv[1:])])


def machine_facts(argv: list[str] | None = None) -> dict:
    """The facts of this machine now, for a measurement's JSON.

    Returns:
        ``{"date", "cpu", "vector_extensions", "cores", "cores_usable", "load_average", "os", "python",
        "numpy", "torch", "numba", "dkmpc", "command"}``: the date in ISO 8601 (UTC, seconds), the CPU's model
        name and its vector extensions (:func:`vector_extensions`), the logical cores (all, and those this
        process may use), the 1 / 5 / 15 min load average when called (``None`` where the system has
        none), the versions, and the command line (:func:`command_line`).
    """
    from dkmpc.version import __version__

    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = os.cpu_count()
    try:
        load = [round(v, 2) for v in os.getloadavg()]
    except (AttributeError, OSError):
        load = None
    now = datetime.datetime.now(datetime.UTC).replace(microsecond=0)
    return {
        "date": now.isoformat().replace("+00:00", "Z"),
        "cpu": cpu_model(),
        "vector_extensions": vector_extensions(),
        "cores": os.cpu_count(),
        "cores_usable": usable,
        "load_average": load,
        "os": f"{platform.system()} {platform.release()} {platform.machine()}",
        "python": platform.python_version(),
        "numpy": _version("numpy"),
        "torch": _version("torch"),
        "numba": _version("numba"),
        "dkmpc": __version__,
        "command": command_line(argv),
    }


def widest_vector(facts: dict) -> str | None:
    """The readable name of the widest vector extension in ``facts`` (``"AVX-512"``, ``"AVX2"``, ...)."""
    for flag in facts.get("vector_extensions") or []:
        if flag in VECTOR_NAMES:
            return VECTOR_NAMES[flag]
    return None


def describe(facts: dict) -> str:
    """One line of ``facts``: ``2026-12-25T04:30:00Z, AMD EPYC (AVX-512), 2 cores, load 0.42 / 0.76 / 0.96``."""
    cpu = facts.get("cpu") or "unknown CPU"
    vec = widest_vector(facts)
    cores = facts.get("cores")
    load = facts.get("load_average")
    parts = [
        str(facts.get("date") or "undated"),
        f"{cpu} ({vec})" if vec else f"{cpu} (no AVX2 / AVX-512 / NEON named)",
        f"{cores} cores" if cores else "cores unknown",
        "load " + " / ".join(f"{v:.2f}" for v in load) if load else "load unknown",
    ]
    return ", ".join(parts)


def versions(facts: dict) -> str:
    """``Python 3.11.7, NumPy 2.4.6, torch 2.13.0+cpu, numba 0.63.1`` of ``facts`` (those it names)."""
    names = (("python", "Python"), ("numpy", "NumPy"), ("torch", "torch"), ("numba", "numba"))
    return ", ".join(f"{label} {facts[k]}" for k, label in names if facts.get(k))


def header(facts: dict, cflags: str | None = None) -> str:
    """The line a benchmark prints first: :func:`describe`, :func:`versions`, the CPU's vector flags and,
    where it builds C, the compiler flags."""
    flags = " ".join(facts.get("vector_extensions") or []) or "none named"
    line = f"machine: {describe(facts)}; {versions(facts)}; CPU flags: {flags}"
    return line + (f"; C flags: {cflags}" if cflags else "")
