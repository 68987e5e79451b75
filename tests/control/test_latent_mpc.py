"""DK-MPC against known answers: LQR, least squares, closed forms, constraints."""

import numpy as np
import pytest
import scipy.linalg

from dkmpc.control.base import Controller, Measurement, Status
from dkmpc.control.dkmpc.latent_config import LatentMPCConfig, estimate_hover
from dkmpc.control.dkmpc.latent_mpc import LatentMPC
from dkmpc.control.dkmpc.qp import FixedHessianQP, QPResult
from dkmpc.errors import ConfigError
from dkmpc.plant.profiles import PELICAN

WIDE = dict(u_min_rad_s=-1e4, u_max_rad_s=1e4, u_hover_rad_s=0.0, governor_distance_m=None)


def _random_linear(km, rng, n=6):
    A = rng.normal(size=(n, n)) / np.sqrt(n) * 1.05  # typically slightly unstable
    B = rng.normal(size=(n, 4))
    return km.linear(A, B)


def _ls_plan(ctrl: LatentMPC, s0, sref, u_prev_sc):
    """The condensed problem solved as an explicit least-squares rollout (independent code)."""
    m, cfg, H = ctrl.model, ctrl.config, ctrl.horizon
    z0 = m.encode(s0[None])[0]
    zr = m.encode(sref)
    R = np.diag(np.broadcast_to(cfg.r_input, (4,)).astype(float))
    S = np.diag(np.broadcast_to(cfg.r_rate, (4,)).astype(float))
    ub = m.scale_u(ctrl.u_hover) if cfg.input_penalty == "deviation" else np.zeros(4)

    def sqrt_psd(M):
        w, v = np.linalg.eigh(0.5 * (M + M.T))
        return (v * np.sqrt(np.maximum(w, 0))).T

    sw, sp, sr, ss = sqrt_psd(ctrl.W), sqrt_psd(ctrl.P), sqrt_psd(R), sqrt_psd(S)

    def resid(U):
        U = U.reshape(H, 4)
        z, out, up = z0, [], u_prev_sc
        for k in range(H):
            out += [sr @ (U[k] - ub), ss @ (U[k] - up)]
            z = m.A @ z + m.B @ U[k]
            up = U[k]
            out.append((sp if k == H - 1 else sw) @ (z - zr[k + 1]))
        return np.concatenate(out)

    r0 = resid(np.zeros(4 * H))
    J = np.stack([resid(e) - r0 for e in np.eye(4 * H)], axis=1)
    return np.linalg.lstsq(J, -r0, rcond=None)[0].reshape(H, 4)


def test_is_a_controller(km):
    ctrl = LatentMPC(km.hover(), LatentMPCConfig(horizon=4))
    assert isinstance(ctrl, Controller)


@pytest.mark.parametrize("H", [1, 3, 12])
def test_unconstrained_with_dare_terminal_equals_latent_lqr(km, H):
    rng = np.random.default_rng(H)
    m = _random_linear(km, rng)
    q = rng.uniform(0.5, 2.0, 6)
    cfg = LatentMPCConfig(horizon=H, q_latent=tuple(q), r_input=0.3, **WIDE)
    ctrl = LatentMPC(m, cfg)
    R = 0.3 * np.eye(4)
    P = scipy.linalg.solve_discrete_are(m.A, m.B, np.diag(q), R)
    K = np.linalg.solve(R + m.B.T @ P @ m.B, m.B.T @ P @ m.A)
    for _ in range(3):
        s0 = rng.normal(scale=0.5, size=6)
        res = ctrl.compute(s0, np.zeros((H + 1, 6)))
        assert res.status == Status.OK
        np.testing.assert_allclose(res.u, -K @ s0, rtol=1e-7, atol=1e-8)


@pytest.mark.parametrize("terminal,penalty", [("q", "absolute"), ("none", "deviation"), ("dare", "deviation")])
def test_unconstrained_equals_least_squares(km, terminal, penalty):
    rng = np.random.default_rng(7)
    m = km.hover(n_features=5, seed=3)
    H = 6
    cfg = LatentMPCConfig(
        horizon=H, terminal=terminal, input_penalty=penalty, r_input=0.5, r_rate=2.0, u_min_rad_s=-1e5, u_max_rad_s=1e5
    )
    ctrl = LatentMPC(m, cfg)
    s0 = rng.normal(scale=0.05, size=12)
    sref = rng.normal(scale=0.05, size=(H + 1, 12))
    res = ctrl.compute(s0, sref)
    plan = _ls_plan(ctrl, s0, sref, m.scale_u(ctrl.u_hover))
    np.testing.assert_allclose(m.scale_u(res.u), plan[0], atol=1e-7)
    # the predicted trajectory is the model's rollout of the whole plan
    roll = m.rollout(s0[None], m.unscale_u(plan)[None])[0]
    np.testing.assert_allclose(res.predicted_x, roll[:, :12], atol=1e-6)


def test_rate_penalty_matches_closed_form_and_pulls_towards_previous_input(km):
    rng = np.random.default_rng(1)
    A, B = np.array([[0.9]]), rng.normal(size=(1, 4))
    m = km.linear(A, B)
    z0, r, q, rr = 0.7, -0.4, 3.0, 0.2
    prev = []
    for s in (0.0, 1.0, 100.0):
        ctrl = LatentMPC(m, LatentMPCConfig(horizon=1, terminal="q", q_latent=(q,), r_input=rr, r_rate=s, **WIDE))
        ctrl.compute(np.array([0.0]), np.zeros((2, 1)))  # sets u_prev
        u_prev = m.scale_u(ctrl.last_command)
        u = ctrl.compute(np.array([z0]), np.full((2, 1), r)).u
        b = B[0]
        M = q * np.outer(b, b) + rr * np.eye(4) + s * np.eye(4)
        expected = np.linalg.solve(M, q * b * (r - 0.9 * z0) + s * u_prev)
        np.testing.assert_allclose(u, expected, atol=1e-9)
        prev.append(np.linalg.norm(u - u_prev))
    assert prev[0] > prev[1] > prev[2]


def test_absolute_input_penalty_is_not_hover_at_hover(km):
    rng = np.random.default_rng(3)
    A = 0.8 * np.eye(3) + 0.05 * rng.normal(size=(3, 3))
    B = rng.normal(size=(3, 4))
    m = km.linear(A, B)
    u_h = np.full(4, 0.5)  # hover is not the scaler's centre, as with min-max scaling
    z_h = np.linalg.solve(np.eye(3) - A, B @ u_h)  # the hover equilibrium
    ref = np.tile(z_h, (2, 1))
    common = dict(
        horizon=1,
        terminal="q",
        q_latent=(1.0,),
        r_input=0.4,
        u_min_rad_s=-10.0,
        u_max_rad_s=10.0,
        u_hover_rad_s=0.5,
        governor_distance_m=None,
    )
    u_hover = LatentMPC(m, LatentMPCConfig(input_penalty="deviation", **common)).compute(z_h, ref).u
    u_paper = LatentMPC(m, LatentMPCConfig(input_penalty="absolute", **common)).compute(z_h, ref).u
    np.testing.assert_allclose(u_hover, u_h, atol=1e-9)
    BtB = B.T @ B
    np.testing.assert_allclose(u_paper, np.linalg.solve(BtB + 0.4 * np.eye(4), BtB @ u_h), atol=1e-9)
    assert np.max(np.abs(u_paper - u_h)) > 0.05


def test_hover_penalty_gives_exact_hover_at_hover(km):
    m = km.hover(n_features=4, rotor_states=True)
    p = PELICAN
    ctrl = LatentMPC(m, LatentMPCConfig(horizon=8, u_hover_rad_s=p.hover_speed_rad_s))
    H = 8
    for _ in range(3):
        res = ctrl.compute(np.r_[np.zeros(12), ctrl.u_hover], np.zeros((H + 1, 12)))
        np.testing.assert_allclose(res.u, p.hover_speed_rad_s, atol=1e-6)


def test_hover_is_estimated_from_the_model(km):
    for rotor in (False, True):
        m = km.hover(rotor_states=rotor)
        w = estimate_hover(m, 300.0, 800.0)
        assert w == pytest.approx(PELICAN.hover_speed_rad_s, abs=1e-3)


def test_q_mapping_through_state_readout(km):
    rng = np.random.default_rng(4)
    m = km.hover(n_features=6, seed=2)
    q = {"px": 3.0, "pitch": 2.0, "vz": 0.5}
    ctrl = LatentMPC(m, LatentMPCConfig(horizon=3, q_state=q))
    s, sr = rng.normal(scale=0.3, size=(2, 12))
    dz = m.encode(s[None])[0] - m.encode(sr[None])[0]
    phys = sum(w * (s[m.state_names.index(k)] - sr[m.state_names.index(k)]) ** 2 for k, w in q.items())
    assert dz @ ctrl.W @ dz == pytest.approx(phys, rel=1e-12)


def test_q_mapping_through_decoder_jacobian(km):
    rng = np.random.default_rng(5)
    n = 7
    m = km.linear(0.9 * np.eye(n), rng.normal(size=(n, 4)))
    Wd, bd = rng.normal(size=(n, n)), rng.normal(size=n)
    m.decoder_layers = [(Wd, bd)]  # an affine decoder: its Jacobian is Wd
    m.encoder_layers = [(np.eye(n), np.zeros(n))]
    m.s_half = rng.uniform(0.5, 2.0, n)
    ctrl = LatentMPC(m, LatentMPCConfig(horizon=2, q_state={"s0": 2.0, "s3": 1.0}, **WIDE))
    Q = np.diag([2.0, 0, 0, 1.0, 0, 0, 0]) * m.s_half**2
    np.testing.assert_allclose(ctrl.C, Wd, atol=1e-8)
    np.testing.assert_allclose(ctrl.W, Wd.T @ Q @ Wd, atol=1e-7)


def test_shifted_reference_cache_equals_fresh_encoding(km):
    rng = np.random.default_rng(6)
    m = km.hover(n_features=6, seed=1)
    H = 6
    cfg = LatentMPCConfig(horizon=H, q_latent=(1.0,))  # latent Q: every reference is encoded
    traj = rng.normal(scale=0.1, size=(20, 12))
    cached = LatentMPC(m, cfg)
    for k in range(8):
        a = cached.compute(traj[k], traj[k : k + H + 1])
        fresh = LatentMPC(m, cfg)
        b = fresh.compute(traj[k], traj[k : k + H + 1])
        np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-10)


def test_bounds_hold_on_extreme_and_broken_states(km):
    rng = np.random.default_rng(8)
    p = PELICAN
    for rotor in (False, True):
        m = km.hover(rotor_states=rotor)
        for solver in ("daqp", "osqp"):
            cfg = LatentMPCConfig(
                horizon=10,
                solver=solver,
                u_min_rad_s=p.rotor_speed_min_rad_s,
                u_max_rad_s=p.rotor_speed_max_rad_s,
                state_abs_max={"roll": 0.4},
            )
            ctrl = LatentMPC(m, cfg)
            for i in range(40):
                x = rng.normal(scale=[20, 20, 20, 2, 2, 10, 10, 10, 10, 20, 20, 20])
                ref = rng.normal(scale=5.0, size=(11, 12))
                if i == 39:
                    x[3] = np.nan
                if rotor:
                    x = np.r_[x, rng.uniform(0.0, 1000.0, 4)]
                res = ctrl.compute(x, ref)
                assert np.all(np.isfinite(res.u))
                assert np.all(res.u >= p.rotor_speed_min_rad_s) and np.all(res.u <= p.rotor_speed_max_rad_s)
            assert res.status in (Status.FALLBACK_PLAN, Status.FALLBACK_HOVER)


def test_failed_solver_returns_shifted_plan_then_hover(km, monkeypatch):
    m = km.hover(n_features=4)
    H = 5
    ctrl = LatentMPC(m, LatentMPCConfig(horizon=H, unconstrained_shortcut=False))
    x, ref = np.zeros(12), np.zeros((H + 1, 12))
    ref[:, 0] = 0.5
    first = ctrl.compute(x, ref)
    plan = m.unscale_u(ctrl._plan.copy())
    monkeypatch.setattr(
        FixedHessianQP, "solve", lambda self, *a, **k: QPResult(np.full(self.n, np.nan), False, -1, 0, 0.0)
    )
    for j in range(1, H):
        res = ctrl.compute(x, ref)
        assert res.status == Status.FALLBACK_PLAN
        np.testing.assert_allclose(res.u, plan[j], atol=1e-9)
    res = ctrl.compute(x, ref)
    assert res.status == Status.FALLBACK_HOVER
    np.testing.assert_allclose(res.u, ctrl.u_hover)
    assert first.status == Status.OK


def test_rotor_speed_observer_follows_commands(km):
    from dkmpc.control.estimators import MeasuredRotors, RotorObserver

    m = km.hover(n_features=4, rotor_states=True)
    ctrl = LatentMPC(m, LatentMPCConfig(horizon=5))
    obs = RotorObserver(0.01, 0.02, ctrl.u_hover)
    alpha = 1 - np.exp(-0.01 / 0.02)
    np.testing.assert_allclose(obs.rotor_speeds, ctrl.u_hover)
    ref = np.zeros((6, 12))
    ref[:, 2] = 1.0
    s = obs.estimate(Measurement(np.zeros(12)))
    np.testing.assert_allclose(s, np.r_[np.zeros(12), ctrl.u_hover])
    u = ctrl.compute(s, ref).u
    obs.update(u)
    np.testing.assert_allclose(obs.rotor_speeds, ctrl.u_hover + alpha * (u - ctrl.u_hover))
    obs.update(u)  # a second step closes the gap by the same factor
    np.testing.assert_allclose(u - obs.rotor_speeds, (1 - alpha) ** 2 * (u - ctrl.u_hover))
    obs.reset()
    np.testing.assert_allclose(obs.rotor_speeds, ctrl.u_hover)
    w = np.array([500.0, 510.0, 520.0, 530.0])
    np.testing.assert_array_equal(MeasuredRotors().estimate(Measurement(np.zeros(12), w))[12:], w)
    with pytest.raises(ConfigError, match="measured rotor speeds"):
        MeasuredRotors().estimate(Measurement(np.zeros(12)))


def test_daqp_and_osqp_agree_with_active_constraints(km):
    m = km.hover()
    p = PELICAN
    x, ref = np.zeros(12), np.zeros((11, 12))
    ref[:, :3] = [2.0, -1.0, 1.0]
    common = dict(
        horizon=10,
        u_min_rad_s=p.rotor_speed_min_rad_s,
        u_max_rad_s=p.rotor_speed_max_rad_s,
        state_abs_max={"roll": 0.2, "pitch": 0.2, "vz": 0.5},
        osqp_eps=1e-9,
    )
    a = LatentMPC(m, LatentMPCConfig(solver="daqp", **common)).compute(x, ref)
    b = LatentMPC(m, LatentMPCConfig(solver="osqp", **common)).compute(x, ref)
    assert np.any(np.isclose(a.u, p.rotor_speed_max_rad_s)) or np.any(np.isclose(a.u, p.rotor_speed_min_rad_s))
    np.testing.assert_allclose(a.u, b.u, atol=1e-4)
    np.testing.assert_allclose(a.predicted_x, b.predicted_x, atol=1e-6)


def test_qp_info_sizes(km):
    m = km.hover(n_features=4)
    info = LatentMPC(m, LatentMPCConfig(horizon=7, state_abs_max={"roll": 0.5, "vx": 2.0})).qp_info()
    # one slack per limited state (roll, vx)
    assert info["input_variables"] == 28 and info["slack_variables"] == 2 and info["variables"] == 30
    assert info["constraints"] == 2 * 2 * 7 and info["latent_dim"] == 16 and info["solver"] == "daqp"
    assert info["hessian_shape"] == [30, 30] and info["hessian_condition"] >= 1.0


def test_config_validation(km):
    for bad in (
        dict(horizon=0),
        dict(terminal="lqr"),
        dict(solver="qpoases"),
        dict(r_input=-1.0),
        dict(r_input=(1.0, 2.0)),
        dict(state_abs_max={"roll": 0.0}),
        dict(input_penalty="x"),
    ):
        with pytest.raises(ConfigError):
            LatentMPCConfig(**bad)
    with pytest.raises(ConfigError, match="unknown"):
        LatentMPCConfig.from_dict({"horizon": 5, "hor1zon": 3})
    with pytest.raises(ConfigError, match="not model states"):
        LatentMPC(km.hover(n_features=2), LatentMPCConfig(q_state={"altitude": 1.0}))
    with pytest.raises(ConfigError, match="expected"):
        LatentMPC(km.hover(n_features=2), LatentMPCConfig(horizon=3)).compute(np.zeros(12), np.zeros((3, 12)))
    with pytest.raises(ConfigError, match="governor"):
        LatentMPC(km.linear(np.eye(2), np.ones((2, 4))), LatentMPCConfig(horizon=3, q_latent=(1.0,)))


def test_rotor_model_fast_path_equals_model_state_path_and_least_squares(km):
    rng = np.random.default_rng(9)
    m = km.hover(n_features=5, rotor_states=True, seed=5)
    H = 6
    cfg = LatentMPCConfig(horizon=H, r_rate=0.5, u_min_rad_s=-1e5, u_max_rad_s=1e5)
    a, b = LatentMPC(m, cfg), LatentMPC(m, cfg)
    for _ in range(4):
        s0 = np.r_[rng.normal(scale=0.05, size=12), b.u_hover + rng.normal(scale=5.0, size=4)]
        ref = rng.normal(scale=0.05, size=(H + 1, 12))
        sr = np.hstack([ref, np.tile(b.u_hover, (H + 1, 1))])
        u_prev = m.scale_u(b.last_command)
        ra, rb = a.compute(s0, ref), b.compute(s0, sr)
        np.testing.assert_allclose(ra.u, rb.u, rtol=0, atol=1e-9)
        np.testing.assert_allclose(ra.predicted_x, rb.predicted_x, atol=1e-9)
        np.testing.assert_allclose(m.scale_u(ra.u), _ls_plan(b, s0, sr, u_prev)[0], atol=1e-7)


@pytest.mark.parametrize("limits", [{}, {"roll": 0.1, "pitch": 0.1}])
def test_unconstrained_shortcut_gives_the_solver_answer(km, limits):
    rng = np.random.default_rng(10)
    p = PELICAN
    m = km.hover(rotor_states=True)
    H = 8
    cfg = dict(
        horizon=H, u_min_rad_s=p.rotor_speed_min_rad_s, u_max_rad_s=p.rotor_speed_max_rad_s, state_abs_max=limits
    )
    fast, full = (
        LatentMPC(m, LatentMPCConfig(**cfg)),
        LatentMPC(m, LatentMPCConfig(unconstrained_shortcut=False, **cfg)),
    )
    for i in range(60):
        x = np.r_[rng.normal(scale=0.02 if i % 2 else 0.5, size=12), fast.u_hover]
        ref = rng.normal(scale=0.02 if i % 3 else 1.0, size=(H + 1, 12))
        a, b = fast.compute(x, ref), full.compute(x, ref)
        np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-6)
    assert fast.solve_counts["unconstrained"] > 10 and fast.solve_counts["qp"] > 10
    assert full.solve_counts["unconstrained"] == 0
