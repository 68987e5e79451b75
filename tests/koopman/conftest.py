"""Fixtures of the koopman tests: a known linear system, its flights, a model for it."""

from __future__ import annotations

import numpy as np
import pytest

from dkmpc.data.flight import Flight, FlightSet

U0 = 400.0  # rad/s, the "hover" input of the linear test system


def linear_system(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A stable 12-state discrete-time system with known eigenvalues."""
    rng = np.random.default_rng(seed)
    lam = np.array([0.99, 0.97, 0.95, 0.9, 0.85, 0.8, 0.7, 0.6])
    r, th = 0.93, 0.2
    blocks = [np.diag(lam)] + [r * np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]]) for t in (th, 2 * th)]
    d = np.zeros((12, 12))
    i = 0
    for blk in blocks:
        k = blk.shape[0]
        d[i : i + k, i : i + k] = blk
        i += k
    t = rng.normal(size=(12, 12)) / np.sqrt(12) + np.eye(12)
    a = t @ d @ np.linalg.inv(t)
    b = rng.normal(size=(12, 4)) * 0.002
    return a, b


def linear_flights(n_flights: int = 6, steps: int = 400, seed: int = 0) -> FlightSet:
    """Flights of ``x' = A x + B (u - U0)`` under random piecewise-constant inputs."""
    a, b = linear_system()
    rng = np.random.default_rng(seed + 1)
    flights = []
    for f in range(n_flights):
        x = np.zeros((steps, 12))
        x[0] = rng.normal(size=12) * 0.3
        u = U0 + rng.normal(size=(steps // 10 + 1, 4)).repeat(10, axis=0)[:steps] * 40.0
        for k in range(steps - 1):
            x[k + 1] = a @ x[k] + b @ (u[k] - U0)
        rotor = u + 1.0
        flights.append(Flight(np.arange(steps) * 0.01, x, u, rotor, {"name": f"lin{f}"}))
    return FlightSet(flights, {"source": "linear test system"})


def make_hover_model(cfg, fs):
    """A DeepKoopman of ``cfg`` (a KoopmanConfig) for the linear test system: hover (x = 0, u = U0) is its
    origin; its weights are seeded with the training seed, ``A, B`` near-stable when the training init says so."""
    from dkmpc.koopman.batches import init_dynamics_near_stable
    from dkmpc.koopman.model import DeepKoopman

    ds = cfg.model.state_dim
    s = np.concatenate([np.concatenate([f.x, f.rotor_speeds], 1)[:, :ds] for f in fs])
    hover = np.zeros(ds)
    if ds == 16:
        hover[12:] = U0 + 1.0
    m = DeepKoopman(
        cfg.model,
        s_center=np.zeros(ds) + hover,
        s_half=np.abs(s - hover).max(0),
        u_center=np.full(4, U0),
        u_half=np.full(4, 150.0),
        hover_state=hover,
        seed=cfg.train.seed,
    )
    if cfg.train.init == "near_stable":
        init_dynamics_near_stable(m, cfg.train.seed)
    return m


@pytest.fixture(scope="session")
def lin_fs():
    return linear_flights()


@pytest.fixture(scope="session")
def lin_system():
    """``(A (12, 12), B (12, 4))`` of the flights in ``lin_fs``."""
    return linear_system()


@pytest.fixture(scope="session")
def hover_model():
    """``hover_model(cfg, fs) -> DeepKoopman`` with hover (x = 0, u = U0) as origin."""
    return make_hover_model


@pytest.fixture(scope="session")
def tiny_cfg():
    from dkmpc.koopman.config import preset

    return preset("plain").replace(
        latent_dim=16,
        hidden=(16,),
        rotor_states=False,
        multistep_len=5,
        epochs=2,
        batch_size=64,
        window_stride=3,
        lr=1e-3,
    )


def random_hover_koopman(cfg, hover_w: float, seed: int = 0):
    """A randomly initialised float64 ``DeepKoopman`` of ``cfg`` around a hover with every rotor at ``hover_w``."""
    from dkmpc.koopman.model import DeepKoopman

    rng = np.random.default_rng(seed)
    hover = np.zeros(16)
    hover[:3] = rng.normal(size=3)
    hover[12:] = hover_w
    return DeepKoopman(
        cfg.model,
        seed=cfg.train.seed,
        s_center=hover + rng.normal(size=16) * 0.1 * np.r_[np.ones(12), np.zeros(4)],
        s_half=1.0 + rng.random(16) * np.r_[np.ones(12), 100 * np.ones(4)],
        u_center=np.full(4, hover_w),
        u_half=np.full(4, 200.0),
        hover_state=hover,
        dt_s=0.01,
    ).double()


def random_hover_states(n: int, hover_w: float, seed: int = 1) -> np.ndarray:
    """``(n, 16)`` random states about hover, the rotors at ``hover_w`` +- 60 rad/s."""
    rng = np.random.default_rng(seed)
    s = rng.normal(size=(n, 16)) * 0.5
    s[:, 12:] = hover_w + rng.normal(size=(n, 4)) * 60
    return s


@pytest.fixture(scope="session")
def random_model():
    """:func:`random_hover_koopman`, for tests of the model's physics structure."""
    return random_hover_koopman


@pytest.fixture(scope="session")
def random_states():
    """:func:`random_hover_states`."""
    return random_hover_states
