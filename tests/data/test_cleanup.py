"""The shared clean-up: one clock, gaps, ground, rotor-speed dropouts, pose dropouts and jumps."""

import numpy as np
import pytest

from dkmpc.data.cleanup import build_flight_set, clean_log
from dkmpc.data.rawlog import CleanupOptions, RawLog, Stream
from dkmpc.errors import ConfigError, DataFormatError
from dkmpc.plant.profiles import CRAZYFLIE

HOVER = CRAZYFLIE.hover_speed_rad_s


def make_raw(
    duration_s=6.0,
    *,
    rate_hz=500.0,
    z=None,
    rotor=None,
    cmd=None,
    hole=None,
    pos_jump=None,
    pose_hole=None,
    name="log",
):
    """A RawLog of a flight at ``rate_hz`` with x = 0.2 t (vx 0.2), z from ``z(t)``, rotors from ``rotor(t)``."""
    t = np.arange(int(duration_s * rate_hz)) / rate_hz + 100.0
    if hole is not None:
        t = t[(t - 100.0 < hole[0]) | (t - 100.0 > hole[1])]
    s = t - 100.0
    zz = z(s) if z is not None else np.full_like(s, 0.5)
    pos = np.stack([0.2 * s, np.zeros_like(s), zz], axis=1)
    vel = np.stack([np.full_like(s, 0.2), np.zeros_like(s), np.gradient(zz, s)], axis=1)
    if pos_jump is not None:
        pos[s > pos_jump, 1] += 0.45
    rs = rotor(s) if rotor is not None else np.full((s.size, 4), HOVER)
    uu = cmd(s) if cmd is not None else np.full((s.size, 4), HOVER)
    euler = np.stack([np.zeros_like(s), np.zeros_like(s), np.angle(np.exp(1j * 1.5 * s))], axis=1)
    streams = {
        "position": Stream(t, pos),
        "velocity": Stream(t, vel),
        "euler": Stream(t, euler, unwrap_cols=(2,)),
        "rates": Stream(t, np.tile([0.0, 0.0, 1.5], (s.size, 1))),
        "inputs": Stream(t, uu),
        "rotor_speeds": Stream(t, rs),
    }
    if pose_hole is not None:
        tp = t[::10]
        tp = tp[(tp - 100 < pose_hole[0]) | (tp - 100 > pose_hole[1])]
        streams["pose_source"] = Stream(tp, np.zeros((tp.size, 0)))
    return RawLog(f"/logs/{name}", streams, {"inputs": "test"})


def test_one_clock_and_unwrapped_yaw():
    res = clean_log(make_raw(4.0), CRAZYFLIE)
    (f,) = res.flights
    np.testing.assert_array_equal(f.t_s, np.arange(f.t_s.size) * 0.01)
    np.testing.assert_allclose(f.x[:, 0], 0.2 * f.t_s, atol=1e-12)
    np.testing.assert_allclose(f.x[:, 5], 1.5 * f.t_s, atol=1e-9)  # wrapped at the source, 6 rad turned
    assert res.report["segments"][0]["start_s"] == 0.0 and res.report["gaps"] == []


def test_gap_splits_and_is_recorded():
    res = clean_log(make_raw(6.0, hole=(2.0, 2.2)), CRAZYFLIE)
    assert len(res.flights) == 2
    (g,) = res.report["gaps"]
    assert g["start_s"] == pytest.approx(2.0, abs=0.003) and g["duration_s"] == pytest.approx(0.2, abs=0.005)
    a, b = res.flights
    assert a.t_s[-1] < 2.0 and b.t_s[0] >= 2.2 - 1e-9
    assert b.meta["segment"] == 1 and b.meta["log"] == "log" and b.meta["start_s"] == pytest.approx(b.t_s[0])
    # a hole shorter than the bound is interpolated over (negative control)
    assert len(clean_log(make_raw(6.0, hole=(2.0, 2.03)), CRAZYFLIE).flights) == 1


def test_gap_bound_follows_a_slow_streams_own_spacing():
    res = clean_log(make_raw(6.0, rate_hz=10.0), CRAZYFLIE)
    assert len(res.flights) == 1 and res.report["gaps"] == []
    assert res.report["streams"]["position"]["gap_bound_s"] == pytest.approx(0.3)
    assert "position" in res.report["upsampled"]


def test_a_stream_slower_than_the_minimum_rate_is_refused_not_interpolated():
    with pytest.raises(DataFormatError, match=r"position channel updates at 5 Hz \(0.2 s between updates\)"):
        clean_log(make_raw(6.0, rate_hz=5.0), CRAZYFLIE)
    assert len(clean_log(make_raw(6.0, rate_hz=10.0), CRAZYFLIE).flights) == 1  # 10 Hz (PX4's local position)
    slow = CleanupOptions(min_rate_hz=4.0)
    assert len(clean_log(make_raw(6.0, rate_hz=5.0), CRAZYFLIE, slow).flights) == 1
    with pytest.raises(ConfigError, match="min_rate_hz"):
        CleanupOptions(min_rate_hz=0.0)


def test_ground_is_cut_only_with_idle_rotors():
    up = lambda s: np.clip((s - 2.0) / 0.25, 0, 1) * np.clip((8.0 - s) / 0.25, 0, 1)
    z = lambda s: 0.02 + 0.5 * up(s)
    rotor = lambda s: np.outer(0.05 + 0.95 * up(s), np.full(4, HOVER))
    res = clean_log(make_raw(10.0, z=z, rotor=rotor, cmd=rotor), CRAZYFLIE)
    (f,) = res.flights
    # ground while up < 0.2 (height within 0.1 m of the floor; rotors below 0.6 hover already at up < 0.58)
    assert f.t_s[0] == pytest.approx(2.05, abs=0.011) and f.t_s[-1] == pytest.approx(7.95, abs=0.011)
    assert res.report["ground_s"] == pytest.approx(4.1, abs=0.03) and res.report["floor_m"] == pytest.approx(0.02)
    # a log whose lowest point is a hover keeps it (rotors not idle)
    hover_low = clean_log(make_raw(10.0, z=z), CRAZYFLIE)
    assert hover_low.report["ground_s"] == 0.0 and len(hover_low.flights) == 1
    kept = clean_log(make_raw(10.0, z=z, rotor=rotor, cmd=rotor), CRAZYFLIE, CleanupOptions(drop_ground=False))
    assert kept.flights[0].duration_s == pytest.approx(9.99, abs=0.01)


def motor1_zero(s):
    r = np.full((s.size, 4), HOVER)
    r[(s > 3.0) & (s < 4.8), 0] = 0.0
    return r


@pytest.mark.parametrize("policy", ["split", "strip", "drop"])
def test_rotor_dropouts_each_policy(policy):
    res = clean_log(make_raw(8.0, rotor=motor1_zero), CRAZYFLIE, CleanupOptions(dropout_policy=policy))
    (d,) = res.report["dropouts"]
    assert d["motor"] == 1 and d["handled"] == policy
    assert d["fraction"] == pytest.approx(1.8 / 8.0, abs=0.01) and d["zero_fraction"] == pytest.approx(d["fraction"])
    if policy == "split":
        a, b = res.flights
        assert a.t_s[-1] < 3.0 and b.t_s[0] > 4.8 and a.rotor_speeds is not None
        assert np.all(np.concatenate([a.rotor_speeds, b.rotor_speeds]) > 0)
    elif policy == "strip":
        (f,) = res.flights
        assert f.rotor_speeds is None and f.duration_s == pytest.approx(7.99) and res.report["segments_stripped"] == 1
        assert f.meta["dropouts"] == [{"motor": 1, "handled": "strip"}]
    else:
        assert res.flights == [] and res.report["segments_dropped_for_dropouts"] == 1


def test_rotor_commanded_low_is_not_a_dropout():
    """Negative control: a rotor that is commanded down (a hard manoeuvre) reads low and is healthy."""

    def low(s):
        r = np.full((s.size, 4), HOVER)
        r[(s > 3.0) & (s < 3.3), 0] = 0.4 * HOVER
        return r

    res = clean_log(make_raw(6.0, rotor=low, cmd=low), CRAZYFLIE)
    assert res.report["dropouts"] == [] and len(res.flights) == 1
    # the same reading with a hover command is a dropout
    assert clean_log(make_raw(6.0, rotor=low), CRAZYFLIE).report["dropouts"][0]["motor"] == 1


def test_pose_dropout_and_position_jump():
    res = clean_log(make_raw(8.0, pose_hole=(3.0, 3.6), pos_jump=6.0), CRAZYFLIE)
    (pg,) = res.report["pose_gaps"]
    assert pg["duration_s"] == pytest.approx(0.62, abs=0.03)
    (j,) = res.report["jumps"]
    assert j["jump_m"] == pytest.approx(0.45, abs=0.01) and j["start_s"] == pytest.approx(6.0, abs=0.003)
    assert len(res.flights) == 3
    assert res.flights[0].t_s[-1] < 3.0 and res.flights[1].t_s[0] > 3.6 and res.flights[2].t_s[0] > 6.0
    assert np.ptp(res.flights[2].x[:, 1]) < 1e-12  # the jump is between segments, not inside one


def test_short_pieces_dropped_and_set_meta():
    res = clean_log(make_raw(6.0, hole=(0.5, 0.6), name="a"), CRAZYFLIE)
    assert res.report["short_dropped"]["count"] == 1 and len(res.flights) == 1
    other = clean_log(make_raw(6.0, rotor=motor1_zero, name="b"), CRAZYFLIE)
    fs = build_flight_set([res, other], fmt="test", source="/logs", vehicle=CRAZYFLIE, options=CleanupOptions())
    assert fs.meta["vehicle"]["name"] == "crazyflie" and fs.meta["segments"]["per_log"] == {"a": 1, "b": 2}
    assert fs.meta["dropouts"][0]["log"] == "b" and fs.meta["gaps"][0]["log"] == "a"
    with pytest.raises(DataFormatError, match="no clean airborne segment"):
        build_flight_set(
            [clean_log(make_raw(6.0, rotor=motor1_zero, name="c"), CRAZYFLIE, CleanupOptions(dropout_policy="drop"))],
            fmt="test",
            source="/logs",
            vehicle=CRAZYFLIE,
            options=CleanupOptions(),
        )


def test_options_and_streams_are_validated():
    with pytest.raises(ConfigError, match="dropout_policy"):
        CleanupOptions(dropout_policy="ignore")
    with pytest.raises(ConfigError, match="max_gap_s"):
        CleanupOptions(max_gap_s=0.01)
    raw = make_raw(2.0)
    with pytest.raises(DataFormatError, match="no rates channels"):
        clean_log(RawLog(raw.source, {k: v for k, v in raw.streams.items() if k != "rates"}), CRAZYFLIE)
    bad = dict(raw.streams)
    t = raw.streams["rates"].t_s.copy()
    t[5] = t[4]
    bad["rates"] = Stream(t, raw.streams["rates"].values)
    with pytest.raises(DataFormatError, match=r"sample 5, stream rates: time .* does not increase"):
        clean_log(RawLog(raw.source, bad), CRAZYFLIE)
