"""DK-MPC's soft constraints: state box (tilt, speed) and obstacle keep-out."""

import numpy as np
import pytest

from dkmpc.control.base import ObstacleWindow, Status
from dkmpc.control.dkmpc.latent_config import LatentMPCConfig
from dkmpc.control.dkmpc.latent_mpc import LatentMPC
from dkmpc.errors import ConfigError
from dkmpc.plant.nominal import rk4_step
from dkmpc.plant.profiles import PELICAN
from dkmpc.state import STATE_NAMES

P = PELICAN
BOUNDS = dict(u_min_rad_s=P.rotor_speed_min_rad_s, u_max_rad_s=P.rotor_speed_max_rad_s)


def test_soft_tilt_limit_holds_on_the_prediction(km):
    m = km.hover()
    H = 15
    x, ref = np.zeros(12), np.zeros((H + 1, 12))
    ref[:, :2] = [2.0, 1.0]
    free = LatentMPC(m, LatentMPCConfig(horizon=H, governor_distance_m=None, **BOUNDS)).compute(x, ref)
    lim = LatentMPC(
        m,
        LatentMPCConfig(
            horizon=H, governor_distance_m=None, state_abs_max={"roll": 0.1, "pitch": 0.1, "vx": 0.5}, **BOUNDS
        ),
    ).compute(x, ref)
    assert np.max(np.abs(free.predicted_x[:, 3:5])) > 0.15  # the limit matters here
    assert np.max(np.abs(free.predicted_x[:, 6])) > 0.6
    assert np.max(np.abs(lim.predicted_x[:, 3:5])) <= 0.1 + 1e-6
    assert np.max(np.abs(lim.predicted_x[:, 6])) <= 0.5 + 1e-6


def test_tilt_and_speed_limits_fly_a_raw_step_on_the_nominal_model(km):
    m = km.hover()
    H = 5
    cfg = LatentMPCConfig(horizon=H, state_abs_max={"roll": 0.4, "pitch": 0.4, "vx": 2.0, "vy": 2.0}, **BOUNDS)
    ctrl = LatentMPC(m, cfg)
    x, ref = np.zeros(12), np.zeros((H + 1, 12))
    ref[:, 0] = 1.0
    tilt = 0.0
    for _ in range(400):
        res = ctrl.compute(x, ref)
        x = rk4_step(x, res.u, 0.01, P)
        tilt = max(tilt, float(np.max(np.abs(x[3:5]))))
    np.testing.assert_allclose(x[:3], [1.0, 0.0, 0.0], atol=0.01)
    assert tilt < 0.5


@pytest.mark.parametrize("solver", ["daqp", "osqp"])
def test_obstacle_on_the_straight_path_is_avoided(km, solver):
    dt, H = 0.05, 20
    A, B = km.double_integrator(dt)
    m = km.linear(A, B, names=STATE_NAMES, dt_s=dt)
    q = {"px": 10, "py": 10, "pz": 10, "vx": 1, "vy": 1, "vz": 1, "yaw": 1, "r": 1}
    cfg = LatentMPCConfig(
        horizon=H,
        q_state=q,
        r_input=0.1,
        u_min_rad_s=-2,
        u_max_rad_s=2,
        u_hover_rad_s=0.0,
        solver=solver,
        osqp_eps=1e-6,
        obstacle_margin_m=0.1,
        slack_linear=1e3,
    )  # OSQP (ADMM) crawls with much larger slack weights
    centre, radius = np.array([0.5, 0.0, 0.0]), 0.15
    out = {}
    for with_obstacle in (False, True):
        ctrl = LatentMPC(m, cfg)
        obs = ObstacleWindow(np.broadcast_to(centre, (H + 1, 1, 3)), np.array([radius])) if with_obstacle else None
        s, ref = np.zeros(12), np.zeros((H + 1, 12))
        ref[:, 0] = 1.0
        d_min, pred_min = np.inf, np.inf
        for _ in range(150):
            res = ctrl.compute(s, ref, obs)
            assert res.status == Status.OK
            pred_min = min(pred_min, np.min(np.linalg.norm(res.predicted_x[1:, :3] - centre, axis=1)))
            s = A @ s + B @ m.scale_u(res.u)
            d_min = min(d_min, np.linalg.norm(s[:3] - centre))
        out[with_obstacle] = (s, d_min, pred_min)
    assert out[False][1] < 0.05  # without the constraint it flies straight through
    s, d_min, pred_min = out[True]
    assert d_min >= radius + 0.1 - 1e-3 and pred_min >= radius + 0.1 - 1e-3
    np.testing.assert_allclose(s[:3], [1.0, 0.0, 0.0], atol=0.02)


def test_obstacle_shapes_are_checked(km):
    ctrl = LatentMPC(km.hover(n_features=2), LatentMPCConfig(horizon=4))
    with pytest.raises(ConfigError, match="expected"):
        ObstacleWindow(np.zeros((5, 1, 3)), np.ones(2))
    with pytest.raises(ConfigError, match="expected 5"):
        ctrl.compute(np.zeros(12), np.zeros((5, 12)), ObstacleWindow(np.zeros((4, 1, 3)), np.ones(1)))
    far = ObstacleWindow(np.zeros((5, 2, 3)) + 5.0, np.ones(2))
    assert ctrl.compute(np.zeros(12), np.zeros((5, 12)), far).status == Status.OK
    assert ctrl.compute(np.zeros(12), np.zeros((5, 12))).status == Status.OK


def test_soft_floor_holds_on_the_prediction(km):
    """A lower limit alone (an altitude floor) bounds the predicted state from below only."""
    m = km.hover()
    H = 15
    x, ref = np.zeros(12), np.zeros((H + 1, 12))
    ref[:, 2] = -1.0  # a reference 1 m below the start
    free = LatentMPC(m, LatentMPCConfig(horizon=H, governor_distance_m=None, **BOUNDS)).compute(x, ref)
    floor = LatentMPC(
        m, LatentMPCConfig(horizon=H, governor_distance_m=None, state_min={"pz": -0.05}, **BOUNDS)
    ).compute(x, ref)
    assert np.min(free.predicted_x[:, 2]) < -0.1  # the floor matters here
    assert np.min(floor.predicted_x[:, 2]) >= -0.05 - 1e-6
    # upward motion is not limited by a floor
    up = LatentMPC(m, LatentMPCConfig(horizon=H, governor_distance_m=None, state_min={"pz": -0.05}, **BOUNDS)).compute(
        x, -ref
    )
    free_up = LatentMPC(m, LatentMPCConfig(horizon=H, governor_distance_m=None, **BOUNDS)).compute(x, -ref)
    np.testing.assert_allclose(up.predicted_x, free_up.predicted_x, atol=1e-6)


def test_floor_and_abs_limit_combine_and_bad_floors_are_refused(km):
    m = km.hover()
    H = 10
    x, ref = np.zeros(12), np.zeros((H + 1, 12))
    ref[:, 2] = -1.0
    res = LatentMPC(
        m,
        LatentMPCConfig(
            horizon=H, governor_distance_m=None, state_abs_max={"vz": 0.3}, state_min={"vz": -0.1}, **BOUNDS
        ),
    ).compute(x, ref)
    vz = res.predicted_x[:, 8]
    assert vz.min() >= -0.1 - 1e-6 and vz.max() <= 0.3 + 1e-6
    with pytest.raises(ConfigError, match="state_min"):
        LatentMPCConfig(horizon=H, state_abs_max={"vz": 0.3}, state_min={"vz": 0.5})
    with pytest.raises(ConfigError, match="state_min"):
        LatentMPCConfig(horizon=H, state_min={"pz": float("nan")})
    with pytest.raises(ConfigError, match="state_min"):
        LatentMPC(m, LatentMPCConfig(horizon=H, state_min={"altitude": 0.5}, **BOUNDS))
