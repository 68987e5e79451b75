"""DK-MPC's 12-column references (hover rotor references folded in) give the numbers of 16-column ones."""

from __future__ import annotations

import numpy as np

from dkmpc.control.dkmpc.encoder import FastEncoder
from dkmpc.control.dkmpc.latent_config import LatentMPCConfig
from dkmpc.control.dkmpc.latent_mpc import LatentMPC
from dkmpc.control.presets import dkmpc_settings
from dkmpc.experiments.setup import shipped_model_path
from dkmpc.koopman.io import load_numpy_model


def _circle(t0: float, n: int) -> np.ndarray:
    t = t0 + 0.01 * np.arange(n)
    ref = np.zeros((n, 12))
    ref[:, 0], ref[:, 1] = np.cos(t) - 1.0, np.sin(t)
    ref[:, 6], ref[:, 7] = -np.sin(t), np.cos(t)
    return ref


def test_folded_rotor_references_match_full_references_on_a_flight():
    model = load_numpy_model(shipped_model_path())
    assert model.rotor_states and model.state_inclusive
    H = 10
    cfg = LatentMPCConfig.from_dict({**dkmpc_settings(model), "horizon": H})
    fast, general = LatentMPC(model, cfg), LatentMPC(model, cfg)
    assert fast.problem.stage.on_states  # the 12-column references fold the hover rotor references
    rng = np.random.default_rng(3)
    s0 = np.r_[np.zeros(12), fast.u_hover]
    n_qp_before = fast.solve_counts["qp"]
    for k in range(60):
        ref = _circle(0.01 * k, H + 1)
        # a hard start (1 m/s reference from rest) makes the soft limits bind on early steps
        a = fast.compute(s0, ref)
        sref = np.hstack([ref, np.tile(general.u_hover, (H + 1, 1))])
        b = general.compute(s0, sref)
        np.testing.assert_allclose(a.u, b.u, rtol=1e-9, atol=1e-9)
        assert a.predicted_x.shape == b.predicted_x.shape == (H + 1, 12)
        np.testing.assert_allclose(a.predicted_x, b.predicted_x, rtol=1e-9, atol=1e-9)
        assert a.status == b.status
        s0 = np.r_[a.predicted_x[1] + 0.002 * rng.standard_normal(12), s0[12:] + 0.5 * (a.u - s0[12:])]
    assert fast.solve_counts == general.solve_counts
    assert fast.solve_counts["qp"] > n_qp_before  # the QP path was exercised too


def test_encoder_trig_slice_matches_model_encode():
    model = load_numpy_model(shipped_model_path())
    enc = FastEncoder(model, max_rows=2)
    assert isinstance(enc.trig_columns, slice)  # (3, 4, 5) is contiguous
    s = np.random.default_rng(0).normal(size=(2, model.state_dim)) * 0.3 + np.asarray(model.s_center)
    out = np.empty((2, model.latent_dim))
    np.testing.assert_allclose(enc.encode(s, out), model.encode(s), rtol=1e-10, atol=1e-10)
