"""The heading frame: the model predicts in the frame of the state it starts from.

Known answers: the frame maps the origin state to zero horizontal position and
yaw and undoes exactly; a heading-frame model's predictions (and DK-MPC's
commands) are equivariant under any world yaw turn and horizontal shift, and a
world-frame model's are not; torch, NumPy and the controller agree.
"""

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from dkmpc.control.base import ObstacleWindow
from dkmpc.control.dkmpc.encoder import FastEncoder
from dkmpc.control.dkmpc.latent_config import LatentMPCConfig
from dkmpc.control.dkmpc.latent_mpc import LatentMPC
from dkmpc.errors import ConfigError
from dkmpc.koopman.batches import ScaledWindows
from dkmpc.koopman.config import preset
from dkmpc.koopman.fit import heading_frame_scaling
from dkmpc.koopman.model import DeepKoopman
from dkmpc.koopman.numpy_model import heading_positions, to_heading_frame

HOVER_W = 500.0
CFG = preset("plain").replace(
    latent_dim=30,
    hidden=(16,),
    kinematic_rows=True,
    thrust_features=True,
    multistep_len=5,
    init="random",
    heading_frame=True,
)


def _model(cfg, seed: int = 0) -> DeepKoopman:
    rng = np.random.default_rng(seed)
    hover = np.zeros(16)
    hover[2] = 1.0
    hover[12:] = HOVER_W
    c, h = heading_frame_scaling(
        np.r_[rng.normal(size=12), np.full(4, HOVER_W)], np.r_[1.0 + rng.random(12), np.full(4, 150.0)]
    )
    if not cfg.model.heading_frame:
        c, h = np.r_[rng.normal(size=12), np.full(4, HOVER_W)], np.r_[1.0 + rng.random(12), np.full(4, 150.0)]
    m = DeepKoopman(
        cfg.model,
        s_center=c,
        s_half=h,
        u_center=np.full(4, HOVER_W),
        u_half=np.full(4, 200.0),
        hover_state=hover,
        dt_s=0.01,
        seed=cfg.train.seed,
    ).double()
    with torch.no_grad():  # a tame latent: near the identity, small input gain
        g = torch.Generator().manual_seed(seed)
        n = cfg.model.latent_dim
        m.A.weight.copy_(
            0.97 * torch.eye(n, dtype=torch.float64) + 0.01 * torch.randn(n, n, generator=g, dtype=torch.float64)
        )
        m.B.weight.copy_(0.05 * torch.randn(n, 4, generator=g, dtype=torch.float64))
        m.sync_dynamics()
    return m


def _states(n: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    s = rng.normal(size=(n, 16)) * 0.4
    s[:, :3] += rng.normal(size=(n, 3)) * 2
    s[:, 5] = rng.uniform(-6, 6, n)  # yaw, unwrapped
    s[:, 12:] = HOVER_W + rng.normal(size=(n, 4)) * 40
    return s


def _turn(s: np.ndarray, yaw: float, shift) -> np.ndarray:
    """States (..., >= 8) seen from a world frame turned by ``yaw`` and moved by ``shift``."""
    c, si = np.cos(yaw), np.sin(yaw)
    out = np.array(s, dtype=float)
    out[..., 0] = c * s[..., 0] - si * s[..., 1] + shift[0]
    out[..., 1] = si * s[..., 0] + c * s[..., 1] + shift[1]
    out[..., 6] = c * s[..., 6] - si * s[..., 7]
    out[..., 7] = si * s[..., 6] + c * s[..., 7]
    out[..., 5] = s[..., 5] + yaw
    return out


def test_frame_known_answers_and_round_trip():
    s = _states(7)
    f = to_heading_frame(s, s)
    np.testing.assert_allclose(f[:, [0, 1, 5]], 0.0, atol=1e-12)
    np.testing.assert_allclose(
        f[:, [2, 3, 4, 8, 9, 10, 11, 12, 13, 14, 15]], s[:, [2, 3, 4, 8, 9, 10, 11, 12, 13, 14, 15]]
    )
    # speed and distances are kept; a vehicle facing +y flying +y flies "forward" (+x) in its frame
    o = np.zeros(16)
    o[5], o[0] = np.pi / 2, 1.0
    p = np.zeros(16)
    p[1], p[7] = 2.0, 3.0
    q = to_heading_frame(p, o)
    np.testing.assert_allclose(q[[0, 1, 6, 7]], [2.0, 1.0, 3.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(q[5], -np.pi / 2)
    w = _states(5, seed=3)
    many = np.stack([w, w + 0.1], axis=1)  # (N, L, ds), one frame per row
    np.testing.assert_allclose(to_heading_frame(to_heading_frame(many, s[:5]), s[:5], inverse=True), many, atol=1e-12)
    np.testing.assert_allclose(heading_positions(heading_positions(w[:, :3], s[0]), s[0], inverse=True), w[:, :3])
    np.testing.assert_allclose(heading_positions(w[:, :3], s[0]), to_heading_frame(w, s[0])[:, :3], atol=1e-12)


def test_torch_frame_matches_numpy():
    m = _model(CFG)
    s = _states(12).reshape(4, 3, 16)
    got = m.heading_frame_scaled(m.scale_s(torch.as_tensor(s)))
    want = m.scale_s(torch.as_tensor(to_heading_frame(s, s[:, 0])))
    torch.testing.assert_close(got, want, rtol=0, atol=1e-12)
    back = m.heading_frame_scaled(got, m.scale_s(torch.as_tensor(s[:, 0])), inverse=True)
    torch.testing.assert_close(back, m.scale_s(torch.as_tensor(s)), rtol=0, atol=1e-12)


def test_prediction_is_equivariant_and_the_world_frame_model_is_not():
    s0 = _states(6)
    u = HOVER_W + np.random.default_rng(2).normal(size=(6, 30, 4)) * 30
    yaw, shift = 1.3, (4.0, -2.5)
    for cfg, equivariant in ((CFG, True), (CFG.replace(heading_frame=False), False)):
        model = _model(cfg)
        nk = model.to_numpy()
        a = nk.rollout(s0, u)
        b = nk.rollout(_turn(s0, yaw, shift), u)
        np.testing.assert_allclose(model.rollout(s0, u), a, atol=1e-9)  # torch == NumPy
        assert np.allclose(b, _turn(a, yaw, shift), atol=1e-9) is equivariant
    # the encoder MLP ignores the horizontal position (weights zero in the export, masked in torch)
    model = _model(CFG)
    nk = model.to_numpy()
    assert np.all(nk.encoder_layers[0][0][:, :2] == 0)
    fs = to_heading_frame(s0, s0)
    np.testing.assert_allclose(
        FastEncoder(nk, max_rows=6).encode(fs, np.empty((6, nk.latent_dim))), nk.encode(fs), atol=1e-12
    )  # the controller's encoder agrees
    z = model.encode(torch.as_tensor(s0))
    moved = s0.copy()
    moved[:, :2] += 3.0
    torch.testing.assert_close(model.encode(torch.as_tensor(moved))[:, 2:], z[:, 2:], rtol=0, atol=1e-12)


def test_latent_dynamics_do_not_depend_on_the_horizontal_position():
    """Translation invariance by construction: A's horizontal-position columns are zero outside
    the position rows, so a frame state 3 m away predicts the same motion (shifted by 3 m)."""
    model = _model(CFG)
    a, _ = model.dynamics()
    assert torch.all(a[2:, :2] == 0) and torch.all(torch.diagonal(a)[:2] == 1)
    nk = model.to_numpy()
    s0 = to_heading_frame(_states(4), _states(4))
    u = HOVER_W + np.random.default_rng(3).normal(size=(4, 20, 4)) * 30
    zz = [nk.encode(s0)]
    moved = s0.copy()
    moved[:, :2] += [3.0, -2.0]
    zm = [nk.encode(moved)]
    for k in range(20):
        zz.append(zz[-1] @ nk.A.T + nk.scale_u(u[:, k]) @ nk.B.T)
        zm.append(zm[-1] @ nk.A.T + nk.scale_u(u[:, k]) @ nk.B.T)
    a_, b_ = nk.decode(np.concatenate(zz)), nk.decode(np.concatenate(zm))
    np.testing.assert_allclose(b_[:, 2:], a_[:, 2:], atol=1e-9)
    np.testing.assert_allclose(b_[:, :2] - a_[:, :2], np.broadcast_to([3.0, -2.0], a_[:, :2].shape), atol=1e-9)
    # a world-frame model has no such structure (the check can fail)
    assert not torch.all(_model(CFG.replace(heading_frame=False)).dynamics()[0][2:, :2] == 0)


def test_training_windows_start_in_their_own_frame():
    model = _model(CFG)
    states = _states(40)
    w = SimpleNamespace(states=states, inputs=np.full((40, 4), HOVER_W), index=np.arange(0, 30, 3), length=5)
    data = ScaledWindows(model, w)
    s_sc, _ = data.batch(torch.arange(len(data)))
    s = model.unscale_s(s_sc).numpy()
    np.testing.assert_allclose(s[:, 0, [0, 1, 5]], 0.0, atol=1e-12)
    np.testing.assert_allclose(
        s, to_heading_frame(states[np.arange(0, 30, 3)[:, None] + np.arange(6)], states[np.arange(0, 30, 3)]), atol=1e-9
    )
    # jitter: a random frame near the first state's, within the bounds, reproducible with the generator
    g1, g2 = torch.Generator().manual_seed(0), torch.Generator().manual_seed(0)
    j1 = model.unscale_s(data.batch(torch.arange(len(data)), g1, (0.5, 1.0))[0]).numpy()
    j2 = model.unscale_s(data.batch(torch.arange(len(data)), g2, (0.5, 1.0))[0]).numpy()
    np.testing.assert_array_equal(j1, j2)
    assert 0.05 < np.max(np.abs(j1[:, 0, 5])) <= 0.5 + 1e-12
    assert np.all(np.abs(j1[:, 0, :2]) <= np.sqrt(2) * 1.0 + 1e-12)
    assert np.max(np.abs(j1[:, 0, :2])) > 0.1
    np.testing.assert_allclose(np.linalg.norm(j1[..., 6:8], axis=-1), np.linalg.norm(s[..., 6:8], axis=-1))


def test_config_prerequisites():
    with pytest.raises(ConfigError, match="heading_frame"):
        preset("plain").replace(frame_jitter_rad=0.5)
    with pytest.raises(ConfigError, match="frame_jitter_m"):
        preset("plain").replace(heading_frame=True, frame_jitter_m=-1.0)
    with pytest.raises(ConfigError, match="state_inclusive"):
        preset("plain").replace(heading_frame=True, state_inclusive=False)
    assert preset("plain").replace(heading_frame=True, frame_jitter_rad=0.5, frame_jitter_m=1.0).model.heading_frame


@pytest.mark.parametrize("ref_cols", [12, 16])
def test_dkmpc_commands_are_equivariant_with_a_heading_frame_model(ref_cols):
    """Same state, references and obstacles seen from a turned, moved world frame: same rotor
    commands (they are body-frame), same plan turned; not so for a world-frame model."""
    H = 8
    rng = np.random.default_rng(4)
    x = np.r_[_states(1, seed=6)[0, :12], np.full(4, HOVER_W)]  # rotor speeds: body-frame, untouched
    ref = x[:12] + rng.normal(size=(H + 1, 12)) * 0.05
    ref[:, :3] += np.linspace(0, 0.5, H + 1)[:, None]
    if ref_cols == 16:  # reference rotor speeds: body-frame, untouched by the frame
        ref = np.hstack([ref, HOVER_W + rng.normal(size=(H + 1, 4)) * 5])
    obst = np.broadcast_to(x[:3] + [0.3, 0.2, 0.0], (H + 1, 1, 3)).copy()
    yaw, shift = -2.2, (1.5, 3.0)
    cfg = LatentMPCConfig(
        horizon=H, terminal="q", u_min_rad_s=300.0, u_max_rad_s=700.0, state_abs_max={"vx": 1.0, "vy": 1.0}
    )
    for kcfg, equivariant in ((CFG, True), (CFG.replace(heading_frame=False), False)):
        nk = _model(kcfg).to_numpy()
        res = []
        for turned in (False, True):
            ctrl = LatentMPC(nk, cfg)
            xx, rr, oo = (
                (x, ref, obst)
                if not turned
                else (
                    _turn(x, yaw, shift),
                    _turn(ref, yaw, shift),
                    _turn(np.pad(obst, ((0, 0), (0, 0), (0, 5))), yaw, shift)[..., :3],
                )
            )
            out = [ctrl.compute(xx, rr, ObstacleWindow(oo, np.array([0.1]))) for _ in range(3)]  # later steps use
            # the stored (world) plan
            res.append(out)
        same = all(np.allclose(a.u, b.u, atol=1e-7) for a, b in zip(*res))
        assert same is equivariant
        if equivariant:
            for a, b in zip(*res):
                np.testing.assert_allclose(b.predicted_x, _turn(a.predicted_x, yaw, shift), atol=1e-7)
