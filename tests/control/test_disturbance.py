"""The disturbance observer and the prediction that carries it: known answers on linear models and plants."""

from __future__ import annotations

import numpy as np
import pytest

from dkmpc.control.base import ControlResult, Status
from dkmpc.control.disturbance import AccelerationObserver, DisturbanceRejection, ObserverGains
from dkmpc.control.dkmpc.latent_config import LatentMPCConfig
from dkmpc.control.dkmpc.latent_mpc import LatentMPC
from dkmpc.control.offset_free import IntegralAction, IntegralGains
from dkmpc.errors import ConfigError
from dkmpc.state import NU, NX

DT = 0.01


def test_observer_follows_a_constant_disturbance_with_its_time_constant():
    obs = AccelerationObserver(ObserverGains(time_constant_s=0.1, max_accel_m_s2=5.0), DT)
    a_true = np.array([0.7, -0.4, 1.5])
    v = np.zeros(3)
    for k in range(1, 41):
        # the plant moves by the true disturbance, the prediction by the estimate: a one-step difference
        v_pred = v + DT * obs.estimate_m_s2
        v = v + DT * a_true
        obs.correct(v, v_pred)
        # known answer: the error shrinks by dt / tau per step
        np.testing.assert_allclose(obs.estimate_m_s2, a_true * (1 - (1 - DT / 0.1) ** k), rtol=1e-12)
    obs.correct(np.full(3, 1e3), np.zeros(3))  # an absurd difference: clamped per axis
    np.testing.assert_allclose(obs.estimate_m_s2, 5.0)
    before = obs.estimate_m_s2
    obs.correct(np.array([np.nan, np.inf, 0.0]), np.zeros(3))  # non-finite axes leave the estimate alone
    np.testing.assert_allclose(obs.estimate_m_s2[:2], before[:2])
    obs.reset()
    np.testing.assert_array_equal(obs.estimate_m_s2, 0.0)
    with pytest.raises(ConfigError, match="time_constant_s"):
        ObserverGains(time_constant_s=0.0)
    with pytest.raises(ConfigError, match="shorter than one step"):
        AccelerationObserver(ObserverGains(time_constant_s=0.001), DT)


@pytest.mark.parametrize("rotor_states", [False, True])
def test_the_prediction_carries_the_disturbance_as_a_rollout_does(km, rotor_states):
    """``problem.predict(zu, a)`` against a step-by-step rollout of ``z' = A z + B u + E a``."""
    model = km.hover(rotor_states=rotor_states)
    mpc = LatentMPC(model, LatentMPCConfig(horizon=7, governor_distance_m=None))
    pb, rng = mpc.problem, np.random.default_rng(3)
    z0, U, a = rng.normal(size=mpc.n) * 0.1, rng.normal(size=NU * 7) * 0.1, np.array([0.9, -0.3, 2.0])
    A, B = np.asarray(model.A), np.asarray(model.B)
    E = np.linalg.pinv(mpc.C) @ (np.vstack([0.5 * DT**2 * np.eye(3), np.zeros((3, 3)), DT * np.eye(3),
                                            np.zeros((mpc.state_dim - 9, 3))]) / model.s_half[:, None])  # fmt: skip
    z, rows = z0.copy(), [z0]
    for k in range(7):
        z = A @ z + B @ U[4 * k : 4 * k + 4] + E @ a
        rows.append(z)
    s_sc = np.array(rows) @ mpc.C.T + mpc.problem.c0
    want = (s_sc * model.s_half + model.s_center)[:, :NX]
    zu = np.r_[z0, U]
    np.testing.assert_allclose(pb.predict(zu, a), want, rtol=1e-10, atol=1e-10)
    # known answer of one step along the same plan: the velocities move by a dt, the positions by a dt^2 / 2
    diff = pb.predict(zu, a) - pb.predict(zu)
    np.testing.assert_allclose(diff[1, 6:9], a * DT, atol=1e-12)
    np.testing.assert_allclose(diff[1, 0:3], 0.5 * a * DT**2, atol=1e-12)
    np.testing.assert_allclose(diff[0], 0.0, atol=1e-15)


def _fly(A, B, ctrl, d, steps):
    """The linear plant with a constant input disturbance ``d`` (4,) (an acceleration on vx, vy, vz), from
    rest at the target; returns the position errors ``(steps, 3)``."""
    s, ref = np.zeros(12), np.zeros((11, 12))
    ref[:, :3] = [0.3, -0.2, 0.1]
    s[:3] = ref[0, :3]
    errors = []
    for _ in range(steps):
        u = ctrl.compute(s, ref).u
        s = A @ s + B @ (u + d)
        errors.append(s[:3] - ref[0, :3])
    return np.array(errors)


def test_observer_finds_the_disturbance_of_a_linear_plant_and_with_integral_action_leaves_no_offset(km):
    d = np.array([0.4, -0.3, 0.5, 0.0])  # an unmodelled constant acceleration on x, y, z [m/s^2]
    gains = IntegralGains(k_i_per_s=1.0, error_band_m=0.5, max_shift_m=1.0)
    A, B, mpc = km.integrator_mpc(DT)
    rej = DisturbanceRejection(mpc, mpc, AccelerationObserver(ObserverGains(time_constant_s=0.1), DT))
    both = _fly(A, B, IntegralAction(rej, gains, np.full(4, -50.0), np.full(4, 50.0)), d, 3000)
    # known answers: the model is the plant but for d, so the estimate is d; with the integral, no offset
    np.testing.assert_allclose(rej.estimate_m_s2, d[:3], atol=1e-9)
    np.testing.assert_allclose(both[-1], 0.0, atol=1e-6)
    # against the integral alone: the same end, and a smaller error on the way (the plan leans into d at once)
    A, B, mpc2 = km.integrator_mpc(DT)
    alone = _fly(A, B, IntegralAction(mpc2, gains, np.full(4, -50.0), np.full(4, 50.0)), d, 3000)
    np.testing.assert_allclose(alone[-1], 0.0, atol=1e-6)
    peak = lambda e: np.abs(e).max(axis=0)
    assert np.all(peak(both) < 0.8 * peak(alone))  # measured: 0.71 of it
    # negative control: no disturbance, nothing estimated, the same flight as without the observer
    A, B, mpc3 = km.integrator_mpc(DT)
    quiet = DisturbanceRejection(mpc3, mpc3, AccelerationObserver(ObserverGains(), DT))
    np.testing.assert_allclose(_fly(A, B, quiet, np.zeros(4), 300), 0.0, atol=1e-12)
    np.testing.assert_allclose(quiet.estimate_m_s2, 0.0, atol=1e-12)
    quiet.reset()
    assert mpc3.disturbance_m_s2 is None


def test_a_step_without_a_prediction_leaves_the_estimate(km):
    _, _, mpc = km.integrator_mpc(DT)

    class Fallback:  # a controller that always falls back: no prediction to compare with
        dt_s, horizon, state_dim = DT, 10, NX

        def reset(self):
            pass

        def compute(self, x, ref, obstacles=None):
            return ControlResult(u=np.zeros(4), status=Status.FALLBACK_HOVER, solve_time_s=0.0, predicted_x=None)

    rej = DisturbanceRejection(Fallback(), mpc, AccelerationObserver(ObserverGains(), DT))
    for k in range(3):
        rej.compute(np.full(12, float(k)), np.zeros((11, 12)))
    np.testing.assert_array_equal(rej.estimate_m_s2, 0.0)
    assert mpc.disturbance_m_s2 is None
    with pytest.raises(ConfigError, match="3 finite"):
        mpc.set_disturbance(np.array([1.0, np.nan, 0.0]))
