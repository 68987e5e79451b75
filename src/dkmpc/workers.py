"""Worker processes that end with the command that started them.

A pool's workers block on their task queue; when the command is killed
(``SIGKILL`` gives it no chance to stop them) they would wait for work that
never comes. :func:`die_with` makes a worker end itself as soon as that command
is gone: on Linux the kernel sends it ``SIGKILL`` when its parent dies
(``PR_SET_PDEATHSIG``), and everywhere a watcher thread checks every
``period_s`` that the command still exists.

Processes that are not our workers (a local Ray's agents, which outlive their raylet) are reaped by
:func:`reap_descendants`: a small watcher process that keeps the list of the command's descendants and
kills those still running once the command is gone.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import subprocess
import sys
import threading
import time

_PR_SET_PDEATHSIG = 1


def alive(pid: int) -> bool:
    """Whether a process ``pid`` runs (one this user may not signal counts; a zombie does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    fields = _stat(pid)  # Linux: an ended process that nobody has reaped yet is still listed, in state Z
    return fields is None or fields[0] != "Z"


def die_with(command_pid: int, period_s: float = 0.5) -> None:
    """In a worker: end this process once the process ``command_pid`` (the command) is gone.

    Args:
        command_pid: the command's process id (``os.getpid()`` where the pool is made).
        period_s: how often the watcher looks [s].
    """
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(period_s)
            if not alive(command_pid) or (parent == command_pid and os.getppid() != parent):
                os._exit(1)

    threading.Thread(target=watch, name="dkmpc-die-with-command", daemon=True).start()


def reap_descendants(command_pid: int | None = None, period_s: float = 0.5) -> subprocess.Popen | None:
    """Start a watcher that kills the command's children of now, and theirs, once the command is gone
    (Linux; else nothing).

    Call it right after the processes to watch are started (a local Ray): it takes the command's
    descendants of that moment as its roots, learns their trees every ``period_s`` and, when the
    command has ended (killed or not), kills every process of them that still runs (the same
    process: its start time is checked, so a reused pid is left alone). What the command starts
    later is not its business.

    Returns:
        The watcher process, or ``None`` where there is no ``/proc``.
    """
    if not sys.platform.startswith("linux") or not os.path.isdir("/proc"):
        return None
    pid = os.getpid() if command_pid is None else int(command_pid)
    roots = _descendants({pid})
    return subprocess.Popen(
        [sys.executable, "-m", "dkmpc.workers", str(pid), str(period_s), *map(str, sorted(roots))],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # not in the command's process group: a signal to the group leaves it
    )


def _stat(pid: int | str) -> list[str] | None:
    """The fields of ``/proc/<pid>/stat`` after the command name (state first), or ``None``."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def _start_time(pid: int) -> str | None:
    """A process's start time since boot (tells a reused pid apart), or ``None`` when it is gone."""
    fields = _stat(pid)
    return fields[19] if fields and len(fields) > 19 else None


def _descendants(roots: set[int]) -> set[int]:
    """The processes below ``roots`` now (children, theirs, ...), from ``/proc``; the roots not included."""
    parent = {}
    for name in os.listdir("/proc"):
        fields = _stat(name) if name.isdigit() else None
        if fields and len(fields) > 1:
            parent[int(name)] = int(fields[1])
    found: set[int] = set()
    frontier = set(roots)
    while frontier:
        frontier = {p for p, pp in parent.items() if pp in frontier and p not in found and p not in roots}
        found |= frontier
    return found


def _reap(command: int, period_s: float, roots: set[int]) -> None:
    """The watcher :func:`reap_descendants` starts: learn the roots' trees until ``command`` is gone, then kill
    what of them still runs (checked by start time)."""
    seen: dict[int, str | None] = {}
    me = os.getpid()
    while alive(command):
        for pid in (roots | _descendants(roots)) - {me}:
            seen.setdefault(pid, _start_time(pid))
        time.sleep(period_s)
    for pid, started in seen.items():
        if started is not None and _start_time(pid) == started:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)


if __name__ == "__main__":  # python -m dkmpc.workers COMMAND PERIOD ROOT...
    _reap(int(sys.argv[1]), float(sys.argv[2]), {int(a) for a in sys.argv[3:]})
