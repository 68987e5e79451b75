import numpy as np
import pytest

from dkmpc.errors import ConfigError, DataFormatError
from dkmpc.sim.references import (
    MovingTarget,
    circle,
    figure_eight,
    from_csv,
    from_samples,
    helix,
    linear_move,
    lissajous,
    step_sequence,
)


def test_circle_speed_radius_and_rate():
    ref = circle(radius_m=1.5, speed_m_s=1.2, center=(0.5, -1.0, 2.0), duration_s=8.0, ramp_s=1.0)
    s = ref.states(ref.n_samples)
    t = np.arange(len(s)) * ref.dt_s
    after = t >= 1.0
    np.testing.assert_allclose(np.linalg.norm(s[:, 0:2] - [0.5, -1.0], axis=1), 1.5, rtol=1e-12)
    np.testing.assert_allclose(s[:, 2], 2.0)
    np.testing.assert_allclose(np.linalg.norm(s[after, 6:9], axis=1), 1.2, rtol=1e-12)
    np.testing.assert_allclose(s[0, 6:9], 0.0, atol=1e-15)  # starts at rest
    np.testing.assert_allclose(s[0, 0:3], [2.0, -1.0, 2.0])
    # velocity is the derivative of position
    fd = (s[2:, 0:3] - s[:-2, 0:3]) / (2 * ref.dt_s)
    np.testing.assert_allclose(s[1:-1, 6:9], fd, atol=2e-4)
    # yaw rate 0 -> body yaw rate r is tiny but roll/pitch are the centripetal tilt
    tilt = np.arccos(np.cos(s[after, 3]) * np.cos(s[after, 4]))
    np.testing.assert_allclose(tilt, np.arctan(1.2**2 / 1.5 / 9.81), rtol=1e-9)
    assert ref.duration_s == pytest.approx(8.0)


def test_paths_mean_speed_and_helix_climb():
    for ref in (
        figure_eight(speed_m_s=1.0, duration_s=30.0, ramp_s=0.0),
        lissajous(speed_m_s=0.8, duration_s=60.0, ramp_s=0.0),
    ):
        s = ref.states(ref.n_samples)
        target = 1.0 if ref.kind == "figure_eight" else 0.8
        # mean over whole periods is the requested speed
        speed = np.linalg.norm(s[:, 6:9], axis=1)
        assert abs(speed.mean() - target) / target < 0.01
    hx = helix(radius_m=1.0, speed_m_s=1.0, climb_m_s=0.3, duration_s=5.0, ramp_s=0.0)
    s = hx.states(hx.n_samples)
    np.testing.assert_allclose(s[:, 8], 0.3)
    np.testing.assert_allclose(np.linalg.norm(s[:, 6:9], axis=1), 1.0, rtol=1e-12)
    with pytest.raises(ConfigError):
        helix(speed_m_s=0.2, climb_m_s=0.3)


def test_window_shape_holds_end_and_matches_states():
    ref = circle(duration_s=1.0)
    w = ref.window(95, 10)
    assert w.shape == (11, 12)
    full = ref.states(ref.n_samples)
    np.testing.assert_array_equal(w[:6], full[95:101])
    np.testing.assert_array_equal(w[6:], np.repeat(full[-1:], 5, axis=0))
    assert ref.states(200).shape == (200, 12)


def test_raw_steps_are_piecewise_constant_with_segments():
    ref = step_sequence([[0, 0, 1, 0], [1, 0, 1, 0], [1, 0, 1, 0.5]], hold_s=2.0)
    s = ref.states(ref.n_samples)
    assert ref.n_samples == 601
    np.testing.assert_array_equal(s[199, 0:3], [0, 0, 1])
    np.testing.assert_array_equal(s[200, 0:3], [1, 0, 1])
    assert s[399, 5] == 0.0 and s[400, 5] == 0.5
    np.testing.assert_array_equal(s[:, [3, 4, 6, 7, 8, 9, 10, 11]], 0.0)
    assert [(g.start_k, g.end_k) for g in ref.segments] == [(0, 200), (200, 400), (400, 601)]
    np.testing.assert_array_equal(ref.segments[2].previous, [1, 0, 1, 0])


def test_smooth_steps_arrive_at_rest():
    ref = step_sequence([[0, 0, 1, 0], [1, 0, 1, 0]], hold_s=3.0, smooth_s=1.0)
    s = ref.states(ref.n_samples)
    np.testing.assert_allclose(s[400, 0:3], [1, 0, 1], atol=1e-12)
    np.testing.assert_allclose(s[400:, 6:12], 0.0, atol=1e-12)
    assert s[350, 6] == pytest.approx(35 / 16, rel=1e-9)  # smooth-blend peak speed at mid-move
    assert s[:, 4].max() > 0.1  # accelerating forward pitches the reference


def test_from_samples_exact_at_sample_points():
    rng = np.random.default_rng(0)
    t = np.arange(0, 4.0001, 0.25)
    pos = rng.normal(size=(t.size, 3))
    pos[:, 2] = 1.0 + np.abs(pos[:, 2])  # above the floor (a reference below it is refused)
    yaw = np.cumsum(rng.normal(size=t.size)) * 0.2
    ref = from_samples(t + 3.0, pos, yaw)  # shifted times start at 0
    s = ref.states(ref.n_samples)
    idx = np.round(t / 0.01).astype(int)
    np.testing.assert_allclose(s[idx, 0:3], pos, atol=1e-12)
    np.testing.assert_allclose(s[idx, 5], yaw, atol=1e-12)
    assert ref.duration_s == pytest.approx(4.0)
    # a straight line at constant speed resamples to exactly that line
    lin = from_samples(t, np.column_stack([2 * t, -t, 1 + 0 * t]))
    ls = lin.states(lin.n_samples)
    np.testing.assert_allclose(ls[:, 6:9], np.tile([2.0, -1.0, 0.0], (ls.shape[0], 1)), atol=1e-9)
    np.testing.assert_allclose(ls[:, 3:5], 0.0, atol=1e-9)


def test_from_samples_errors():
    with pytest.raises(DataFormatError, match="strictly increasing"):
        from_samples(np.array([0.0, 0.0, 1.0]), np.zeros((3, 3)))
    with pytest.raises(DataFormatError, match="shape"):
        from_samples(np.arange(3.0), np.zeros((3, 2)))


def test_from_csv_reads_and_resamples(tmp_path):
    t = np.arange(0, 2.0001, 0.1)
    path = tmp_path / "ref.csv"
    rows = ["t_s,px,py,pz,yaw"] + [f"{a:.3f},{np.sin(a):.9f},{np.cos(a):.9f},1.0,{0.1 * a:.9f}" for a in t]
    path.write_text("\n".join(rows) + "\n")
    ref = from_csv(path)
    s = ref.states(ref.n_samples)
    np.testing.assert_allclose(s[::10, 0], np.round(np.sin(t), 9), atol=1e-9)
    np.testing.assert_allclose(s[::10, 5], np.round(0.1 * t, 9), atol=1e-9)
    assert ref.kind == "csv"


def test_moving_target_window_is_extrapolated_from_now_only():
    path = circle(radius_m=1.0, speed_m_s=1.0, duration_s=5.0, ramp_s=0.0)
    target = MovingTarget(path)
    truth = path.states(path.n_samples)
    np.testing.assert_array_equal(target.states(path.n_samples), truth)
    w = target.window(100, 20)
    now = truth[100]
    steps = np.arange(21)[:, None] * 0.01
    np.testing.assert_allclose(w[:, 0:3], now[0:3] + steps * now[6:9])
    np.testing.assert_allclose(w[:, 6:9], np.tile(now[6:9], (21, 1)))
    np.testing.assert_array_equal(w[:, [3, 4, 9, 10, 11]], 0.0)
    # the window differs from the true future (the target turns)
    assert np.linalg.norm(w[-1, 0:3] - truth[120, 0:3]) > 0.01


def test_linear_move_reaches_goal():
    ref = linear_move((0, 0, 1), (4, 0, 1), move_s=4.0, duration_s=6.0, start_s=1.0)
    s = ref.states(ref.n_samples)
    np.testing.assert_allclose(s[:101, 0:3], np.tile([0, 0, 1], (101, 1)), atol=1e-12)
    np.testing.assert_allclose(s[500:, 0:3], np.tile([4, 0, 1], (101, 1)), atol=1e-12)
    assert s[300, 6] == pytest.approx(35 / 16, rel=1e-9)


def test_demand_of_a_circle_is_its_speed_centripetal_acceleration_and_bank_angle():
    r, v, g = 1.5, 3.0, 9.81
    d = circle(r, v, duration_s=8.0, ramp_s=0.0).demand()  # no ramp: at speed throughout
    a = v**2 / r
    assert d["peak_speed_m_s"] == pytest.approx(v, rel=1e-3)
    assert d["peak_accel_m_s2"] == pytest.approx(a, rel=2e-3)
    assert d["peak_tilt_rad"] == pytest.approx(np.arctan(a / g), rel=2e-3)
    slow = circle(r, 1.0, duration_s=8.0, ramp_s=0.0).demand()  # a third of the speed: a ninth of the acceleration
    assert slow["peak_accel_m_s2"] == pytest.approx(a / 9, rel=2e-3)
    assert slow["peak_tilt_rad"] < d["peak_tilt_rad"]
    ramped = circle(r, v, duration_s=8.0).demand()  # the ramp's tangential acceleration adds to the turn's
    assert ramped["peak_accel_m_s2"] > d["peak_accel_m_s2"]
    hover = step_sequence([(0.0, 0.0, 1.0, 0.0)], hold_s=1.0).demand()
    assert hover == {"peak_speed_m_s": 0.0, "peak_accel_m_s2": 0.0, "peak_tilt_rad": 0.0}
