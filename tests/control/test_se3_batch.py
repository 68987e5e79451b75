"""BatchSE3 against its twin, SE3Controller (RotorPy's SE3Control), vehicle by vehicle."""

import math

import numpy as np
import pytest
from rotorpy.controllers.quadrotor_control import SE3Control

from dkmpc.control.classic.se3 import SE3Controller
from dkmpc.control.classic.se3_batch import BatchSE3
from dkmpc.errors import ConfigError
from dkmpc.plant.batch_plant import BatchRotorPyPlant
from dkmpc.plant.profiles import PELICAN
from dkmpc.plant.rotorpy_plant import RotorPyPlant
from dkmpc.state import euler_to_quat

_A = 0.21 / math.sqrt(2.0)
X_FRAME = PELICAN.replace(name="pelican-x", rotor_positions_m=((_A, _A, 0), (-_A, _A, 0), (-_A, -_A, 0), (_A, -_A, 0)))
#: bounds so wide that only negative speeds are clipped (at 0): RotorPy's law itself is compared
WIDE = {"rotor_speed_min_rad_s": 0.0, "rotor_speed_max_rad_s": 1e5}


def _states_and_refs(rng, b, h=2, scale=1.0):
    """Random states and smooth references ``dt = 0.01`` apart; ``scale`` sizes the tracking errors.

    The yaw errors are small: the yaw moment's lever is ``k_m / k_eta`` = 1.6 cm, so a few hundredths
    of a radian of yaw error already drive RotorPy's law (gain 310 / s^2) to the rotor bounds.
    """
    x = np.zeros((b, 12))
    x[:, 0:3] = rng.uniform(-2, 2, (b, 3))
    x[:, 3:5] = rng.uniform(-0.5, 0.5, (b, 2)) * scale
    x[:, 5] = rng.uniform(-7, 7, b)
    x[:, 6:9] = rng.uniform(-2, 2, (b, 3))
    x[:, 9:11] = rng.uniform(-1, 1, (b, 2)) * scale
    x[:, 11] = rng.uniform(-0.02, 0.02, b) * scale
    t = 0.01 * np.arange(h + 1)[None, :, None]
    v_ref = x[:, None, 6:9] + rng.uniform(-1, 1, (b, 1, 3)) * scale
    a_ref = rng.uniform(-4, 4, (b, 1, 3)) * scale
    ref = np.zeros((b, h + 1, 12))
    ref[:, :, 0:3] = x[:, None, 0:3] + rng.uniform(-1, 1, (b, 1, 3)) * scale + v_ref * t
    ref[:, :, 6:9] = v_ref + a_ref * t
    ref[:, :, 5] = (
        x[:, None, 5] + (rng.uniform(-5e-3, 5e-3, (b, 1, 1)) * scale + rng.uniform(-0.02, 0.02, (b, 1, 1)) * t)[..., 0]
    )
    return x, ref


def _rel(a, b):
    return float((np.abs(a - b) / np.maximum(np.abs(b), 1.0)).max())


@pytest.mark.parametrize("vehicle", [PELICAN, X_FRAME], ids=["plus", "x"])
@pytest.mark.parametrize("feedforward", [True, False])
def test_law_is_rotorpys_se3control(vehicle, feedforward):
    veh = vehicle.replace(**WIDE)
    rng = np.random.default_rng(4)
    b = 40
    x, ref = _states_and_refs(rng, b, scale=0.15)
    got = BatchSE3(veh, feedforward=feedforward).compute(x, ref)
    seq = SE3Controller(veh, feedforward=feedforward)
    rp = SE3Control(veh.to_rotorpy_dict())
    compared = 0
    for i in range(b):
        state = {"x": x[i, 0:3], "v": x[i, 6:9], "q": euler_to_quat(x[i, 3:6]), "w": x[i, 9:12]}
        want = rp.update(0.0, state, seq.flat_output(ref[i]))["cmd_motor_speeds"]
        if np.all(want > 0):  # RotorPy's signed square root; a negative speed is clipped at 0
            assert _rel(got[i], want) < 1e-9
            compared += 1
    assert compared >= 0.8 * b
    if feedforward:  # the feed-forward terms matter (negative control)
        assert _rel(BatchSE3(veh, feedforward=False).compute(x, ref), got) > 1e-3


@pytest.mark.parametrize("feedforward", [True, False])
def test_clipped_commands_equal_se3controller(feedforward):
    rng = np.random.default_rng(8)
    b = 40
    x, ref = _states_and_refs(rng, b, h=5, scale=3.0)
    got = BatchSE3(PELICAN, feedforward=feedforward).compute(x, ref)
    seq = SE3Controller(PELICAN, feedforward=feedforward)
    want = np.array([seq.compute(x[i], ref[i]).u for i in range(b)])
    assert _rel(got, want) < 1e-9
    assert np.any(got == PELICAN.u_max) and np.any(got == PELICAN.u_min)  # both bounds were hit
    # a one-row reference has no feed-forward, as in SE3Controller
    one = BatchSE3(PELICAN, feedforward=feedforward).compute(x, ref[:, :1])
    want1 = np.array([seq.compute(x[i], ref[i, :1]).u for i in range(b)])
    assert _rel(one, want1) < 1e-9


def test_gains_and_hover():
    kw = {"kp_pos": [2.0, 3.0, 4.0], "kd_pos": [1.0, 1.5, 2.0], "kp_att": 200.0, "kd_att": 30.0}
    rng = np.random.default_rng(0)
    x, ref = _states_and_refs(rng, 10)
    veh = PELICAN.replace(**WIDE)
    got = BatchSE3(veh, **kw).compute(x, ref)
    seq = SE3Controller(veh, **kw)
    assert _rel(got, np.array([seq.compute(x[i], ref[i]).u for i in range(10)])) < 1e-9
    xh = np.zeros((3, 12))
    xh[:, 2] = 1.0
    u_hover = BatchSE3().compute(xh, np.repeat(xh[:, None], 2, axis=1))
    np.testing.assert_allclose(u_hover, np.tile(PELICAN.hover_input, (3, 1)), rtol=1e-9)


def test_non_finite_state_falls_back_to_hover_for_that_vehicle_only():
    rng = np.random.default_rng(1)
    x, ref = _states_and_refs(rng, 3)
    x[1, 0] = np.nan
    c = BatchSE3()
    u = c.compute(x, ref)
    np.testing.assert_array_equal(u[1], PELICAN.hover_input)
    np.testing.assert_array_equal(c.fallback, [False, True, False])
    seq = SE3Controller()
    assert _rel(u[[0, 2]], np.array([seq.compute(x[i], ref[i]).u for i in (0, 2)])) < 1e-9


def test_short_batched_flight_equals_sequential_flights():
    """2 s of batched plant + batched SE3 equals per-vehicle RotorPyPlant + SE3Controller."""
    b, n = 3, 200
    x0 = np.zeros((b, 12))
    x0[:, 2] = 1.0
    x0[:, 5] = [3.0, -1.0, 0.5]
    t = 0.01 * np.arange(n + 1)
    refs = np.zeros((b, n + 1, 12))
    for i in range(b):
        refs[i, :, 0] = 0.8 * np.sin(0.9 * t + i)
        refs[i, :, 6] = 0.8 * 0.9 * np.cos(0.9 * t + i)
        refs[i, :, 2] = 1.0 + 0.3 * i * t
        refs[i, :, 8] = 0.3 * i
        refs[i, :, 5] = x0[i, 5] + 0.4 * t  # vehicle 0 turns through yaw = pi
    wind = np.array([[2.0, 0.0, 0.0], [0.0, -1.0, 0.0], [1.0, 1.0, 0.0]])
    plant = BatchRotorPyPlant(PELICAN, b)
    ctrl = BatchSE3(PELICAN)
    x = plant.reset(x0, wind_m_s=wind)
    xb, ub = [], []
    for k in range(n):
        u = ctrl.compute(x, refs[:, k : k + 2])
        x = plant.step(u)
        xb.append(x)
        ub.append(u)
    xb, ub = np.array(xb), np.array(ub)
    assert xb[-1, 0, 5] > math.pi
    for i in range(b):
        seq = RotorPyPlant(PELICAN, wind=wind[i], integrator="rk4")
        c = SE3Controller(PELICAN)
        xi = seq.reset(x0[i])
        xs, us = [], []
        for k in range(n):
            u = c.compute(xi, refs[i, k : k + 2]).u
            xi = seq.step(u)
            xs.append(xi)
            us.append(u)
        assert _rel(xb[:, i], np.array(xs)) < 1e-9
        assert _rel(ub[:, i], np.array(us)) < 1e-9


def test_bad_shapes_raise_config_errors():
    c = BatchSE3()
    with pytest.raises(ConfigError, match=r"expected \(B, 12\)"):
        c.compute(np.zeros(12), np.zeros((1, 2, 12)))
    with pytest.raises(ConfigError, match=r"expected \(2, H\+1, 12\)"):
        c.compute(np.zeros((2, 12)), np.zeros((3, 2, 12)))
    with pytest.raises(ConfigError, match="dt_s"):
        BatchSE3(dt_s=0.0)
    with pytest.raises(ConfigError, match="kp_pos"):
        BatchSE3(kp_pos=[1.0, 2.0])
