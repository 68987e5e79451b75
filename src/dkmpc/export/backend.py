"""The compiled backend: a DK-MPC pilot flown through its exported C step, built once per pilot.

The Python pilot (:func:`~dkmpc.control.presets.preset_pilot`: DK-MPC and the integral action, the
disturbance observer and the rotor feed-forward around it) stays the reference; where a C compiler and
DAQP's C sources are at hand, :func:`compiled_pilot` exports it (:func:`~dkmpc.export.c_export.export_c`),
builds ``libdkmpc.so`` with the host's flags into the cache and returns the same pilot with its controller
in C (:class:`~dkmpc.export.c_controller.CController`, which runs the rotor observer itself).

The cache folder is ``<cache>/pilots/<hash>``, the hash of the numbers, the sources, the flags, the compiler
and the CPU: a second pilot with the same numbers on the same kind of CPU loads the library built before, and
a home shared by a cluster of other CPUs gets one build per CPU kind (``-march=native``). DAQP's objects are
compiled once per compiler, target and CPU kind and reused by every build (its flags do not depend on the
pilot), so a new pilot costs the compilation of its own two files. The cache keeps the :data:`KEEP_PILOTS`
most recently used pilots.

``DKMPC_BACKEND`` picks: ``auto`` (default: C where it can be built and covers the pilot, else Python),
``c`` (C or an error), ``python`` (the reference). Not covered, so flown in Python: an estimator other than
the rotor observer (measured rotor speeds), obstacles given to a pilot without obstacle slots, and what the
export refuses (:func:`~dkmpc.export.c_export.controller_arrays`). The C step takes at most the slots of
its pilot's ``max_obstacles`` (the ``obstacles`` preset's 3) and refuses more.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from dkmpc.control.base import Pilot, StateOnly
from dkmpc.control.estimators import RotorObserver
from dkmpc.control.presets import pilot_layers
from dkmpc.errors import ConfigError
from dkmpc.export.c_controller import CController
from dkmpc.export.c_export import TEMPLATES, controller_arrays, export_c
from dkmpc.export.daqp_source import DAQP_VERSION, ExportError, cache_dir, daqp_sources
from dkmpc.export.verify import build, compiler, host_cflags
from dkmpc.machine import cpu_identity

#: The environment variable that picks the backend, and its values.
BACKEND_ENV = "DKMPC_BACKEND"
BACKENDS = ("auto", "c", "python")
#: Pilots kept in the cache (about 0.3 MB each): a new build removes the least recently used beyond these.
KEEP_PILOTS = 200


@dataclass(frozen=True)
class Backend:
    """Which backend flies a pilot and why.

    Attributes:
        name: ``"c"`` (the exported step, through ctypes) or ``"python"`` (the NumPy reference).
        reason: one line: what was built or loaded, or what kept the pilot in Python.
        library: the loaded ``libdkmpc.so`` (``None`` in Python).
    """

    name: str
    reason: str
    library: str | None = None


def backend_mode(value: str | None = None) -> str:
    """``value``, else ``$DKMPC_BACKEND``, else ``"auto"``, checked.

    Raises:
        ConfigError: not one of :data:`BACKENDS`.
    """
    mode = (value or os.environ.get(BACKEND_ENV) or "auto").strip().lower()
    if mode not in BACKENDS:
        raise ConfigError(f"{BACKEND_ENV}={mode!r}; expected one of {', '.join(BACKENDS)}")
    return mode


@functools.lru_cache(maxsize=8)
def _host_flags(cflags_env: str | None, cc: str | None) -> str | None:
    """:func:`~dkmpc.export.verify.host_cflags`, probed once per ``$CFLAGS`` and compiler (a probe runs the
    compiler)."""
    return host_cflags()


def _not_covered(pilot: Pilot) -> str | None:
    """Why the C step cannot fly ``pilot`` (``None``: it can, as far as the pilot's parts go)."""
    try:
        pilot_layers(pilot.controller)
    except ConfigError as exc:
        return str(exc)
    if not isinstance(pilot.estimator, (RotorObserver, StateOnly)):
        return f"the C step runs its own rotor observer; this pilot's estimator is {type(pilot.estimator).__name__}"
    return None


def _digest(consts: dict, arrays: dict, flags: str) -> str:
    """A hash of everything a build depends on: the numbers, the step's sources, DAQP's release, the flags."""
    h = hashlib.sha256()
    h.update(json.dumps(consts, sort_keys=True, default=str).encode())
    for name in sorted(arrays):
        values, ctype = arrays[name]
        h.update(f"{name}:{ctype}:".encode())
        h.update(np.ascontiguousarray(values, dtype=float).tobytes())
    src = resources.files("dkmpc.export") / "csrc"
    for name in TEMPLATES:
        h.update((src / name).read_bytes())
    h.update(f"{DAQP_VERSION}|{flags}|{compiler()}|{cpu_identity()}".encode())  # -march=native: this CPU's build
    return h.hexdigest()[:20]


_DAQP_FAILED: list[str] = []  # why this process could not get DAQP's sources (tried once, not per pilot)


def _daqp_root() -> Path:
    """DAQP's sources (:func:`~dkmpc.export.daqp_source.daqp_sources`, fetched once); a failed fetch is not tried
    again in this process (offline, each pilot would wait for pip).

    Raises:
        ExportError: they are not in the cache and could not be fetched.
    """
    if _DAQP_FAILED:
        raise ExportError(_DAQP_FAILED[0])
    try:
        return daqp_sources()
    except ExportError as exc:
        _DAQP_FAILED.append(str(exc))
        raise


def _daqp_objects(flags: str) -> Path:
    """Where DAQP's compiled objects are kept for reuse: per DAQP release, compiler, the target ``flags`` name
    (the Makefile compiles DAQP for the controller's ``-march``) and CPU (``-march=native``: this kind's)."""
    arch = " ".join(f for f in flags.split() if f.startswith(("-march=", "-mcpu=", "-mtune=")))
    tag = hashlib.sha256(f"{DAQP_VERSION}|{compiler()}|{arch}|{cpu_identity()}".encode()).hexdigest()[:12]
    return cache_dir() / "daqp-objects" / tag


def _build(controller, motor_tau_s: float, folder: Path, flags: str) -> Path:
    """Export and build into ``folder`` (atomically: a half-built folder never stays); its ``libdkmpc.so``."""
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=".build-"))
    try:
        export_c(controller, motor_tau_s, tmp, _daqp_root())
        objects = _daqp_objects(flags)
        if objects.is_dir():  # copied after the sources: newer, so make leaves them
            for o in objects.glob("*.o"):
                shutil.copy(o, tmp / "daqp" / "src" / o.name)
        build(tmp, "libdkmpc.so", cflags=flags)  # the flags the cache key holds, not probed again
        if not objects.is_dir():
            keep = Path(tempfile.mkdtemp(dir=cache_dir(), prefix=".daqp-"))
            for o in (tmp / "daqp" / "src").glob("*.o"):
                shutil.copy(o, keep / o.name)
            objects.parent.mkdir(parents=True, exist_ok=True)
            try:
                keep.rename(objects)
            except OSError:  # another process kept them first
                shutil.rmtree(keep, ignore_errors=True)
        for f in sorted(tmp.rglob("*"), reverse=True):  # keep the library and what it is: the sources can be
            if f.is_file() and f.name not in ("libdkmpc.so", "export.json", "dkmpc_params.h"):  # exported again
                f.unlink()
            elif f.is_dir() and not any(f.iterdir()):
                f.rmdir()
        try:
            tmp.rename(folder)
        except OSError:  # another process built the same pilot first: use that one
            shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return folder / "libdkmpc.so"


def prune_pilots(folder: Path, keep: int) -> list[Path]:
    """Remove all but the ``keep`` most recently used pilot builds in ``folder`` (a folder's time: its build or
    its last load); returns what was removed. Builds in progress (``.build-*``) are left alone."""
    builds = [p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")]
    builds.sort(key=lambda p: p.stat().st_mtime, reverse=True)
    removed = builds[keep:]
    for p in removed:
        shutil.rmtree(p, ignore_errors=True)
    return removed


def compiled_pilot(
    pilot: Pilot, motor_tau_s: float, mode: str | None = None, *, obstacles: bool = False
) -> tuple[Pilot, Backend]:
    """``pilot`` with its controller in C where the backend is C (module docstring), else ``pilot`` itself.

    Args:
        pilot: a DK-MPC pilot (:func:`~dkmpc.control.presets.preset_pilot`); used as it is, not changed.
        motor_tau_s: its rotor observer's motor time constant [s] (the C step runs the observer itself).
        mode: ``"auto"``, ``"c"`` or ``"python"`` (default: ``$DKMPC_BACKEND``, else ``"auto"``).
        obstacles: the pilot will be given obstacles: the C step takes them in the slots of the pilot's
            ``max_obstacles`` (a pilot without slots stays in Python, which builds its QPs for any count).

    Returns:
        The pilot flown, and which backend and why.

    Raises:
        ExportError: ``mode="c"`` and the C step cannot be built or does not cover the pilot.
        ConfigError: an unknown mode.
    """
    mode = backend_mode(mode)
    if mode == "python":
        return pilot, Backend("python", f"{BACKEND_ENV}=python")
    try:
        why = _not_covered(pilot)
        if why is None and obstacles and pilot_layers(pilot.controller).mpc.config.max_obstacles == 0:
            why = "the pilot will be given obstacles but has no obstacle slots (the obstacles preset has them)"
        if why is not None:
            raise ExportError(why)
        flags = _host_flags(os.environ.get("CFLAGS"), compiler())
        if compiler() is None or shutil.which("make") is None or flags is None:
            raise ExportError("no C compiler and make on this machine")
        consts, arrays = controller_arrays(pilot.controller, motor_tau_s)
        folder = cache_dir() / "pilots" / _digest(consts, arrays, flags)
        lib = folder / "libdkmpc.so"
        built = not lib.is_file()
        if built:
            lib = _build(pilot.controller, motor_tau_s, folder, flags)
            prune_pilots(folder.parent, KEEP_PILOTS)
        else:
            os.utime(folder)  # used now: the pruning keeps the recently used
        ctrl = CController(lib, float(pilot_layers(pilot.controller).mpc.dt_s))
    except (ExportError, OSError) as exc:  # OSError: a cache folder that cannot be written, say
        if mode == "c":
            raise ExportError(f"the C backend cannot fly this pilot: {exc}") from None
        return pilot, Backend("python", f"the C step is not used: {exc}")
    flown = Pilot(ctrl, StateOnly(), pilot.training_range, pilot.tilt_limit_rad, backend="c")
    what = "built" if built else "loaded"
    return flown, Backend("c", f"{what} {lib} ({flags})", str(lib))
