"""NMPC on its own models: hover, set-points, predictions, the motor model, obstacles, fallbacks."""

import math

import numpy as np
import pytest

from dkmpc.control.base import Controller, ObstacleWindow, Status
from dkmpc.control.nmpc import NMPC, NMPCConfig
from dkmpc.control.nmpc.model import rotor_step
from dkmpc.errors import ConfigError
from dkmpc.plant.nominal import rk4_step
from dkmpc.plant.profiles import PELICAN

P = PELICAN
H = 10
TAU = P.motor_tau_s


def _fly(ctrl, x, target, steps, obstacles=None):
    """Fly ``ctrl`` on its own prediction model (the rigid body, or it and the rotors) towards ``target``."""
    ref = np.zeros((ctrl.H + 1, 12))
    ref[:, :3] = target
    s = ctrl.model_state(x)
    statuses, path = set(), []
    for _ in range(steps):
        res = ctrl.compute(s[:12], ref, obstacles)
        statuses.add(res.status)
        assert np.all(res.u >= ctrl.u_min) and np.all(res.u <= ctrl.u_max)
        s = ctrl.rollout(s, res.u[None])[1]
        path.append(s[:3].copy())
    return s[:12], statuses, np.array(path)


@pytest.mark.parametrize("model", ["full", "rigid"])
@pytest.mark.parametrize("solver", ["ipopt", "fast"])
def test_holds_hover_on_its_model(solver, model):
    ctrl = NMPC(P, NMPCConfig(horizon=H, solver=solver, model=model))
    assert isinstance(ctrl, Controller) and ctrl.state_dim == 12
    assert ctrl.model_states == (16 if model == "full" else 12) and ctrl.P.shape == (ctrl.model_states,) * 2
    x, statuses, _ = _fly(ctrl, np.zeros(12), [0.0, 0.0, 0.0], 50)
    assert statuses == {Status.OK}
    np.testing.assert_allclose(x, 0.0, atol=1e-6)
    res = ctrl.compute(np.zeros(12), np.zeros((H + 1, 12)))
    np.testing.assert_allclose(res.u, P.hover_speed_rad_s, atol=1e-4)
    assert res.predicted_x.shape == (H + 1, 12)
    np.testing.assert_allclose(res.predicted_x, 0.0, atol=1e-6)


@pytest.mark.parametrize("model", ["full", "rigid"])
@pytest.mark.parametrize("solver", ["ipopt", "fast"])
def test_reaches_a_one_metre_set_point(solver, model):
    ctrl = NMPC(P, NMPCConfig(horizon=H, solver=solver, model=model))
    x, statuses, _ = _fly(ctrl, np.zeros(12), [1.0, -0.5, 0.5], 300)
    assert statuses == {Status.OK}
    np.testing.assert_allclose(x[:3], [1.0, -0.5, 0.5], atol=0.01)
    np.testing.assert_allclose(x[3:], 0.0, atol=0.02)


def test_rigid_prediction_is_the_nominal_rollout_of_the_plan():
    ctrl = NMPC(P, NMPCConfig(horizon=H, solver="ipopt", model="rigid"))
    ref = np.zeros((H + 1, 12))
    ref[:, 0] = 1.0
    res = ctrl.compute(np.zeros(12), ref)
    x = np.zeros(12)
    for k in range(H):
        x = rk4_step(x, ctrl._plan[k], 0.01, P)
        np.testing.assert_allclose(res.predicted_x[k + 1], x, atol=1e-6)


@pytest.mark.parametrize("solver", ["ipopt", "fast"])
def test_full_prediction_lags_the_rotors_behind_the_plan(solver):
    ctrl = NMPC(P, NMPCConfig(horizon=H, solver=solver))
    ref = np.zeros((H + 1, 12))
    ref[:, 0], ref[:, 6] = 1.0, 0.5
    res = ctrl.compute(np.zeros(12), ref)
    assert res.status == Status.OK
    # known answer of the rotor rows: the exact first-order lag of the plan from hover
    w, a = P.hover_input.copy(), math.exp(-0.01 / TAU)
    plan = ctrl._plan
    pred = ctrl._w[ctrl._ix]  # the OCP's own states s_1..s_H
    for k in range(H):
        w = plan[k] + (w - plan[k]) * a
        np.testing.assert_allclose(pred[k, 12:], w, atol=1e-6)
    if solver == "ipopt":  # the body rows are the model's rollout of the plan (the OCP's equality rows hold;
        # one real-time iteration holds only their linearisation, the rotor rows' own)
        roll = ctrl.rollout(np.r_[np.zeros(12), P.hover_input], plan)
        np.testing.assert_allclose(res.predicted_x, roll[:, :12], atol=1e-6)
    assert not np.allclose(plan[0], P.hover_input, atol=1.0)  # it did move the rotors


def test_motor_model_follows_the_commands_and_a_16_state_overrides_it():
    ctrl = NMPC(P, NMPCConfig(horizon=H, solver="fast"))
    ref = np.zeros((H + 1, 12))
    ref[:, 2] = 1.0
    np.testing.assert_array_equal(ctrl.rotor_speeds, P.hover_input)
    u0 = ctrl.compute(np.zeros(12), ref).u
    np.testing.assert_allclose(ctrl.rotor_speeds, rotor_step(P.hover_input, u0, 0.01, TAU))
    w_before = ctrl.rotor_speeds
    np.testing.assert_allclose(ctrl.model_state(np.zeros(12))[12:], w_before)
    # rotor speeds the state carries (an estimator's) are where the next prediction starts
    w_meas = P.hover_input * np.array([1.05, 0.95, 1.02, 0.98])
    x16 = np.r_[np.zeros(12), w_meas]
    np.testing.assert_array_equal(ctrl.model_state(x16)[12:], w_meas)
    u1 = ctrl.compute(x16, ref).u
    np.testing.assert_allclose(ctrl.rotor_speeds, rotor_step(w_meas, u1, 0.01, TAU))
    ctrl.reset()
    np.testing.assert_array_equal(ctrl.rotor_speeds, P.hover_input)
    assert NMPC(P, NMPCConfig(horizon=3, measured_rotors=True)).state_dim == 16
    rigid = NMPC(P, NMPCConfig(horizon=3, model="rigid"))
    np.testing.assert_array_equal(rigid.model_state(x16), np.zeros(12))  # no rotor states to start


def test_dare_terminal_of_the_full_model_weighs_the_lagging_rotors():
    full = NMPC(P, NMPCConfig(horizon=H, solver="fast"))
    rigid = NMPC(P, NMPCConfig(horizon=H, solver="fast", model="rigid"))
    assert np.allclose(full.P, full.P.T) and np.all(np.linalg.eigvalsh(full.P) > -1e-9)
    # a rotor that is still spinning up is a state the cost-to-go must see: its block is not zero
    assert np.max(np.abs(full.P[12:, :12])) > 0 and np.all(np.diag(full.P)[12:] > 0)
    assert not np.allclose(full.P[:12, :12], rigid.P)
    q = NMPC(P, NMPCConfig(horizon=H, terminal="q"))
    np.testing.assert_array_equal(np.diag(q.P)[12:], 0.0)


@pytest.mark.parametrize("model", ["full", "rigid"])
def test_prediction_carries_a_set_disturbance_and_the_observer_finds_it(model):
    from dkmpc.control.disturbance import AccelerationObserver, DisturbanceRejection, ObserverGains

    a = np.array([0.6, -0.4, 0.9])
    ctrl = NMPC(P, NMPCConfig(horizon=H, solver="ipopt", model=model))
    n = ctrl.model_states
    kick = np.zeros(n)
    kick[:3], kick[6:9] = 0.5 * 0.01**2 * a, 0.01 * a
    ref = np.zeros((H + 1, 12))
    ref[:, 2] = 1.0
    x0 = ref[0].copy()
    s0 = ctrl.model_state(x0)
    ctrl.set_disturbance(a)
    res = ctrl.compute(x0, ref)
    s = s0
    for k in range(H):  # known answer: the model's step of the plan plus the disturbance at every step
        s = np.asarray(ctrl._step(s, ctrl._plan[k])).reshape(-1) + kick
        np.testing.assert_allclose(res.predicted_x[k + 1], s[:12], atol=1e-6)
    with pytest.raises(ConfigError, match="3 finite"):
        ctrl.set_disturbance(np.array([0.0, np.inf, 0.0]))
    # closed loop on the model plus that disturbance: the observer's estimate reaches it
    nmpc = NMPC(P, NMPCConfig(horizon=H, solver="fast", model=model))
    rej = DisturbanceRejection(nmpc, nmpc, AccelerationObserver(ObserverGains(time_constant_s=0.05), 0.01))
    s = nmpc.model_state(x0)
    for _ in range(150):
        u = rej.compute(s[:12], ref).u
        s = np.asarray(nmpc._step(s, u)).reshape(-1) + kick
    np.testing.assert_allclose(rej.estimate_m_s2, a, atol=1e-3)


def test_obstacle_on_the_path_is_avoided_with_ipopt():
    cfg = NMPCConfig(horizon=20, solver="ipopt", max_obstacles=2, obstacle_margin_m=0.05, model="rigid")
    ctrl = NMPC(P, cfg)
    centre, radius = np.array([0.5, 0.02, 0.0]), 0.15
    obs = ObstacleWindow(np.broadcast_to(centre, (21, 1, 3)), np.array([radius]))
    x, _statuses, path = _fly(ctrl, np.zeros(12), [1.0, 0.0, 0.0], 300, obs)
    d = np.min(np.linalg.norm(path - centre, axis=1))
    assert d >= radius + 0.05 - 0.01
    np.testing.assert_allclose(x[:3], [1.0, 0.0, 0.0], atol=0.02)
    with pytest.raises(ConfigError, match="max_obstacles"):
        ctrl.compute(np.zeros(12), np.zeros((21, 12)), ObstacleWindow(np.zeros((21, 3, 3)), np.ones(3)))


def test_obstacle_rows_hold_with_the_full_model():
    # the keep-out rows read the positions of the 16-state as of the 12-state: the pass by the sphere
    cfg = NMPCConfig(horizon=15, solver="ipopt", max_obstacles=1, obstacle_margin_m=0.05)
    ctrl = NMPC(P, cfg)
    centre, radius = np.array([0.5, 0.02, 0.0]), 0.15
    obs = ObstacleWindow(np.broadcast_to(centre, (16, 1, 3)), np.array([radius]))
    x0 = np.zeros(12)
    x0[6] = 1.0  # on the way at 1 m/s
    _x, statuses, path = _fly(ctrl, x0, [1.0, 0.0, 0.0], 50, obs)
    assert statuses == {Status.OK} and path[-1, 0] > centre[0] + radius  # past it
    assert np.min(np.linalg.norm(path - centre, axis=1)) >= radius + 0.05 - 0.01


@pytest.mark.parametrize("model", ["full", "rigid"])
def test_solver_failure_falls_back_to_shifted_plan_then_hover(model):
    ctrl = NMPC(P, NMPCConfig(horizon=4, solver="fast", model=model))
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
        dict(model="exact"),
        dict(reference_tilt="flat"),
        dict(measured_rotors=1),
    ):
        with pytest.raises(ConfigError):
            NMPCConfig(**bad)
    with pytest.raises(ConfigError, match="expected"):
        NMPC(P, NMPCConfig(horizon=3)).compute(np.zeros(12), np.zeros((3, 12)))
    with pytest.raises(ConfigError, match=r"\(12,\) or \(16,\)"):
        NMPC(P, NMPCConfig(horizon=3)).compute(np.zeros(14), np.zeros((4, 12)))
