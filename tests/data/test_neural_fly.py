"""Neural-Fly's CSVs as published: list cells, an index column, about 50 Hz; read without hand code."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dkmpc.cli import main
from dkmpc.data.loaders import flight_format, load_flights
from dkmpc.data.neural_fly import PWM_FULL_SCALE
from dkmpc.errors import DataFormatError
from dkmpc.plant.profiles import PELICAN
from dkmpc.plant.vehicle import CommandMap
from dkmpc.state import rotmat_to_euler

COLUMNS = ["", "t", "p", "p_d", "v", "v_d", "q", "R", "w", "T_sp", "q_sp", "hover_throttle", "fa", "pwm"]


def _rot(roll, pitch, yaw):
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _write(path, n=200, dt=0.02, bad_cell=None):
    """A 4 s flight at 50 Hz: x = 0.5 t, z = 1.5, roll 0.1 sin t, yaw 0.2 t, pwm 1200 + 100 k (rotor k)."""
    lines = [",".join(COLUMNS)]
    for k in range(n):
        t = k * dt
        cells = {
            "t": f"{t}",
            "p": [0.5 * t, 0.0, 1.5],
            "p_d": [0.0, 0.0, 1.5],
            "v": [0.5, 0.0, 0.0],
            "v_d": [0.0, 0.0, 0.0],
            "q": [0.0, 0.0, 0.0, 1.0],
            "R": _rot(0.1 * np.sin(t), 0.0, 0.2 * t).tolist(),
            "w": [0.1 * np.cos(t), 0.0, 0.2],
            "T_sp": [0.5],
            "q_sp": [0.0, 0.0, 0.0, 1.0],
            "hover_throttle": [0.48],
            "fa": [0.0, 0.0, 0.0],
            "pwm": [1200.0, 1300.0, 1400.0, 1500.0],
        }
        if bad_cell is not None and k == 7:
            cells[bad_cell] = [1.0]
        row = [str(k)] + [c if isinstance(c, str) else f'"{json.dumps(c)}"' for c in (cells[h] for h in COLUMNS[1:])]
        lines.append(",".join(row))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_rotation_to_euler_inverts_zyx():
    angles = np.array([[0.1, -0.2, 2.5], [-0.4, 0.3, -1.0]])
    r = np.stack([_rot(*a) for a in angles])
    np.testing.assert_allclose(rotmat_to_euler(r), angles, atol=1e-12)


def test_a_file_and_a_folder_read_at_100_hz_without_a_vehicle(tmp_path):
    path = _write(tmp_path / "nf_a.csv")
    assert flight_format(path) == "neural-fly"
    fs = load_flights(path)
    (f,) = fs.flights
    assert fs.dt_s == pytest.approx(0.01) and fs.meta["input_unit"].startswith("normalised 0..1")
    t = f.t_s
    # linear interpolation between the 50 Hz samples: a line stays that line, known angles come back
    np.testing.assert_allclose(f.x[:, 0], f.x[0, 0] + 0.5 * (t - t[0]), atol=1e-9)
    np.testing.assert_allclose(f.x[:, 2], 1.5, atol=1e-12)
    assert np.abs(f.x[:, 5] - (f.x[0, 5] + 0.2 * (t - t[0]))).max() < 1e-3
    np.testing.assert_allclose(f.u[0], np.array([1200.0, 1300.0, 1400.0, 1500.0]) / PWM_FULL_SCALE, atol=1e-12)
    assert f.rotor_speeds is None
    folder = tmp_path / "logs"
    folder.mkdir()
    _write(folder / "one.csv")
    _write(folder / "two.csv", n=150)
    (folder / "notes.txt").write_text("not a log")
    assert flight_format(folder) == "neural-fly-folder"
    assert len(load_flights(folder)) == 2


def test_a_vehicle_maps_the_commands_only_through_a_pwm_map(tmp_path):
    path = _write(tmp_path / "nf.csv")
    with pytest.raises(DataFormatError, match="no 'PWM us' command map"):
        load_flights(path, vehicle=PELICAN)
    veh = PELICAN.replace(name="nf_quad", command_map=CommandMap("PWM us", (0.0, 0.5), 1000.0, 2000.0))
    fs = load_flights(path, vehicle=veh)
    np.testing.assert_allclose(fs[0].u[0], [600.0, 650.0, 700.0, 750.0], atol=1e-9)
    assert fs.meta["vehicle"]["name"] == "nf_quad"


def test_a_bad_cell_is_one_line_naming_line_and_column(tmp_path, capsys):
    path = _write(tmp_path / "bad.csv", bad_cell="w")
    assert main(["data", "info", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "bad.csv, line 9, column w: 1 values; expected 3" in err
