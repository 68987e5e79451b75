"""Worker processes that end with the command that started them.

A pool's workers block on their task queue; when the command is killed
(``SIGKILL`` gives it no chance to stop them) they would wait for work that
never comes. :func:`die_with` makes a worker end itself as soon as that command
is gone: on Linux the kernel sends it ``SIGKILL`` when its parent dies
(``PR_SET_PDEATHSIG``), and everywhere a watcher thread checks every
``period_s`` that the command still exists.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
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
