"""BatchRotorPyPlant against its twin, RotorPyPlant(integrator="rk4"), vehicle by vehicle."""

import math

import numpy as np
import pytest
from rotorpy.vehicles.multirotor import Multirotor

from dkmpc.control.classic.se3 import SE3Controller
from dkmpc.errors import PlantError
from dkmpc.plant.batch_plant import BatchRotorPyPlant, quat_to_rotmat_batch
from dkmpc.plant.profiles import PELICAN
from dkmpc.plant.rotorpy_plant import RotorPyPlant

_A = 0.21 / math.sqrt(2.0)
#: an 'x' frame with rotors above the centre of mass, so every lever arm of the wrench is exercised
X_FRAME = PELICAN.replace(
    name="pelican-x",
    rotor_positions_m=((_A, _A, 0.03), (-_A, _A, 0.03), (-_A, -_A, 0.03), (_A, -_A, 0.03)),
)
VEHICLES = {"plus": PELICAN, "x": X_FRAME}
HOVER = PELICAN.hover_input


def _random_states(rng, b):
    x = np.zeros((b, 12))
    x[:, 0:3] = rng.uniform(-3, 3, (b, 3))
    x[:, 3:5] = rng.uniform(-0.6, 0.6, (b, 2))
    x[:, 5] = rng.uniform(-6, 6, b)  # beyond +-pi: the unwrapped yaw must be kept
    x[:, 6:9] = rng.uniform(-4, 4, (b, 3))
    x[:, 9:12] = rng.uniform(-3, 3, (b, 3))
    return x


def _close(a, ref, rel):
    """Largest difference relative to each column's scale (at least 1)."""
    scale = np.maximum(np.abs(ref).max(axis=0, keepdims=True), 1.0)
    err = float((np.abs(a - ref) / scale).max())
    assert err <= rel, f"relative difference {err:.2e} > {rel:.0e}"
    return err


@pytest.mark.parametrize("frame", sorted(VEHICLES))
@pytest.mark.parametrize("aero", [True, False])
def test_derivative_is_rotorpys(frame, aero):
    rng = np.random.default_rng(11)
    veh = VEHICLES[frame]
    b = 16
    s = rng.normal(size=(b, 20))  # quaternions deliberately not unit (as inside an RK4 stage)
    s[:, 16:] = rng.uniform(100.0, 800.0, (b, 4))
    cmd = rng.uniform(100.0, 800.0, (b, 4))
    got = BatchRotorPyPlant(veh, b, aero=aero).derivative(s, cmd)
    mr = Multirotor(veh.to_rotorpy_dict(), aero=aero, enable_ground=False)
    want = np.array([mr._s_dot_fn(0.0, s[i], cmd[i]) for i in range(b)])
    _close(got, want, 1e-12)


def test_rotation_matrix_is_scipys():
    from scipy.spatial.transform import Rotation

    q = np.random.default_rng(2).normal(size=(9, 4)) * 3.0
    np.testing.assert_allclose(quat_to_rotmat_batch(q), Rotation.from_quat(q).as_matrix(), atol=1e-14)


@pytest.mark.parametrize("frame", sorted(VEHICLES))
@pytest.mark.parametrize("aero", [True, False])
def test_steps_equal_rotorpy_plant_per_vehicle(frame, aero):
    rng = np.random.default_rng(5)
    veh = VEHICLES[frame]
    b, n = 6, 4
    x0 = _random_states(rng, b)
    u = rng.uniform(0.5 * veh.u_min, 1.2 * veh.u_max, (n, b, 4))  # some beyond the bounds: clipped
    wind = rng.uniform(-5, 5, (n, b, 3))
    batch = BatchRotorPyPlant(veh, b, aero=aero)
    xb = [batch.reset(x0)]
    rb = [batch.rotor_speeds]
    for k in range(n):
        batch.wind_m_s = wind[k]
        xb.append(batch.step(u[k]))
        rb.append(batch.rotor_speeds)
    for i in range(b):
        seq = RotorPyPlant(veh, aero=aero, wind=lambda t, i=i: wind[round(t / 0.01), i], integrator="rk4")
        xs = [seq.reset(x0[i])]
        rs = [seq.rotor_speeds]
        for k in range(n):
            xs.append(seq.step(u[k, i]))
            rs.append(seq.rotor_speeds)
        np.testing.assert_array_equal(batch.last_command[i], seq.last_command)  # the same clip
        _close(np.array(xb)[:, i], np.array(xs), 1e-10)
        _close(np.array(rb)[:, i], np.array(rs), 1e-10)
        np.testing.assert_allclose(batch.packed_state[i, 6:10], seq.state_dict["q"], atol=1e-12)
    assert batch.t_s == pytest.approx(n * 0.01)


def test_hover_is_an_equilibrium():
    b = 3
    x0 = np.zeros((b, 12))
    x0[:, 0:3] = [[1.0, -2.0, 3.0], [0.0, 0.0, 1.0], [-4.0, 2.0, 8.0]]
    x0[:, 5] = [0.7, -3.0, 10.0]
    plant = BatchRotorPyPlant(PELICAN, b, aero=True)
    plant.reset(x0)
    for _ in range(100):
        x = plant.step(np.tile(HOVER, (b, 1)))
    assert np.abs(x[:, 0:3] - x0[:, 0:3]).max() < 1e-3
    assert np.abs(x[:, 3:] - x0[:, 3:]).max() < 1e-6
    np.testing.assert_allclose(plant.rotor_speeds, np.tile(HOVER, (b, 1)), rtol=1e-9)


def test_wind_acts_per_vehicle_and_only_with_aero():
    """Negative control: the same commands with different winds, or aero off, give different flights."""
    b = 3
    wind = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [0.0, -4.0, 0.0]])
    x0 = np.zeros((b, 12))
    x0[:, 2] = 2.0
    out = {}
    for aero in (True, False):
        plant = BatchRotorPyPlant(PELICAN, b, aero=aero)
        plant.reset(x0, wind_m_s=wind)
        for _ in range(50):
            x = plant.step(np.tile(HOVER, (b, 1)))
        out[aero] = x
    assert np.abs(out[True][1, 0:3] - out[True][0, 0:3]).max() > 1e-3  # wind pushes vehicle 1
    assert np.abs(out[True][2, 0:3] - out[True][1, 0:3]).max() > 1e-3  # and vehicle 2 elsewhere
    assert out[True][1, 0] > 0 and out[True][2, 1] < 0  # downwind
    np.testing.assert_allclose(out[False][1], out[False][0], atol=1e-12)  # aero off: wind does nothing
    assert np.abs(out[True][1] - out[False][1]).max() > 1e-3


def _flight_refs(b):
    """Per-vehicle set-points; vehicle 0 turns through yaw = pi (unwrapping)."""
    refs = np.zeros((b, 2, 12))
    refs[:, :, 0] = np.arange(b)[:, None] * 0.5
    refs[:, :, 2] = 1.5
    refs[:, :, 5] = (3.6 + np.arange(b))[:, None]
    return refs


def test_closed_flight_equals_sequential_flights():
    """3 s under the SE3 controller with a gusting wind: the batch equals B sequential RotorPy plants."""
    b, n = 3, 300
    x0 = np.zeros((b, 12))
    x0[:, 2] = 1.0
    x0[:, 5] = [3.0, -2.0, 7.0]
    refs = _flight_refs(b)

    def wind(t, i):
        return np.array([1.5 + i, -1.0, 0.2]) * (1.0 + 0.3 * math.sin(2.0 * t + i))

    ctrl = SE3Controller(PELICAN)
    batch = BatchRotorPyPlant(PELICAN, b, aero=True)
    x = batch.reset(x0)
    xb = []
    for k in range(n):
        u = np.array([ctrl.compute(x[i], refs[i]).u for i in range(b)])
        x = batch.step(u, wind_m_s=np.array([wind(k * 0.01, i) for i in range(b)]))
        xb.append(x)
    xb = np.array(xb)
    assert xb[-1, 0, 5] > math.pi  # vehicle 0 crossed yaw = pi continuously
    for i in range(b):
        seq = RotorPyPlant(PELICAN, aero=True, wind=lambda t, i=i: wind(t, i), integrator="rk4")
        xi = seq.reset(x0[i])
        xs = []
        for _ in range(n):
            xi = seq.step(ctrl.compute(xi, refs[i]).u)
            xs.append(xi)
        _close(xb[:, i], np.array(xs), 1e-9)


def test_active_mask_freezes_vehicles():
    rng = np.random.default_rng(1)
    b = 4
    x0 = _random_states(rng, b)
    u = rng.uniform(PELICAN.u_min, PELICAN.u_max, (b, 4))
    free = BatchRotorPyPlant(PELICAN, b)
    free.reset(x0)
    want = free.step(u)
    masked = BatchRotorPyPlant(PELICAN, b)
    before = masked.reset(x0)
    u_bad = u.copy()
    u_bad[2] = np.nan  # a frozen vehicle's command is ignored
    active = np.array([True, True, False, True])
    got = masked.step(u_bad, active=active)
    np.testing.assert_array_equal(got[active], want[active])
    np.testing.assert_array_equal(got[2], before[2])
    np.testing.assert_array_equal(masked.rotor_speeds[2], HOVER)


def test_bad_inputs_raise_plant_errors():
    with pytest.raises(PlantError, match="batch size"):
        BatchRotorPyPlant(PELICAN, 0)
    with pytest.raises(PlantError, match="dt_s"):
        BatchRotorPyPlant(PELICAN, 2, dt_s=0.0)
    with pytest.raises(PlantError, match="rk4_substeps"):
        BatchRotorPyPlant(PELICAN, 2, rk4_substeps=0)
    plant = BatchRotorPyPlant(PELICAN, 2)
    with pytest.raises(PlantError, match="before reset"):
        plant.step(np.tile(HOVER, (2, 1)))
    with pytest.raises(PlantError, match=r"expected finite \(2, 12\)"):
        plant.reset(np.zeros((3, 12)))
    plant.reset(np.zeros((2, 12)))
    with pytest.raises(PlantError, match=r"expected \(2, 4\)"):
        plant.step(HOVER)
    with pytest.raises(PlantError, match=r"vehicles \[1\]"):
        plant.step(np.array([HOVER, [np.nan] * 4]))
    with pytest.raises(PlantError, match="wind_m_s"):
        plant.wind_m_s = np.zeros(3)
    with pytest.raises(PlantError, match="active"):
        plant.step(np.tile(HOVER, (2, 1)), active=np.array([1, 0]))


@pytest.mark.parametrize("aero", [True, False])
def test_a_rows_derivative_does_not_depend_on_the_batch(aero):
    rng = np.random.default_rng(5)
    s = rng.normal(size=(37, 20))
    s[:, 16:] = rng.uniform(100.0, 800.0, (37, 4))
    cmd = rng.uniform(100.0, 800.0, (37, 4))
    whole = BatchRotorPyPlant(PELICAN, 37, aero=aero).derivative(s, cmd)
    order = rng.permutation(37)
    shuffled = BatchRotorPyPlant(PELICAN, 37, aero=aero).derivative(s[order], cmd[order])
    np.testing.assert_array_equal(shuffled, whole[order])
    for i in (0, 17, 36):
        alone = BatchRotorPyPlant(PELICAN, 1, aero=aero).derivative(s[i : i + 1], cmd[i : i + 1])
        np.testing.assert_array_equal(alone[0], whole[i])
