"""Kinematic position rows, thrust observables and the least-squares polish of A, B."""

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from dkmpc.control.dkmpc.encoder import FastEncoder
from dkmpc.data.windows import make_windows
from dkmpc.errors import ConfigError
from dkmpc.koopman.batches import ScaledWindows, init_dynamics_lstsq
from dkmpc.koopman.config import N_THRUST_FEATURES, ROTATION2_SCALE, preset
from dkmpc.koopman.io import load_numpy_model, save_model
from dkmpc.koopman.numpy_model import thrust_observables
from dkmpc.koopman.polish import polish_dynamics
from dkmpc.state import POS, VEL

HOVER_W = 500.0
CFG = preset("plain").replace(
    latent_dim=30, hidden=(16,), kinematic_rows=True, thrust_features=True, multistep_len=5, init="random"
)


def test_thrust_observables_known_answers(random_states):
    s = np.zeros((1, 16))
    s[0, 12:] = HOVER_W
    np.testing.assert_allclose(thrust_observables(s, HOVER_W**2)[0], [0, 0, 1] + [0] * 9, atol=1e-15)
    # random attitude, rates and rotor speeds: the columns of the rotation matrix of state.py's ZYX angles
    s = random_states(20, HOVER_W)
    t = np.mean(s[:, 12:] ** 2, axis=1) / HOVER_W**2
    r = Rotation.from_euler("ZYX", s[:, [5, 4, 3]]).as_matrix()  # yaw, pitch, roll (intrinsic)
    p_, q_, r_ = s[:, 9:10], s[:, 10:11], s[:, 11:12]
    second = r_ * (p_ * r[:, :, 0] + q_ * r[:, :, 1]) - (p_**2 + q_**2) * r[:, :, 2]
    want = np.concatenate(
        [
            r[:, :, 2] * t[:, None],
            r[:, :, 0] * (t * s[:, 10])[:, None],
            r[:, :, 1] * (t * s[:, 9])[:, None],
            ROTATION2_SCALE * second * t[:, None],
        ],
        axis=1,
    )
    np.testing.assert_allclose(thrust_observables(s, HOVER_W**2), want, atol=1e-12)
    # doubling every rotor speed quadruples the thrust
    s2 = s.copy()
    s2[:, 12:] *= 2
    np.testing.assert_allclose(thrust_observables(s2, HOVER_W**2), 4 * thrust_observables(s, HOVER_W**2))


def test_rotation_terms_are_the_derivatives_of_the_thrust_direction():
    """For constant body rates, d(R e3)/dt = q R e1 - p R e2 and
    d2(R e3)/dt2 = r (p R e1 + q R e2) - (p^2 + q^2) R e3: what the observables carry."""
    rng = np.random.default_rng(5)
    r0 = Rotation.from_euler("ZYX", rng.normal(size=3) * 0.5)
    w = rng.normal(size=3)  # body rates p, q, r
    h = 1e-4

    def e3(t):
        return (r0 * Rotation.from_rotvec(w * t)).as_matrix()[:, 2]

    m = r0.as_matrix()
    p, q, r = w
    d1 = (e3(h) - e3(-h)) / (2 * h)
    d2 = (e3(h) - 2 * e3(0.0) + e3(-h)) / h**2
    np.testing.assert_allclose(d1, q * m[:, 0] - p * m[:, 1], atol=1e-7)
    np.testing.assert_allclose(d2, r * (p * m[:, 0] + q * m[:, 1]) - (p**2 + q**2) * m[:, 2], atol=1e-5)


def test_thrust_features_torch_numpy_fast_encoder_agree(tmp_path, random_model, random_states):
    m = random_model(CFG, HOVER_W)
    nk = m.to_numpy()
    assert nk.thrust_w2 == pytest.approx(HOVER_W**2)
    s = random_states(6, HOVER_W)
    z_t = m.encode(torch.as_tensor(s)).detach().numpy()
    z_n = nk.encode(s)
    np.testing.assert_allclose(z_t, z_n, atol=1e-12)
    fe = FastEncoder(nk, max_rows=2)
    assert fe.thrust_fast  # the monomial path (sin/cos of the angles are encoder inputs)
    np.testing.assert_allclose(fe.encode(s[:2].copy(), np.empty((2, nk.latent_dim))), z_n[:2], atol=1e-12)
    np.testing.assert_allclose(fe.encode(s[2:3].copy(), np.empty((1, nk.latent_dim))), z_n[2:3], atol=1e-12)
    # a non-default weight of the second-order terms reaches every path, and the model file keeps it
    other = random_model(CFG.replace(rotation2_scale=0.5), HOVER_W)
    nk5 = other.to_numpy()
    assert nk5.rotation2_scale == 0.5
    np.testing.assert_allclose(
        nk5.encode(s)[:, 16 + 9 : 16 + 12] + nk5.z_offset[16 + 9 : 16 + 12],
        thrust_observables(s, HOVER_W**2, 0.5)[:, 9:],
        atol=1e-12,
    )
    np.testing.assert_allclose(
        FastEncoder(nk5, 2).encode(s[:2].copy(), np.empty((2, nk5.latent_dim))), nk5.encode(s[:2]), atol=1e-12
    )
    np.testing.assert_allclose(other.encode(torch.as_tensor(s)).detach().numpy(), nk5.encode(s), atol=1e-12)
    path = tmp_path / "m.safetensors"
    save_model(path, other.float())
    assert load_numpy_model(path).rotation2_scale == 0.5
    plain = random_model(CFG.replace(trig_inputs=False), HOVER_W).to_numpy()  # the generic path
    fe2 = FastEncoder(plain, max_rows=2)
    assert not fe2.thrust_fast
    np.testing.assert_allclose(
        fe2.encode(s[:2].copy(), np.empty((2, plain.latent_dim))), plain.encode(s[:2]), atol=1e-12
    )
    # the lift is [s_sc, thrust observables, MLP features] - offset; hover is the origin
    ds = 16
    np.testing.assert_allclose(
        z_n[:, ds : ds + N_THRUST_FEATURES] + nk.z_offset[ds : ds + N_THRUST_FEATURES],
        thrust_observables(s, HOVER_W**2),
        atol=1e-12,
    )
    hover = m.hover_state.numpy()[None]
    np.testing.assert_allclose(nk.encode(hover), 0.0, atol=1e-12)
    u = np.random.default_rng(2).normal(size=(6, 4, 4)) * 50 + HOVER_W
    np.testing.assert_allclose(m.rollout(s, u), nk.rollout(s, u), atol=1e-9)


def test_kinematic_rows_integrate_the_predicted_velocity(random_model, random_states):
    m = random_model(CFG, HOVER_W)
    nk = m.to_numpy()
    s = random_states(8, HOVER_W)
    u = np.random.default_rng(4).normal(size=(8, 6, 4)) * 80 + HOVER_W
    pred = nk.rollout(s, u)  # (8, 7, 16)
    dp = pred[:, 1:, POS] - pred[:, :-1, POS]
    trap = 0.5 * m.dt_s * (pred[:, 1:, VEL] + pred[:, :-1, VEL])
    np.testing.assert_allclose(dp, trap, atol=1e-12)
    # without the option the (random) position rows do not
    free = random_model(CFG.replace(kinematic_rows=False), HOVER_W).to_numpy().rollout(s, u)
    assert (
        np.abs((free[:, 1:, POS] - free[:, :-1, POS]) - 0.5 * m.dt_s * (free[:, 1:, VEL] + free[:, :-1, VEL])).max()
        > 1e-3
    )
    # the stored weights are the matrices stepped with once synced (as training leaves them)
    a, b = m.dynamics()
    m.sync_dynamics()
    assert torch.equal(m.A.weight, a) and torch.equal(m.B.weight, b)


def test_options_need_their_prerequisites():
    with pytest.raises(ConfigError, match="thrust_features"):
        preset("plain").replace(rotor_states=False, thrust_features=True)
    with pytest.raises(ConfigError, match="thrust_features"):
        preset("plain").replace(state_inclusive=False, thrust_features=True, hover_origin=True)
    with pytest.raises(ConfigError, match="kinematic_rows"):
        preset("plain").replace(kinematic_rows=True, hover_origin=False)
    with pytest.raises(ConfigError, match="latent_dim"):
        preset("plain").replace(latent_dim=20, thrust_features=True)  # 16 states + 12 features do not fit
    with pytest.raises(ConfigError, match="polish_iters"):
        preset("plain").replace(polish_iters=-1)


def test_polish_refits_a_known_linear_system(lin_fs, hover_model, lin_system):
    """The true system is in the model class (prediction loss minimum ~0): from a perturbed
    least-squares fit, the polish alone cuts the validation prediction loss by orders of
    magnitude and brings the eigenvalues back towards the true ones."""
    a_true, _ = lin_system
    true = np.linalg.eigvals(a_true)
    cfg = preset("plain").replace(
        latent_dim=13,
        hidden=(4,),
        rotor_states=False,
        multistep_len=10,
        window_stride=3,
        polish_iters=100,
        trig_inputs=False,
        stability_weight=0.0,
    )
    model = hover_model(cfg, lin_fs).double()
    tr = ScaledWindows(model, make_windows(lin_fs.subset([0, 1, 2, 3]), 10, stride=3))
    va = ScaledWindows(model, make_windows(lin_fs.subset([4, 5]), 10, stride=3))
    init_dynamics_lstsq(model, tr, ridge=1e-9)
    with torch.no_grad():
        model.A.weight.add_(torch.as_tensor(np.random.default_rng(0).normal(size=(13, 13)) * 0.01))

    def dist():
        est = model.eigenvalues()
        return max(np.min(np.abs(est - lam)) for lam in true)

    before = dist()
    rec = polish_dynamics(model, tr, va, cfg.train)
    assert rec["kept"] and rec["val_loss_after"] < 1e-3 * rec["val_loss_before"]
    assert rec["train_loss_after"] < 1e-3 * rec["train_loss_before"]
    assert dist() < 0.3 * before


def test_polish_is_dropped_when_validation_gets_worse(lin_fs, hover_model, monkeypatch):
    import dkmpc.koopman.polish as polish_mod

    cfg = preset("plain").replace(
        latent_dim=13,
        hidden=(4,),
        rotor_states=False,
        multistep_len=5,
        window_stride=5,
        polish_iters=5,
        trig_inputs=False,
    )
    model = hover_model(cfg, lin_fs).double()
    tr = ScaledWindows(model, make_windows(lin_fs.subset([0]), 5, stride=5))
    va = ScaledWindows(model, make_windows(lin_fs.subset([4]), 5, stride=5))
    a0, b0 = model.A.weight.detach().clone(), model.B.weight.detach().clone()
    scores = iter([1.0, 2.0])  # validation before, after: worse
    monkeypatch.setattr(polish_mod, "_polish_score", lambda *a: next(scores))
    rec = polish_dynamics(model, tr, va, cfg.train)
    assert not rec["kept"] and rec["train_loss_after"] < rec["train_loss_before"]
    assert torch.equal(model.A.weight, a0) and torch.equal(model.B.weight, b0)


def test_fitted_kinematics_learn_how_the_log_integrates(lin_fs, hover_model):
    """Flights whose logged position is ``p[k+1] = p[k] + c dt v[k]`` with ``c`` 0.9 / 1.1 / 1.0 per axis
    (an estimator's velocity against motion capture): with ``kinematics_fitted`` the least-squares start
    keeps the position's own coefficient at 1 and finds ``c`` in the rest of the row, so one step of
    position is exact; the fixed trapezoid (``kinematics_fitted`` off) misses it by ``(1 - c) dt v``."""
    from dkmpc.data.flight import Flight, FlightSet

    c = np.array([0.9, 1.1, 1.0])
    flights = []
    for f in lin_fs:
        x = f.x.copy()
        x[1:, POS] = x[0, POS] + np.cumsum(c * 0.01 * x[:-1, VEL], axis=0)
        flights.append(Flight(f.t_s, x, f.u, f.rotor_speeds, dict(f.meta)))
    fs = FlightSet(flights, dict(lin_fs.meta))
    base = preset("plain").replace(
        latent_dim=14, hidden=(4,), rotor_states=False, kinematic_rows=True, multistep_len=1, trig_inputs=False
    )
    w = make_windows(fs, 1)
    errors = {}
    for fitted in (True, False):
        model = hover_model(base.replace(kinematics_fitted=fitted), fs).double()
        init_dynamics_lstsq(model, ScaledWindows(model, w), ridge=1e-12)
        model.sync_dynamics()
        a, _ = model.dynamics()
        if fitted:  # the position rows: the identity on the position, the rest fitted
            np.testing.assert_array_equal(a[0:3, 0:3].detach().numpy(), np.eye(3))
        pred = model.rollout(w.s[:, 0], w.u)
        errors[fitted] = np.abs(pred[:, 1, POS] - w.s[:, 1, POS]).max()
    assert errors[True] < 1e-9
    assert errors[False] > 1e-5  # the negative control: the trapezoid of the logged velocity
    # training holds the fitted rows (they read no learned feature) while the rest of A moves
    from dkmpc.koopman.train import train

    cfg = base.replace(kinematics_fitted=True, epochs=2, batch_size=64, lr=1e-2, init="lstsq", ridge=1e-12)
    model = hover_model(cfg, fs).double()
    init_dynamics_lstsq(model, ScaledWindows(model, w), ridge=1e-12)
    model.sync_dynamics()
    a0, b0 = (t.detach().clone() for t in model.dynamics())
    train(model, w, None, cfg.train, progress=False)
    a1, b1 = (t.detach() for t in model.dynamics())
    assert torch.equal(a1[0:3], a0[0:3]) and torch.equal(b1[0:3], b0[0:3])
    assert not torch.equal(a1[3:], a0[3:])
    assert torch.count_nonzero(a1[0:3, 12:]) == 0  # the MLP features' columns
    with pytest.raises(ConfigError, match="kinematics_fitted"):
        base.replace(kinematic_rows=False, kinematics_fitted=True)


def test_step_weights_give_the_short_horizons_their_share(hover_model, lin_fs):
    """``step_weight_power`` weighs step j of the prediction loss by j^-power, normalised to mean 1: a
    prediction wrong only at the first step costs (L / H_L) times more at power 1 than at power 0."""
    from dkmpc.koopman.losses import prediction_loss

    cfg = preset("plain").replace(latent_dim=14, hidden=(4,), rotor_states=False, multistep_len=4, trig_inputs=False)
    model = hover_model(cfg, lin_fs).double()
    z0 = torch.zeros(1, 14, dtype=torch.float64)
    u = torch.zeros(1, 4, 4, dtype=torch.float64)
    s_next = torch.zeros(1, 4, 12, dtype=torch.float64)
    s_next[0, 0, 6] = 1.0  # only step 1 is missed
    off = torch.zeros(14, dtype=torch.float64)
    with torch.no_grad():
        flat = float(prediction_loss(model, z0, s_next, u, off, cfg.train))
        steep = float(prediction_loss(model, z0, s_next, u, off, cfg.replace(step_weight_power=1.0).train))
    assert flat == pytest.approx(1.0 / (4 * 12))
    assert steep == pytest.approx(flat * 4 / (1 + 1 / 2 + 1 / 3 + 1 / 4))
    with pytest.raises(ConfigError, match="step_weight_power"):
        cfg.replace(step_weight_power=-1.0)


def test_select_kinematics_keeps_the_position_rows_the_validation_flights_prefer(tmp_path):
    """``select_kinematics`` trains with the trapezoid and with fitted position rows and keeps the lower
    validation loss: on logs whose position integrates ``0.9 / 1.1 / 1.0 x v`` (as in the test above) that
    is the fitted rows, and the file says what was chosen between."""
    from dkmpc.data.flight import Flight, FlightSet
    from dkmpc.koopman.fit import fit_from_flights
    from dkmpc.plant.profiles import PELICAN

    from .conftest import linear_flights

    c = np.array([0.9, 1.1, 1.0])
    flights = []
    for f in linear_flights(n_flights=8):
        x = f.x.copy()
        x[1:, POS] = x[0, POS] + np.cumsum(c * 0.01 * x[:-1, VEL], axis=0)
        flights.append(Flight(f.t_s, x, f.u, f.rotor_speeds, dict(f.meta)))
    fs = FlightSet(flights, {"source": "scaled velocity"})
    cfg = preset("plain").replace(
        latent_dim=14,
        hidden=(4,),
        rotor_states=False,
        kinematic_rows=True,
        trig_inputs=False,
        multistep_len=5,
        epochs=2,
        batch_size=64,
        val_fraction=0.25,
        test_fraction=0.0,
        select_kinematics=True,
    )
    ckpt = tmp_path / "run.ckpt"
    fit = fit_from_flights(fs, cfg, vehicle=PELICAN, progress=False, checkpoint=ckpt)
    sel = fit.model.meta["kinematics_selection"]
    # each run its own checkpoint; a resumed selection resumes both and chooses alike
    assert ckpt.is_file() and (tmp_path / "run.ckpt.fitted").is_file()
    again = fit_from_flights(fs, cfg, vehicle=PELICAN, progress=False, checkpoint=ckpt, resume=True)
    assert again.model.meta["kinematics_selection"]["best_val"] == sel["best_val"]
    assert sel["chosen"] == "fitted" and fit.model.cfg.kinematics_fitted
    assert sel["best_val"]["fitted"] < sel["best_val"]["trapezoid"]
    assert fit.result.best_val == sel["best_val"]["fitted"]
    plain = fit_from_flights(fs, cfg.replace(select_kinematics=False), vehicle=PELICAN, progress=False)
    assert "kinematics_selection" not in plain.model.meta and not plain.model.cfg.kinematics_fitted
    assert plain.result.best_val == pytest.approx(sel["best_val"]["trapezoid"], rel=1e-6)  # the same run
    for bad in ({"val_fraction": 0.0}, {"kinematic_rows": False}, {"init": "random"}):
        with pytest.raises(ConfigError, match="select_kinematics"):
            cfg.replace(**bad)
