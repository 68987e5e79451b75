"""The compiled calls of the general path give the NumPy functions' numbers (the reference)."""

from __future__ import annotations

import numpy as np
import pytest

from dkmpc.control.base import Measurement, ObstacleWindow
from dkmpc.control.dkmpc.general_kernels import StepKernels
from dkmpc.control.dkmpc.shaping import ReferenceGovernor, deflect_reference, govern_reference
from dkmpc.control.presets import dkmpc_config, dkmpc_pilot
from dkmpc.experiments.setup import shipped_model_path
from dkmpc.export.replay import record_flight
from dkmpc.koopman.io import load_numpy_model
from dkmpc.plant.profiles import PELICAN

H = 10


@pytest.fixture(scope="module")
def model():
    return load_numpy_model(shipped_model_path())


@pytest.fixture(scope="module")
def pilots(model):
    cfg = dkmpc_config(model, H, "obstacles")
    return dkmpc_pilot(model, cfg, PELICAN.motor_tau_s), dkmpc_pilot(
        model, dkmpc_config(model, H, "obstacles", overrides={"compiled_step": False}), PELICAN.motor_tau_s
    )


def _kernels(pilot) -> StepKernels:
    return pilot.controller._kernels


def test_the_kernels_are_compiled_by_default_and_not_when_asked(pilots):
    fast, slow = pilots
    assert _kernels(fast).compiled and not _kernels(slow).compiled


def test_governor_and_deflection_equal_the_numpy_functions(pilots):
    k = _kernels(pilots[0])
    rng = np.random.default_rng(3)
    limits = ReferenceGovernor(0.3, 2.0, 0.2, 1.0).limits(H, 0.01)
    x = np.zeros(12)
    x[5] = 0.4
    ref = np.zeros((H + 1, 12))
    ref[:, :3] = np.linspace(0.0, 1.0, H + 1)[:, None] * [1.0, 0.5, 0.2]  # runs out of the funnel
    ref[:, 5] = np.linspace(0.0, 1.5, H + 1)  # and so does the yaw
    got, want = k.govern(x, ref, limits), govern_reference(x, ref, limits)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
    assert not np.allclose(want, ref)  # the governor acted
    inside = ref * 0.0
    inside[:, 5] = x[5]
    assert k.govern(x, inside, limits) is inside  # nothing outside: the window itself
    centers = np.repeat(rng.normal(scale=0.3, size=(1, 3, 3)), H + 1, axis=0) + [0.5, 0.25, 0.1]
    centers[2, 0] = ref[2, :3]  # a row on a centre: pushed straight up
    radii = np.array([0.3, 0.2, 0.25])
    got, want = k.deflect(ref, centers, radii, 0.1), deflect_reference(ref, centers, radii, 0.1)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)
    assert not np.allclose(want, ref)
    far = centers + 100.0
    assert k.deflect(ref, far, radii, 0.1) is ref


@pytest.mark.parametrize("with_path", [True, False])
def test_keep_out_normals_equal_the_numpy_ones(pilots, with_path):
    ctrl = pilots[0].controller
    k, ko = _kernels(pilots[0]), ctrl.keep_out
    assert ko.tau_s > 0  # the look-ahead row is exercised
    rng = np.random.default_rng(4)
    z0 = rng.normal(scale=0.2, size=ctrl.n)
    centers = rng.normal(scale=0.5, size=(H + 1, 2, 3))
    centers[:, 1] += np.linspace(0.0, 0.3, H + 1)[:, None]  # a moving sphere
    obs = ObstacleWindow(centers, np.array([0.4, 0.3]))
    path = rng.normal(scale=0.5, size=(H + 1, 3)) if with_path else None
    pos = np.array([0.1, -0.2, 1.0])
    path_on = None if path is None else path.copy()
    if path_on is not None:
        path_on[ko.linearisation_steps[0]] = centers[ko.keep_out_steps[0], 0]  # a linearisation point on a centre
    shift = rng.normal(scale=0.01, size=ctrl._keep_out_free[1].shape[0])
    for sh in (None, shift):
        args = (ctrl.problem, ctrl._vel, z0, obs, path_on, pos, ctrl._keep_out_free, sh)
        n1, r1 = k.normals(ko, *args)
        n0, r0 = ko.normals(*args)
        np.testing.assert_allclose(n1, n0, rtol=0, atol=1e-14)
        np.testing.assert_allclose(r1, r0, rtol=1e-12, atol=1e-12)
    # negative control: another margin moves every right-hand side
    other = type(ko)(ko.margin_m + 0.05, ko.lookahead_s, ko.horizon, ko.dt_s, ko.steps)
    assert np.abs(k.normals(other, *args)[1] - r0).min() > 0.04


@pytest.mark.parametrize("scenario", ["avoid_crossing", "avoid_head_on"])
def test_an_avoid_flight_replays_the_same_through_both(model, pilots, scenario):
    fast, slow = pilots
    flight = record_flight(scenario, fast, PELICAN, max_steps=300)
    out = []
    for p in (fast, slow):
        p.controller.reset()
        p.estimator.reset()
        us = []
        for j in range(flight.steps):
            x = p.estimator.estimate(Measurement(flight.x[j]))
            res = p.controller.compute(x, flight.window(j, H), flight.obstacles(j, H))
            p.estimator.update(res.u)
            us.append(res.u)
        out.append((np.array(us), dict(p.controller.solve_counts)))
    assert out[0][1]["qp"] > 50  # the obstacle rows bound: DAQP ran on the general path
    np.testing.assert_allclose(out[0][0], out[1][0], rtol=0, atol=1e-6)


def test_flights_meet_only_the_signatures_the_warm_up_loaded(model, pilots):
    from dkmpc.control.dkmpc import general_kernels as gk

    fast = pilots[0]
    before = {f: len(f.signatures) for f in (gk._govern_c, gk._deflect_c, gk._normals_c)}  # type: ignore[union-attr]
    flight = record_flight("avoid_head_on", fast, PELICAN, max_steps=120)  # obstacles in view: all four run
    for j in range(flight.steps):  # a window of another memory layout: the wrappers hand over the same types
        win = flight.obstacles(j, H)
        odd = ObstacleWindow(np.asfortranarray(win.centers_m), win.radii_m) if win is not None else None
        x = fast.estimator.estimate(Measurement(flight.x[j]))
        fast.estimator.update(fast.controller.compute(x, np.asfortranarray(flight.window(j, H)), odd).u)
    assert {f: len(f.signatures) for f in before} == before and all(n == 1 for n in before.values())
