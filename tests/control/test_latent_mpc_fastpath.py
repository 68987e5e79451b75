"""DK-MPC's 12-state fast path (``compute``) gives the numbers of the general model-state path."""

from __future__ import annotations

import numpy as np

from dkmpc.control.encoder import FastEncoder
from dkmpc.control.latent_config import LatentMPCConfig
from dkmpc.control.latent_mpc import LatentMPC
from dkmpc.experiments.setup import dkmpc_settings, shipped_model_path
from dkmpc.koopman.io import load_numpy_model


def _circle(t0: float, n: int) -> np.ndarray:
    t = t0 + 0.01 * np.arange(n)
    ref = np.zeros((n, 12))
    ref[:, 0], ref[:, 1] = np.cos(t) - 1.0, np.sin(t)
    ref[:, 6], ref[:, 7] = -np.sin(t), np.cos(t)
    return ref


def test_fast_path_matches_model_state_path_on_a_flight():
    model = load_numpy_model(shipped_model_path())
    assert model.rotor_states and model.state_inclusive
    H = 10
    # no governor: compute_model_state does not govern, compute would
    cfg = LatentMPCConfig.from_dict({**dkmpc_settings(model), "horizon": H, "governor_distance_m": None})
    fast, general = LatentMPC(model, cfg), LatentMPC(model, cfg)
    assert fast._fold_rotors
    rng = np.random.default_rng(3)
    x = np.zeros(12)
    n_qp_before = fast.solve_counts["qp"]
    for k in range(60):
        ref = _circle(0.01 * k, H + 1)
        # a hard start (1 m/s reference from rest) makes the soft limits bind on early steps
        a = fast.compute(x, ref)
        s0 = np.concatenate([x, general.rotor_estimate])
        sref = np.hstack([ref, np.tile(general.u_hover, (H + 1, 1))])
        b = general.compute_model_state(s0, sref)
        np.testing.assert_allclose(a.u, b.u, rtol=1e-9, atol=1e-9)
        assert a.predicted_x.shape == (H + 1, 12) and b.predicted_x.shape == (H + 1, model.state_dim)
        np.testing.assert_allclose(a.predicted_x, b.predicted_x[:, :12], rtol=1e-9, atol=1e-9)
        assert a.status == b.status
        x = a.predicted_x[1] + 0.002 * rng.standard_normal(12)
    assert fast.solve_counts == general.solve_counts
    assert fast.solve_counts["qp"] > n_qp_before  # the QP path was exercised too


def test_encoder_trig_slice_matches_model_encode():
    model = load_numpy_model(shipped_model_path())
    enc = FastEncoder(model, max_rows=2)
    assert isinstance(enc._trig_idx, slice)  # (3, 4, 5) is contiguous
    s = np.random.default_rng(0).normal(size=(2, model.state_dim)) * 0.3 + np.asarray(model.s_center)
    out = np.empty((2, model.latent_dim))
    np.testing.assert_allclose(enc.encode(s, out), model.encode(s), rtol=1e-10, atol=1e-10)
