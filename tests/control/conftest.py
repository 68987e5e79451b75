"""Fixtures for the controller tests: small NumpyKoopman models with known behaviour.

The ``km`` fixture gives ``km.hover(...)`` (:func:`hover_koopman`) and
``km.linear(...)`` (:func:`linear_koopman`).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from dkmpc.koopman.linearized import hover_jacobians, linearized_koopman
from dkmpc.koopman.numpy_model import NumpyKoopman
from dkmpc.plant.profiles import PELICAN


def linear_koopman(A, B, *, u_center=0.0, u_half=1.0, s_half=None, names=None, dt_s=0.01, meta=None):
    """A model whose latent is the scaled state itself (no MLP): z = s_sc."""
    n = A.shape[0]
    names = names or tuple(f"s{i}" for i in range(n))
    return NumpyKoopman(
        A=np.asarray(A, float),
        B=np.asarray(B, float),
        encoder_layers=[],
        decoder_layers=[],
        activation="tanh",
        state_inclusive=False,
        s_center=np.zeros(n),
        s_half=np.ones(n) if s_half is None else np.asarray(s_half, float),
        u_center=np.full(4, u_center, dtype=float),
        u_half=np.full(4, u_half, dtype=float),
        z_offset=np.zeros(n),
        state_names=tuple(names),
        dt_s=dt_s,
        meta=dict(meta or {}),
    )


def hover_koopman(*, n_features=8, hidden=(16,), rotor_states=False, seed=0, dt_s=0.01, vehicle=PELICAN, u_half=300.0):
    """A state-inclusive model whose state block is the nominal model's hover linearisation
    (:func:`dkmpc.koopman.linearized.linearized_koopman`)."""
    return linearized_koopman(
        vehicle, rotor_states=rotor_states, n_features=n_features, hidden=hidden, seed=seed, dt_s=dt_s, u_half=u_half
    )


def double_integrator(dt):
    """Positions integrate velocities, which integrate inputs 1..3; input 4 drives yaw rate."""
    A = np.eye(12)
    for i in range(3):
        A[i, 6 + i] = dt
    for i in (3, 4, 9, 10):
        A[i, i] = 0.9
    A[5, 11] = dt
    B = np.zeros((12, 4))
    for i in range(3):
        B[6 + i, i] = dt
    B[11, 3] = dt
    return A, B


def integrator_mpc(dt, horizon=10):
    """``(A, B, LatentMPC)``: DK-MPC on the :func:`double_integrator` model itself (the model is the plant),
    position-weighted, inputs in ``[-50, 50]`` about 0, no governor."""
    from dkmpc.control.dkmpc.latent_config import LatentMPCConfig
    from dkmpc.control.dkmpc.latent_mpc import LatentMPC
    from dkmpc.state import STATE_NAMES

    A, B = double_integrator(dt)
    m = linear_koopman(A, B, names=STATE_NAMES, dt_s=dt)
    cfg = LatentMPCConfig(
        horizon=horizon,
        q_state={"px": 10, "py": 10, "pz": 10, "vx": 1, "vy": 1, "vz": 1, "yaw": 1, "r": 1},
        r_input=0.5,
        u_min_rad_s=-50.0,
        u_max_rad_s=50.0,
        u_hover_rad_s=0.0,
        governor_distance_m=None,
    )
    return A, B, LatentMPC(m, cfg)


@pytest.fixture
def km():
    """The model builders of this module."""
    return SimpleNamespace(
        hover=hover_koopman,
        linear=linear_koopman,
        jacobians=hover_jacobians,
        double_integrator=double_integrator,
        integrator_mpc=integrator_mpc,
    )
