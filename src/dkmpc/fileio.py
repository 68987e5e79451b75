"""File output that loses nothing: atomic files, and run folders that are locked and keep a manifest.

Everything dkmpc writes goes to a temporary file beside its destination, which
replaces the destination only once it is complete (``os.replace``); on failure
the temporary file is removed and a :class:`~dkmpc.errors.DkmpcError` names the
destination.

A command that writes into a folder first opens it as a :class:`RunFolder`
(:func:`open_run_folder`): the folder is locked for the run (``.dkmpc.lock``, an
``flock`` that the system drops when the process dies, so a lock left by a
killed run is taken over), and every file the run writes there is listed in
``.dkmpc-manifest.json`` before it is written. A later run with ``force``
removes the files of that list, and only those, just before it writes its own
first file (so a run that fails on its inputs leaves the earlier output as it
was). A file the manifest does not list is never removed or replaced, and
nothing is written or removed through a symbolic link.
"""

from __future__ import annotations

import atexit
import fnmatch
import json
import os
import socket
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, suppress
from pathlib import Path

from dkmpc.errors import DkmpcError

try:
    import fcntl
except ImportError:  # pragma: no cover (not POSIX: folders are not locked)
    fcntl = None

MANIFEST = ".dkmpc-manifest.json"
LOCK = ".dkmpc.lock"
_MANIFEST_FORMAT = "dkmpc-run-folder"


class OutputError(DkmpcError):
    """An output cannot be written where it was asked for."""


class InputError(DkmpcError):
    """An input cannot be read where it was asked for."""


def read_input_text(path: str | os.PathLike, what: str) -> str:
    """The text of the regular file ``path`` (``what`` it is, for the messages); never opens a FIFO or device.

    Raises:
        InputError: no such file, a folder, a FIFO, device or socket, or unreadable text.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such {what}")
    if not path.is_file():
        kind = "a folder" if path.is_dir() else "not a regular file (a FIFO, device or socket)"
        raise InputError(f"{path}: {kind}; expected a {what}")
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not a readable {what} ({exc})") from None


def _tmp_name(path: Path, suffix: str) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.tmp{suffix}")


@contextmanager
def atomic_output(path: str | os.PathLike, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path to write; it replaces ``path`` when the block ends without an error.

    Inside an open :class:`RunFolder` the destination is first entered in its manifest (and an
    earlier run's files are cleared, with ``force``); a file there that no run wrote is refused.

    Args:
        path: the destination file.
        suffix: the temporary file's ending (some writers need the destination's, e.g. ``.npz``).

    Raises:
        OutputError: ``path`` is a folder, a link, a file the run folder does not own, or cannot be written.
    """
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path}: is a folder; expected a file name")
    tmp = _tmp_name(path, suffix)
    folder = _folder_of(path)
    if folder is not None:
        folder.before_write(path, tmp)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        yield tmp
        os.replace(tmp, path)
    except OSError as exc:
        raise OutputError(f"{path}: cannot be written ({exc.strerror or exc})") from None
    finally:
        tmp.unlink(missing_ok=True)
        if folder is not None:
            folder.after_write(tmp)


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically; returns ``path``."""
    with atomic_output(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def copy_file(src: str | os.PathLike, dst: str | os.PathLike) -> Path:
    """Copy the bytes of ``src`` to ``dst`` atomically; returns ``dst``."""
    with atomic_output(dst) as tmp:
        tmp.write_bytes(Path(src).read_bytes())
    return Path(dst)


def save_figure(fig, path: str | os.PathLike, dpi: int = 110) -> Path:
    """Save a matplotlib figure as a PNG atomically; returns ``path``."""
    with atomic_output(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=dpi)
    return Path(path)


def matches(rel: str, pattern: str) -> bool:
    """Whether the ``/``-separated relative path ``rel`` matches ``pattern`` (``*`` within a name, ``**`` any depth)."""
    return _match(rel.split("/"), pattern.split("/"))


def lies_where_written(rel: str, patterns: Sequence[str]) -> bool:
    """Whether a file or folder at ``rel`` lies where a run writing ``patterns`` writes (or on the way there)."""
    for pat in patterns:
        parts = pat.split("/")
        if any(matches(rel, "/".join(parts[:i])) for i in range(1, len(parts) + 1)):
            return True
    return False


def _match(parts: list[str], pats: list[str]) -> bool:
    if not pats:
        return not parts
    if pats[0] == "**":
        return any(_match(parts[i:], pats[1:]) for i in range(len(parts) + 1))
    return bool(parts) and fnmatch.fnmatchcase(parts[0], pats[0]) and _match(parts[1:], pats[1:])


def _walk(root: Path) -> Iterator[tuple[str, bool]]:
    """``(relative path, is a link)`` of every file and link under ``root``, never entering a linked folder."""
    for here, dirs, files in os.walk(root, followlinks=False):
        base = Path(here).relative_to(root)
        for name in dirs:
            if (Path(here) / name).is_symlink():
                yield (base / name).as_posix(), True
        for name in files:
            yield (base / name).as_posix(), (Path(here) / name).is_symlink()


class RunFolder:
    """A folder one run writes into: locked while it runs, its files listed in a manifest.

    Use :func:`open_run_folder`; the folder is released by :meth:`close` or at exit.

    Attributes:
        path: the folder (resolved).
        earlier: the files an earlier run listed and left there (removed before this run's first write).
        took_over: who held the lock that a killed run left behind (``""`` if none).
    """

    def __init__(self, path: Path, flag: str, shown: Path | None = None) -> None:
        self.path = path
        self.flag = flag
        self.shown = shown or path  # the folder as the user named it, for the messages
        self.earlier: list[str] = []
        self.took_over = ""
        self._mine: list[str] = []
        self._pending: set[str] = set()
        self._cleared = False
        self._fd: int | None = None
        self._owner_pid = os.getpid()
        self.made: list[Path] = []

    # ---------------------------------------------------------------- lock
    def _lock(self) -> None:
        lock = self.path / LOCK
        for _ in range(5):
            try:
                fd = os.open(lock, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o644)
            except OSError as exc:
                raise OutputError(f"{self.flag} {self.shown} cannot be written ({exc.strerror or exc})") from None
            if fcntl is None:
                self._fd = fd
                return
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                holder = os.read(fd, 200).decode(errors="replace").strip() or "another process"
                os.close(fd)
                raise OutputError(
                    f"{self.flag} {self.shown} is in use by another dkmpc run ({holder}); "
                    "wait for it to end or pick another folder"
                ) from None
            try:
                same = os.fstat(fd).st_ino == os.stat(lock).st_ino
            except FileNotFoundError:
                same = False
            if not same:  # the holder removed the lock file as we took it: take the new one
                os.close(fd)
                continue
            self.took_over = os.read(fd, 200).decode(errors="replace").strip()
            os.ftruncate(fd, 0)
            stamp = time.strftime("%Y-%m-%d %H:%M:%S")
            os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()} since {stamp}\n".encode(), 0)
            self._fd = fd
            return
        raise OutputError(f"{self.flag} {self.shown}: its lock keeps changing hands; try again")

    def close(self) -> None:
        """Write the final manifest and release the lock (idempotent)."""
        if self._fd is None or os.getpid() != self._owner_pid:  # a forked child leaves its parent's lock alone
            return
        if self._cleared:
            self._save()
        with suppress(OSError):
            os.unlink(self.path / LOCK)
        os.close(self._fd)
        self._fd = None
        if not self._mine:  # a run that wrote nothing leaves no folder it made
            for d in self.made:
                with suppress(OSError):
                    d.rmdir()
        if self in _OPEN:
            _OPEN.remove(self)

    # ------------------------------------------------------------ manifest
    def _read_manifest(self) -> list[str]:
        f = self.path / MANIFEST
        if f.is_symlink() or (f.exists() and not f.is_file()):
            raise OutputError(f"{self.flag} {self.shown}: {MANIFEST} is not a plain file; remove it to go on")
        if not f.exists():
            return []
        try:
            data = json.loads(f.read_text())
            files = data["files"] if isinstance(data, dict) and data.get("format") == _MANIFEST_FORMAT else None
        except (OSError, ValueError, KeyError):
            files = None
        ok = isinstance(files, list) and all(isinstance(r, str) and _inside(r) for r in files)
        if not ok:
            raise OutputError(f"{self.flag} {self.shown}: {MANIFEST} is damaged; remove it (and the outputs) to go on")
        return list(files)  # pyright: ignore[reportArgumentType] (checked above)

    def _save(self) -> None:
        files = sorted(set(self._mine) | self._pending | (set() if self._cleared else set(self.earlier)))
        text = json.dumps({"format": _MANIFEST_FORMAT, "files": files}, indent=1) + "\n"
        dest = self.path / MANIFEST
        tmp = _tmp_name(dest, "")
        try:
            tmp.write_text(text)
            os.replace(tmp, dest)
        except OSError as exc:
            tmp.unlink(missing_ok=True)
            raise OutputError(f"{dest}: cannot be written ({exc.strerror or exc})") from None

    # ------------------------------------------------------------- writing
    def _rel(self, path: Path) -> str | None:
        # lexically first (a link inside the folder must not carry the path out of it unseen), then resolved
        absolute = Path(os.path.abspath(path))
        for base in (Path(os.path.abspath(self.shown)), self.path):
            with suppress(ValueError):
                return absolute.relative_to(base).as_posix()
        try:
            return path.parent.resolve().joinpath(path.name).relative_to(self.path).as_posix()
        except ValueError:
            return None

    def _check_no_link(self, rel: str) -> None:
        here = self.path
        for part in rel.split("/")[:-1]:
            here = here / part
            if here.is_symlink():
                rel_link = here.relative_to(self.path)
                raise OutputError(
                    f"{self.flag} {self.shown}: {rel_link} is a link; dkmpc writes nothing through a link"
                )

    def before_write(self, path: Path, tmp: Path) -> None:
        """Enter ``path`` (and its temporary file) in the manifest; clear the earlier run first."""
        rel, rel_tmp = self._rel(path), self._rel(tmp)
        if rel is None or rel_tmp is None:
            return
        self._check_no_link(rel)
        if not self._cleared:
            self._clear()
        if path.is_symlink():
            raise OutputError(f"{path}: is a link; dkmpc replaces no link")
        if path.exists() and rel not in self._mine:
            raise OutputError(f"{path}: exists and was not written by dkmpc; refusing to replace it")
        if rel not in self._mine:
            self._mine.append(rel)
        self._pending.add(rel_tmp)
        self._save()

    def after_write(self, tmp: Path) -> None:
        rel_tmp = self._rel(tmp)
        if rel_tmp in self._pending and not tmp.exists():
            self._pending.discard(rel_tmp)

    def _clear(self) -> None:
        """Remove the earlier run's files: regular files inside the folder, reached through no link."""
        for rel in self.earlier:
            f = self.path / rel
            try:
                self._check_no_link(rel)
            except OutputError:
                continue
            if f.is_file() and not f.is_symlink():
                f.unlink()
        self._cleared = True
        self._save()


_OPEN: list[RunFolder] = []


def _folder_of(path: Path) -> RunFolder | None:
    """The open run folder that ``path`` lies in (the innermost), if any."""
    found = [f for f in _OPEN if f._rel(path) is not None]
    return max(found, key=lambda f: len(f.path.parts)) if found else None


def _inside(rel: str) -> bool:
    parts = rel.split("/")
    return bool(rel) and not rel.startswith("/") and ".." not in parts and "" not in parts


def _owned_by_dkmpc(rel: str) -> bool:
    name = rel.rsplit("/", 1)[-1]
    return rel in (MANIFEST, LOCK) or (name.startswith(".") and ".tmp" in name)


def open_run_folder(
    path: str | os.PathLike, patterns: Sequence[str], *, force: bool = False, flag: str = "--out"
) -> RunFolder:
    """Lock ``path`` for this run and check what it holds; nothing is removed yet.

    Args:
        path: the folder (created if missing).
        patterns: what the run writes there, relative glob patterns (``*`` within a name, ``**`` any depth).
        force: allow replacing an earlier run's files (those its manifest lists).
        flag: the option that named the folder, for the messages.

    Raises:
        OutputError: the folder cannot be created or written, is in use by another run, holds a link or a
            file no run wrote where this run writes, or holds an earlier run's output without ``force``.
    """
    given = Path(path)
    if given.exists() and not given.is_dir():
        raise OutputError(f"{flag} {given} is a file; expected a folder")
    made = [d for d in [given, *given.parents] if not d.exists()]
    try:
        given.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{flag} {given} cannot be created ({exc.strerror or exc})") from None
    folder = RunFolder(given.resolve(), flag, given)
    folder.made = made  # removed again if the run writes nothing there
    folder._lock()
    try:
        listed = folder._read_manifest()
        links, foreign = [], []
        for rel, is_link in _walk(folder.path):
            if _owned_by_dkmpc(rel) and not is_link:
                continue
            ours = lies_where_written(rel, patterns)
            if is_link and ours:
                links.append(rel)
            elif ours and rel not in listed:
                foreign.append(rel)
        if links:
            raise OutputError(
                f"{flag} {given} holds the link {links[0]} where dkmpc writes; dkmpc writes nothing through a link: "
                "remove it or pick another folder"
            )
        if foreign:
            more = f" (and {len(foreign) - 1} more)" if len(foreign) > 1 else ""
            raise OutputError(
                f"{flag} {given} holds {foreign[0]}{more}, which no dkmpc run wrote there; "
                "move it or pick another folder"
            )
        folder.earlier = [r for r in listed if (folder.path / r).is_file() and not (folder.path / r).is_symlink()]
        if folder.earlier and not force:
            raise OutputError(f"{flag} {given} holds the output of an earlier run; give --force to replace it")
    except BaseException:
        folder.close()
        raise
    _OPEN.append(folder)
    return folder


def adopt_new_files(folder: str | os.PathLike, since_s: float) -> list[str]:
    """List in the open run folder ``folder``'s manifest the files a tool it ran wrote there (``make``, say).

    Args:
        folder: a folder opened with :func:`open_run_folder` in this process.
        since_s: the time (``time.time()``) the tool started: older files are left out.

    Returns:
        The files adopted, relative to the folder (nothing if the folder is not open).
    """
    run = _folder_of(Path(folder) / "_")
    if run is None:
        return []
    new = []
    for rel, is_link in _walk(run.path):
        f = run.path / rel
        if not is_link and not _owned_by_dkmpc(rel) and rel not in run._mine and f.stat().st_mtime >= since_s:
            new.append(rel)
    if new:
        if not run._cleared:
            run._clear()
        run._mine.extend(new)
        run._save()
    return new


def close_run_folders() -> None:
    """Release every open run folder of this process (the CLI calls it when a command ends)."""
    for f in list(_OPEN):
        f.close()


atexit.register(close_run_folders)
