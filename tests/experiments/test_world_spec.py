"""PlantSpec: plant mismatch, wind and the signal chain reach the experiments; the factories pickle."""

import pickle

import numpy as np
import pytest

from dkmpc.errors import ConfigError
from dkmpc.experiments.common import World, fly_all, hover_at, signals_of
from dkmpc.experiments.setup import ControllerSpec, PlantSpec
from dkmpc.experiments.track import build_path, track
from dkmpc.plant.profiles import CRAZYFLIE, PELICAN
from dkmpc.plant.wind import ConstantWind, DrydenGusts
from dkmpc.sim.references import circle, figure_eight, helix, lissajous, step_sequence
from dkmpc.sim.sensors import SensorModel
from dkmpc.sim.world import SignalChain


def test_spec_builds_the_scaled_plant_and_its_chain():
    spec = PlantSpec(mass_scale=1.2, inertia_scale=0.8, thrust_scale=0.9, torque_scale=1.1, motor_tau_scale=2.0)
    v = spec.true_vehicle()
    assert v.mass_kg == pytest.approx(1.2 * PELICAN.mass_kg)
    assert (v.ixx_kg_m2, v.iyy_kg_m2, v.izz_kg_m2) == pytest.approx(
        (0.8 * PELICAN.ixx_kg_m2, 0.8 * PELICAN.iyy_kg_m2, 0.8 * PELICAN.izz_kg_m2)
    )
    assert v.k_thrust == pytest.approx(0.9 * PELICAN.k_thrust) and v.k_torque == pytest.approx(1.1 * PELICAN.k_torque)
    assert v.motor_tau_s == pytest.approx(2 * PELICAN.motor_tau_s)
    plant = spec()
    assert plant.vehicle == v and spec.vehicle == PELICAN
    world = PlantSpec(sensors=SensorModel.preset("nominal"), act_delay_steps=2, meas_delay_steps=1).factory()
    assert isinstance(world, World) and signals_of(world) == SignalChain(SensorModel.preset("nominal"), 1, 2)
    assert signals_of(lambda: plant) == SignalChain()
    assert PlantSpec().wind_field() is None
    assert isinstance(PlantSpec(wind_m_s=(3.0, 0.0, 0.0)).wind_field(), ConstantWind)
    assert isinstance(PlantSpec(wind_m_s=(3.0, 0.0, 0.0), gusts_sigma_m_s=1.0)().wind, DrydenGusts)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"mass_scale": 0.0}, "mass_scale"),
        ({"thrust_scale": float("nan")}, "thrust_scale"),
        ({"gusts_sigma_m_s": -1.0}, "gusts_sigma_m_s"),
        ({"wind_m_s": (1.0, 2.0)}, "wind_m_s"),
        ({"act_delay_steps": -1}, "act_delay_steps"),
        ({"thrust_scale": 0.5}, "not a vehicle"),
    ],
)
def test_spec_refuses(kw, match):
    with pytest.raises(ConfigError, match=match):
        PlantSpec(**kw)


def test_mismatch_acts_on_the_plant_not_the_controller():
    """SE3 (nominal vehicle) holding hover sags on a heavier true plant; on the nominal one it holds (control)."""
    ref = step_sequence(np.array([[0.0, 0.0, 1.5, 0.0]]), 1.5)
    se3 = ControllerSpec(names=("se3",)).factories()
    sag = {}
    for scale in (1.0, 1.2):
        res = fly_all(se3, PlantSpec(mass_scale=scale).factory(), ref, hover_at(ref), horizon=1, duration_s=1.5, seed=0)
        sag[scale] = res["se3"].x[-1, 2] - 1.5
    assert abs(sag[1.0]) < 0.005 and sag[1.2] < -0.02


def test_fly_all_flies_the_worlds_chain(fakes):
    ref = step_sequence(np.array([[0.0, 0.0, 1.0, 0.0]]), 0.3)
    ctrl = {"pd": lambda h: fakes.pilot(fakes.FakePD(horizon=h))}
    res = fly_all(ctrl, World(fakes.FakePlant, SignalChain(act_delay_steps=3)), ref, hover_at(ref), horizon=2,
                  duration_s=0.3, seed=0)["pd"]  # fmt: skip
    np.testing.assert_array_equal(res.u[:3], np.tile(fakes.FAKE_VEHICLE.hover_input, (3, 1)))
    np.testing.assert_array_equal(res.u[3:], res.commands[:-3])


def test_factories_and_worlds_pickle():
    facts = ControllerSpec(names=("dkmpc", "nmpc_fast", "se3")).factories()
    back = pickle.loads(pickle.dumps((facts, PlantSpec(gusts_sigma_m_s=1.0, mass_scale=1.1).factory())))
    assert set(back[0]) == {"dkmpc", "nmpc_fast", "se3"}
    assert back[0]["dkmpc"](5).controller.horizon == 5
    assert back[0]["se3"].uses_horizon is False and back[0]["nmpc_fast"].uses_horizon is True
    assert back[1]().vehicle.mass_kg == pytest.approx(1.1 * PELICAN.mass_kg)


def test_dkmpc_and_nmpc_fly_with_integral_action_unless_told_not_to(monkeypatch):
    monkeypatch.setenv("DKMPC_BACKEND", "python")  # the Python pilot's layers (the C backend holds them in C)
    from dkmpc.control.disturbance import DisturbanceRejection
    from dkmpc.control.dkmpc.feedforward import ReferenceFeedForward
    from dkmpc.control.dkmpc.latent_mpc import LatentMPC
    from dkmpc.control.nmpc import NMPC
    from dkmpc.control.offset_free import IntegralAction
    from dkmpc.control.presets import INTEGRAL, NMPC_INTEGRAL

    on = ControllerSpec(names=("dkmpc", "nmpc_fast")).factories()
    off = ControllerSpec(names=("dkmpc", "nmpc_fast"), integral=False).factories()
    # the shipped model has rotor states: DK-MPC flies the disturbance observer around the rotor
    # feed-forward inside the integral action; NMPC the same observer and integral action around it
    for name, gains in (("dkmpc", INTEGRAL), ("nmpc_fast", NMPC_INTEGRAL)):
        wrapped = on[name](5).controller
        assert isinstance(wrapped, IntegralAction) and isinstance(wrapped.inner, DisturbanceRejection)
        assert wrapped.gains == gains
        assert isinstance(off[name](5).controller, DisturbanceRejection)
    assert isinstance(on["dkmpc"](5).controller.inner.inner, ReferenceFeedForward)
    assert isinstance(off["dkmpc"](5).controller.inner.inner, LatentMPC)
    assert isinstance(on["nmpc_fast"](5).controller.inner.inner, NMPC)
    bare = ControllerSpec(names=("dkmpc", "nmpc_fast"), integral=False, observer=False).factories()
    assert isinstance(bare["dkmpc"](5).controller, ReferenceFeedForward)
    assert isinstance(bare["nmpc_fast"](5).controller, NMPC)
    nmpc = on["nmpc_fast"](5).controller
    np.testing.assert_array_equal(nmpc._hi, nmpc.inner.inner.u_max)  # saturation pauses it at NMPC's own bounds


def test_a_model_flies_only_its_own_vehicle(tmp_path, capsys):
    from dkmpc.cli import main
    from dkmpc.experiments.setup import DkmpcFactory
    from dkmpc.plant.profiles import CRAZYFLIE

    with pytest.raises(ConfigError, match="a model of the 'pelican' cannot fly the 'crazyflie'"):
        ControllerSpec(names=("dkmpc",), vehicle=CRAZYFLIE).factories()
    assert DkmpcFactory(None).vehicle.name == "pelican"  # the model's own, by default
    facts = ControllerSpec(names=("nmpc_fast", "se3"), vehicle=CRAZYFLIE).factories()
    assert facts["nmpc_fast"](5).controller.inner.inner.vehicle == CRAZYFLIE  # integral -> observer -> NMPC
    assert facts["se3"](5).controller.vehicle == CRAZYFLIE
    out = tmp_path / "never"
    assert main(["track", "--controllers", "dkmpc", "--vehicle", "crazyflie", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "cannot fly the 'crazyflie'" in err and "\n" not in err and not out.exists()


def test_paths_at_any_speed_and_the_defaults_unchanged(tmp_path, fakes):
    old = {
        "circle": circle(1.0, 1.0, (0.0, 0.0, 1.5), duration_s=12, dt_s=0.01),
        "figure_eight": figure_eight(1.5, 1.0, (0.0, 0.0, 1.5), duration_s=12, dt_s=0.01),
        "helix": helix(1.0, 1.0, 0.15, (0.0, 0.0, 1.0), duration_s=12, dt_s=0.01),
        "lissajous": lissajous((1.2, 1.2, 0.4), (1.0, 2.0, 3.0), (0, 0, 0), 1.0, (0.0, 0.0, 1.5), duration_s=12),
    }
    for name, ref in old.items():
        np.testing.assert_array_equal(build_path(name, 12, 0.01).states(ref.n_samples), ref.states(ref.n_samples))
    fast = build_path("circle", 6.0, 0.01, speed_m_s=2.5, size_m=2.0).states(600)
    speed = np.linalg.norm(fast[200:, 6:9], axis=1)
    np.testing.assert_allclose(speed, 2.5, rtol=1e-3)
    np.testing.assert_allclose(np.linalg.norm(fast[200:, :2], axis=1), 2.0, rtol=1e-6)
    m = track({"pd": lambda h: fakes.pilot(fakes.FakePD(horizon=h))}, fakes.FakePlant, tmp_path, horizon=3,
              paths=("helix",), duration_s=2.0, speed_m_s=1.5, size_m=0.8)  # fmt: skip
    assert m["speed_m_s"] == 1.5 and m["size_m"] == 0.8 and "steady_offset_m" in m["paths"]["helix"]["pd"]
    with pytest.raises(ConfigError, match="speed_m_s"):
        build_path("circle", 5.0, 0.01, speed_m_s=0.0)


def test_a_flight_beyond_its_models_training_range_is_recorded_and_warned(fakes):
    """A pilot that carries a training range gets the flight's excess in its metrics and one warning line;
    the same flight inside the range (negative control) and a pilot without a range get none."""
    from dkmpc.control.base import Pilot
    from dkmpc.experiments.common import range_warnings
    from dkmpc.koopman.ranges import flight_columns, range_excess
    from dkmpc.sim.metrics import metrics_dict

    ref = step_sequence(np.array([[0.0, 0.0, 1.0, 0.0], [0.5, 0.0, 1.0, 0.0]]), 0.4)
    runs = {
        "narrow": lambda h: Pilot(fakes.FakePD(horizon=h), training_range={"speed": [0.0, 0.01], "vz": [-5.0, 5.0]}),
        "wide": lambda h: Pilot(fakes.FakePD(horizon=h), training_range={"speed": [0.0, 50.0], "vz": [-5.0, 5.0]}),
        "none": lambda h: fakes.pilot(fakes.FakePD(horizon=h)),
    }
    res = fly_all(runs, World(fakes.FakePlant, SignalChain()), ref, hover_at(ref), horizon=2, duration_s=0.8, seed=0)
    narrow = res["narrow"].range_excess
    assert [e["channel"] for e in narrow] == ["speed"] and res["wide"].range_excess == [] == res["none"].range_excess
    top = float(np.linalg.norm(res["narrow"].x[:, 6:9], axis=1).max())
    assert top > 0.02 and narrow[0]["data"][1] == pytest.approx(top)
    assert narrow[0]["beyond"] == pytest.approx(top - 0.01)
    cols = flight_columns(res["narrow"].x, res["narrow"].u, res["narrow"].rotor_speeds)
    assert narrow == range_excess({"speed": [0.0, 0.01], "vz": [-5.0, 5.0]}, cols)
    metrics = {"paths": {"steps": {name: metrics_dict(r) for name, r in res.items()}}}
    (line,) = range_warnings(metrics)
    assert line.startswith("narrow on ") and "the flight's states leave the model's training range: speed 0.." in line


def test_a_reference_that_starts_moving_is_joined_on_the_move(tmp_path, fakes, monkeypatch):
    """``start_on``: the first position, yaw and velocity of the reference, level; a reference at rest gives
    ``hover_at``'s state (negative control), and the track task's runs start there."""
    from dkmpc.experiments.common import start_on
    from dkmpc.experiments.track import fly_references
    from dkmpc.sim.references import from_csv

    t = np.arange(0.0, 2.0, 0.02)
    path = tmp_path / "moving.csv"
    rows = "\n".join(f"{ti:.2f},{3.0 * ti:.6f},{-1.0 + 0.5 * ti:.6f},1.5" for ti in t)
    path.write_text("t_s,px,py,pz\n" + rows + "\n")
    ref = from_csv(path)
    x0 = start_on(ref)
    np.testing.assert_allclose(x0[6:9], [3.0, 0.5, 0.0], atol=1e-6)
    np.testing.assert_allclose(x0[:3], [0.0, -1.0, 1.5], atol=1e-9)
    assert np.all(x0[3:5] == 0.0) and np.all(x0[9:] == 0.0)
    still = circle(duration_s=3.0)  # the built-in paths ramp up from rest
    np.testing.assert_array_equal(start_on(still), hover_at(still))
    import dkmpc.experiments.track as track_module

    starts = []
    monkeypatch.setattr(track_module, "start_on", lambda r: starts.append(start_on(r)) or starts[-1])
    ctrl = {"pd": lambda h: fakes.pilot(fakes.FakePD(horizon=h))}
    fly_references(ctrl, World(fakes.FakePlant, SignalChain()), {"moving": ref}, tmp_path, horizon=2, seed=0)
    assert len(starts) == 1 and np.allclose(starts[0][6:9], [3.0, 0.5, 0.0], atol=1e-6)


def test_a_comparison_flies_the_tightest_tilt_limit_and_says_whose():
    import math

    from dkmpc.control.presets import tilt_limit_rad

    heavy = PlantSpec(mass_scale=1.25, thrust_scale=0.9).true_vehicle()  # lifts 1.29 x its weight
    spec = ControllerSpec(names=("dkmpc", "nmpc_fast", "se3"), vehicle=PELICAN, plant=heavy)
    assert spec.tilt_limits_rad() == {"dkmpc": tilt_limit_rad(heavy), "nmpc_fast": tilt_limit_rad(PELICAN)}
    assert spec.shared_tilt_rad() == (tilt_limit_rad(heavy), "dkmpc")
    assert math.degrees(tilt_limit_rad(heavy)) < math.degrees(tilt_limit_rad(PELICAN)) - 10
    note = spec.envelope_note()
    assert "dkmpc's, the tightest" in note and f"{math.degrees(tilt_limit_rad(heavy)):.0f} deg" in note
    # without DK-MPC, NMPC's belief sets it; SE3 alone flies its vehicle's rule
    others = ControllerSpec(names=("nmpc_fast", "se3"), vehicle=PELICAN, plant=heavy)
    assert others.shared_tilt_rad() == (tilt_limit_rad(PELICAN), "nmpc_fast")
    se3 = ControllerSpec(names=("se3",), vehicle=CRAZYFLIE)
    assert se3.shared_tilt_rad() == (tilt_limit_rad(CRAZYFLIE), "se3")
    pilot = se3.factories()["se3"](1)
    assert pilot.tilt_limit_rad == tilt_limit_rad(CRAZYFLIE) == pilot.controller.tilt_max_rad
    # 'own': each its own, SE3 none (the negative control)
    own = ControllerSpec(names=("se3",), vehicle=CRAZYFLIE, envelope="own")
    assert own.shared_tilt_rad() is None and own.factories()["se3"](1).tilt_limit_rad is None
    with pytest.raises(ConfigError, match="envelope"):
        ControllerSpec(envelope="loose")
