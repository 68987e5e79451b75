"""NMPC on the nominal model: hover, set-points, obstacles, fallbacks."""

import numpy as np
import pytest

from dkmpc.control.base import Controller, ObstacleWindow, Status
from dkmpc.control.nmpc import NMPC, NMPCConfig
from dkmpc.errors import ConfigError
from dkmpc.plant.nominal import rk4_step
from dkmpc.plant.profiles import PELICAN

P = PELICAN
H = 10


def _fly(ctrl, x, target, steps, obstacles=None):
    ref = np.zeros((ctrl.H + 1, 12))
    ref[:, :3] = target
    statuses, tilt, path = set(), 0.0, []
    for _ in range(steps):
        res = ctrl.compute(x, ref, obstacles)
        statuses.add(res.status)
        assert np.all(res.u >= ctrl.u_min) and np.all(res.u <= ctrl.u_max)
        x = rk4_step(x, res.u, 0.01, P)
        tilt = max(tilt, float(np.max(np.abs(x[3:5]))))
        path.append(x[:3].copy())
    return x, statuses, tilt, np.array(path)


@pytest.mark.parametrize("solver", ["ipopt", "fast"])
def test_holds_hover_on_the_nominal_model(solver):
    ctrl = NMPC(P, NMPCConfig(horizon=H, solver=solver))
    assert isinstance(ctrl, Controller)
    x, statuses, _tilt, _ = _fly(ctrl, np.zeros(12), [0.0, 0.0, 0.0], 50)
    assert statuses == {Status.OK}
    np.testing.assert_allclose(x, 0.0, atol=1e-6)
    res = ctrl.compute(np.zeros(12), np.zeros((H + 1, 12)))
    np.testing.assert_allclose(res.u, P.hover_speed_rad_s, atol=1e-4)
    np.testing.assert_allclose(res.predicted_x, 0.0, atol=1e-6)


@pytest.mark.parametrize("solver", ["ipopt", "fast"])
def test_reaches_a_one_metre_set_point(solver):
    ctrl = NMPC(P, NMPCConfig(horizon=H, solver=solver))
    x, statuses, _tilt, _ = _fly(ctrl, np.zeros(12), [1.0, -0.5, 0.5], 300)
    assert statuses == {Status.OK}
    np.testing.assert_allclose(x[:3], [1.0, -0.5, 0.5], atol=0.01)
    np.testing.assert_allclose(x[3:], 0.0, atol=0.02)


def test_prediction_is_the_nominal_rollout_of_the_plan():
    ctrl = NMPC(P, NMPCConfig(horizon=H, solver="ipopt"))
    ref = np.zeros((H + 1, 12))
    ref[:, 0] = 1.0
    res = ctrl.compute(np.zeros(12), ref)
    x = np.zeros(12)
    for k in range(H):
        x = rk4_step(x, ctrl._plan[k], 0.01, P)
        np.testing.assert_allclose(res.predicted_x[k + 1], x, atol=1e-6)


def test_prediction_carries_a_set_disturbance_and_the_observer_finds_it():
    from dkmpc.control.disturbance import AccelerationObserver, DisturbanceRejection, ObserverGains

    a = np.array([0.6, -0.4, 0.9])
    kick = lambda x: x + np.r_[0.5 * 0.01**2 * a, np.zeros(3), 0.01 * a, np.zeros(3)]
    ctrl = NMPC(P, NMPCConfig(horizon=H, solver="ipopt"))
    ctrl.set_disturbance(a)
    ref = np.zeros((H + 1, 12))
    ref[:, 2] = 1.0
    x0 = ref[0].copy()
    res = ctrl.compute(x0, ref)
    x = x0
    for k in range(H):  # known answer: the nominal rollout of the plan plus the disturbance at every step
        x = kick(rk4_step(x, ctrl._plan[k], 0.01, P))
        np.testing.assert_allclose(res.predicted_x[k + 1], x, atol=1e-6)
    with pytest.raises(ConfigError, match="3 finite"):
        ctrl.set_disturbance(np.array([0.0, np.inf, 0.0]))
    # closed loop on the nominal model plus that disturbance: the observer's estimate reaches it
    nmpc = NMPC(P, NMPCConfig(horizon=H, solver="ipopt"))
    rej = DisturbanceRejection(nmpc, nmpc, AccelerationObserver(ObserverGains(time_constant_s=0.05), 0.01))
    x = x0.copy()
    for _ in range(150):
        x = kick(rk4_step(x, rej.compute(x, ref).u, 0.01, P))
    np.testing.assert_allclose(rej.estimate_m_s2, a, atol=1e-3)


def test_obstacle_on_the_path_is_avoided_with_ipopt():
    cfg = NMPCConfig(horizon=20, solver="ipopt", max_obstacles=2, obstacle_margin_m=0.05)
    ctrl = NMPC(P, cfg)
    centre, radius = np.array([0.5, 0.02, 0.0]), 0.15
    obs = ObstacleWindow(np.broadcast_to(centre, (21, 1, 3)), np.array([radius]))
    x, _statuses, _tilt, path = _fly(ctrl, np.zeros(12), [1.0, 0.0, 0.0], 300, obs)
    d = np.min(np.linalg.norm(path - centre, axis=1))
    assert d >= radius + 0.05 - 0.01
    np.testing.assert_allclose(x[:3], [1.0, 0.0, 0.0], atol=0.02)
    with pytest.raises(ConfigError, match="max_obstacles"):
        ctrl.compute(np.zeros(12), np.zeros((21, 12)), ObstacleWindow(np.zeros((21, 3, 3)), np.ones(3)))


def test_solver_failure_falls_back_to_shifted_plan_then_hover():
    ctrl = NMPC(P, NMPCConfig(horizon=4, solver="fast"))
    ref = np.zeros((5, 12))
    ref[:, 0] = 1.0
    assert ctrl.compute(np.zeros(12), ref).status == Status.OK
    plan = ctrl._plan.copy()

    def broken(**kwargs):
        raise RuntimeError("forced failure")

    ctrl._solver = broken
    for j in range(1, 4):
        res = ctrl.compute(np.zeros(12), ref)
        assert res.status == Status.FALLBACK_PLAN
        np.testing.assert_allclose(res.u, plan[j])
    res = ctrl.compute(np.zeros(12), ref)
    assert res.status == Status.FALLBACK_HOVER
    np.testing.assert_allclose(res.u, P.hover_speed_rad_s)
    assert "forced failure" in ctrl.last_solver_status


def test_config_validation():
    for bad in (
        dict(horizon=0),
        dict(solver="acados"),
        dict(q_state={"z": 1.0}),
        dict(r_input=0.0),
        dict(terminal="lqr"),
        dict(solver="fast", max_obstacles=1),
    ):
        with pytest.raises(ConfigError):
            NMPCConfig(**bad)
    with pytest.raises(ConfigError, match="expected"):
        NMPC(P, NMPCConfig(horizon=3)).compute(np.zeros(12), np.zeros((3, 12)))
