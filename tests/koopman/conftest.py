"""Shared fixtures of the koopman tests: small flight sets with known answers."""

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
    blocks = [np.diag(lam)] + [r * np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
                               for t in (th, 2 * th)]
    d = np.zeros((12, 12))
    i = 0
    for blk in blocks:
        k = blk.shape[0]
        d[i:i + k, i:i + k] = blk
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


class SimpleWindows:
    """Windows of a flight set (same fields as dkmpc.data.windows.Windows)."""

    def __init__(self, fs: FlightSet, length: int, rotor_states: bool = False, stride: int = 1) -> None:
        ss, us, fl, st = [], [], [], []
        for i, f in enumerate(fs):
            s = np.concatenate([f.x, f.rotor_speeds], axis=1) if rotor_states else f.x
            for k in range(0, len(f) - length, stride):
                ss.append(s[k:k + length + 1])
                us.append(f.u[k:k + length])
                fl.append(i)
                st.append(k)
        self.s = np.array(ss).reshape(-1, length + 1, s.shape[1])
        self.u = np.array(us).reshape(-1, length, 4)
        self.flight = np.array(fl, dtype=int)
        self.start = np.array(st, dtype=int)


@pytest.fixture(scope="session")
def lin_fs() -> FlightSet:
    return linear_flights()
