"""The compiled bookkeeping of the wrappers (feed-forward, disturbance observer, integral action) gives
the numbers of their Python reference code, on recorded flights and on hand-made windows."""

from __future__ import annotations

import numpy as np
import pytest

from dkmpc.control.base import Measurement
from dkmpc.control.disturbance import DisturbanceRejection
from dkmpc.control.dkmpc.feedforward import ReferenceFeedForward
from dkmpc.control.offset_free import IntegralAction
from dkmpc.control.presets import INTEGRAL, OBSERVER, dkmpc_config, dkmpc_pilot
from dkmpc.experiments.setup import shipped_model_path
from dkmpc.export.replay import record_flight
from dkmpc.koopman.io import load_numpy_model
from dkmpc.plant.profiles import PELICAN

H = 10


@pytest.fixture(scope="module")
def model():
    return load_numpy_model(shipped_model_path())


def _pilot(model, compiled: bool):
    cfg = dkmpc_config(model, H, "default")
    return dkmpc_pilot(model, cfg, PELICAN.motor_tau_s, INTEGRAL, 0.6, PELICAN.g_m_s2, OBSERVER, compiled=compiled)


def _layers(pilot):
    ia = pilot.controller
    dr = ia.inner
    return ia, dr, dr.inner


@pytest.mark.parametrize("scenario, steps", [("circle", 300), ("fast_circle", 200), ("raw_steps", 300)])
def test_compiled_wrappers_replay_a_flight_as_their_python_reference(model, scenario, steps):
    flight = record_flight(scenario, _pilot(model, True), PELICAN, max_steps=steps)
    fast, ref = _pilot(model, True), _pilot(model, False)
    ia, dr, ff = _layers(fast)
    ia_r, dr_r, ff_r = _layers(ref)
    assert isinstance(ia, IntegralAction) and isinstance(dr, DisturbanceRejection)
    assert isinstance(ff, ReferenceFeedForward)
    assert all(w.compiled for w in (ia, dr, ff)) and not any(w.compiled for w in (ia_r, dr_r, ff_r))
    moved = 0
    for k in range(flight.steps):
        outs = []
        for p in (fast, ref):
            res = p.controller.compute(p.estimator.estimate(Measurement(flight.x[k])), flight.window(k, H))
            p.estimator.update(res.u)
            outs.append(res)
        assert outs[0].status == outs[1].status
        np.testing.assert_allclose(outs[0].u, outs[1].u, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(dr.estimate_m_s2, dr_r.estimate_m_s2, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(ia.shift_m, ia_r.shift_m, rtol=1e-9, atol=1e-12)
        moved += bool(np.any(ia.shift_m) and np.any(dr.estimate_m_s2))
    assert moved > steps // 4  # the integral and the estimate did move (the bookkeeping was exercised)


def test_compiled_feedforward_window_equals_cap_tilt_and_collective_feedforward(model):
    fast, ref = (_layers(_pilot(model, c))[2] for c in (True, False))
    rng = np.random.default_rng(3)
    w = np.zeros((H + 1, 12))
    w[:, 3:5] = rng.uniform(-1.0, 1.0, (H + 1, 2))  # rows beyond the 0.6 rad limit and within it
    w[:, 8] = rng.normal(0.0, 0.05, H + 1)  # vertical accelerations both ways ...
    w[5, 8] = 3.0  # ... and one beyond what the rotors give (rows 4 and 6 at the bounds)
    w[:, :3] = rng.normal(size=(H + 1, 3))
    x = np.r_[np.zeros(12), fast.inner.u_hover]
    a, b = fast.window(x, w), ref.window(x, w)
    assert a.shape == b.shape == (H + 1, 16)
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-9)
    assert np.any(b[:, 3:5] != w[:, 3:5]) and np.any(b[:, 3:5] == w[:, 3:5])  # some rows capped, some not
    clipped = (b[:, 12:] == fast.inner.u_max) | (b[:, 12:] == fast.inner.u_min)
    assert clipped.any() and not clipped.all()  # the rotor bounds were reached on some rows only
