"""Windows over flights (counts, no boundary crossing, content) and the split by whole flight."""

import functools
import operator

import numpy as np
import pytest

from dkmpc.data.flight import Flight, FlightSet
from dkmpc.data.windows import make_windows, peak_speed, split_by_flight, split_by_speed, split_flights
from dkmpc.errors import DataFormatError, DkmpcError


def marked_set(lengths, rotors=True):
    """Flight i: x[k] = 1000 i + k in every column, u[k] = -(1000 i + k), rotor speeds 0.5 + x."""
    flights = []
    for i, n in enumerate(lengths):
        k = np.arange(n, dtype=float) + 1000 * i
        x = np.repeat(k[:, None], 12, axis=1)
        u = -np.repeat(k[:, None], 4, axis=1)
        flights.append(Flight(np.arange(n) * 0.01, x, u, (x[:, :4] + 0.5) if rotors else None, {"name": f"m{i}"}))
    return FlightSet(flights)


@pytest.mark.parametrize("length, stride", [(1, 1), (5, 1), (5, 3), (7, 4)])
def test_counts_and_content(length, stride):
    lengths = [30, 12, 7, 50]
    fs = marked_set(lengths)
    w = make_windows(fs, length, stride=stride)
    expected = sum(len(range(0, max(0, n - length), stride)) for n in lengths)
    if stride == 1:
        assert expected == sum(max(0, n - length) for n in lengths)
    assert len(w) == expected
    s, u = w.s, w.u
    assert s.shape == (expected, length + 1, 12) and u.shape == (expected, length, 4)
    for j in range(len(w)):  # manual slicing, window by window
        f, k = fs[w.flight[j]], w.start[j]
        np.testing.assert_array_equal(s[j], f.x[k : k + length + 1])
        np.testing.assert_array_equal(u[j], f.u[k : k + length])
    # no window crosses a flight: every state in a window carries its flight's marker
    np.testing.assert_array_equal(s[:, :, 0] // 1000, np.repeat(w.flight[:, None], length + 1, axis=1))
    assert np.all(np.diff(s[:, :, 0], axis=1) == 1)
    assert set(np.unique(w.start % stride)) == {0}


def test_rotor_states_and_batch():
    fs = marked_set([20, 15])
    w = make_windows(fs, 3, rotor_states=True)
    assert w.s.shape == (17 + 12, 4, 16) and w.state_names[12:] == ("rotor1", "rotor2", "rotor3", "rotor4")
    np.testing.assert_array_equal(w.s[..., 12:], w.s[..., :4] + 0.5)
    s, u = w.batch(np.array([0, 20, 5]))
    np.testing.assert_array_equal(s, w.s[[0, 20, 5]])
    np.testing.assert_array_equal(u, w.u[[0, 20, 5]])
    with pytest.raises(DataFormatError, match="m0 has no measured rotor speeds"):
        make_windows(marked_set([20], rotors=False), 3, rotor_states=True)


def test_too_short_and_bad_args():
    with pytest.raises(DataFormatError, match="longest of 2 flights has 6 samples"):
        make_windows(marked_set([5, 6]), 6)
    with pytest.raises(DkmpcError, match="window length = 0"):
        make_windows(marked_set([5]), 0)
    with pytest.raises(DkmpcError, match="stride = 0"):
        make_windows(marked_set([5]), 1, stride=0)


def test_split_by_flight_seeded_disjoint_nonempty():
    fs = marked_set([10 + i for i in range(20)])
    train, val, test = split_by_flight(fs, 0.15, 0.15, seed=3)
    ids = [[int(f.x[0, 0] // 1000) for f in part] for part in (train, val, test)]
    assert [len(i) for i in ids] == [14, 3, 3]
    assert sorted(functools.reduce(operator.iadd, ids, [])) == list(range(20))
    assert ids[0] == train.meta["flight_indices"] and train.meta["split"] == "train"
    again = split_by_flight(fs, 0.15, 0.15, seed=3)
    assert [p.meta["flight_indices"] for p in again] == [p.meta["flight_indices"] for p in (train, val, test)]
    other = split_by_flight(fs, 0.15, 0.15, seed=4)
    assert [p.meta["flight_indices"] for p in other] != [p.meta["flight_indices"] for p in again]


def test_split_small_sets():
    train, val, test = split_by_flight(marked_set([5, 6, 7]), 0.15, 0.15)
    assert (len(train), len(val), len(test)) == (1, 1, 1)
    with pytest.raises(DkmpcError, match="cannot split 2 flight"):
        split_by_flight(marked_set([5, 6]))
    train, val, test = split_by_flight(marked_set([5, 6]), 0.5, 0.0)
    assert (len(train), len(val), len(test)) == (1, 1, 0)
    with pytest.raises(DkmpcError, match="expected < 1"):
        split_by_flight(marked_set([5, 6, 7]), 0.6, 0.5)
    with pytest.raises(DkmpcError, match=r"expected a value in \[0, 1\)"):
        split_by_flight(marked_set([5, 6, 7]), -0.1)


def log_set(segments_per_log, speeds=None):
    """Flights cut from logs as dkmpc.data.cleanup names them: ``log`` and ``source`` in each flight's meta.

    Log j has ``segments_per_log[j]`` segments; its flights move at ``speeds[j]`` m/s along x (default j).
    """
    flights = []
    for j, n_seg in enumerate(segments_per_log):
        v = float(j if speeds is None else speeds[j])
        for k in range(n_seg):
            x = np.zeros((20, 12))
            x[:, 6] = v
            meta = {"name": f"log{j} [{k}]", "log": f"log{j}", "source": f"/logs/log{j}", "segment": k}
            flights.append(Flight(np.arange(20) * 0.01, x, np.ones((20, 4)), None, meta))
    return FlightSet(flights)


def _logs(part):
    return {f.meta["log"] for f in part}


def test_split_keeps_the_segments_of_a_log_together():
    fs = log_set([3, 1, 2, 4, 1, 2, 1, 3, 2, 1])
    for seed in range(6):
        parts = split_by_flight(fs, 0.2, 0.2, seed=seed)
        logs = [_logs(p) for p in parts]
        assert [len(x) for x in logs] == [6, 2, 2]  # counted in logs, not in flights
        assert not (logs[0] & logs[1] or logs[0] & logs[2] or logs[1] & logs[2])
        assert sum(len(p) for p in parts) == len(fs)
        for p, x in zip(parts, logs):  # every segment of a log is where its log is
            assert len(p) == sum(1 for f in fs if f.meta["log"] in x)
            assert p.meta["split_logs"] == sorted(x)
    # negative control: the same flights without log names split by flight, so segments of a log scatter
    bare = FlightSet([Flight(f.t_s, f.x, f.u, None, {"name": f.meta["name"]}) for f in fs])
    scattered = 0
    for seed in range(6):
        idx = [set(p.meta["flight_indices"]) for p in split_by_flight(bare, 0.2, 0.2, seed=seed)]
        groups = [{i for i, f in enumerate(fs) if f.meta["log"] == f"log{j}"} for j in range(10)]
        scattered += sum(1 for g in groups if not any(g <= part for part in idx))
    assert scattered > 0


def test_split_without_logs_is_the_old_split_by_flight():
    """Flights that name no log are their own groups: the permutation and counts of earlier versions."""
    fs = marked_set([10 + i for i in range(20)])
    train, val, test = split_by_flight(fs, 0.15, 0.15, seed=3)
    perm = np.random.default_rng(3).permutation(20)
    assert val.meta["flight_indices"] == sorted(int(i) for i in perm[:3])
    assert test.meta["flight_indices"] == sorted(int(i) for i in perm[3:6])
    assert train.meta["flight_indices"] == sorted(int(i) for i in perm[6:])


def test_split_too_few_logs_is_a_clear_error():
    with pytest.raises(DataFormatError, match=r"cannot split 4 flights of 2 logs .* by whole log; need at least 3"):
        split_by_flight(log_set([3, 1]), 0.15, 0.15)
    train, val, test = split_by_flight(log_set([3, 1, 2]), 0.15, 0.15)
    assert [len(_logs(p)) for p in (train, val, test)] == [1, 1, 1]


def test_split_by_speed_tests_on_the_fastest_logs():
    speeds = [0.3, 1.5, 0.1, 0.9, 1.2, 0.5, 0.2, 0.7, 1.1, 0.4]
    fs = log_set([2, 1, 1, 3, 1, 2, 1, 1, 2, 1], speeds)
    train, val, test = split_by_speed(fs, 0.1, 0.3, seed=0)
    assert _logs(test) == {"log1", "log4", "log8"}  # 1.5, 1.2, 1.1 m/s
    assert len(_logs(val)) == 1 and len(_logs(train)) == 6
    assert test.meta["split_rule"] == "speed" and test.meta["split_peak_speed_m_s"]["test"] == 1.5
    assert max(peak_speed(fs, p.meta["flight_indices"]) for p in (train, val)) < min(
        peak_speed(fs, [i]) for i in test.meta["flight_indices"]
    )
    other = split_by_speed(fs, 0.1, 0.3, seed=1)
    assert _logs(other[2]) == _logs(test) and other[1].meta["flight_indices"] != val.meta["flight_indices"]
    assert [p.meta["flight_indices"] for p in split_flights(fs, "speed", 0.1, 0.3, 0)] == [
        p.meta["flight_indices"] for p in (train, val, test)
    ]
    with pytest.raises(DkmpcError, match="split rule 'fastest'"):
        split_flights(fs, "fastest")


def test_split_by_time_holds_out_the_end_of_every_flight():
    from dkmpc.data.windows import blocks_subset, split_by_time

    n = 200
    x = np.zeros((n, 12))
    x[:, 0] = np.arange(n)  # the sample index, to read back which samples went where
    one = FlightSet([Flight(np.arange(n) * 0.01, x, np.full((n, 4), 500.0), None, {"name": "long"})])
    train, val, test = split_by_time(one, 0.15, 0.25)
    assert [len(f) for f in (train[0], val[0], test[0])] == [120, 30, 50]
    np.testing.assert_array_equal(train[0].x[:, 0], np.arange(0, 120))
    np.testing.assert_array_equal(val[0].x[:, 0], np.arange(120, 150))
    np.testing.assert_array_equal(test[0].x[:, 0], np.arange(150, 200))  # the future of the flight, unseen
    assert test.meta["split_rule"] == "time" and test.meta["split_blocks"] == [[0, 150, 200]]
    np.testing.assert_array_equal(blocks_subset(one, test.meta["split_blocks"])[0].x, test[0].x)
    assert [len(p) for p in split_flights(one, "time", 0.15, 0.25)] == [1, 1, 1]
    with pytest.raises(DataFormatError, match="too short to cut"):
        split_by_time(FlightSet([Flight(np.arange(6) * 0.01, x[:6], np.full((6, 4), 500.0))]), 0.15, 0.15)
