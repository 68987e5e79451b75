"""Where a command may write: never over its own inputs, never over an earlier run unless ``--force``.

A command declares its output (a file, or a folder and the file patterns it
writes there) and its inputs. :func:`claim_output` runs before any work and
refuses, in one line: an input that is not a regular file or folder (a FIFO
would hang the reader); an output that is one of the inputs, or a folder
holding one of them among what it would write; a file where a folder is
expected and the reverse; an output that cannot be written; and an existing
output unless ``force``. A folder is opened as a locked
:class:`~dkmpc.fileio.RunFolder`: a second run into it is refused, and with
``force`` only the files its manifest lists are replaced, just before the new
run's first write. Every file is then written atomically (:mod:`dkmpc.fileio`).
"""

from __future__ import annotations

import os
import stat
import sys
from collections.abc import Sequence
from pathlib import Path

from dkmpc.fileio import OutputError, lies_where_written, open_run_folder


def _same(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def check_inputs(inputs: Sequence[Path]) -> None:
    """Refuse an existing input that is neither a regular file nor a folder (a FIFO, a device, a socket).

    A missing input is left to its reader, whose message says what it expected.
    """
    for src in inputs:
        try:
            mode = os.stat(src).st_mode
        except OSError:
            continue
        if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
            raise OutputError(f"{src} is not a regular file or folder; give a file (or folder) to read")


def _writable_parent(out: Path, flag: str) -> None:
    """Refuse a file output whose folder cannot be created or written (probed with a file of its own)."""
    for parent in [out.parent, *out.parent.parents]:
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"{flag} {out} cannot be written: {parent} is a file, not a folder")
            break
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        probe = out.parent / f".{out.name}.{os.getpid()}.probe"
        probe.touch(exist_ok=False)
        probe.unlink()
    except OSError as exc:
        raise OutputError(f"{flag} {out} cannot be written ({exc.strerror or exc})") from None


def claim_output(
    path: str | os.PathLike,
    *,
    inputs: Sequence[str | os.PathLike | None] = (),
    force: bool = False,
    folder_patterns: Sequence[str] | None = None,
    flag: str = "--out",
) -> Path:
    """Check (and for a folder, lock) an output before anything is computed; nothing is removed yet.

    Args:
        path: the output file, or folder when ``folder_patterns`` is given.
        inputs: the command's input files and folders (``None`` entries are skipped).
        force: allow replacing an earlier run's output.
        folder_patterns: glob patterns (relative to the folder) of what the command writes there.
        flag: the option that named the output, for the messages.

    Returns:
        The output path.

    Raises:
        OutputError: see the module docstring.
    """
    out = Path(path)
    ins = [Path(p) for p in inputs if p is not None]
    check_inputs(ins)
    for src in ins:
        if _same(out, src) or out.resolve() == src.resolve():
            raise OutputError(f"{flag} {out} is one of this command's inputs; refusing to overwrite it")
    if folder_patterns is None:
        if out.is_dir():
            raise OutputError(f"{flag} {out} is a folder; expected a file name")
        if out.exists() and not force:
            raise OutputError(f"{flag} {out} exists; give --force to replace it")
        _writable_parent(out, flag)
        return out
    if out.exists() and not out.is_dir():
        raise OutputError(f"{flag} {out} is a file; expected a folder")
    for src in ins:
        if src.exists() and (src.resolve() == out.resolve() or out.resolve() in src.resolve().parents):
            rel = src.resolve().relative_to(out.resolve()).as_posix() if src.resolve() != out.resolve() else "."
            if rel == "." or lies_where_written(rel, folder_patterns):
                raise OutputError(f"{flag} {out} holds this command's input {src}; refusing to overwrite it")
    folder = open_run_folder(out, folder_patterns, force=force, flag=flag)
    if folder.took_over:
        note = f"note: {flag} {out} was left locked by a run that ended early ({folder.took_over}); taken over"
        print(note, file=sys.stderr)
    return out
