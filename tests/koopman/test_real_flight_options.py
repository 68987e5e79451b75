"""The model options chosen on real logs: kinematic attitude rows, pose-free rate rows, per-motor hover,
and the training range a model records (dkmpc.koopman.ranges)."""

import numpy as np
import pytest
import torch

from dkmpc.data.flight import Flight, FlightSet
from dkmpc.errors import ConfigError
from dkmpc.koopman.batches import ScaledWindows, init_dynamics_lstsq
from dkmpc.koopman.config import preset
from dkmpc.koopman.fit import build_model, hover_speeds
from dkmpc.koopman.ranges import excess_line, range_excess, range_from_scaler, training_range
from dkmpc.plant.profiles import CRAZYFLIE
from dkmpc.state import EULER, RATES

HOVER_W = 500.0
CFG = preset("plain").replace(
    latent_dim=30, hidden=(16,), kinematic_rows=True, thrust_features=True, multistep_len=5, init="random"
)


def test_kinematic_attitude_rows_integrate_the_predicted_rates(random_model, random_states):
    m = random_model(CFG.replace(kinematic_attitude=True), HOVER_W)
    nk = m.to_numpy()
    s = random_states(8, HOVER_W)
    u = np.random.default_rng(4).normal(size=(8, 6, 4)) * 80 + HOVER_W
    pred = nk.rollout(s, u)
    d_att = pred[:, 1:, EULER] - pred[:, :-1, EULER]
    np.testing.assert_allclose(d_att, 0.5 * m.dt_s * (pred[:, 1:, RATES] + pred[:, :-1, RATES]), atol=1e-12)
    # negative control: without the option the (random) attitude rows do not integrate the rates
    free = random_model(CFG, HOVER_W).to_numpy().rollout(s, u)
    off = (free[:, 1:, EULER] - free[:, :-1, EULER]) - 0.5 * m.dt_s * (free[:, 1:, RATES] + free[:, :-1, RATES])
    assert np.abs(off).max() > 1e-3
    a, b = m.dynamics()
    m.sync_dynamics()
    assert torch.equal(m.A.weight, a) and torch.equal(m.B.weight, b)


def test_pose_free_rate_rows_ignore_height_and_attitude(random_model, random_states):
    m = random_model(CFG.replace(rate_rows="pose_free"), HOVER_W)
    a = m.to_numpy().A
    assert np.all(a[RATES, 2:6] == 0.0) and np.any(a[RATES, 6:] != 0.0) and np.any(a[3:6, 2:6] != 0.0)
    assert np.any(random_model(CFG, HOVER_W).to_numpy().A[RATES, 2:6] != 0.0)  # negative control
    # the least-squares start fits the rate rows on the columns they may use: it recovers a system built so
    lin = random_model(CFG.replace(rate_rows="pose_free", kinematic_rows=False), HOVER_W)
    rng = np.random.default_rng(0)
    s = random_states(600, HOVER_W)
    n, ds = lin.latent_dim, 16
    with torch.no_grad():
        z = lin.encode(torch.as_tensor(s)).numpy()
    a_true = 0.9 * np.eye(n) + 0.01 * rng.normal(size=(n, n))
    a_true[9:12, 2:6] = 0.0
    b_true = 0.05 * rng.normal(size=(n, 4))
    u_sc = rng.normal(size=(600, 4))
    z1 = z @ a_true.T + u_sc @ b_true.T
    # the windows' next states must encode to z1: use the state part only (a state-inclusive latent)
    s1 = s.copy()
    s1[:, :ds] = (z1[:, :ds] + lin.z_offset().detach().numpy()[:ds]) * lin.s_half.numpy() + lin.s_center.numpy()
    states = np.stack([s, s1], axis=1).reshape(-1, ds)
    u = np.repeat((u_sc * 200.0 + HOVER_W)[:, None], 2, axis=1).reshape(-1, 4)

    class W:
        pass

    w = W()
    w.states, w.inputs, w.index, w.length = states, u, np.arange(0, 1200, 2), 1
    init_dynamics_lstsq(lin, ScaledWindows(lin, w), ridge=0.0)
    got = lin.A.weight.detach().numpy()
    np.testing.assert_allclose(got[9:12, :ds], a_true[9:12, :ds], atol=1e-6)
    assert np.all(got[9:12, 2:6] == 0.0)
    with pytest.raises(ConfigError, match="rate_rows other than 'full' needs state_inclusive"):
        preset("paper").replace(rate_rows="pose_free")
    with pytest.raises(ConfigError, match="kinematic_attitude needs"):
        preset("plain").replace(kinematic_attitude=True, kinematic_rows=False, hover_origin=False)


def _flights(rotor_offsets=(-80.0, 30.0, 60.0, -10.0), n=400):
    rng = np.random.default_rng(2)
    flights = []
    for j in range(3):
        x = np.zeros((n, 12))
        x[:, 2] = 0.5
        x[:, 6] = np.sin(np.arange(n) / 40) * (0.3 + 0.3 * j)
        u = 2070.0 + np.asarray([20.0, -15.0, 5.0, 0.0]) + rng.normal(size=(n, 4)) * 10
        rs = 2070.0 + np.asarray(rotor_offsets) + rng.normal(size=(n, 4)) * 10
        flights.append(Flight(np.arange(n) * 0.01, x, u, rs, {"name": f"f{j}"}))
    return FlightSet(flights, {"vehicle": CRAZYFLIE.to_dict()})


def test_per_motor_hover_is_the_latent_origin():
    fs = _flights()
    cfg = preset("default")
    assert cfg.train.hover_per_motor
    hu, hw = hover_speeds(cfg, fs)
    np.testing.assert_allclose(hu, 2070.0 + np.array([20.0, -15.0, 5.0, 0.0]), atol=2.0)
    np.testing.assert_allclose(hw, 2070.0 + np.array([-80.0, 30.0, 60.0, -10.0]), atol=2.0)
    m = build_model(cfg, fs, CRAZYFLIE)
    np.testing.assert_allclose(m.u_center.numpy(), hu, rtol=1e-6)
    np.testing.assert_allclose(m.hover_state[12:].numpy(), hw, rtol=1e-6)
    np.testing.assert_allclose(m.vehicle.hover_input_rad_s, hu)
    z_hover = m.encode(m.hover_state[None])[0]
    assert float(z_hover.detach().abs().max()) < 1e-5  # the data's hover maps to z = 0
    # negative control: one speed for all four motors leaves the measured hover away from the origin
    one = build_model(preset("default").replace(hover_per_motor=False), fs, CRAZYFLIE)
    assert np.ptp(one.u_center.numpy()) == 0.0
    s_real = m.hover_state.clone()
    assert float(one.encode(s_real[None])[0, 12:16].detach().abs().max()) > 0.05
    # an explicit hover still wins
    hu2, hw2 = hover_speeds(cfg.replace(hover_input_rad_s=2000.0), fs)
    assert np.all(hu2 == 2000.0) and np.all(hw2 == 2000.0)


def test_training_range_and_excess_known_answers():
    fs = _flights()
    rng = training_range(fs)
    assert rng["speed"] == pytest.approx([0.0, 0.9], abs=2e-3) and set(rng) >= {"rotor1", "u4", "p", "roll"}
    assert range_excess(rng, fs) == []  # the training data do not leave their own range
    faster = FlightSet([Flight(f.t_s, f.x * np.r_[np.ones(6), 2.0, np.ones(5)], f.u, f.rotor_speeds) for f in fs])
    ex = range_excess(rng, faster)
    assert [e["channel"] for e in ex] == ["speed"]
    assert ex[0]["data"][1] == pytest.approx(1.8, abs=4e-3) and ex[0]["beyond"] == pytest.approx(0.9, abs=4e-3)
    assert ex[0]["beyond_fraction"] == pytest.approx(1.0, abs=0.01) and 0.2 < ex[0]["samples_outside"] < 0.6
    line = excess_line(ex)
    assert line.startswith("the evaluation data leave the model's training range: speed 0..1.8 m/s (trained 0..0.9")
    assert excess_line([]) == ""
    # a model file without a recorded range: its scaler says the range of the channels it scales exactly
    c, h = np.zeros(16), np.ones(16)
    c[12:], h[12:] = 2000.0, 100.0
    sc = range_from_scaler(c, h, heading_frame=True)
    assert sc["rotor2"] == [1900.0, 2100.0] and sc["p"] == [-1.0, 1.0] and "speed" not in sc


def test_lagged_commands_are_the_observers_recursion():
    from dkmpc.control.estimators import RotorObserver
    from dkmpc.koopman.rotors import lagged_commands, with_command_rotor_states

    rng = np.random.default_rng(3)
    u = 2000.0 + rng.normal(size=(50, 4)) * 30
    w = lagged_commands(u, 0.01, 0.072)
    obs = RotorObserver(0.01, 0.072, u[0])
    for k in range(50):
        np.testing.assert_allclose(w[k], obs.rotor_speeds, rtol=0, atol=1e-9)
        obs.update(u[k])
    step = lagged_commands(np.r_[np.zeros((1, 4)), np.ones((200, 4))], 0.01, 0.05)
    assert step[6, 0] == pytest.approx(1 - np.exp(-0.05 / 0.05), abs=1e-12)  # 63 % after one time constant
    fs = with_command_rotor_states(_flights(), 0.072)
    assert "motor lag" in fs[0].meta["rotor_speeds"]
    np.testing.assert_allclose(fs[1].rotor_speeds, lagged_commands(fs[1].u, 0.01, 0.072))


def test_motor_rows_are_the_first_order_lag(random_model, random_states):
    m = random_model(CFG.replace(motor_rows=True), HOVER_W)
    nk = m.to_numpy()
    s = random_states(4, HOVER_W)
    u = np.random.default_rng(5).normal(size=(4, 8, 4)) * 80 + HOVER_W
    pred = nk.rollout(s, u)
    alpha = 1 - np.exp(-m.dt_s / m.vehicle.motor_tau_s)
    w, hw = pred[:, :, 12:16], m.hover_state[12:16].double().numpy()
    np.testing.assert_allclose(w[:, 1:] - hw, (1 - alpha) * (w[:, :-1] - hw) + alpha * (u - HOVER_W), atol=1e-9)
    free = random_model(CFG, HOVER_W).to_numpy().rollout(s, u)[:, :, 12:16]  # negative control: learned (random) rows
    assert np.abs(free[:, 1:] - hw - (1 - alpha) * (free[:, :-1] - hw) - alpha * (u - HOVER_W)).max() > 1.0


def test_physics_rows_known_answers():
    from dkmpc.koopman.physics_rows import moment_matrix

    hw = np.full(4, 2070.0)
    facts = build_model(preset("default"), _flights(), CRAZYFLIE).vehicle
    mm = moment_matrix(facts, hw)
    # M1, M2 (right side, -y) up: a negative roll; M1, M4 (front) up: a negative pitch; M2, M4 (CW) up: positive yaw
    right, front, cw, common = (mm @ np.array(d, float) for d in ([1, 1, 0, 0], [1, 0, 0, 1], [0, 1, 0, 1], [1] * 4))
    assert right[0] < 0 and abs(right[1]) < 1e-9 and front[1] < 0 and abs(front[0]) < 1e-9 and cw[2] > 0
    np.testing.assert_allclose(common, 0.0, atol=1e-9)
    # roll: dM = 2 k w y per rotor with k from the hover: m g = 4 k w^2
    k = CRAZYFLIE.mass_kg * 9.81 / (4 * 2070.0**2)
    y = CRAZYFLIE.rotor_positions_m[0][1]
    assert mm[0, 0] == pytest.approx(2 * k * 2070.0 * y / CRAZYFLIE.ixx_kg_m2, rel=1e-9)
    # in a model: the inputs reach the 12-state only through the rotors, the fixed entries are what is stepped
    cfg = preset("physics").replace(latent_dim=32, hidden=(8,))
    m = build_model(cfg, _flights(), CRAZYFLIE)
    a, b = (t.detach().numpy() for t in m.dynamics())
    assert np.all(b[:12] == 0.0) and np.any(b[12:16] != 0.0)
    hs = m.s_half.numpy()
    hwm = m.hover_state[12:16].numpy()
    np.testing.assert_allclose(
        a[9:12, 12:16], m.dt_s * moment_matrix(m.vehicle, hwm) * hs[12:16] / hs[9:12, None], rtol=1e-5
    )
    np.testing.assert_allclose(np.diag(a[6:9, 16:19]), m.dt_s * 9.81 / hs[6:9], rtol=1e-6)
    assert np.all(a[6:9, 12:16] == 0.0) and np.all(a[9:12, 16:] == 0.0)
    with pytest.raises(ConfigError, match="physics_rows needs thrust_features"):
        preset("plain").replace(physics_rows=True)


def _perturbed(cfg, seed=7):
    """A ``cfg`` model of the test flights with every learnable entry of ``A, B`` moved (nothing rests on an
    initialisation)."""
    m = build_model(cfg, _flights(), CRAZYFLIE)
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        m.A.weight.add_(0.02 * torch.randn(m.A.weight.shape, generator=g))
        m.B.weight.add_(0.02 * torch.randn(m.B.weight.shape, generator=g))
    return m


def test_physics_translation_is_the_hover_linearisation_whatever_is_learned():
    """A collective rise of the rotor commands: the vertical speed is that of the extra thrust after the
    motor lag, ``v_z[k] = dt g sum_j dT/dw (w_j - w_h)``; the horizontal thrust follows the body rates."""
    cfg = preset("physics").replace(latent_dim=32, hidden=(8,))
    assert cfg.model.physics_translation
    m = _perturbed(cfg)
    nk = m.to_numpy()
    ds, dt, hs = nk.state_dim, nk.dt_s, nk.s_half
    a = nk.A
    np.testing.assert_allclose(a[6:9, 6:9], np.eye(3), atol=1e-7)  # no drag, no coupling: only the thrust columns
    others = np.ones(a.shape[1], bool)
    others[6:9] = others[ds : ds + 3] = False
    assert np.all(a[6:9][:, others] == 0.0)
    np.testing.assert_allclose([a[ds, 10], a[ds + 1, 9]], [dt * hs[10], -dt * hs[9]], rtol=1e-6)
    assert np.all(a[ds : ds + 3, ds + 3 : ds + 9] == 0.0) and a[ds + 2, ds + 2] == 0.0

    w_h = m.hover_state[12:16].double().numpy()
    u_h = np.asarray(nk.vehicle.hover_input_rad_s)
    s0 = np.zeros(ds)
    s0[2], s0[12:16] = 0.5, w_h
    rise, steps = 40.0, 12
    pred = nk.rollout(s0[None], np.tile(u_h + rise, (1, steps, 1)))[0]
    alpha = 1.0 - np.exp(-dt / nk.vehicle.motor_tau_s)
    dtdw = 2.0 * w_h / np.sum(w_h * w_h)
    dw = np.outer(1.0 - (1.0 - alpha) ** np.arange(steps + 1), np.full(4, rise))  # w_j - w_h after the motor lag
    vz = dt * 9.81 * np.concatenate([[0.0], np.cumsum(dw[:-1] @ dtdw)])
    np.testing.assert_allclose(pred[:, 8], vz, rtol=1e-5, atol=1e-9)
    # the horizontal thrust from the predicted body rates: T R e3 [k+1] = T R e3 + dt (q, -p), from level
    tilt = dt * np.cumsum(np.stack([pred[:-1, 10], -pred[:-1, 9]], axis=1), axis=0)
    vxy = dt * 9.81 * np.concatenate([np.zeros((2, 2)), np.cumsum(tilt[:-1], axis=0)])
    assert np.abs(pred[:, 9:11]).max() > 1e-4  # the per-motor hover makes an even rise turn the vehicle a little
    np.testing.assert_allclose(pred[:, 6:8], vxy, rtol=1e-5, atol=1e-12)

    # negative control: without it the velocity rows' learned (here: moved) columns change the answer
    free = _perturbed(preset("physics").replace(latent_dim=32, hidden=(8,), physics_translation=False)).to_numpy()
    assert np.abs(free.rollout(s0[None], np.tile(u_h + rise, (1, steps, 1)))[0][:, 8] - vz).max() > 1e-3
    with pytest.raises(ConfigError, match="physics_translation needs physics_rows"):
        preset("default").replace(physics_translation=True)


def test_a_physics_file_from_before_physics_translation_loads_as_it_was_trained(tmp_path):
    """A file whose config has no ``physics_translation`` key (the preset before it) keeps its learned velocity rows."""
    import json

    from safetensors import safe_open
    from safetensors.torch import save_file

    from dkmpc.koopman.io import load_model, save_model

    cfg = preset("physics").replace(latent_dim=32, hidden=(8,), physics_translation=False)
    m = _perturbed(cfg)
    path = save_model(tmp_path / "old.dkm", m, training=cfg.train)
    with safe_open(str(path), framework="pt") as f:
        meta, tensors = dict(f.metadata()), {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 (safe_open is not iterable)

    def drop(d):
        if isinstance(d, dict):
            d.pop("physics_translation", None)
            for v in d.values():
                drop(v)
        return d

    meta["spec"] = json.dumps(drop(json.loads(meta["spec"])))
    assert "physics_translation" not in meta["spec"]
    save_file(tensors, str(path), metadata=meta)
    back = load_model(path)
    assert back.cfg.physics_translation is False
    np.testing.assert_allclose(back.to_numpy().A, m.to_numpy().A, rtol=1e-6, atol=1e-7)
    assert np.abs(back.to_numpy().A[6:9, 6:9] - np.eye(3)).max() > 1e-3  # learned, not the physics identity
