"""The flat path's rotor feed-forward: tilt cap, collective thrust, governed rows, the wrapper, the step data."""

from __future__ import annotations

import numpy as np
import pytest

from dkmpc.control.disturbance import DisturbanceRejection
from dkmpc.control.dkmpc.feedforward import ReferenceFeedForward
from dkmpc.control.dkmpc.latent_config import LatentMPCConfig
from dkmpc.control.dkmpc.latent_mpc import LatentMPC
from dkmpc.control.dkmpc.shaping import cap_tilt, collective_feedforward
from dkmpc.control.offset_free import IntegralAction
from dkmpc.control.presets import OBSTACLE_ENVELOPE_SHARE, Q_STATE, dkmpc_config, preset_pilot, tilt_limit_rad
from dkmpc.errors import ConfigError
from dkmpc.plant.profiles import PELICAN
from dkmpc.sim.flatness import flat_to_states
from dkmpc.sim.references import circle

G = PELICAN.g_m_s2
HOVER = np.full(4, 600.0)
LO, HI = np.full(4, 100.0), np.full(4, 900.0)


def _tilt(ref):
    return np.arccos(np.cos(ref[:, 3]) * np.cos(ref[:, 4]))


def _lean_direction(ref):
    """Azimuth of the thrust's horizontal part in the yaw frame."""
    r, p = ref[:, 3], ref[:, 4]
    return np.arctan2(-np.sin(r), np.sin(p) * np.cos(r))


def test_cap_tilt_leans_rows_back_to_the_limit_in_the_same_direction():
    ref = np.zeros((4, 12))
    ref[:, 3] = [0.1, 0.9, -0.7, 0.0]
    ref[:, 4] = [0.2, 0.5, 0.6, 1.2]
    lim = 0.8
    out = cap_tilt(ref, lim)
    tilt = _tilt(ref)
    over = tilt > lim
    assert over.tolist() == [False, True, True, True]
    np.testing.assert_allclose(_tilt(out)[over], lim, atol=1e-12)
    np.testing.assert_allclose(_lean_direction(out)[over], _lean_direction(ref)[over], atol=1e-12)
    np.testing.assert_array_equal(out[~over], ref[~over])
    assert ref[1, 3] == 0.9  # the caller's window is not modified


def test_cap_tilt_keeps_a_window_within_the_limit():
    ref = np.zeros((3, 12))
    ref[:, 3] = 0.3
    assert cap_tilt(ref, 0.8) is ref


def test_collective_feedforward_of_a_level_row_at_rest_is_hover():
    w = collective_feedforward(np.zeros((5, 12)), 0.01, HOVER, LO, HI, G)
    np.testing.assert_allclose(w, np.tile(HOVER, (5, 1)))


def test_collective_feedforward_on_a_flat_turn_carries_the_centripetal_thrust():
    # steady 2 m/s on a 1 m circle: thrust / weight = sqrt(g^2 + (v^2/r)^2) / g, the rotors turn with its root
    ref = circle(1.0, 2.0, duration_s=4.0, ramp_s=1.0).states(401)[300:311]
    w = collective_feedforward(ref, 0.01, HOVER, LO, HI, G)
    ratio = np.hypot(G, 2.0**2 / 1.0) / G
    np.testing.assert_allclose(w, np.tile(HOVER * np.sqrt(ratio), (11, 1)), rtol=1e-6)


def test_collective_feedforward_follows_the_vertical_acceleration_and_stays_in_bounds():
    n, dt = 11, 0.01
    t = np.arange(n) * dt
    up = flat_to_states(
        np.zeros((n, 3)), np.c_[0 * t, 0 * t, 3.0 * t], np.tile([0, 0, 3.0], (n, 1)), np.zeros((n, 3)), 0 * t, 0 * t
    )
    w = collective_feedforward(up, dt, HOVER, LO, HI, G)
    np.testing.assert_allclose(w, np.tile(HOVER * np.sqrt(1 + 3.0 / G), (n, 1)), rtol=1e-9)
    steep = up.copy()
    steep[:, 4] = 1.4  # leaning 80 deg asks more thrust than the rotors give
    np.testing.assert_allclose(collective_feedforward(steep, dt, HOVER, LO, HI, G), np.tile(HI, (n, 1)))


def _rotor_mpc(km, horizon=8, **over):
    m = km.hover(rotor_states=True)
    cfg = dict(
        horizon=horizon,
        u_min_rad_s=PELICAN.rotor_speed_min_rad_s,
        u_max_rad_s=PELICAN.rotor_speed_max_rad_s,
        q_state={k: v for k, v in Q_STATE.items() if k in m.state_names},
    )
    return m, LatentMPC(m, LatentMPCConfig(**{**cfg, **over}))


def _circle_window(horizon):
    return circle(1.0, 3.0, duration_s=3.0, ramp_s=1.0).states(301)[150 : 151 + horizon]


def test_wrapper_gives_dk_mpc_the_feedforward_rows(km):
    H = 8
    _, mpc = _rotor_mpc(km, H)
    ff = ReferenceFeedForward(mpc, tilt_limit_rad(PELICAN), G)
    ref = _circle_window(H)
    x = np.concatenate([ref[0], mpc.u_hover])
    rows = ff.window(x, ref)
    assert rows.shape == (H + 1, 16)
    np.testing.assert_array_equal(rows[:, :12], ref)  # a 42 deg turn flown on the path: no cap
    np.testing.assert_allclose(
        rows[:, 12:], collective_feedforward(ref, mpc.dt_s, mpc.u_hover, mpc.u_min, mpc.u_max, G)
    )
    u = ff.compute(x, ref).u
    _, twin = _rotor_mpc(km, H)
    np.testing.assert_allclose(u, twin.compute(x, rows).u, rtol=0, atol=1e-9)
    _, plain = _rotor_mpc(km, H)
    assert np.max(np.abs(plain.compute(x, ref).u - u)) > 1.0  # the rotor rows change the plan (negative control)


def test_wrapper_at_hover_flies_as_dk_mpc_alone(km):
    H = 6
    _, mpc = _rotor_mpc(km, H)
    _, alone = _rotor_mpc(km, H)
    ff = ReferenceFeedForward(mpc, tilt_limit_rad(PELICAN), G)
    ref = np.zeros((H + 1, 12))
    ref[:, :3] = [1.0, 0.0, 1.5]  # a raw step: the rows' rotor speeds are the hover a 12-column row means
    x = np.concatenate([np.r_[0, 0, 1.5, np.zeros(9)], mpc.u_hover])
    np.testing.assert_allclose(ff.compute(x, ref).u, alone.compute(x, ref).u, rtol=0, atol=1e-9)


def test_wrapper_needs_a_rotor_state_model(km):
    m = km.hover(rotor_states=False)
    mpc = LatentMPC(m, LatentMPCConfig(horizon=4))
    with pytest.raises(ConfigError, match="rotor-state"):
        ReferenceFeedForward(mpc, 0.8, G)
    _, rot = _rotor_mpc(km, 4)
    with pytest.raises(ConfigError, match="tilt_rad"):
        ReferenceFeedForward(rot, 2.0, G)


def test_the_step_data_takes_16_column_rows_only_where_the_stage_leaves_the_rotors_out(km):
    """What the C export's feed-forward needs: the stage cost reads no rotor column, the terminal reads the last
    row's (:attr:`StepData.widths`)."""
    _, mpc = _rotor_mpc(km, 8)
    assert mpc.step_data is not None and mpc.step_data.widths == (12, 16)
    _, weighed = _rotor_mpc(km, 6, q_state={"px": 100.0, "rotor1": 1e-5})
    assert weighed.step_data is not None and weighed.step_data.widths == (12,)


def test_preset_pilot_flies_the_feedforward_on_a_rotor_state_model_only(km):
    rot = km.hover(rotor_states=True)
    pilot = preset_pilot(rot, 6)
    # integral action -> disturbance observer -> rotor feed-forward -> DK-MPC
    assert isinstance(pilot.controller, IntegralAction) and isinstance(pilot.controller.inner, DisturbanceRejection)
    ff = pilot.controller.inner.inner
    assert isinstance(ff, ReferenceFeedForward)
    assert ff.tilt_rad == pytest.approx(tilt_limit_rad(PELICAN))
    assert isinstance(preset_pilot(rot, 6, "plain").controller, LatentMPC)
    assert isinstance(preset_pilot(rot, 6, "paper").controller, LatentMPC)
    dodge = preset_pilot(rot, 6, "obstacles").controller
    assert isinstance(dodge, IntegralAction) and isinstance(dodge.inner, DisturbanceRejection)
    assert isinstance(dodge.inner.inner, ReferenceFeedForward)
    assert dodge.inner.inner.tilt_rad == pytest.approx(OBSTACLE_ENVELOPE_SHARE * tilt_limit_rad(PELICAN))
    flat = preset_pilot(km.hover(rotor_states=False), 6)
    assert isinstance(flat.controller, IntegralAction) and isinstance(flat.controller.inner, DisturbanceRejection)
    assert isinstance(flat.controller.inner.inner, LatentMPC)
    bare = preset_pilot(rot, 6, observer=False).controller
    assert isinstance(bare, IntegralAction) and isinstance(bare.inner, ReferenceFeedForward)
    cfg = dkmpc_config(rot, 6)
    assert cfg.q_state["roll"] == 0.0 and cfg.q_state["px"] == Q_STATE["px"]
