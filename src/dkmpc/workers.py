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
from pathlib import Path

_PR_SET_PDEATHSIG = 1


def alive(pid: int) -> bool:
    """Whether a process ``pid`` runs (one this user may not signal counts; a zombie does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # Linux: an ended process that nobody has reaped yet is still listed, in state Z
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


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


_REAPER = """
import os, signal, sys, time
command, period, roots = int(sys.argv[1]), float(sys.argv[2]), {int(a) for a in sys.argv[3:]}

def stat(pid):
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None

def start(pid):
    fields = stat(pid)
    return fields[19] if fields else None  # start time since boot: tells a reused pid apart

def running(pid):
    fields = stat(pid)
    return fields is not None and fields[0] != "Z"

def tree():
    parent = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            fields = stat(name)
            if fields:
                parent[int(name)] = int(fields[1])
    found, frontier = set(), set(roots)
    while frontier:
        found |= frontier
        frontier = {p for p, pp in parent.items() if pp in frontier and p not in found and p != os.getpid()}
    return found

seen = {}
while running(command):
    for pid in tree():
        seen.setdefault(pid, start(pid))
    time.sleep(period)
for pid, t in seen.items():
    if t is not None and start(pid) == t:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
"""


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
    roots = _descendants(pid)
    return subprocess.Popen(
        [sys.executable, "-c", _REAPER, str(pid), str(period_s), *map(str, sorted(roots))],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # not in the command's process group: a signal to the group leaves it
    )


def _descendants(pid: int) -> set[int]:
    """The processes below ``pid`` now (children, theirs, ...), from ``/proc``."""
    parent = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/stat") as fh:
                    parent[int(name)] = int(fh.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                pass
    found: set[int] = set()
    frontier = {pid}
    while frontier:
        frontier = {p for p, pp in parent.items() if pp in frontier and p not in found}
        found |= frontier
    return found
