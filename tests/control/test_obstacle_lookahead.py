"""DK-MPC's obstacle look-ahead row, reference deflection and per-state slacks."""

import numpy as np
import pytest

from dkmpc.control.base import ObstacleWindow, Status
from dkmpc.control.dkmpc.latent_config import LatentMPCConfig
from dkmpc.control.dkmpc.latent_mpc import LatentMPC
from dkmpc.control.dkmpc.shaping import deflect_reference
from dkmpc.errors import ConfigError
from dkmpc.plant.profiles import PELICAN
from dkmpc.state import STATE_NAMES

P = PELICAN
BOUNDS = dict(u_min_rad_s=P.rotor_speed_min_rad_s, u_max_rad_s=P.rotor_speed_max_rad_s)


def _di_controller(km, H, lookahead_s):
    dt = 0.01
    m = km.linear(*km.double_integrator(dt), names=STATE_NAMES, dt_s=dt)
    q = {"px": 10, "py": 10, "pz": 10, "vx": 1, "vy": 1, "vz": 1, "yaw": 1, "r": 1}
    cfg = LatentMPCConfig(
        horizon=H,
        q_state=q,
        r_input=0.1,
        u_min_rad_s=-2,
        u_max_rad_s=2,
        u_hover_rad_s=0.0,
        obstacle_margin_m=0.05,
        obstacle_lookahead_s=lookahead_s,
        deflect_reference=False,
        governor_distance_m=None,
        slack_quadratic=1e6,
        slack_linear=1e6,
    )
    return LatentMPC(m, cfg)


def test_lookahead_row_brakes_a_short_horizon_before_the_obstacle(km):
    H, tau = 5, 0.5 - 5 * 0.01  # the plan's end (0.05 s) is extrapolated by 0.45 s
    centre, radius = np.array([0.4, 0.0, 0.0]), 0.1
    s = np.zeros(12)
    s[6] = 0.5  # flying at 0.5 m/s straight at the obstacle
    ref = np.zeros((H + 1, 12))
    ref[:, 0], ref[:, 6] = 1.0, 0.5  # the reference runs through it
    ends = {}
    for look in (0.0, 0.5):
        ctrl = _di_controller(km, H, look)
        assert ctrl.keep_out.row_count(1) == (H + int(look > 0)) * 1
        res = ctrl.compute(s, ref, ObstacleWindow(np.broadcast_to(centre, (H + 1, 1, 3)), np.array([radius])))
        assert res.status == Status.OK
        ends[look] = res.predicted_x[-1, 0] + tau * res.predicted_x[-1, 6]
    # halfspace about the current position (no plan yet): x_H + tau vx_H <= 0.4 - 0.1 - 0.05
    assert ends[0.0] > 0.25 + 0.01  # without look-ahead the plan keeps going (every step is 0.2 m+ clear)
    assert ends[0.5] <= 0.25 + 1e-3


def test_no_lookahead_row_once_the_horizon_covers_it(km):
    ctrl = _di_controller(km, 60, 0.5)  # 0.6 s > 0.5 s
    assert ctrl.keep_out.row_count(2) == 60 * 2
    far = ObstacleWindow(np.zeros((61, 2, 3)) + 5.0, np.ones(2))
    assert ctrl.compute(np.zeros(12), np.zeros((61, 12)), far).status == Status.OK
    assert ctrl.layout(ctrl.keep_out.row_count(2)).m == 60 * 2


def test_deflect_reference_pushes_rows_to_the_ball_surface():
    ref = np.zeros((3, 12))
    ref[:, 0] = [0.0, 0.9, 2.0]  # row 1 is 0.1 m from the centre, row 2 exactly on it
    ref[:, 5] = 0.3
    centers = np.zeros((3, 1, 3))
    centers[:, 0, 0] = [5.0, 1.0, 2.0]
    out = deflect_reference(ref, centers, np.array([0.4]), 0.1)
    np.testing.assert_allclose(out[0], ref[0])  # far away: untouched
    np.testing.assert_allclose(out[1, :3], [0.5, 0.0, 0.0])  # along the ray, 0.5 m from the centre
    np.testing.assert_allclose(out[2, :3], [2.0, 0.0, 0.5])  # on the centre: straight up
    np.testing.assert_allclose(out[:, 3:], ref[:, 3:])  # only positions move
    assert deflect_reference(ref, centers + 10.0, np.array([0.4]), 0.1) is ref


def test_a_limit_already_broken_does_not_loosen_the_others(km):
    """One slack per limited state: vx starts far beyond its limit, roll's limit still holds."""
    m = km.hover()
    H = 10
    x = np.zeros(12)
    x[6] = 1.0  # vx limit 0.3 cannot be met within the horizon
    ref = np.zeros((H + 1, 12))
    ref[:, 1] = 2.0  # a y move asks for roll
    cfg = LatentMPCConfig(horizon=H, governor_distance_m=None, state_abs_max={"roll": 0.05, "vx": 0.3}, **BOUNDS)
    free = LatentMPC(m, LatentMPCConfig(horizon=H, governor_distance_m=None, **BOUNDS)).compute(x, ref)
    res = LatentMPC(m, cfg).compute(x, ref)
    assert res.status == Status.OK
    assert np.max(np.abs(free.predicted_x[:, 3])) > 0.1  # the roll limit matters here
    assert np.max(np.abs(res.predicted_x[1:, 6])) > 0.3 + 0.2  # vx stays beyond its limit
    assert np.max(np.abs(res.predicted_x[:, 3])) <= 0.05 + 1e-4


def test_state_slack_factor_weighs_the_state_slacks(km):
    m = km.hover(n_features=4)
    ctrl = LatentMPC(
        m,
        LatentMPCConfig(
            horizon=4,
            state_abs_max={"roll": 0.5, "vx": 2.0},
            state_slack_factor=50.0,
            slack_quadratic=10.0,
            slack_linear=3.0,
        ),
    )
    lay = ctrl.layout(ctrl.keep_out.row_count(1))
    np.testing.assert_allclose(np.diag(lay.qp.H)[16:], [1000.0, 1000.0, 20.0])
    np.testing.assert_allclose(lay.f[16:], [150.0, 150.0, 3.0])
    with pytest.raises(ConfigError, match="state_slack_factor"):
        LatentMPCConfig(state_slack_factor=0.0)
    with pytest.raises(ConfigError, match="obstacle_lookahead_s"):
        LatentMPCConfig(obstacle_lookahead_s=-1.0)
