"""The fused DK-MPC step gives the general path's numbers (the reference implementation) on recorded flights."""

from __future__ import annotations

import numpy as np
import pytest

from dkmpc.control.base import Measurement
from dkmpc.control.presets import dkmpc_config, dkmpc_pilot
from dkmpc.experiments.setup import shipped_model_path
from dkmpc.export.replay import record_flight
from dkmpc.koopman.io import load_numpy_model
from dkmpc.plant.profiles import PELICAN

#: Soft limits the 3 m/s circle presses (the preset's envelope, from the vehicle and the training speeds, is
#: wider than that circle asks): both branches of the step, the shortcut and DAQP, get replayed.
TIGHT = {"state_abs_max": {"roll": 0.35, "pitch": 0.35, "vx": 1.5, "vy": 1.5, "vz": 1.0}}


@pytest.fixture(scope="module")
def model():
    return load_numpy_model(shipped_model_path())


def _replay(model, flight, H, overrides, disturbance=None):
    pilot = dkmpc_pilot(model, dkmpc_config(model, H, "default", overrides={**TIGHT, **overrides}), PELICAN.motor_tau_s)
    pilot.controller.set_disturbance(disturbance)  # type: ignore[attr-defined]
    out = []
    for k in range(flight.steps):
        res = pilot.controller.compute(pilot.estimator.estimate(Measurement(flight.x[k])), flight.window(k, H))
        pilot.estimator.update(res.u)
        out.append(res)
    return pilot.controller, out


def _replay_equal(model, scenario, steps, disturbance, other):
    """Replay the recorded ``scenario`` at H = 10 through the preset and through it with ``other``
    overrides; asserts the same statuses, commands and predictions (1e-9) and solve counts, both
    branches (shortcut and QP) replayed; returns both controllers."""
    H = 10
    rec = dkmpc_pilot(model, dkmpc_config(model, H, "default", overrides=TIGHT), PELICAN.motor_tau_s)
    flight = record_flight(scenario, rec, PELICAN, max_steps=steps)
    first, a = _replay(model, flight, H, {}, disturbance)
    second, b = _replay(model, flight, H, other, disturbance)
    for ra, rb in zip(a, b):
        assert ra.status == rb.status
        np.testing.assert_allclose(ra.u, rb.u, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(ra.predicted_x, rb.predicted_x, rtol=1e-9, atol=1e-9)
    assert first.solve_counts == second.solve_counts
    assert first.solve_counts["qp"] > 0 and first.solve_counts["unconstrained"] > 0  # both branches replayed
    return first, second


@pytest.mark.parametrize(
    "scenario, steps, disturbance",
    [("raw_steps", 420, None), ("fast_circle", 150, None), ("fast_circle", 150, np.array([0.8, -1.1, 0.6]))],
)
def test_lean_step_equals_the_general_path_on_a_recorded_flight(model, scenario, steps, disturbance):
    lean, ref = _replay_equal(model, scenario, steps, disturbance, {"lean_step": False})
    assert lean._lean is not None and ref._lean is None


def test_lean_step_is_not_used_where_it_does_not_apply(model):
    H = 5
    q = {**dkmpc_config(model, H, "default").q_state, "rotor1": 1e-5}  # a stage cost on a rotor state
    cfg = dkmpc_config(model, H, "default", overrides={"q_state": q})
    ctrl = dkmpc_pilot(model, cfg, PELICAN.motor_tau_s).controller
    assert ctrl._lean is not None and ctrl._lean.widths == (12,)
    x = np.r_[np.zeros(12), ctrl.u_hover]
    ref16 = np.hstack([np.zeros((H + 1, 12)), np.tile(ctrl.u_hover, (H + 1, 1))])
    calls = []
    orig = ctrl._lean.compute
    ctrl._lean.compute = lambda *a: calls.append(1) or orig(*a)  # type: ignore[method-assign]
    ctrl.compute(x, ref16)  # 16-column references whose rotor columns the stage weighs: the general path
    assert not calls
    ctrl.compute(x, ref16[:, :12])
    assert calls


@pytest.mark.parametrize(
    "scenario, steps, disturbance", [("raw_steps", 420, None), ("fast_circle", 150, np.array([0.8, -1.1, 0.6]))]
)
def test_compiled_step_equals_the_numpy_fused_step(model, scenario, steps, disturbance):
    """The compiled kernel (control/dkmpc/lean_kernel.py) against the fused step in NumPy, both branches."""
    fast, slow = _replay_equal(model, scenario, steps, disturbance, {"compiled_step": False})
    assert fast._lean.kernel is not None and slow._lean.kernel is None


def test_a_fused_step_predicts_its_rows_when_read_and_each_row_alone(model):
    """The fused step leaves its prediction to be computed when read (PlanRollout), on the shortcut's plan as
    on the QP's: a row read alone is that row of the whole prediction, in the world frame, and the general
    path's."""
    H = 10
    rec = dkmpc_pilot(model, dkmpc_config(model, H, "default", overrides=TIGHT), PELICAN.motor_tau_s)
    flight = record_flight("fast_circle", rec, PELICAN, max_steps=80)
    (lean, a), (_, b) = (_replay(model, flight, H, o, np.array([0.3, 0.0, -0.2])) for o in ({}, {"lean_step": False}))
    assert lean._lean is not None and lean._lean.kernel is not None
    lazy = [r for r in a if r.rollout is not None]
    assert len(lazy) == len(a)  # every step leaves a rollout ...
    assert lean.solve_counts["qp"] > 10 and lean.solve_counts["unconstrained"] > 10  # ... of both branches
    for ra, rb in zip(a, b):
        rows = [ra.predicted_state(k) for k in (0, 1, H)]
        assert ra.rollout is not None and ra.predicted_state(H + 1) is None  # nothing computed in full yet
        assert rb.rollout is not None  # the general path leaves its prediction to be read too
        pos_a, pos_b = ra.rollout.positions(), rb.rollout.positions()  # the path alone, from its rows
        full = ra.predicted_x
        np.testing.assert_allclose(pos_a, full[:, :3], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(pos_b, rb.predicted_x[:, :3], rtol=1e-12, atol=1e-12)
        assert ra.rollout is None and full is not None and full.shape == (H + 1, 12)
        for k, row in zip((0, 1, H), rows):
            np.testing.assert_allclose(row, full[k], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(full, rb.predicted_x, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(full[0, :3], rb.predicted_x[0, :3], atol=1e-9)  # world frame: starts at x
