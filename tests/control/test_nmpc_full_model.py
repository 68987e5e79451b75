"""NMPC's full model (motor lag and RotorPy's aerodynamics) against the plant, and NMPC told the true vehicle
as the oracle it should be."""

import numpy as np
import pytest

from dkmpc.control.nmpc import NMPC, NMPCConfig
from dkmpc.control.nmpc.model import casadi_body_xdot
from dkmpc.control.nmpc.reference import aero_tilt
from dkmpc.experiments.setup import ControllerSpec, PlantSpec
from dkmpc.plant.rotorpy_plant import RotorPyPlant

#: A Pelican with three times its drag and twice its motor lag: what the rigid model misses most.
DRAGGY = PlantSpec(drag_scale=3.0, motor_tau_scale=2.0)


def _moving_state() -> np.ndarray:
    x0 = np.zeros(12)
    x0[2] = 1.0
    x0[3:6] = [0.1, -0.15, 0.3]
    x0[6:9] = [2.0, -1.0, 0.3]
    x0[9:12] = [0.2, -0.3, 0.1]
    return x0


def test_full_model_matches_rotorpy_open_loop_and_rigid_does_not():
    veh = DRAGGY.true_vehicle()
    x0 = _moving_state()
    k = np.arange(20)[:, None]  # 0.2 s of a fixed input sequence around 3 % above hover
    commands = veh.hover_input * (1.03 + 0.04 * np.sin(0.3 * k + np.arange(4)))
    plant = RotorPyPlant(veh, aero=True)  # no wind: the controller's airspeed is the velocity
    plant.reset(x0)  # the rotors at hover
    flown = np.array([plant.x] + [plant.step(u) for u in commands])
    err = {}
    for model in ("full", "rigid"):
        ctrl = NMPC(veh, NMPCConfig(model=model))
        pred = ctrl.rollout(ctrl.model_state(np.r_[x0, veh.hover_input]), commands)[:, :12]
        err[model] = np.abs(pred - flown)
    # full: the integrator's own error (measured 8e-7 m, 8e-6 m/s); rigid: the lag and the drag (1.5 cm, 0.14 m/s)
    assert err["full"][:, :3].max() < 1e-5 and err["full"][:, 6:9].max() < 1e-4
    assert err["rigid"][:, :3].max() > 5e-3 and err["rigid"][:, 6:9].max() > 0.05
    assert err["rigid"][:, :3].max() > 300 * err["full"][:, :3].max()


def test_full_body_derivative_is_rotorpys():
    from rotorpy.vehicles.multirotor import Multirotor

    from dkmpc.state import euler_to_quat

    rng = np.random.default_rng(3)
    veh = DRAGGY.true_vehicle()
    rotorpy = Multirotor(veh.to_rotorpy_dict(), control_abstraction="cmd_motor_speeds", aero=True, enable_ground=False)
    f = casadi_body_xdot(veh)
    for _ in range(5):
        eul, v, om = rng.uniform(-0.5, 0.5, 3), rng.uniform(-3, 3, 3), rng.uniform(-2, 2, 3)
        w = veh.hover_input * rng.uniform(0.8, 1.2, 4)
        st = {"x": np.zeros(3), "v": v, "q": euler_to_quat(eul), "w": om, "wind": np.zeros(3), "rotor_speeds": w}
        ref = rotorpy._s_dot_fn(0.0, Multirotor._pack_state(st), w)
        got = np.asarray(f(np.r_[np.zeros(3), eul, v, om], w)).reshape(-1)
        np.testing.assert_allclose(got[6:9], ref[3:6], atol=1e-6)  # the smoothed |va| of the parasitic drag
        np.testing.assert_allclose(got[9:12], ref[10:13], rtol=1e-9, atol=1e-9)


def test_aero_tilt_holds_a_steady_flight_against_the_drag():
    veh = DRAGGY.true_vehicle()
    ref = np.zeros((11, 12))
    ref[:, 0] = 2.0 * 0.01 * np.arange(11)
    ref[:, 6] = 2.0  # 2 m/s along x, level: the drag-free reference's attitude
    f = casadi_body_xdot(veh)

    def accel(row):
        return np.asarray(f(row, veh.hover_input)).reshape(-1)[6:9]

    shaped = aero_tilt(ref, veh, 0.01)
    np.testing.assert_array_equal(np.delete(shaped, [3, 4], axis=1), np.delete(ref, [3, 4], axis=1))
    assert shaped[0, 4] > 0.02 and abs(shaped[0, 3]) < 1e-9  # pitched forward into the drag
    assert accel(ref[0])[0] < -0.3  # level, the drag slows it down
    assert abs(accel(shaped[0])[0]) < 0.01  # tilted, it holds its speed
    still = np.zeros((11, 12))
    np.testing.assert_array_equal(aero_tilt(still, veh, 0.01), still)


def test_aero_tilt_compiled_is_its_numpy_reference():
    from dkmpc.experiments.track import build_path

    veh = DRAGGY.true_vehicle()
    ref = build_path("figure_eight", 4.0, 0.01, 3.0, 3.0)
    for k in range(0, 400, 37):
        window = ref.window(k, 10)
        np.testing.assert_allclose(
            aero_tilt(window, veh, 0.01), aero_tilt(window, veh, 0.01, compiled=False), rtol=0, atol=1e-12
        )
    one = ref.window(150, 0)  # a window of one row: no acceleration to take
    np.testing.assert_allclose(aero_tilt(one, veh, 0.01), aero_tilt(one, veh, 0.01, compiled=False), atol=1e-12)


@pytest.fixture(scope="module")
def circle_flights():
    from dkmpc.experiments.common import fly_all, start_on
    from dkmpc.experiments.track import build_path

    duration = 2.0  # the 1 s ramp to 2 m/s and a second at speed
    ref = build_path("circle", duration, 0.01, 2.0, 3.0)
    told = {
        "true_full": (DRAGGY.true_vehicle(), "full"),
        "nominal_full": (DRAGGY.vehicle, "full"),
        "true_rigid": (DRAGGY.true_vehicle(), "rigid"),
    }
    out = {}
    for name, (veh, model) in told.items():
        facts = ControllerSpec(names=("nmpc_fast",), vehicle=veh, nmpc={"model": model}).factories()
        run = fly_all(facts, DRAGGY.factory(), ref, start_on(ref), horizon=10, duration_s=duration, seed=0)
        out[name] = run["nmpc_fast"]
    return out


def test_nmpc_told_the_true_vehicle_is_the_oracle(circle_flights):
    rmse = {}
    for name, res in circle_flights.items():
        assert not res.crashed and set(res.status) == {"ok"}
        rmse[name] = float(np.sqrt(np.mean(np.sum((res.x[:, :3] - res.ref[:, :3]) ** 2, axis=1))))
    # measured: 0.21 cm told the true vehicle, 1.17 cm told the nominal one, 1.43 cm with the rigid model
    assert rmse["true_full"] < 0.5 * rmse["nominal_full"]
    assert rmse["true_full"] < 0.5 * rmse["true_rigid"]  # the old 'oracle' was none
    assert rmse["true_full"] < 0.005
