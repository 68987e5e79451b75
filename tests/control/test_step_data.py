"""DK-MPC's step data (dkmpc.control.dkmpc.step_data): the maps of one vector that the C export reads."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dkmpc.control.dkmpc.latent_mpc import LatentMPC
from dkmpc.control.presets import dkmpc_config
from dkmpc.experiments.setup import shipped_model_path
from dkmpc.koopman.io import load_numpy_model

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


def test_an_unconstrained_step_is_k_v(model):
    """The general path's plan of a step whose limits do not bind is ``K v`` of the ``v`` the module docstring
    describes (what the C step computes): the encodings, the stage rows, the previous input, 1, the frame's
    translation, the disturbance, all in the heading frame of the state."""
    from dkmpc.control.dkmpc.step_data import FRAME_COLUMNS

    cfg = dkmpc_config(model, H, "default")
    mpc = LatentMPC(model, cfg)
    sd = mpc.step_data
    assert sd is not None and sd.frame is not None and sd.dist is not None
    rng = np.random.default_rng(4)
    x = np.concatenate([[0.3, -0.2, 1.5, 0.01, -0.02, 0.4, 0.2, 0.1, 0.0, 0.0, 0.0, 0.0], mpc.u_hover + 5.0])
    ref = np.zeros((H + 1, 12))
    ref[:, :3] = x[:3] + 0.02 * rng.normal(size=(H + 1, 3))
    ref[:, 5] = 0.4
    d_world = np.array([0.4, -0.3, 0.1])
    mpc.set_disturbance(d_world)
    res = mpc.compute(x, ref)
    assert mpc.solve_counts == {"unconstrained": 1, "qp": 0}
    fr = mpc.frame.at(x)
    rows = fr.states(np.vstack([x[:12], ref[-1]]))
    s2 = np.vstack([np.r_[rows[0], x[12:]], np.r_[rows[1], mpc.u_hover]])
    v = sd.first_vector()
    v[: 2 * mpc.n] = model.encode(s2).reshape(-1)
    rot, shift = fr.affine(12)
    v[sd.stage] = (ref[1:-1] @ rot).reshape(-1)
    v[sd.u_prev] = model.scale_u(mpc.u_hover)  # the previous input after a reset: hover
    v[sd.frame] = shift[list(FRAME_COLUMNS)]
    c, s = np.cos(x[5]), np.sin(x[5])
    v[sd.dist] = [c * d_world[0] + s * d_world[1], c * d_world[1] - s * d_world[0], d_world[2]]
    u0 = (sd.K @ v)[:4] * model.u_half + model.u_center
    np.testing.assert_allclose(res.u, u0, rtol=0, atol=1e-8)
    v[sd.dist] = 0.0  # negative control: the disturbance's entries matter
    assert np.abs((sd.K @ v)[:4] * model.u_half + model.u_center - res.u).max() > 1e-3


def test_a_latent_stage_cost_or_no_shortcut_has_no_step_data(model):
    base = dkmpc_config(model, H, "default")
    assert LatentMPC(model, replace(base, q_latent=(1.0,))).step_data is None  # the stage cost on the latents
    assert LatentMPC(model, replace(base, unconstrained_shortcut=False)).step_data is None
    assert LatentMPC(model, base).step_data is not None


def test_pilot_layers_take_dkmpc_pilots_order_only(model):
    from dkmpc.control.disturbance import AccelerationObserver, DisturbanceRejection
    from dkmpc.control.offset_free import IntegralAction
    from dkmpc.control.presets import INTEGRAL, OBSERVER, pilot_layers, preset_pilot
    from dkmpc.errors import ConfigError
    from dkmpc.plant.profiles import PELICAN

    flown = preset_pilot(model, H, "default", PELICAN, motor_tau_s=PELICAN.motor_tau_s).controller
    parts = pilot_layers(flown)
    assert parts.integral is flown and parts.observer is flown.inner and parts.feedforward is not None
    mpc = parts.mpc
    swapped = DisturbanceRejection(
        IntegralAction(mpc, INTEGRAL, mpc.u_min, mpc.u_max), mpc, AccelerationObserver(OBSERVER, mpc.dt_s)
    )
    with pytest.raises(ConfigError, match="not dkmpc_pilot's"):
        pilot_layers(swapped)
    assert pilot_layers(mpc).integral is None


def test_the_keep_out_rows_are_the_controllers_own(model):
    from dkmpc.control.base import ObstacleWindow

    assert LatentMPC(model, dkmpc_config(model, H, "default")).step_data.keep_out is None  # no obstacle slots
    c = LatentMPC(model, dkmpc_config(model, H, "obstacles"))
    ko = c.step_data.keep_out
    assert ko is not None and ko.slots == 3 and ko.look == 1 and ko.deflect
    rng = np.random.default_rng(2)
    z0, U = rng.normal(size=c.n) * 0.1, rng.normal(size=4 * H) * 0.1
    obs = ObstacleWindow(rng.normal(size=(H + 1, 2, 3)), np.array([0.3, 0.5]))
    pos = np.array([0.1, -0.2, 1.0])
    nrm, rhs = c.keep_out.normals(c.problem, [6, 7, 8], z0, obs, None, pos)
    # the rows from the step data: free response, then the halfspace at the current position (no path yet)
    fr = ko.free @ z0 + ko.free_offset
    K = ko.steps.size
    p_free = np.vstack([fr[: 3 * K].reshape(K, 3), fr[3 * (K - 1) : 3 * K] + ko.tau_s * fr[3 * K :]])
    centres = np.vstack(
        [obs.centers_m[ko.steps], (obs.centers_m[-1] + ko.tau_s * np.diff(obs.centers_m[-2:], axis=0) / c.dt_s)]
    )
    d = pos - centres
    n = d / np.linalg.norm(d, axis=2, keepdims=True)
    np.testing.assert_allclose(n, nrm, atol=1e-12)
    mine = (np.einsum("kmi,kmi->km", n, p_free[:, None] - centres) - (obs.radii_m + ko.margin_m)).reshape(-1)
    np.testing.assert_allclose(mine, rhs, atol=1e-10)
    # the whitened rows give the same predicted positions as the plain ones
    y = np.linalg.solve(ko.rinv, U)
    np.testing.assert_allclose(ko.positions_white @ y, ko.positions @ U, atol=1e-9)
    with pytest.raises(ValueError):
        ko.rows[0, 0] = 1.0
