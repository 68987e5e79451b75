import numpy as np
import pytest

from dkmpc.control.base import Controller
from dkmpc.control.classic.se3 import SE3Controller
from dkmpc.errors import ConfigError
from dkmpc.plant.profiles import PELICAN
from dkmpc.plant.rotorpy_plant import RotorPyPlant

P = PELICAN


def _closed_loop(ctrl, ref_fn, x0, n, plant=None):
    plant = plant or RotorPyPlant(aero=True)
    x = plant.reset(x0)
    xs, us = [], []
    for k in range(n):
        r = ctrl.compute(x, ref_fn(k))
        assert r.status == "ok" and r.solve_time_s > 0
        us.append(r.u)
        x = plant.step(r.u)
        xs.append(x)
    return np.array(xs), np.array(us)


def test_is_a_controller():
    assert isinstance(SE3Controller(), Controller)


def test_hover_command_at_hover():
    c = SE3Controller()
    x = np.zeros(12)
    x[2] = 1.0
    r = c.compute(x, np.tile(x, (6, 1)))
    np.testing.assert_allclose(r.u, P.hover_input, rtol=1e-9)


def test_holds_hover_and_reaches_setpoint():
    c = SE3Controller()
    x0 = np.zeros(12)
    x0[2] = 1.0
    ref = np.zeros((11, 12))
    ref[:, :3] = [1.0, 0.0, 1.0]  # 1 m step in x
    ref[:, 5] = 0.5
    xs, _us = _closed_loop(c, lambda k: ref, x0, 400)
    err = np.linalg.norm(xs[:, :3] - ref[0, :3], axis=1)
    assert err[300:].max() < 0.05  # settled within 5 cm after 3 s
    assert abs(xs[-1, 5] - 0.5) < 0.02
    # and holds hover there (no drift in the last second)
    assert np.abs(xs[-1, 6:9]).max() < 0.02


def test_saturation_is_clipped():
    c = SE3Controller()
    x = np.zeros(12)
    ref = np.zeros((2, 12))
    ref[:, :3] = [20.0, 0.0, 20.0]  # far away: RotorPy's SE3 asks beyond the rotors
    r = c.compute(x, ref)
    assert np.all(r.u <= P.rotor_speed_max_rad_s) and np.all(r.u >= P.rotor_speed_min_rad_s)
    assert np.any(r.u == P.rotor_speed_max_rad_s)


def test_feedforward_from_finite_differences():
    c = SE3Controller(dt_s=0.01)
    ref = np.zeros((3, 12))
    ref[1, 6:9] = [0.02, -0.01, 0.03]
    ref[1, 5] = 0.005
    fo = c.flat_output(ref)
    np.testing.assert_allclose(fo["x_ddot"], [2.0, -1.0, 3.0])
    assert fo["yaw_dot"] == pytest.approx(0.5)
    fo = SE3Controller(feedforward=False).flat_output(ref)
    np.testing.assert_allclose(fo["x_ddot"], 0.0)


def test_feedforward_tracks_a_circle_better():
    omega, radius = 1.0, 1.0  # 1 m/s circle

    def ref_fn(k, h=5):
        t = 0.01 * (k + np.arange(h + 1))
        r = np.zeros((h + 1, 12))
        r[:, 0] = radius * np.cos(omega * t)
        r[:, 1] = radius * np.sin(omega * t)
        r[:, 2] = 1.0
        r[:, 6] = -radius * omega * np.sin(omega * t)
        r[:, 7] = radius * omega * np.cos(omega * t)
        return r

    x0 = ref_fn(0)[0]
    errs = []
    for ff in (True, False):
        xs, _ = _closed_loop(SE3Controller(feedforward=ff), ref_fn, x0, 400, RotorPyPlant(integrator="rk4"))
        t = 0.01 * np.arange(1, 401)
        pos = np.stack([radius * np.cos(omega * t), radius * np.sin(omega * t), np.ones_like(t)], 1)
        errs.append(np.sqrt(np.mean(np.sum((xs[:, :3] - pos) ** 2, axis=1))))
    assert errs[0] < 0.7 * errs[1]


def test_bad_shapes():
    c = SE3Controller()
    with pytest.raises(ConfigError):
        c.compute(np.zeros(11), np.zeros((2, 12)))
    with pytest.raises(ConfigError):
        c.compute(np.zeros(12), np.zeros((2, 11)))


def test_a_tilt_limit_keeps_a_far_set_point_within_it():
    """A 5 m step asks RotorPy's position loop for more tilt than 0.25 rad: capped, the flight stays within
    it (the attitude loop lags a little) and still gets there; uncapped (the negative control) it tilts far more."""

    def ref(k):
        r = np.zeros((2, 12))
        r[:, 0] = 5.0
        r[:, 2] = 1.0
        return r

    x0 = np.zeros(12)
    x0[2] = 1.0
    capped, _ = _closed_loop(SE3Controller(tilt_max_rad=0.25), ref, x0, 500)
    free, _ = _closed_loop(SE3Controller(), ref, x0, 500)
    tilt = lambda xs: np.arccos(np.cos(xs[:, 3]) * np.cos(xs[:, 4]))
    assert tilt(capped).max() < 0.25 + 0.02
    assert tilt(free).max() > 0.4
    assert abs(capped[-1, 0] - 5.0) < abs(5.0 - x0[0])  # on its way


def test_the_capped_force_is_the_cone_edge_and_an_inside_one_is_untouched():
    c = SE3Controller(tilt_max_rad=0.3)
    flat = c.flat_output(np.zeros((2, 12)))
    x = np.zeros(12)
    x[0] = -5.0  # far behind: the position loop pulls hard along +x
    fb = -c._ctrl.kp_pos * (x[0:3] - flat["x"]) - c._ctrl.kd_pos * (x[6:9] - flat["x_dot"])
    a = fb + c.capped_flat_output(x, flat)["x_ddot"] + np.array([0.0, 0.0, c._ctrl.g])
    assert np.arctan2(np.hypot(a[0], a[1]), a[2]) == pytest.approx(0.3)
    assert a[2] == pytest.approx(c._ctrl.g) and a[1] == pytest.approx(0.0)  # the vertical kept, the direction too
    x[0] = -0.01
    assert c.capped_flat_output(x, flat) is flat
    with pytest.raises(ConfigError, match="tilt_max_rad"):
        SE3Controller(tilt_max_rad=1.6)
