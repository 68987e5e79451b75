"""CSVs of any layout through a mapping file: frames, units, attitude forms, list cells; known answers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dkmpc.cli import main
from dkmpc.data.csv_mapping import CsvMapping
from dkmpc.data.loaders import load_flights
from dkmpc.errors import ConfigError, DataFormatError
from dkmpc.plant.vehicle import RPM_TO_RAD_S

T_W = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # ENU <-> NED
T_B = np.diag([1.0, -1.0, -1.0])  # FLU <-> FRD
NED_MAP = """
name = "ned logger"
time = "time_ms"
time_unit = "ms"
position = ["n", "e", "d"]
velocity = ["vn", "ve", "vd"]
quaternion = ["qw", "qx", "qy", "qz"]
quaternion_order = "wxyz"
rates = ["gx", "gy", "gz"]
rates_unit = "deg/s"
inputs = ["r1", "r2", "r3", "r4"]
inputs_kind = "rpm"
inputs_measured = true
world_frame = "NED"
body_frame = "FRD"
"""


def _truth(n=300, dt=0.01):
    """An ENU/FLU flight: a slow climb along x, roll and pitch swinging, yaw turning; rotors at 5000 rpm."""
    t = np.arange(n) * dt
    euler = np.stack([0.2 * np.sin(t), 0.1 * np.cos(2 * t), 0.5 + 0.3 * t], axis=1)
    pos = np.stack([0.4 * t, 0.1 + 0 * t, 1.0 + 0.05 * t], axis=1)
    vel = np.tile([0.4, 0.0, 0.05], (n, 1))
    rates = np.stack([0.3 * np.cos(t), -0.1 * np.sin(t), 0.3 + 0 * t], axis=1)
    return t, pos, vel, euler, rates


def _write_ned(path, n=300):
    t, pos, vel, euler, rates = _truth(n)
    r_enu_flu = Rotation.from_euler("ZYX", euler[:, ::-1]).as_matrix()
    q = Rotation.from_matrix(T_W @ r_enu_flu @ T_B).as_quat()  # x y z w, NED/FRD
    cols = {"time_ms": 1000 * t, "qw": q[:, 3], "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2]}
    cols |= dict(zip(("n", "e", "d"), (pos @ T_W.T).T))
    cols |= dict(zip(("vn", "ve", "vd"), (vel @ T_W.T).T))
    cols |= dict(zip(("gx", "gy", "gz"), np.rad2deg(rates @ T_B.T).T))
    cols |= {f"r{k}": np.full(n, 5000.0 + 10 * k) for k in range(1, 5)}
    names = list(cols)
    lines = [",".join(names)] + [",".join(f"{cols[c][k]:.12g}" for c in names) for k in range(n)]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_a_ned_frd_log_in_ms_deg_s_and_rpm_reads_back_as_the_enu_flu_truth(tmp_path):
    (tmp_path / "ned.toml").write_text(NED_MAP)
    csv = _write_ned(tmp_path / "log.csv")
    fs = load_flights(csv, mapping=tmp_path / "ned.toml")
    (f,) = fs.flights
    t, pos, vel, euler, rates = _truth()
    k = np.round((f.t_s - t[0]) / 0.01).astype(int)  # the clean-up keeps the log's own 100 Hz clock
    np.testing.assert_allclose(f.x[:, 0:3], pos[k], atol=1e-9)
    np.testing.assert_allclose(f.x[:, 3:6], euler[k], atol=1e-9)
    np.testing.assert_allclose(f.x[:, 6:9], vel[k], atol=1e-9)
    np.testing.assert_allclose(f.x[:, 9:12], rates[k], atol=1e-9)
    np.testing.assert_allclose(f.u[0], (5000.0 + 10 * np.arange(1, 5)) * RPM_TO_RAD_S)
    assert fs.meta["input_source"] == "measured" and fs.meta["mapping"]["world_frame"] == "NED"
    assert "input_unit" not in fs.meta  # rotor speeds in rad/s: a set to train on (no vehicle needed to read them)


def test_a_bad_mapping_or_a_missing_column_is_one_line(tmp_path, capsys):
    with pytest.raises(ConfigError, match="give one of quaternion, rotation, euler"):
        CsvMapping(name="m", time="t", position="p", velocity="v", rates="w", inputs="u")
    with pytest.raises(ConfigError, match="unknown mapping keys"):
        CsvMapping.from_dict({"time": "t", "colour": "red"}, where="m.toml")
    with pytest.raises(ConfigError, match="world_frame = 'NWU'"):
        CsvMapping.from_dict({"time": "t", "position": "p", "velocity": "v", "rates": "w", "inputs": "u",
                              "euler": ["r", "p", "y"], "world_frame": "NWU"})  # fmt: skip
    (tmp_path / "ned.toml").write_text(NED_MAP.replace('"gz"]', '"yaw_rate"]'))
    csv = _write_ned(tmp_path / "log.csv")
    with pytest.raises(DataFormatError, match="no column 'yaw_rate'"):
        load_flights(csv, mapping=tmp_path / "ned.toml")
    argv = ["data", "info", str(csv), "--mapping", str(tmp_path / "ned.toml")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no column 'yaw_rate'" in err
    (tmp_path / "ok.toml").write_text(NED_MAP)
    assert main(["data", "info", str(csv), "--mapping", str(tmp_path / "ok.toml")]) == 0
    assert "(measured, rad/s)" in capsys.readouterr().out


def test_a_log_without_position_integrates_the_velocity_and_says_so(tmp_path, capsys):
    no_pos = "\n".join(ln for ln in NED_MAP.splitlines() if not ln.startswith("position"))
    (tmp_path / "nopos.toml").write_text(no_pos)
    csv = _write_ned(tmp_path / "log.csv")
    fs = load_flights(csv, mapping=tmp_path / "nopos.toml")
    (f,) = fs.flights
    _, _, vel, _, _ = _truth()
    # a constant velocity integrates to a straight line from where the flight starts (0 in the log's frame)
    np.testing.assert_allclose(f.x[:, 0:3] - f.x[0, 0:3], (f.t_s - f.t_s[0])[:, None] * vel[0], atol=1e-9)
    assert "integrated from the velocity" in fs.meta["position_source"]
    assert main(["data", "info", str(csv), "--mapping", str(tmp_path / "nopos.toml")]) == 0
    assert "position  integrated from the velocity" in capsys.readouterr().out
