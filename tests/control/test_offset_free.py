"""Integral action: a constant disturbance leaves no steady offset (known answer on a linear plant)."""

import numpy as np
import pytest

from dkmpc.control.disturbance import DisturbanceRejection
from dkmpc.control.dkmpc.latent_mpc import LatentMPC
from dkmpc.control.offset_free import IntegralAction, IntegralGains
from dkmpc.errors import ConfigError

DT = 0.01


def _setup(km, gains=None):
    A, B, ctrl = km.integrator_mpc(DT)
    if gains is not None:
        ctrl = IntegralAction(ctrl, gains, np.full(4, -50.0), np.full(4, 50.0))
    return A, B, ctrl


def _fly(A, B, ctrl, d, steps=3000):
    """The linear plant with a constant input disturbance ``d`` (4,), from rest at the target."""
    s, ref = np.zeros(12), np.zeros((11, 12))
    ref[:, :3] = [0.3, -0.2, 0.1]
    s[:3] = ref[0, :3]
    for _ in range(steps):
        u = ctrl.compute(s, ref).u
        s = A @ s + B @ (u + d)
    return s[:3] - ref[0, :3]


def test_integral_action_removes_the_offset_of_a_constant_input_disturbance(km):
    d = np.array([0.4, -0.3, 0.5, 0.0])  # an unmodelled constant force on x, y, z
    A, B, plain = _setup(km)
    offset = _fly(A, B, plain, d)
    assert np.all(np.abs(offset[:3]) > 1e-3)  # without integral action: a steady offset
    # (its known value: where the input cost balances the disturbance)
    A, B, wrapped = _setup(km, IntegralGains(k_i_per_s=1.0, error_band_m=0.5, max_shift_m=1.0))
    np.testing.assert_allclose(_fly(A, B, wrapped, d), 0.0, atol=1e-6)
    assert np.all(np.abs(wrapped.shift_m) > 1e-3)  # the references were shifted to get there
    # no disturbance: nothing to integrate, the same answer as without the wrapper
    A, B, quiet = _setup(km, IntegralGains())
    np.testing.assert_allclose(_fly(A, B, quiet, np.zeros(4), steps=500), _fly(*_setup(km), np.zeros(4), steps=500))


def test_anti_windup_band_clamp_and_reset(km):
    *_, ctrl = _setup(km, IntegralGains(k_i_per_s=2.0, error_band_m=0.05, max_shift_m=0.02))
    s, ref = np.zeros(12), np.zeros((11, 12))
    ref[:, 0] = 1.0  # a 1 m step: outside the band, nothing integrates
    ctrl.compute(s, ref)
    np.testing.assert_array_equal(ctrl.shift_m, 0.0)
    ref[:, 0] = 0.04  # inside the band: integrates, and the shift is clamped
    for _ in range(2000):
        ctrl.compute(s, ref)
    np.testing.assert_allclose(np.abs(ctrl.shift_m[0]), 0.02)
    ctrl.reset()
    np.testing.assert_array_equal(ctrl.shift_m, 0.0)
    with pytest.raises(ConfigError, match="k_i_per_s"):
        IntegralGains(k_i_per_s=0.0)
    with pytest.raises(ConfigError, match="axes"):
        IntegralGains(axes=(0, 3))


def test_presets_derive_the_envelope_from_the_vehicle_and_the_model(km):
    from dkmpc.control.presets import envelope, preset_pilot, tilt_limit_rad
    from dkmpc.plant.profiles import CRAZYFLIE, PELICAN

    # known answers: holding altitude at the limit takes 60 % of the thrust beyond the weight,
    # 1 / cos(tilt) = 1 + 0.6 (T/W - 1); a stronger vehicle may tilt further
    assert tilt_limit_rad(PELICAN) == pytest.approx(np.arccos(1.0 / (1.0 + 0.6 * (PELICAN.thrust_to_weight - 1.0))))
    assert np.degrees(tilt_limit_rad(PELICAN)) == pytest.approx(47.2, abs=0.1)  # T/W 1.79
    strong = PELICAN.replace(rotor_speed_max_rad_s=1200.0)
    assert tilt_limit_rad(strong) > tilt_limit_rad(PELICAN) > 0.0
    # a vehicle that lifts only 1.29 x its weight keeps 31 deg (a fixed 20 % margin left it 21 deg)
    heavy = PELICAN.replace(mass_kg=PELICAN.mass_kg * PELICAN.thrust_to_weight / 1.287)
    assert np.degrees(tilt_limit_rad(heavy)) == pytest.approx(31.4, abs=0.1)
    weak = PELICAN.replace(rotor_speed_max_rad_s=PELICAN.hover_speed_rad_s * 1.001)
    assert 0.0 < tilt_limit_rad(weak) < np.radians(3.0)  # barely hovers: barely tilts
    m = km.hover(rotor_states=True)  # its scaler: vx, vy half range 3 m/s, vz 2 m/s, centred at 0
    env = envelope(m, CRAZYFLIE)
    assert env.speed_xy_m_s == pytest.approx(1.25 * 3.0) and env.speed_z_m_s == pytest.approx(1.25 * 2.0)
    assert env.tilt_rad == pytest.approx(tilt_limit_rad(CRAZYFLIE))
    pilot = preset_pilot(m, 10, "default", PELICAN)
    assert isinstance(pilot.controller, IntegralAction) and pilot.estimator.state_dim == 16
    rej = pilot.controller.inner  # integral action -> disturbance observer -> rotor feed-forward -> DK-MPC
    assert isinstance(rej, DisturbanceRejection) and rej.prediction is rej.inner.inner
    inner = rej.inner.inner
    assert inner.governor is not None and inner.governor.speed_m_s == pytest.approx(env.speed_xy_m_s)
    assert not isinstance(preset_pilot(m, 10, "plain").controller, IntegralAction)
    assert not isinstance(
        preset_pilot(m, 10, "default", PELICAN, observer=False).controller.inner, DisturbanceRejection
    )
    assert envelope(m, weak).tilt_rad == pytest.approx(tilt_limit_rad(weak))  # flies, barely tilting
    # the pilot says its tilt limit; a comparison's tighter one replaces the vehicle's (obstacles: a share)
    assert pilot.tilt_limit_rad == pytest.approx(tilt_limit_rad(PELICAN))
    assert preset_pilot(m, 10, "default", PELICAN, tilt_rad=0.3).tilt_limit_rad == pytest.approx(0.3)
    assert preset_pilot(m, 10, "obstacles", PELICAN, tilt_rad=0.3).tilt_limit_rad == pytest.approx(0.4 * 0.3)
    assert preset_pilot(m, 10, "plain").tilt_limit_rad is None
    with pytest.raises(ConfigError, match="tilt_rad"):
        preset_pilot(m, 10, "default", PELICAN, tilt_rad=2.0)


def test_paper_preset_is_the_papers_cost_and_nothing_else(km):
    from dkmpc.control.presets import dkmpc_config, preset_pilot
    from dkmpc.plant.profiles import PELICAN

    m = km.hover(rotor_states=True)
    cfg = dkmpc_config(m, 10, "paper", PELICAN)
    assert cfg.q_latent == (1.0,) and cfg.input_penalty == "absolute" and cfg.terminal == "q"
    assert cfg.governor_distance_m is None and not cfg.state_abs_max and not cfg.state_min
    assert (cfg.u_min_rad_s, cfg.u_max_rad_s) == (PELICAN.rotor_speed_min_rad_s, PELICAN.rotor_speed_max_rad_s)
    pilot = preset_pilot(m, 10, "paper", PELICAN)
    assert isinstance(pilot.controller, LatentMPC) and pilot.controller.governor is None
    # the latent weight is the identity, not the state weight mapped through the read-out
    np.testing.assert_allclose(pilot.controller.W, np.eye(m.latent_dim))
    np.testing.assert_allclose(pilot.controller.P, pilot.controller.W)  # terminal "q": the stage weight


def test_turn_rate_fade_halves_the_increment_at_its_turn_rate(km):
    w0, r, n = 2.0, 1.0, 50
    window = lambda w: np.array(
        [[0, 0, 0, 0, 0, 0, np.cos(w * k * DT), np.sin(w * k * DT), 0, 0, 0, 0] for k in (0, 1)]
    )
    gains = IntegralGains(k_i_per_s=1.0, error_band_m=0.5, speed_band_m_s=5.0, max_shift_m=1.0, turn_rate_rad_s=w0)
    *_, ctrl = _setup(km, gains)
    assert ctrl.turn_fade(np.zeros((11, 12))) == 1.0  # a hover integrates fully
    straight = np.zeros((11, 12))
    straight[:, 6] = 3.0
    assert ctrl.turn_fade(straight) == 1.0
    # a unit-speed turn at w rad/s (r = 1 m): 1 / (1 + (w / w0)^2); at w0 one half
    assert ctrl.turn_fade(window(w0 / r)) == pytest.approx(0.5, rel=1e-4)
    assert ctrl.turn_fade(window(3 * w0)) == pytest.approx(0.1, rel=2e-3)  # finite differences
    # the integral of a constant error of 0.1 m on the turn at w0 moves at half speed
    ref = np.zeros((11, 12))
    ref[:2] = window(w0)
    x = np.zeros(12)
    x[0] = 0.1
    for _ in range(n):
        ctrl.compute(x, ref)
    np.testing.assert_allclose(ctrl.shift_m[0], -1.0 * 0.5 * n * DT * 0.1, rtol=1e-4)
    *_, plain = _setup(km, IntegralGains(k_i_per_s=1.0, error_band_m=0.5, speed_band_m_s=5.0, max_shift_m=1.0))
    for _ in range(n):
        plain.compute(x, ref)
    np.testing.assert_allclose(plain.shift_m[0], -1.0 * n * DT * 0.1, rtol=1e-9)  # no fade: the full increment
    with pytest.raises(ConfigError, match="turn_rate_rad_s"):
        IntegralGains(turn_rate_rad_s=0.0)


def _circle_window(t0, radius, w, rows=11):
    """``(rows, 12)`` a circle of ``radius`` [m] flown at ``w`` [rad/s] from time ``t0``, every DT."""
    t = t0 + DT * np.arange(rows)
    ref = np.zeros((rows, 12))
    ref[:, 0], ref[:, 1] = radius * np.cos(w * t), radius * np.sin(w * t)
    ref[:, 6], ref[:, 7] = -radius * w * np.sin(w * t), radius * w * np.cos(w * t)
    return ref


def _fly_circle(A, B, ctrl, d_path, radius=2.0, w=0.5, steps=4000):
    """The linear plant on a circle with an input disturbance fixed in the path's frame: ``d_path[0]`` outwards,
    ``d_path[1]`` along the path (it turns with the path: what a model's error at speed looks like); returns the
    position errors of the last turn (m)."""
    s = _circle_window(0.0, radius, w, 1)[0]
    errs = []
    for k in range(steps):
        ref = _circle_window(k * DT, radius, w)
        u = np.asarray(ctrl.compute(s, ref).u, float)
        th = w * k * DT
        d = np.zeros(4)
        d[:2] = d_path[0] * np.array([np.cos(th), np.sin(th)]) + d_path[1] * np.array([-np.sin(th), np.cos(th)])
        s = A @ s + B @ (u + d)
        if k >= steps - round(2 * np.pi / w / DT):
            errs.append(np.linalg.norm(s[:2] - _circle_window((k + 1) * DT, radius, w, 1)[0, :2]))
    return np.array(errs)


def test_the_path_turned_integral_removes_an_offset_that_turns_with_the_path(km):
    d_path = (0.3, -0.2)  # outwards and against the motion [the plant's input units]
    loose = dict(k_i_per_s=1.0, error_band_m=0.5, speed_band_m_s=5.0, max_shift_m=1.0)
    none = _fly_circle(*_setup(km), d_path)
    world = _fly_circle(*_setup(km, IntegralGains(**loose)), d_path)
    # a world-frame integral cannot hold a shift that turns: a steady error of the order of none's remains
    assert world.min() > 0.5 * none.min() > 0.02
    turned = _fly_circle(*_setup(km, IntegralGains(**loose, path_share=1.0)), d_path)
    assert turned.max() < 1e-4  # the turned integral alone removes it
    half = _fly_circle(*_setup(km, IntegralGains(**loose, path_share=0.5)), d_path)
    assert half.max() < 0.1 * world.min()  # beside the world-frame one: most of it, and still converging
    # a hover or a straight line: the turned integral equals the world-frame one, the same flight
    d = np.array([0.4, -0.3, 0.5, 0.0])
    A, B, both = _setup(km, IntegralGains(k_i_per_s=1.0, error_band_m=0.5, max_shift_m=1.0, path_share=0.5))
    np.testing.assert_allclose(_fly(A, B, both, d), 0.0, atol=1e-6)


def test_path_turn_is_the_turn_of_the_reference_velocity():
    from dkmpc.control.offset_free import TURN_SPEED_M_S, path_turn_rad

    w, r = 1.5, 2.0  # 3 m/s on a 2 m circle: the velocity turns by w dt each step
    assert path_turn_rad(_circle_window(0.3, r, w)) == pytest.approx(w * DT, rel=1e-9)
    assert path_turn_rad(_circle_window(0.3, r, -w)) == pytest.approx(-w * DT, rel=1e-9)
    slow = _circle_window(0.3, 0.1, w)  # 0.15 m/s: its heading counts (v / TURN_SPEED)^2
    assert path_turn_rad(slow) == pytest.approx(w * DT * (0.15 / TURN_SPEED_M_S) ** 2, rel=1e-9)
    assert path_turn_rad(np.zeros((11, 12))) == 0.0  # at rest
    assert path_turn_rad(_circle_window(0.3, r, w, rows=1)) == 0.0  # one row: nothing to turn by
    with pytest.raises(ConfigError, match="path_share"):
        IntegralGains(path_share=1.5)
    with pytest.raises(ConfigError, match="lack one"):
        IntegralGains(axes=(0, 2), path_share=0.5)
