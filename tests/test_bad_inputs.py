"""Bad files and values from the issue's list, each answered in one line with exit 2 and nothing lost."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from dkmpc.cli import main
from dkmpc.data.flight import Flight, FlightSet
from dkmpc.errors import ConfigError, DataFormatError
from dkmpc.plant.profiles import PELICAN, vehicle_profile


def _one_line(capsys, *needles: str) -> str:
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "Traceback" not in err[0] and "unexpected" not in err[0], err
    for n in needles:
        assert n in err[0], (n, err[0])
    return err[0]


def _flight(n: int = 200) -> Flight:
    x = np.zeros((n, 12))
    x[:, 2] = 1.0
    u = np.full((n, 4), 620.0)
    return Flight(np.arange(n) * 0.01, x, u, u.copy(), {"name": "f"})


def _npz_with_meta(path, meta) -> None:
    f = _flight()
    np.savez(path, f0_t_s=f.t_s, f0_x=f.x, f0_u=f.u, meta=np.array(json.dumps(meta)))


GOOD_META = {"format": "dkmpc-flightset", "format_version": 1, "set": {}, "flights": [{"name": "f"}]}


@pytest.mark.parametrize(
    "meta, needle",
    [
        ([1, 2], "JSON list; expected an object"),
        ("text", "JSON str; expected an object"),
        ({k: v for k, v in GOOD_META.items() if k != "flights"}, "no list of flight objects"),
        (GOOD_META | {"format_version": "1"}, "format version '1'; expected an integer"),
        (GOOD_META | {"flights": ["f"]}, "no list of flight objects"),
        (GOOD_META | {"set": []}, "under 'set'"),
    ],
)
def test_a_flight_set_with_a_bad_meta_is_one_line(meta, needle, tmp_path, capsys):
    path = tmp_path / "bad.npz"
    _npz_with_meta(path, meta)
    assert main(["data", "info", str(path)]) == 2
    _one_line(capsys, "bad.npz", needle)


def test_complex_or_text_values_are_refused_not_cut(tmp_path, capsys):
    f = _flight()
    path = tmp_path / "complex.npz"
    np.savez(path, f0_t_s=f.t_s, f0_x=f.x + 1j, f0_u=f.u, meta=np.array(json.dumps(GOOD_META)))
    assert main(["data", "info", str(path)]) == 2
    _one_line(capsys, "x of f holds complex128 values; expected real numbers")
    with pytest.raises(DataFormatError, match="holds <U"):
        Flight(f.t_s.astype(str), f.x, f.u)


def test_a_position_jump_no_vehicle_flies_is_refused(tmp_path, capsys):
    f = _flight()
    f.x[120:, 0] += 100.0  # 100 m in 10 ms
    path = tmp_path / "jump.npz"
    FlightSet([f]).save(path)
    assert main(["data", "info", str(path)]) == 2
    _one_line(capsys, "sample 120", "jumps 100 m in 0.01 s")
    g = _flight()
    g.x[:, 0] = np.arange(200) * 0.01 * 20.0  # 20 m/s, sampled: a fast flight, not a jump
    FlightSet([g]).save(tmp_path / "fast.npz")
    assert main(["data", "info", str(tmp_path / "fast.npz")]) == 0


def test_data_info_checks_the_files_vehicle_as_train_does(tmp_path, capsys):
    bad = PELICAN.to_dict() | {"mass_kg": -1.0}
    FlightSet([_flight()], {"vehicle": bad}).save(tmp_path / "v.npz")
    assert main(["data", "info", str(tmp_path / "v.npz")]) == 2
    _one_line(capsys, "mass_kg")


def test_a_vehicle_whose_rotors_sit_in_one_place_is_refused():
    with pytest.raises(ConfigError, match="co-located or in a line"):
        PELICAN.replace(rotor_positions_m=((0.1, 0.0, 0.0),) * 4)
    with pytest.raises(ConfigError, match="co-located or in a line"):
        PELICAN.replace(rotor_positions_m=((0.1, 0, 0), (0.2, 0, 0), (-0.1, 0, 0), (-0.2, 0, 0)))


def test_a_vehicle_file_that_takes_a_profiles_name_must_be_that_profile(tmp_path):
    toml = "\n".join(
        f"{k} = {json.dumps(v)}" for k, v in PELICAN.to_dict().items() if not isinstance(v, (dict, type(None)))
    )
    same = tmp_path / "same.toml"
    same.write_text(toml)
    assert vehicle_profile(same).mass_kg == PELICAN.mass_kg
    other = tmp_path / "heavy.toml"
    other.write_text(toml.replace(f"mass_kg = {PELICAN.mass_kg}", f"mass_kg = {1.1 * PELICAN.mass_kg}"))
    with pytest.raises(ConfigError, match="names itself 'pelican' but is not that profile"):
        vehicle_profile(other)


@pytest.mark.parametrize(
    "rows, needle",
    [
        ("0,0,0,1\n1,0,0,-0.5\n2,0,0,1", "pz = -0.5 m (below the floor)"),
        ("0,0,0,1\n1,1e30,0,1\n2,0,0,1", "px = 1e+30 m"),
        ("0,0,0,1,90\n1,0,0,1,90\n2,0,0,1,90", "looks like degrees"),
        ("0,0,0,1\n1000000000,1,0,1", "spans 1e+09 s"),
    ],
)
def test_an_implausible_reference_is_refused_for_every_controller(rows, needle, tmp_path, capsys):
    header = "t_s,px,py,pz,yaw" if rows.count(",") > rows.count("\n") * 3 + 3 else "t_s,px,py,pz"
    ref = tmp_path / "ref.csv"
    ref.write_text(f"{header}\n{rows}\n")
    assert main(["track", "--path", str(ref), "--controllers", "se3", "--out", str(tmp_path / "o")]) == 2
    _one_line(capsys, needle)
    assert not (tmp_path / "o").exists()


def test_a_wrapped_yaw_in_radians_is_taken(tmp_path):
    from dkmpc.sim.references import from_csv

    ref = tmp_path / "wrap.csv"
    ref.write_text("t_s,px,py,pz,yaw\n0,0,0,1,3.0\n1,0,0,1,-3.1\n2,0,0,1,-2.9\n")
    assert from_csv(ref).states(201).shape == (201, 12)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_a_fifo_is_refused_without_reading_it(tmp_path, capsys):
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    assert main(["data", "info", str(fifo)]) == 2  # would block forever if it were opened
    _one_line(capsys, "not a regular file")
    argv = ["track", "--path", str(fifo), "--controllers", "se3", "--out", str(tmp_path / "o")]
    assert main(argv) == 2
    _one_line(capsys, "not a regular file")
    for name, argv in (
        ("pipe.json", ["train", "--config", "FIFO", "--show-config"]),
        ("pipe.toml", ["track", "--controllers", "se3", "--vehicle", "FIFO", "--out", str(tmp_path / "o")]),
        ("map.toml", ["data", "info", str(tmp_path / "x.csv"), "--mapping", "FIFO"]),
    ):
        other = tmp_path / name
        os.mkfifo(other)
        assert main([str(other) if a == "FIFO" else a for a in argv]) == 2  # a config, a vehicle, a mapping
        _one_line(capsys, "not a regular file")


class Evil:
    """Not a tensor nor plain data: ``torch.load(weights_only=True)`` refuses to build it."""


def test_a_pickled_checkpoint_is_one_line(tmp_path, capsys):
    import torch

    data = tmp_path / "d.npz"
    FlightSet([_flight(400) for _ in range(6)]).save(data)
    ckpt = tmp_path / "c.pt"
    torch.save({"format": "x", "obj": Evil()}, ckpt)
    argv = ["train", "--data", str(data), "--out", str(tmp_path / "m.safetensors"), "--vehicle", "pelican"]
    assert main([*argv, "--checkpoint", str(ckpt), "--resume", "--set", "epochs=1", "--no-progress"]) == 2
    _one_line(capsys, "c.pt", "not a readable training checkpoint", "pickled objects")
    assert not (tmp_path / "m.safetensors").exists()


def test_a_model_is_not_scored_on_another_vehicles_data(tmp_path, capsys):
    from dkmpc.experiments.setup import shipped_model_path
    from dkmpc.plant.profiles import CRAZYFLIE

    path = tmp_path / "cf.npz"
    FlightSet([_flight() for _ in range(3)], {"vehicle": CRAZYFLIE.to_dict()}).save(path)
    argv = ["evaluate", "--model", str(shipped_model_path()), "--data", str(path), "--out", str(tmp_path / "e")]
    assert main(argv) == 2
    _one_line(capsys, "flown by 'crazyflie', not by 'pelican'", "mass_kg")
    assert not (tmp_path / "e").exists()
