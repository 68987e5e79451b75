"""Plausibility on every load: physical ranges, one sample time per set, the rate a caller needs."""

import numpy as np
import pytest

from dkmpc.data.csv import write_flight_csv
from dkmpc.data.flight import Flight, FlightSet
from dkmpc.data.loaders import load_flights
from dkmpc.data.plausibility import check_flight, check_rate, check_set
from dkmpc.errors import DataFormatError


def flight(n=50, dt=0.01, name="f"):
    t = np.arange(n) * dt
    x = np.zeros((n, 12))
    x[:, 2] = 1.0 + 0.1 * t
    x[:, 5] = 0.5 * t
    return Flight(t, x, np.full((n, 4), 500.0), np.full((n, 4), 490.0), {"name": name})


def test_plausible_data_passes_every_format(tmp_path, kit):
    check_set(FlightSet([flight(), flight()]), source="mem", expected_dt_s=0.01)
    write_flight_csv(flight(), tmp_path / "ok.csv")
    load_flights(tmp_path / "ok.csv", expected_dt_s=0.01)
    load_flights(kit.write("ok.mat", [kit.to_fields(kit.make_truth(100, seed=1))]))
    FlightSet([flight()]).save(tmp_path / "ok.npz")
    load_flights(tmp_path / "ok.npz")


def test_a_huge_value_is_named_by_file_flight_sample_and_channel(tmp_path):
    f = flight()
    f.x[17, 7] = 1e30
    write_flight_csv(f, tmp_path / "huge.csv")
    with pytest.raises(DataFormatError, match=r"huge.csv, flight 1 \(f\), sample 17, channel vy: 1e\+30 outside"):
        load_flights(tmp_path / "huge.csv")


@pytest.mark.parametrize(
    "row, col, value, channel",
    [(3, 3, 20.0, "roll"), (4, 4, 1.7, "pitch"), (5, 9, 150.0, "p"), (6, 0, -2000.0, "px"), (7, 12, -1.0, "w1")],
)
def test_each_bound(row, col, value, channel):
    f = flight()
    if col < 12:
        f.x[row, col] = value
    else:
        f.u[row, col - 12] = value
    with pytest.raises(DataFormatError, match=rf"sample {row}, channel {channel}:"):
        check_flight(f, source="s.npz")


def test_rotor_speeds_in_rpm_are_refused():
    f = flight()
    f.rotor_speeds[:] = 21000.0  # rpm read as rad/s
    with pytest.raises(DataFormatError, match="channel rotor1: 21000 outside the plausible range"):
        check_flight(f)


def test_degrees_read_as_radians_are_refused(kit):
    path = kit.write("deg.mat", [kit.to_fields(kit.make_truth(200, seed=2, tilt_rad=0.5), unit="deg")])
    with pytest.raises(DataFormatError, match="channel roll"):
        load_flights(path, angle_unit="rad")
    load_flights(path)  # detected as degrees: plausible


def test_a_5_hz_file_names_the_rate_found_and_needed(tmp_path):
    write_flight_csv(flight(dt=0.2), tmp_path / "slow.csv")
    want = r"slow.csv: sampled at 5 Hz \(dt 0.2 s\); this needs 100 Hz \(dt 0.01 s\)"
    with pytest.raises(DataFormatError, match=want):
        load_flights(tmp_path / "slow.csv", expected_dt_s=0.01)
    with pytest.raises(DataFormatError, match=want):  # the project's 100 Hz is the default
        load_flights(tmp_path / "slow.csv")
    load_flights(tmp_path / "slow.csv", expected_dt_s=None)  # any rate asked for: it loads
    with pytest.raises(DataFormatError, match="sampled at 5 Hz"):
        check_rate(FlightSet([flight(dt=0.2)]), 0.01)
    check_rate(0.01, 0.01)


def test_mixed_rates_in_a_set_and_unsteady_sampling(tmp_path):
    folder = tmp_path / "mixed"
    folder.mkdir()
    write_flight_csv(flight(name="a"), folder / "a.csv")
    write_flight_csv(flight(dt=0.02, name="b"), folder / "b.csv")
    write_flight_csv(flight(name="c"), folder / "c.csv")
    with pytest.raises(DataFormatError, match=r"mixed sample rates: flight 2 \(b\) from b.csv at 50 Hz .* at 100 Hz"):
        load_flights(folder)
    # the file is named even when the flights' names do not say it (CSVs written from another set)
    for name in ("a", "b", "c"):
        text = (folder / f"{name}.csv").read_text().replace(f'"name": "{name}"', '"name": "flight 1"')
        (folder / f"{name}.csv").write_text(text)
    with pytest.raises(DataFormatError, match=r"flight 2 \(flight 1\) from b.csv at 50 Hz"):
        load_flights(folder)
    f = flight()
    f.t_s[30:] += 0.05  # a hole: one interval of 0.06 s
    with pytest.raises(DataFormatError, match=r"sample 30: sample interval 0.06 s where the flight's is 0.01 s"):
        check_flight(f, source="gap.csv")


def _hover_set(scale_u=1.0, scale_w=1.0, n=300):
    from dkmpc.plant.profiles import PELICAN

    hover = PELICAN.hover_speed_rad_s
    x = np.zeros((n, 12))
    x[:, 2] = 1.0
    u = np.full((n, 4), scale_u * hover)
    return FlightSet([Flight(np.arange(n) * 0.01, x, u, scale_w * u, {"name": "h"})], {"input_source": "commanded"})


def test_data_that_are_not_the_vehicles_are_said_so():
    from dkmpc.data.plausibility import vehicle_mismatch
    from dkmpc.plant.profiles import PELICAN

    assert vehicle_mismatch(_hover_set(), PELICAN) == []  # the negative control: the vehicle's own hover
    (line,) = vehicle_mismatch(_hover_set(scale_u=1.4), PELICAN, source="f.npz")
    assert line.startswith("f.npz: the median input is") and "+40 % from pelican's hover speed" in line
    beyond = vehicle_mismatch(_hover_set(scale_u=2.5), PELICAN)
    assert any("beyond pelican's rotor range" in s for s in beyond)
    (mapped,) = vehicle_mismatch(_hover_set(scale_w=1.5), PELICAN)
    assert "measured rotor speeds are +50 % from the commanded ones" in mapped


def test_data_info_warns_on_another_vehicles_data_and_labels_measured_inputs(tmp_path, capsys):
    from dkmpc.cli import main

    path = tmp_path / "h.npz"
    _hover_set(scale_u=1.4).save(path)
    assert main(["data", "info", str(path), "--vehicle", "pelican"]) == 0
    err = capsys.readouterr().err
    assert err.count("warning:") == 1 and "+40 %" in err
    fs = _hover_set()
    fs.meta["input_source"] = "measured"
    fs.save(tmp_path / "m.npz")
    assert main(["data", "info", str(tmp_path / "m.npz")]) == 0
    assert "(measured, rad/s)" in capsys.readouterr().out
