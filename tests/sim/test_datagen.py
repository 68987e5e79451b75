import numpy as np
import pytest

from dkmpc.data.summary import summarize
from dkmpc.errors import ConfigError
from dkmpc.plant.profiles import PELICAN
from dkmpc.plant.rotorpy_plant import RotorPyPlant
from dkmpc.plots.data_plots import plot_state_histograms
from dkmpc.sim.batch_fleet import BatchPlantFleet
from dkmpc.sim.closed_loop import Arena
from dkmpc.sim.datagen import draw_flight, flight_seed, simulate_flights

P = PELICAN


@pytest.fixture(scope="module")
def small():
    return simulate_flights(3, 3.0, seed=11, progress=False, workers=1)


@pytest.fixture(scope="module")
def small_seq():
    """The reference path: one RotorPyPlant and SE3Controller per flight."""
    return simulate_flights(3, 3.0, seed=11, progress=False, workers=1, batched=False)


def test_shapes_dt_and_meta(small):
    assert len(small) == 3 and small.meta["n_redrawn"] == 0 and small.meta["vehicle"] == P.to_dict()
    for i, f in enumerate(small):
        assert f.x.shape == (300, 12) and f.u.shape == (300, 4) and f.rotor_speeds.shape == (300, 4)
        np.testing.assert_allclose(np.diff(f.t_s), 0.01)
        assert f.meta["source"] == "rotorpy" and f.meta["seed"] == 11 and f.meta["flight"] == i
        assert f.meta["episode"] in ("minsnap", "sweep", "steps")
        # the log starts at rest, rotors at hover
        np.testing.assert_allclose(f.x[0, 6:12], 0.0)
        np.testing.assert_allclose(f.rotor_speeds[0], P.hover_input)
        assert np.all(f.u >= P.rotor_speed_min_rad_s) and np.all(f.u <= P.rotor_speed_max_rad_s)


@pytest.mark.parametrize("batched", [True, False])
def test_reproducible_and_seed_dependent(small, small_seq, batched):
    # neither the worker count nor the batch size matters, bit for bit, on either path
    again = simulate_flights(3, 3.0, seed=11, progress=False, workers=2, batch_flights=1, batched=batched)
    for a, b in zip(small if batched else small_seq, again):
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.u, b.u)
        np.testing.assert_array_equal(a.rotor_speeds, b.rotor_speeds)
        assert a.meta == b.meta
    other = simulate_flights(1, 3.0, seed=12, progress=False, workers=1)
    assert np.abs(other[0].u - small[0].u).max() > 1.0


def _replay(plant, f):
    """States and rotor speeds of ``plant`` (a Plant or a fleet of one) fed the flight's logged commands."""
    fleet = isinstance(plant, BatchPlantFleet)
    x = plant.reset(f.x[:1] if fleet else f.x[0], np.random.default_rng(0))
    xs, rs = [x], [plant.rotor_speeds]
    for u in f.u[:-1]:
        xs.append(plant.step(u[None] if fleet else u))
        rs.append(plant.rotor_speeds)
    return np.array(xs).reshape(f.x.shape), np.array(rs).reshape(f.rotor_speeds.shape)


def test_logged_u_reproduces_x_open_loop(small, small_seq):
    # each path's logged commands reproduce its states exactly on its own plant, the other's to round-off
    for fb, fs in zip(small, small_seq):
        x, r = _replay(RotorPyPlant(P, aero=True, integrator=fs.meta["integrator"]), fs)
        np.testing.assert_array_equal(x, fs.x)
        np.testing.assert_array_equal(r, fs.rotor_speeds)
        x, r = _replay(BatchPlantFleet(P, 1, aero=True), fb)
        np.testing.assert_array_equal(x, fb.x)
        np.testing.assert_array_equal(r, fb.rotor_speeds)
        x, r = _replay(RotorPyPlant(P, aero=True, integrator="rk4"), fb)
        np.testing.assert_allclose(x, fb.x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(r, fb.rotor_speeds, rtol=0, atol=1e-9)


def test_batched_path_equals_sequential(small, small_seq):
    # same seeds, same flights: states, commands and rotor speeds to round-off, and the same meta
    assert [f.meta for f in small] == [f.meta for f in small_seq]
    assert small.meta["batched"] and not small_seq.meta["batched"]
    drop = ("batched", "wall_time_s")
    assert {k: v for k, v in small.meta.items() if k not in drop} == {
        k: v for k, v in small_seq.meta.items() if k not in drop
    }
    for a, b in zip(small, small_seq):
        np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.rotor_speeds, b.rotor_speeds, rtol=0, atol=1e-9)
    # negative control: another seed's flights are far from these
    assert np.abs(simulate_flights(1, 3.0, seed=12, progress=False, workers=1)[0].x - small[0].x).max() > 0.01


def test_batched_path_in_wind_equals_sequential():
    kw = {"n_flights": 2, "duration_s": 2.0, "seed": 4, "wind_max_m_s": 4.0, "progress": False, "workers": 1}
    a, b = simulate_flights(**kw), simulate_flights(**kw, batched=False)
    assert all(np.linalg.norm(f.meta["wind_mean_m_s"]) > 0.1 for f in a)
    for fa, fb in zip(a, b):
        np.testing.assert_allclose(fa.x, fb.x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(fa.u, fb.u, rtol=0, atol=1e-9)
    # the wind acts: the same flight in calm air differs
    calm = simulate_flights(**{**kw, "wind_max_m_s": 0.0})
    assert np.abs(calm[0].x[:, 0:3] - a[0].x[:, 0:3]).max() > 1e-3


def _histograms(fs):
    fig = plot_state_histograms(fs)
    return [[p.get_height() for p in ax.patches] for ax in fig.axes], [ax.get_xlim() for ax in fig.axes]


def test_data_statistics_and_coverage_histograms_equal_on_both_paths(small, small_seq):
    sa, sb = summarize(small, "npz"), summarize(small_seq, "npz")
    for k in ("state_min", "state_max", "input_min", "input_max"):
        np.testing.assert_allclose(sa[k], sb[k], rtol=0, atol=1e-9)
    assert sa["samples"] == sb["samples"] and sa["flights"] == sb["flights"]
    xa, xb = np.concatenate([f.x for f in small]), np.concatenate([f.x for f in small_seq])
    np.testing.assert_allclose(xa.mean(0), xb.mean(0), rtol=0, atol=1e-10)
    np.testing.assert_allclose(xa.std(0), xb.std(0), rtol=0, atol=1e-10)
    (ha, la), (hb, lb) = _histograms(small), _histograms(small_seq)
    assert ha == hb and sum(map(sum, ha)) == 16 * small.samples
    np.testing.assert_allclose(la, lb, rtol=0, atol=1e-6)


def test_dither_is_in_u(small):
    # the command differs from what the SE3 controller alone would send
    from dkmpc.control.classic.se3 import SE3Controller

    f = small[0]
    c = SE3Controller(P)
    ref = np.tile(f.x[0], (2, 1))
    u_se3 = c.compute(f.x[0], ref).u
    frac = f.meta["dither_frac"]
    assert 0.02 <= frac <= 0.06
    assert np.abs(f.u[0] - u_se3).max() > 0.1


def test_excites_beyond_hover():
    fs = simulate_flights(3, 12.0, seed=3, progress=False, workers=2)
    x = np.concatenate([f.x for f in fs])
    speed = np.linalg.norm(x[:, 6:9], axis=1)
    tilt = np.degrees(np.arccos(np.cos(x[:, 3]) * np.cos(x[:, 4])))
    assert speed.max() > 1.0 and tilt.max() > 8.0
    assert np.ptp(x[:, 0:3], axis=0).min() > 0.5 and np.ptp(x[:, 5]) > 0.5
    assert speed.max() < 5.0 and tilt.max() < 70.0
    assert np.all(np.abs(x[:, :3]) < 10) and x[:, 2].min() > 0.0


def test_crashed_paths_are_redrawn_so_exactly_n_flights_are_written(small):
    # a small arena: flight 0's first two paths leave it, its third does not
    arena = Arena(lo_m=(-0.4, -0.4, 0.0), hi_m=(0.4, 0.4, 20.0))
    fs = simulate_flights(3, 3.0, seed=11, progress=False, workers=1, arena=arena)
    assert len(fs) == 3 and fs.meta["n_redrawn"] == 2
    assert [(r["flight"], r["attempt"]) for r in fs.meta["redrawn"]] == [(0, 0), (0, 1)]
    assert all("left the arena" in r["reason"] for r in fs.meta["redrawn"])
    assert fs[0].meta["redraw"] == 2 and fs[1].meta["redraw"] == 0
    for f in fs:  # nothing kept leaves the arena
        assert all(arena.check(x) is None for x in f.x)
    # the flights that did not crash are the ones the normal arena gives, and the redraw is a new path
    np.testing.assert_array_equal(fs[1].x, small[1].x)
    assert fs[0].x.shape == small[0].x.shape and not np.array_equal(fs[0].x, small[0].x)
    d2 = draw_flight(11, 0, 2, P, simulate_flights.__globals__["DataSettings"](duration_s=3.0))
    assert fs[0].meta["episode"] == d2.episode
    # seeds: the first draw of flight i is SeedSequence(seed).spawn(n)[i]; redraws are independent keys
    a, b = np.random.SeedSequence(11).spawn(3)[2], flight_seed(11, 2, 0)
    assert np.random.default_rng(a).random() == np.random.default_rng(b).random()
    assert flight_seed(11, 2, 1).spawn_key == (2, 1)
    # a vehicle that cannot follow its paths is reported, not looped on forever
    weak = PELICAN.replace(rotor_speed_max_rad_s=P.hover_speed_rad_s * 1.001)
    with pytest.raises(ConfigError, match="crashed"):
        simulate_flights(1, 6.0, seed=5, vehicle=weak, dither=(0.06, 0.06), progress=False, workers=1)


def test_wind_recorded_and_bad_arguments():
    fs = simulate_flights(1, 1.0, seed=1, wind_max_m_s=3.0, progress=False, workers=1)
    w = np.array(fs[0].meta["wind_mean_m_s"])
    assert 0 < np.linalg.norm(w) <= 3.0
    for kw in ({"dither": (0.1, 0.05)}, {"max_speed_m_s": 0.0}, {"wind_max_m_s": -1.0}, {"integrator": "euler"}):
        with pytest.raises(ConfigError):
            simulate_flights(1, 1.0, seed=1, progress=False, workers=1, **kw)
    with pytest.raises(ConfigError):
        simulate_flights(0, 1.0, seed=1, progress=False)
    with pytest.raises(ConfigError, match="batched=False"):
        simulate_flights(1, 1.0, seed=1, integrator="RK45", progress=False)
    fs = simulate_flights(1, 0.2, seed=1, integrator="RK45", batched=False, progress=False, workers=1)
    assert fs[0].meta["integrator"] == "RK45" and not fs.meta["batched"]


def test_cli_sequential_flag(tmp_path, monkeypatch):
    import dkmpc.sim.datagen as sim
    from dkmpc.cli import main
    from dkmpc.data.flight import Flight, FlightSet

    calls: list[dict] = []

    def fake(n_flights, duration_s, seed, **kwargs):
        calls.append(kwargs)
        return FlightSet([Flight(np.arange(5) * 0.01, np.zeros((5, 12)), np.full((5, 4), 500.0))], {})

    monkeypatch.setattr(sim, "simulate_flights", fake)
    argv = ["data", "simulate", "--flights", "1", "--duration-s", "0.5", "--force"]
    assert main([*argv, "--out", str(tmp_path / "a.npz")]) == 0
    assert main([*argv, "--out", str(tmp_path / "b.npz"), "--sequential"]) == 0
    assert "batched" not in calls[0] and calls[1]["batched"] is False


def test_path_reference_windows_are_reference_windows():
    from dkmpc.sim.datagen import PathReference
    from dkmpc.sim.references import Reference

    states = np.random.default_rng(0).normal(size=(50, 12))
    a, b = PathReference(states, 0.01, "excitation:x"), Reference(states, 0.01, "excitation:x")
    for k in (0, 1, 30, 48, 49, 50, 60):
        for h in (0, 1, 5):
            w = a.window(k, h)
            np.testing.assert_array_equal(w, b.window(k, h))
            w[:] = 0.0  # a copy, not a view
    assert np.array_equal(a.states(50), states) and a.n_samples == 50
