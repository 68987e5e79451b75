"""Run folders lose nothing: a lock per run, a manifest of what it wrote, no link followed, no worker left."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from dkmpc.fileio import (
    LOCK,
    MANIFEST,
    OutputError,
    adopt_new_files,
    close_run_folders,
    lies_where_written,
    matches,
    open_run_folder,
    write_text,
)
from dkmpc.workers import alive

PATTERNS = ("metrics.json", "*.png", "data/*")


@pytest.fixture(autouse=True)
def _release():
    yield
    close_run_folders()


def _listed(folder: Path) -> list[str]:
    return json.loads((folder / MANIFEST).read_text())["files"]


def test_patterns_match_by_path_segment():
    assert matches("a.png", "*.png") and not matches("sub/a.png", "*.png")
    assert matches("data/x.npz", "data/*") and not matches("data/s/x.npz", "data/*")
    assert matches("tasks/t/a.png", "tasks/**/*") and matches("tasks/a.png", "tasks/**/*")
    assert lies_where_written("data", ["data/*"]) and not lies_where_written("notes.txt", PATTERNS)


def test_a_run_lists_what_it_writes_and_a_second_run_is_refused_while_it_holds_the_folder(tmp_path):
    out = tmp_path / "o"
    open_run_folder(out, PATTERNS)
    write_text(out / "metrics.json", "{}")
    write_text(out / "data" / "a.png", "x")
    assert (out / LOCK).is_file()
    with pytest.raises(OutputError, match="in use by another dkmpc run"):
        open_run_folder(out, PATTERNS, force=True)
    close_run_folders()
    assert not (out / LOCK).exists()
    assert _listed(out) == ["data/a.png", "metrics.json"]


def test_force_removes_only_the_listed_files_and_only_at_the_first_write(tmp_path):
    out = tmp_path / "o"
    open_run_folder(out, PATTERNS)
    write_text(out / "metrics.json", "old")
    write_text(out / "a.png", "old")
    close_run_folders()
    (out / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match="earlier run; give --force"):
        open_run_folder(out, PATTERNS)
    open_run_folder(out, PATTERNS, force=True)
    assert (out / "a.png").read_text() == "old"  # nothing removed before the new run writes
    write_text(out / "metrics.json", "new")
    assert not (out / "a.png").exists() and (out / "notes.txt").read_text() == "mine"
    close_run_folders()
    assert _listed(out) == ["metrics.json"]


def test_a_file_no_run_wrote_is_never_removed_or_replaced(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "mine.png").write_text("user")
    with pytest.raises(OutputError, match=r"mine\.png, which no dkmpc run wrote"):
        open_run_folder(out, PATTERNS, force=True)
    assert (out / "mine.png").read_text() == "user"
    # nor one that appears during the run where it writes
    (out / "mine.png").unlink()
    open_run_folder(out, PATTERNS)
    (out / "metrics.json").write_text("user")
    with pytest.raises(OutputError, match="not written by dkmpc"):
        write_text(out / "metrics.json", "run")
    assert (out / "metrics.json").read_text() == "user"


def test_no_link_is_followed_out_of_the_folder(tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "keep.png").write_text("keep")
    out = tmp_path / "o"
    out.mkdir()
    (out / "data").symlink_to(outside, target_is_directory=True)
    with pytest.raises(OutputError, match="holds the link data"):
        open_run_folder(out, PATTERNS, force=True)
    (out / "data").unlink()
    (out / "x.png").symlink_to(outside / "keep.png")
    with pytest.raises(OutputError, match=r"holds the link x\.png"):
        open_run_folder(out, PATTERNS, force=True)
    (out / "x.png").unlink()
    # a manifest that lists a path through a link (edited by hand) removes nothing there
    (out / "data").symlink_to(outside, target_is_directory=True)
    (out / MANIFEST).write_text(json.dumps({"format": "dkmpc-run-folder", "files": ["data/keep.png"]}))
    with pytest.raises(OutputError, match="holds the link data"):
        open_run_folder(out, PATTERNS, force=True)
    assert (outside / "keep.png").read_text() == "keep"


def test_a_damaged_manifest_is_refused_in_one_line(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    for text in ("[]", "{", json.dumps({"format": "dkmpc-run-folder", "files": ["../x"]})):
        (out / MANIFEST).write_text(text)
        with pytest.raises(OutputError, match="is damaged"):
            open_run_folder(out, PATTERNS, force=True)
        assert not (out / LOCK).exists()


def test_a_run_that_writes_nothing_leaves_no_folder(tmp_path):
    out = tmp_path / "a" / "b"
    open_run_folder(out, PATTERNS)
    close_run_folders()
    assert not (tmp_path / "a").exists()


def test_files_a_tool_wrote_are_adopted(tmp_path):
    out = tmp_path / "o"
    (out).mkdir()
    (out / "old.o").write_text("user's build")
    os.utime(out / "old.o", (1e9, 1e9))
    open_run_folder(out, ("*.c",))
    write_text(out / "a.c", "int x;")
    t0 = time.time() - 1
    (out / "a.o").write_text("built")
    assert adopt_new_files(out, t0) == ["a.o"]
    close_run_folders()
    assert _listed(out) == ["a.c", "a.o"]


_HOLDER = textwrap.dedent(
    """
    import sys, time
    from dkmpc.fileio import open_run_folder, write_text
    from dkmpc.experiments.runner import run_jobs
    from tests_helper_jobs import nap
    if __name__ == "__main__":
        out = sys.argv[1]
        open_run_folder(out, ["*.txt"])
        write_text(out + "/a.txt", "a")
        print("ready", flush=True)
        run_jobs(nap, [60.0, 60.0], workers=2, progress=False)
    """
)


def _worker_pids(parent: int) -> list[int]:
    out = subprocess.run(["ps", "-e", "-o", "pid=,ppid=,args="], capture_output=True, text=True).stdout
    kids = {parent}
    changed = True
    rows = [ln.split(None, 2) for ln in out.splitlines() if ln.strip()]
    while changed:
        changed = False
        for pid, ppid, *_ in rows:
            if int(ppid) in kids and int(pid) not in kids:
                kids.add(int(pid))
                changed = True
    return sorted(kids - {parent})


@pytest.mark.slow
@pytest.mark.skipif(sys.platform != "linux", reason="process tree read with ps, SIGKILL semantics of Linux")
def test_a_killed_run_leaves_no_worker_and_its_lock_is_taken_over(tmp_path):
    (tmp_path / "tests_helper_jobs.py").write_text("import time\ndef nap(s):\n    time.sleep(s)\n")
    script = tmp_path / "holder.py"
    script.write_text(_HOLDER)
    out = tmp_path / "o"
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    proc = subprocess.Popen([sys.executable, str(script), str(out)], stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        deadline = time.time() + 60
        while len(_worker_pids(proc.pid)) < 3 and time.time() < deadline:  # the fork server and two workers
            time.sleep(0.2)
        workers = _worker_pids(proc.pid)
        assert len(workers) >= 2, workers
        with pytest.raises(OutputError, match="in use by another dkmpc run"):
            open_run_folder(out, ["*.txt"], force=True)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    deadline = time.time() + 20
    while any(alive(p) for p in workers) and time.time() < deadline:
        time.sleep(0.2)
    assert not any(alive(p) for p in workers), "workers outlived the killed command"
    # the lock file is still there, but nobody holds it: the next run takes it over and says so
    assert (out / LOCK).exists()
    folder = open_run_folder(out, ["*.txt"], force=True)
    assert "pid" in folder.took_over
    write_text(out / "b.txt", "b")
    assert not (out / "a.txt").exists()


FIXTURE = Path(__file__).resolve().parent / "fixtures" / "pelican_format_sample.mat"


def _one_line(capsys, *needles: str) -> None:
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "Traceback" not in err[0] and "unexpected" not in err[0], err
    for n in needles:
        assert n in err[0], (n, err[0])


def test_the_cli_keeps_a_users_figure_and_an_earlier_run_until_it_has_its_inputs(tmp_path, capsys):
    from dkmpc.cli import main

    out = tmp_path / "figs"
    out.mkdir()
    (out / "positions.png").write_bytes(b"the user's own figure")
    assert main(["data", "plot", str(FIXTURE), "--out", str(out), "--force"]) == 2
    _one_line(capsys, "positions.png", "no dkmpc run wrote")
    assert (out / "positions.png").read_bytes() == b"the user's own figure"
    (out / "positions.png").rename(tmp_path / "kept.png")
    assert main(["data", "plot", str(FIXTURE), "--out", str(out)]) == 0
    capsys.readouterr()
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.suffix == ".png"}
    # an evaluation with a missing model into that folder fails before it removes anything
    argv = ["evaluate", "--model", str(tmp_path / "none.safetensors"), "--data", str(FIXTURE), "--out", str(out)]
    assert main([*argv, "--force"]) == 2
    _one_line(capsys, "no such model file")
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.suffix == ".png"} == before


def test_an_output_that_cannot_be_written_is_refused_before_any_work(tmp_path, capsys):
    from dkmpc.cli import main

    (tmp_path / "FILE").write_text("x")
    argv = ["data", "simulate", "--flights", "2", "--duration-s", "1", "--out", str(tmp_path / "FILE" / "o.npz")]
    assert main(argv) == 2
    _one_line(capsys, "FILE is a file, not a folder")
    assert main(["data", "plot", str(FIXTURE), "--out", str(tmp_path / "FILE" / "figs")]) == 2
    _one_line(capsys, "cannot be created")


def test_a_link_made_during_the_run_does_not_carry_a_write_out_of_the_folder(tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    out = tmp_path / "o"
    open_run_folder(out, PATTERNS)
    (out / "data").symlink_to(outside, target_is_directory=True)
    with pytest.raises(OutputError, match="data is a link"):
        write_text(out / "data" / "a.png", "x")
    assert list(outside.iterdir()) == []


_ORPHAN_MAKER = textwrap.dedent(
    """
    import subprocess, sys, time
    from dkmpc.workers import reap_descendants
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"], start_new_session=True)
    reap_descendants(period_s=0.1)
    later = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"], start_new_session=True)
    time.sleep(0.5)  # the watcher has seen the child
    print(child.pid, later.pid, flush=True)
    time.sleep(120)
    """
)


@pytest.mark.skipif(sys.platform != "linux", reason="the watcher reads /proc")
def test_descendants_that_outlive_a_killed_command_are_reaped(tmp_path):
    bystander = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])  # not the command's
    proc = subprocess.Popen([sys.executable, "-c", _ORPHAN_MAKER], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        orphan, later = (int(v) for v in proc.stdout.readline().split())
        assert alive(orphan) and alive(later)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        deadline = time.time() + 10
        while alive(orphan) and time.time() < deadline:
            time.sleep(0.1)
        assert not alive(orphan), "the command's own child outlived it"
        assert alive(bystander.pid), "a process that is not the command's was killed"
        assert alive(later), "a process the command started after the watcher was killed"
    finally:
        with contextlib.suppress(NameError, ProcessLookupError):
            os.kill(later, signal.SIGKILL)
        bystander.kill()
        bystander.wait()
