"""The learned NMPC residual: known answers on simulated flights, the file, the CasADi graph."""

import numpy as np
import pytest

from dkmpc.control.nmpc.residual import (
    ResidualConfig,
    fit_residual,
    load_residual,
    residual_targets,
    save_residual,
)
from dkmpc.errors import ConfigError, ModelFileError
from dkmpc.experiments.setup import PlantSpec
from dkmpc.plant.profiles import PELICAN
from dkmpc.sim.datagen import simulate_flights

#: A vehicle unlike its profile: heavier, weaker props, slower motors, three times the drag.
TRUE = PlantSpec(drag_scale=3, motor_tau_scale=2, mass_scale=1.25, thrust_scale=0.9).true_vehicle()


@pytest.fixture(scope="module")
def flights():
    return simulate_flights(4, 8.0, 0, vehicle=TRUE, progress=False, workers=1)


def test_the_true_vehicles_own_model_leaves_no_residual_and_the_profile_does(flights):
    _, _, own, _ = residual_targets(flights, TRUE, "full")
    _, _, profile, _ = residual_targets(flights, PELICAN, "full")
    rms = lambda r: np.sqrt(np.mean(r**2, axis=0))
    assert rms(own).max() < 0.05  # central differences of RK4 flights: round-off of the derivative only
    assert rms(profile)[2] > 1.0  # the profile's thrust and mass are wrong: m/s^2 along body z
    # the rigid model of the true vehicle misses its drag: a residual in the horizontal axes
    _, _, rigid, _ = residual_targets(flights, TRUE, "rigid")
    assert rms(rigid)[:2].max() > 5 * rms(own)[:2].max()


def test_the_residual_learns_what_the_profile_gets_wrong_and_survives_its_file(flights, tmp_path):
    cfg = ResidualConfig(hidden=(16,), epochs=30, batch_size=64, lr=1e-2, seed=1)
    model = fit_residual(flights, PELICAN, cfg)
    rep = model.report
    assert rep["val_rmse_with_residual_m_s2"] < 0.2 * rep["val_rmse_model_m_s2"]
    assert rep["flights"] == 4 and rep["val_flights"] == 1
    path = save_residual(tmp_path / "residual.bin", model)  # any file name
    again = load_residual(path)
    x, w, _, _ = residual_targets(flights.subset([0]), PELICAN, "full")
    assert np.array_equal(again(x, w), model(x, w))
    # the CasADi graph is the same network
    f = model.casadi()
    for k in (0, len(x) // 2, len(x) - 1):
        assert np.allclose(np.asarray(f(x[k], w[k])).ravel(), model(x[k : k + 1], w[k : k + 1])[0], atol=1e-12)
    # seeded: the same config learns the same weights
    assert np.array_equal(fit_residual(flights, PELICAN, cfg).weights[0], model.weights[0])


def test_a_changed_or_foreign_file_is_refused(flights, tmp_path):
    model = fit_residual(flights, PELICAN, ResidualConfig(hidden=(4,), epochs=1))
    path = save_residual(tmp_path / "r.safetensors", model)
    data = bytearray(path.read_bytes())
    data[-3] ^= 0xFF  # a weight's byte
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(bytes(data))
    with pytest.raises(ModelFileError, match="SHA-256"):
        load_residual(bad)
    with pytest.raises(ModelFileError, match="no such"):
        load_residual(tmp_path / "missing.safetensors")
    from dkmpc.experiments.setup import shipped_model_path

    with pytest.raises(ModelFileError, match="give it to --model"):
        load_residual(shipped_model_path())


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"hidden": (0,)}, "hidden"),
        ({"epochs": 0}, "epochs"),
        ({"lr": True}, "lr"),
        ({"val_fraction": 1.0}, "val_fraction"),
        ({"nmpc_model": "exact"}, "nmpc_model"),
        ({"dropout": 0.1}, "unknown config keys"),
    ],
)
def test_config_refusals(changes, match):
    with pytest.raises(ConfigError, match=match):
        ResidualConfig().replace(**changes)


def test_one_flight_is_not_enough(flights):
    with pytest.raises(ConfigError, match="2 flights"):
        fit_residual(flights.subset([0]), PELICAN, ResidualConfig(epochs=1))


def test_dkmpc_train_learns_a_residual_into_any_file_name(flights, tmp_path, capsys):
    import json

    from dkmpc.cli import main

    data = tmp_path / "heavy.npz"
    flights.save(data)
    out = tmp_path / "residual.dat"
    argv = ["train", "--preset", "nmpc-residual", "--data", str(data), "--vehicle", "pelican", "--out", str(out)]
    assert main([*argv, "--set", "epochs=2", "--set", "hidden=8", "--seed", "2"]) == 0
    said = capsys.readouterr().out
    assert "pelican's full model from 4 flights" in said and "--residual-model" in said
    model = load_residual(out)
    assert model.vehicle.name == "pelican" and model.report["config"]["seed"] == 2
    assert [w.shape for w in model.weights] == [(8, 10), (3, 8)]
    import dkmpc

    flown = dkmpc.pilot("nmpc_residual", 5, model=out)  # the script's way: the residual as the model
    assert flown.controller.inner.inner.residual.vehicle.name == "pelican"  # integral -> observer -> NMPC
    with pytest.raises(ConfigError, match="needs its residual model"):
        dkmpc.pilot("nmpc_residual", 5)
    assert main([*argv, "--set", "epochs=2"]) == 2  # an earlier output is refused without --force
    assert "--force" in capsys.readouterr().err
    assert main(["train", "--preset", "nmpc-residual", "--set", "lr=2", "--show-config"]) == 2
    assert "lr = 2" in capsys.readouterr().err
    assert main(["train", "--preset", "nmpc-residual", "--split", "speed", "--show-config"]) == 2
    assert "--split" in capsys.readouterr().err
    assert main(["train", "--preset", "nmpc-residual", "--show-config"]) == 0
    assert json.loads(capsys.readouterr().out)["hidden"] == [32, 32]


def _fly(spec, world, ref, x0):
    from dkmpc.sim.closed_loop import run_closed_loop

    (factory,) = spec.factories().values()
    pilot = factory(10)
    res = run_closed_loop(world(), pilot.controller, ref, x0, estimator=pilot.estimator, duration_s=ref.duration_s,
                          rng=np.random.default_rng(0), signals=world.signals, name="nmpc")  # fmt: skip
    return res, pilot


def test_nmpc_with_the_learned_residual_tracks_the_unlike_vehicle_closer_than_nominal_nmpc(flights, tmp_path):
    from dkmpc.experiments.common import start_on
    from dkmpc.experiments.setup import ControllerSpec
    from dkmpc.experiments.track import build_path
    from dkmpc.sim.metrics import metrics_dict

    cfg = ResidualConfig(hidden=(16,), epochs=30, batch_size=64, lr=1e-2, seed=1)
    path = save_residual(tmp_path / "r.safetensors", fit_residual(flights, PELICAN, cfg))
    world = PlantSpec(drag_scale=3, motor_tau_scale=2, mass_scale=1.25, thrust_scale=0.9)
    ref = build_path("circle", 3.0, 0.01, 1.5, 2.0)
    rmse = {}
    for name, extra in (("nmpc_fast", {}), ("nmpc_residual", {"residual_model": str(path)})):
        spec = ControllerSpec(names=(name,), vehicle=PELICAN, integral=False, observer=False, **extra)
        res, _ = _fly(spec, world.factory(), ref, start_on(ref))
        m = metrics_dict(res)
        assert not m["crashed"] and m["solver_failures"] == 0
        rmse[name] = m["rmse_position_m"]
    # without the observer and the integral action, only the residual corrects the heavier, weaker vehicle
    assert rmse["nmpc_residual"] < 0.5 * rmse["nmpc_fast"]
    # a residual of another vehicle is refused where the controllers are built
    from dkmpc.plant.profiles import CRAZYFLIE

    with pytest.raises(ConfigError, match="cannot correct NMPC believing 'crazyflie'"):
        ControllerSpec(names=("nmpc_residual",), vehicle=CRAZYFLIE, residual_model=str(path)).factories()
    with pytest.raises(ConfigError, match="needs its residual model"):
        ControllerSpec(names=("nmpc_residual",))


def test_nmpc_keeps_a_soft_tilt_limit_and_says_it():
    from dkmpc.experiments.setup import ControllerSpec
    from dkmpc.sim.references import step_sequence

    ref = step_sequence(np.array([[4.0, 0.0, 1.5, 0.0]]), 2.5, 0.01)
    x0 = np.zeros(12)
    x0[2] = 1.5
    tilt = lambda r: float(np.max(np.maximum(np.abs(r.x[:, 3]), np.abs(r.x[:, 4]))))
    capped, pilot = _fly(ControllerSpec(names=("nmpc_fast",), tilt_rad=0.2), PlantSpec().factory(), ref, x0)
    free, free_pilot = _fly(ControllerSpec(names=("nmpc_fast",), envelope="own"), PlantSpec().factory(), ref, x0)
    assert pilot.tilt_limit_rad == 0.2 and free_pilot.tilt_limit_rad is None
    assert tilt(capped) < 0.2 + 0.03  # soft: a little over, never far
    assert tilt(free) > 0.35  # the negative control: a 4 m step without the limit tilts far more


def test_a_reference_beyond_the_tilt_limit_is_cut_not_chased():
    """A 3 m/s circle of 3 m asks 34 deg of a vehicle that lifts 1.29x its weight, whose limit is 31 deg:
    NMPC flies it within the limit (the negative control: a linear penalty term, a kink at the limit, diverged)."""
    from dkmpc.experiments.common import start_on
    from dkmpc.experiments.setup import ControllerSpec
    from dkmpc.experiments.track import build_path
    from dkmpc.sim.metrics import metrics_dict

    heavy = PlantSpec(mass_scale=1.25, thrust_scale=0.9, motor_tau_scale=2, drag_scale=3).true_vehicle()
    ref = build_path("circle", 6.0, 0.01, 3.0, 3.0)
    world = PlantSpec(vehicle=heavy).factory()
    out = {}
    for label, nmpc in (("default", {}), ("kinked", {"tilt_linear": 1e5})):
        res, pilot = _fly(ControllerSpec(names=("nmpc_fast",), vehicle=heavy, nmpc=nmpc), world, ref, start_on(ref))
        out[label] = (metrics_dict(res), float(np.max(np.abs(res.x[:, 3:5]))), pilot.tilt_limit_rad)
    m, tilt, limit = out["default"]
    assert not m["crashed"] and m["rmse_position_m"] < 0.05 and tilt < limit + 0.01
    assert out["kinked"][0]["rmse_position_m"] > 3 * m["rmse_position_m"]
