"""``dkmpc data ...`` through the CLI: info, convert, plot, simulate, and error handling."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from dkmpc.cli import main
from dkmpc.data.flight import Flight, FlightSet
from dkmpc.state import STATE_NAMES

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "pelican_format_sample.mat"
KEYS = {
    "format",
    "flights",
    "samples",
    "dt_s",
    "angle_unit_detected",
    "state_names",
    "state_min",
    "state_max",
    "input_min",
    "input_max",
    "duration_s",
    "has_rotor_speeds",
}


def run_json(capsys, *argv):
    assert main(list(argv)) == 0
    out = capsys.readouterr().out
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert len(lines) == 1
    return json.loads(lines[0])


def test_info_json_on_fixture(capsys):
    info = run_json(capsys, "data", "info", str(FIXTURE), "--json")
    assert set(info) >= KEYS
    raw = scipy.io.loadmat(str(FIXTURE))["flights"]
    lens = [int(raw[0, i]["len"][0, 0][0, 0]) for i in range(2)]
    assert info["format"] == "pelican-mat" and info["flights"] == 2
    assert info["samples"] == sum(n - 1 for n in lens)
    assert info["dt_s"] == pytest.approx(0.01) and info["duration_s"] == pytest.approx(0.01 * (498 + 298))
    assert info["angle_unit_detected"] == "rad" and info["state_names"] == list(STATE_NAMES)
    assert info["has_rotor_speeds"] is True
    cmd = np.concatenate([raw[0, i]["Motors_CMD"][0, 0][: n - 1] for i, n in enumerate(lens)])
    expect = (25 + 0.875 * cmd) * 43 * 2 * np.pi / 60
    np.testing.assert_allclose(info["input_min"], expect.min(axis=0))
    np.testing.assert_allclose(info["input_max"], expect.max(axis=0))
    pos = np.concatenate([raw[0, i]["Pos"][0, 0][: n - 1] for i, n in enumerate(lens)])
    np.testing.assert_allclose(info["state_min"][:3], pos.min(axis=0))
    np.testing.assert_allclose(info["state_max"][:3], pos.max(axis=0))


def test_info_json_on_npz(tmp_path, capsys):
    x = np.zeros((11, 12))
    x[:, 2] = np.linspace(1, 2, 11)
    u = np.full((11, 4), 500.0)
    u[3, 1] = 650.0
    fs = FlightSet([Flight(np.arange(11) * 0.01, x, u), Flight(np.arange(5) * 0.01, x[:5], u[:5])])
    fs.save(tmp_path / "s.npz")
    info = run_json(capsys, "data", "info", str(tmp_path / "s.npz"), "--json")
    assert info["format"] == "npz" and info["flights"] == 2 and info["samples"] == 16
    assert info["dt_s"] == pytest.approx(0.01) and info["duration_s"] == pytest.approx(0.14)
    assert info["angle_unit_detected"] is None and info["has_rotor_speeds"] is False
    assert info["state_min"][2] == 1.0 and info["state_max"][2] == 2.0
    assert info["input_min"] == [500.0] * 4 and info["input_max"] == [500.0, 650.0, 500.0, 500.0]


def test_info_on_empty_set_exits_2(tmp_path, capsys):
    FlightSet([]).save(tmp_path / "empty.npz")
    assert main(["data", "info", str(tmp_path / "empty.npz")]) == 2
    assert capsys.readouterr().err.strip().endswith("empty.npz: holds no flights")


def test_info_human(capsys):
    assert main(["data", "info", str(FIXTURE)]) == 0
    out = capsys.readouterr().out
    assert "flights   2" in out and "stored in rad" in out and "pz" in out


def test_convert_mat_to_npz_and_csv_folder(tmp_path, capsys):
    from dkmpc.data.pelican import read_pelican_mat

    assert main(["data", "convert", str(FIXTURE), str(tmp_path / "p.npz")]) == 0
    back = FlightSet.load(tmp_path / "p.npz")
    direct = read_pelican_mat(FIXTURE)
    assert back.fingerprint() == direct.fingerprint()
    assert back.meta["angle_unit_detected"] == "rad" and back[1].meta["name"] == "flight 2"
    assert main(["data", "convert", str(tmp_path / "p.npz"), str(tmp_path / "csv")]) == 0
    written = ["flight_001.csv", "flight_002.csv"]
    assert sorted(p.name for p in (tmp_path / "csv").iterdir()) == [".dkmpc-manifest.json", *written]
    assert main(["data", "convert", str(tmp_path / "csv"), str(tmp_path / "q.npz")]) == 0
    assert FlightSet.load(tmp_path / "q.npz").fingerprint() == direct.fingerprint()
    assert main(["data", "convert", str(FIXTURE), str(tmp_path / "d.npz"), "--angle-unit", "deg"]) == 0
    deg = FlightSet.load(tmp_path / "d.npz")
    np.testing.assert_allclose(deg[0].x[:, 4], np.deg2rad(direct[0].x[:, 4]))


def _broken_mat(tmp_path):
    raw = scipy.io.loadmat(str(FIXTURE))
    cells = raw["flights"].copy()
    f = cells[0, 1].copy()
    f[0, 0]["Pos"] = f[0, 0]["Pos"][:, :2]
    cells[0, 1] = f
    path = tmp_path / "broken.mat"
    scipy.io.savemat(str(path), {"flights": cells})
    return path


def test_broken_mat_exits_2_with_one_line(tmp_path, capsys):
    path = _broken_mat(tmp_path)
    assert main(["data", "info", str(path), "--json"]) == 2
    cap = capsys.readouterr()
    assert cap.out == ""
    lines = cap.err.strip().splitlines()
    assert lines == ["dkmpc: error: Pos in flight 2 has shape (300, 2); expected (len, 3) or (3, len) with len = 300"]


def test_broken_mat_via_subprocess(tmp_path):
    path = _broken_mat(tmp_path)
    r = subprocess.run(
        [sys.executable, "-m", "dkmpc.cli", "data", "info", str(path)], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines() == [
        "dkmpc: error: Pos in flight 2 has shape (300, 2); expected (len, 3) or (3, len) with len = 300"
    ]


def test_plot_writes_pngs(tmp_path):
    assert main(["data", "plot", str(FIXTURE), "--out", str(tmp_path / "figs")]) == 0
    names = {"positions.png", "attitudes.png", "rotor_commands.png", "state_histograms.png"}
    assert {p.name for p in (tmp_path / "figs").iterdir()} == {*names, ".dkmpc-manifest.json"}
    for n in names:
        data = (tmp_path / "figs" / n).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_simulate_passes_arguments(tmp_path, monkeypatch, capsys):
    import dkmpc.sim.datagen as sim

    calls = {}

    def fake(n_flights, duration_s, seed, **kwargs):
        calls.update(n=n_flights, d=duration_s, seed=seed, **kwargs)
        n = int(duration_s / 0.01)
        return FlightSet(
            [Flight(np.arange(n) * 0.01, np.zeros((n, 12)) + i, np.full((n, 4), 500.0)) for i in range(n_flights)],
            {"seed": seed},
        )

    monkeypatch.setattr(sim, "simulate_flights", fake)
    out = tmp_path / "sim.npz"
    argv = [
        "data",
        "simulate",
        "--flights",
        "3",
        "--duration-s",
        "0.5",
        "--seed",
        "7",
        "--out",
        str(out),
        "--wind-m-s",
        "2.5",
        "--workers",
        "2",
    ]
    assert main(argv) == 0
    from dkmpc.plant.profiles import PELICAN

    assert calls == {
        "n": 3,
        "d": 0.5,
        "seed": 7,
        "wind_max_m_s": 2.5,
        "workers": 2,
        "progress": True,
        "vehicle": PELICAN,
    }
    fs = FlightSet.load(out)
    assert len(fs) == 3 and fs.samples == 150 and fs.meta == {"seed": 7}
    # an existing output is refused without --force, and written with it
    assert main(argv) == 2
    assert "exists; give --force" in capsys.readouterr().err
    assert main([*argv, "--force"]) == 0
    assert main(["data", "simulate", "--flights", "0", "--duration-s", "1", "--out", str(tmp_path / "o.npz")]) == 2
    assert "argument --flights: 0 is out of range" in capsys.readouterr().err


def test_simulate_real_plant(tmp_path, capsys):
    out = tmp_path / "real.npz"
    assert (
        main(
            [
                "data",
                "simulate",
                "--flights",
                "1",
                "--duration-s",
                "1",
                "--seed",
                "3",
                "--out",
                str(out),
                "--workers",
                "1",
            ]
        )
        == 0
    )
    fs = FlightSet.load(out)
    assert len(fs) == 1 and len(fs[0]) == 100 and fs.dt_s == pytest.approx(0.01) and fs.has_rotor_speeds
    info = run_json(capsys, "data", "info", str(out), "--json")
    assert info["samples"] == 100
