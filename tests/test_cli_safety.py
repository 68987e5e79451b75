"""The CLI never loses data and never shows a traceback: outputs, inputs, bad arguments, broken pipes."""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dkmpc.cli import main
from dkmpc.data.flight import Flight, FlightSet

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "pelican_format_sample.mat"


def _set(n: int, steps: int = 300, seed: int = 0) -> FlightSet:
    rng = np.random.default_rng(seed)
    flights = []
    for i in range(n):
        x = np.zeros((steps, 12))
        x[:, 2] = 1.0 + 0.01 * rng.standard_normal(steps)
        u = np.full((steps, 4), 620.0) + rng.standard_normal((steps, 4))
        flights.append(Flight(np.arange(steps) * 0.01, x, u, u + 1.0, {"name": f"f{i}"}))
    return FlightSet(flights, {"source": "test"})


def _one_line_error(capsys, *needles: str) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


@pytest.fixture
def data_file(tmp_path):
    path = tmp_path / "flights.npz"
    _set(6).save(path)
    return path


def test_train_never_overwrites_its_data(data_file, capsys):
    before = data_file.read_bytes()
    assert main(["train", "--data", str(data_file), "--out", str(data_file), "--vehicle", "pelican"]) == 2
    _one_line_error(capsys, "--out", "one of this command's inputs")
    assert data_file.read_bytes() == before
    # nor through another spelling of the same path
    alias = data_file.parent / "." / data_file.name
    assert main(["train", "--data", str(data_file), "--out", str(alias), "--vehicle", "pelican"]) == 2
    _one_line_error(capsys, "inputs")
    assert data_file.read_bytes() == before
    # nor as the checkpoint
    argv = [
        "train",
        "--data",
        str(data_file),
        "--out",
        str(data_file.with_suffix(".m")),
        "--checkpoint",
        str(data_file),
    ]
    assert main(argv) == 2
    _one_line_error(capsys, "--checkpoint", "inputs")
    assert data_file.read_bytes() == before


def test_existing_outputs_are_refused_without_force(data_file, tmp_path, capsys):
    folder = tmp_path / "a_folder"
    folder.mkdir()
    assert main(["train", "--data", str(data_file), "--out", str(folder), "--vehicle", "pelican"]) == 2
    _one_line_error(capsys, "--out", "is a folder")
    existing = tmp_path / "m.safetensors"
    existing.write_bytes(b"precious")
    assert main(["train", "--data", str(data_file), "--out", str(existing), "--vehicle", "pelican"]) == 2
    _one_line_error(capsys, "exists; give --force")
    assert existing.read_bytes() == b"precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_folder", "flights.npz", "m.safetensors"]


def test_resume_refuses_a_missing_checkpoint_and_needs_one(data_file, tmp_path, capsys):
    out = tmp_path / "m.safetensors"
    base = ["train", "--data", str(data_file), "--out", str(out), "--vehicle", "pelican", "--no-progress"]
    assert main([*base, "--resume"]) == 2
    _one_line_error(capsys, "--resume needs --checkpoint")
    assert main([*base, "--resume", "--checkpoint", str(tmp_path / "none.pt")]) == 2
    _one_line_error(capsys, "no checkpoint")
    assert not out.exists()


def test_convert_into_a_folder_of_another_set_removes_its_stale_files_only_with_force(tmp_path, capsys):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    _set(5).save(a)
    _set(2, seed=1).save(b)
    folder = tmp_path / "csv"
    assert main(["data", "convert", str(a), str(folder)]) == 0
    capsys.readouterr()
    (folder / "notes.txt").write_text("mine")
    assert sorted(p.name for p in folder.glob("flight_*.csv")) == [f"flight_00{i}.csv" for i in range(1, 6)]
    assert main(["data", "convert", str(b), str(folder)]) == 2
    _one_line_error(capsys, "earlier run", "--force")
    assert len(list(folder.glob("flight_*.csv"))) == 5
    assert main(["data", "convert", str(b), str(folder), "--force"]) == 0
    capsys.readouterr()
    # the folder holds the new set only (and the user's own file), and the list of what dkmpc wrote
    names = ["flight_001.csv", "flight_002.csv", "notes.txt"]
    assert sorted(p.name for p in folder.iterdir()) == [".dkmpc-manifest.json", *names]
    assert json.loads((folder / ".dkmpc-manifest.json").read_text())["files"] == names[:2]
    assert main(["data", "info", str(folder), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["flights"] == 2
    # converting a folder into itself is refused
    assert main(["data", "convert", str(folder), str(folder), "--force"]) == 2
    _one_line_error(capsys, "inputs")


@pytest.mark.parametrize(
    "argv, needles",
    [
        (["train", "--set", "hidden=abc", "--show-config"], ["--set", "hidden", "abc"]),
        (["train", "--set", "epochs=0", "--show-config"], ["--set", "epochs"]),
        (["train", "--set", "lr=nan", "--show-config"], ["--set", "lr"]),
        (["sweep", "--horizons", "5,x", "--out", "OUT"], ["argument --horizons"]),
        (["track", "--horizon", "1000", "--out", "OUT"], ["argument --horizon", "1000"]),
        (["stabilize", "--horizon", "0", "--out", "OUT"], ["argument --horizon"]),
        (["data", "plot", "FIXTURE", "--dpi", "0", "--out", "OUT"], ["argument --dpi"]),
        (["data", "simulate", "--flights", "2", "--duration-s", "-1", "--out", "OUT"], ["argument --duration-s"]),
        (
            ["data", "simulate", "--flights", "2", "--duration-s", "1", "--vehicle", "zeppelin", "--out", "O.npz"],
            ["zeppelin"],
        ),
        (["data", "info", "MISSING"], ["no such"]),
        (["data", "info", "TMP"], ["csv"]),
        (["model", "info", "MISSING"], ["no such model file"]),
        (["model", "info", "TMP"], ["is a folder"]),
        (["control", "info", "MISSING", "--horizon", "5"], ["no such model file"]),
        (["evaluate", "--model", "MISSING", "--data", "FIXTURE", "--out", "OUT"], ["no such model file"]),
        (["track", "--path", "MISSING", "--controllers", "se3", "--out", "OUT"], ["nope.npz", "no such"]),
        (["track", "--controllers", "", "--out", "OUT"], ["argument --controllers"]),
        (["track", "--world", "MISSING.toml", "--out", "OUT"], ["--condition/--world", "no such world file"]),
        (["no-such-command"], ["invalid choice"]),
    ],
)
def test_bad_arguments_and_files_give_one_line_and_exit_2(argv, needles, tmp_path, capsys):
    subs = {"OUT": str(tmp_path / "out"), "FIXTURE": str(FIXTURE), "MISSING": str(tmp_path / "nope.npz"),
            "TMP": str(tmp_path), "O.npz": str(tmp_path / "o.npz")}  # fmt: skip
    assert main([subs.get(a, a) for a in argv]) == 2
    _one_line_error(capsys, *needles)
    assert not (tmp_path / "out").exists()  # nothing written


def test_a_model_with_non_finite_weights_is_refused(tmp_path, capsys):
    import torch
    from safetensors import safe_open
    from safetensors.torch import save_file

    from dkmpc.experiments.setup import shipped_model_path

    src = shipped_model_path()
    with safe_open(str(src), framework="pt") as f:
        header = f.metadata()
        tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 (safe_open is not iterable)
    tensors["A.weight"] = torch.full_like(tensors["A.weight"], float("nan"))
    bad = tmp_path / "nan.safetensors"
    save_file(tensors, str(bad), metadata=header)
    for argv in (["model", "info", str(bad)], ["control", "info", str(bad)]):
        assert main(argv) == 2
        _one_line_error(capsys, "NaN or inf", "A.weight")


def test_an_unexpected_error_is_one_line_with_a_hint_and_debug_shows_it(monkeypatch, capsys):
    import dkmpc.cli.data as cli_data

    def boom(*a, **k):
        raise ValueError("something nobody expected")

    monkeypatch.setattr(cli_data, "load_flights", boom)
    assert main(["data", "info", str(FIXTURE)]) == 1
    line = _one_line_error(capsys, "unexpected ValueError", "something nobody expected", "--debug")
    assert line.startswith("dkmpc: error:")
    with pytest.raises(ValueError, match="nobody expected"):
        main(["--debug", "data", "info", str(FIXTURE)])


def test_a_closed_pipe_ends_quietly(tmp_path):
    # the reader goes away before dkmpc writes: no traceback, no "Exception ignored"
    p = subprocess.Popen(
        [sys.executable, "-m", "dkmpc.cli", "data", "info", str(FIXTURE)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert p.stdout is not None and p.stderr is not None
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == 0
    assert err.strip() == "", err


def test_progress_is_a_few_plain_lines_when_not_a_terminal():
    from dkmpc.progress import progress_bar

    out = io.StringIO()
    bar = progress_bar(1000, "train", unit="batch", stream=out)
    for _ in range(1000):
        bar.update(1)
    bar.close()
    text = out.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert len(lines) == 5 and lines[0].startswith("train: started") and "100 %" in lines[-1]


def test_simulate_says_how_many_paths_were_redrawn_and_why(tmp_path, monkeypatch, capsys):
    import dkmpc.sim.datagen as datagen

    def fake(n_flights, duration_s, seed, **kwargs):
        fs = _set(n_flights, steps=int(duration_s / 0.01))
        fs.meta["redrawn"] = [{"flight": 1, "attempt": 0, "reason": "tilt 85 deg beyond 80 deg", "t_s": 1.0}]
        return fs

    monkeypatch.setattr(datagen, "simulate_flights", fake)
    assert main(["data", "simulate", "--flights", "3", "--duration-s", "1", "--out", str(tmp_path / "s.npz")]) == 0
    err = capsys.readouterr().err
    assert "3 flights" in err and "1 crashed path(s) redrawn (tilt 85 deg beyond 80 deg)" in err


def test_atomic_writes_leave_nothing_behind_on_failure(tmp_path):
    from dkmpc.fileio import OutputError, atomic_output, write_text

    target = tmp_path / "out.txt"
    with pytest.raises(RuntimeError), atomic_output(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("writer failed")
    assert list(tmp_path.iterdir()) == []
    write_text(target, "whole")
    assert target.read_text() == "whole"
    with pytest.raises(OutputError, match="is a folder"):
        write_text(tmp_path, "x")
