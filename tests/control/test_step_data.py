"""DK-MPC's step data (dkmpc.control.dkmpc.step_data): the maps the fused step, its kernel and the C export read."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dkmpc.control.base import Measurement
from dkmpc.control.dkmpc.latent_mpc import LatentMPC
from dkmpc.control.presets import dkmpc_config, dkmpc_pilot
from dkmpc.experiments.setup import shipped_model_path
from dkmpc.export.replay import record_flight
from dkmpc.koopman.io import load_numpy_model
from dkmpc.plant.profiles import PELICAN

H = 8


@pytest.fixture(scope="module")
def model():
    return load_numpy_model(shipped_model_path())


@pytest.fixture(scope="module")
def ctrl(model):
    cfg = dkmpc_config(model, H, "default", overrides={"state_abs_max": {"roll": 0.3, "pitch": 0.3, "vx": 1.0}})
    c = LatentMPC(model, cfg)
    assert c.step_data is not None
    return c


def test_k_is_the_unconstrained_minimiser_of_m(ctrl):
    sd = ctrl.step_data
    hess = ctrl.problem.hessian
    v = np.random.default_rng(0).normal(size=sd.M.shape[1])
    U = sd.K @ v  # argmin 0.5 U' Hess U + (M v)' U  =>  Hess U = -M v
    np.testing.assert_allclose(hess @ U, -(sd.M @ v), rtol=0, atol=1e-8 * np.abs(sd.M @ v).max())
    assert sd.n_inputs == 4 * H and sd.first_vector()[sd.u_prev.stop] == 1.0 and sd.first_vector().sum() == 1.0


def test_box_rows_are_the_prediction_at_the_limited_entries(ctrl):
    sd = ctrl.step_data
    box = sd.box
    assert box is not None and box.index.size > 0
    rng = np.random.default_rng(1)
    z0, U, d = rng.normal(size=ctrl.n), rng.normal(size=4 * H), rng.normal(size=3)
    full = ctrl.problem.predict(np.concatenate([z0, U]), d).reshape(-1)  # (H+1) x 12, step-major
    np.testing.assert_allclose(box.pred @ np.concatenate([z0, U, d]) + box.offset, full[box.index], atol=1e-9)
    roll = ctrl.model.state_names.index("roll")
    at_roll = box.index % 12 == roll  # the roll limit of 0.3 rad, both sides, at every limited step
    assert at_roll.any() and np.all(box.upper[at_roll] == 0.3) and np.all(box.lower[at_roll] == -0.3)


def test_the_data_is_read_only_and_the_controller_keeps_its_own_arrays(ctrl):
    sd = ctrl.step_data
    for a in (sd.M, sd.K, sd.pred, sd.u_mid, sd.u_hover):
        with pytest.raises(ValueError):
            a[0] = 1.0
    assert ctrl.problem.pred_full.flags.writeable and ctrl.u_hover.flags.writeable  # copies, not views frozen
    assert sd.governor is not None
    np.testing.assert_array_equal(sd.governor[0], ctrl.governor.limits(H, ctrl.dt_s)[0])


def test_the_fused_step_computes_k_v(model):
    """A flown step's unconstrained plan is ``K v`` of the ``v`` it filled (NumPy reference of the step)."""
    cfg = dkmpc_config(model, H, "default", overrides={"compiled_step": False})
    pilot = dkmpc_pilot(model, cfg, PELICAN.motor_tau_s)
    mpc = pilot.controller
    assert isinstance(mpc, LatentMPC) and mpc.step_data is not None
    flight = record_flight("fast_circle", pilot, PELICAN, max_steps=40)
    lean = mpc._lean  # type: ignore[attr-defined]
    pilot.controller.reset()
    pilot.estimator.reset()
    for k in range(flight.steps):
        x = pilot.estimator.estimate(Measurement(flight.x[k]))
        _, U = lean.compute(x, flight.window(k, H))
        np.testing.assert_allclose(U, mpc.step_data.K @ lean.v, rtol=0, atol=1e-12)
        pilot.estimator.update(mpc.compute(x, flight.window(k, H)).u)


def test_a_latent_stage_cost_or_no_shortcut_has_no_step_data(model):
    base = dkmpc_config(model, H, "default")
    assert LatentMPC(model, replace(base, q_latent=(1.0,))).step_data is None  # the stage cost on the latents
    assert LatentMPC(model, replace(base, unconstrained_shortcut=False)).step_data is None
    assert LatentMPC(model, base).step_data is not None
