"""MinMaxScaler (paper Eq. 11) known answers, constant columns, dict round trip, fit on flights."""

import json

import numpy as np
import pytest

from dkmpc.data.flight import Flight, FlightSet
from dkmpc.data.scaling import MinMaxScaler, fit_flights
from dkmpc.errors import DataFormatError


def test_known_answer_eq11():
    data = np.array([[0.0, -2.0, 10.0], [4.0, 2.0, 30.0], [1.0, 0.0, 20.0]])
    s = MinMaxScaler().fit(data)
    np.testing.assert_array_equal(s.data_min, [0, -2, 10])
    np.testing.assert_array_equal(s.data_max, [4, 2, 30])
    np.testing.assert_array_equal(s.center, [2, 0, 20])
    np.testing.assert_array_equal(s.half, [2, 2, 10])
    # x_sc = 2 (x - min) / (max - min) - 1, by hand for each row
    expect = np.array([[-1, -1, -1], [1, 1, 1], [-0.5, 0, 0]])
    np.testing.assert_allclose(s.transform(data), expect)
    np.testing.assert_allclose(s.transform(np.array([6.0, 4.0, 0.0])), [2, 2, -2])  # outside extrapolates
    np.testing.assert_allclose(s.inverse_transform(expect), data)


def test_batched_shapes_round_trip():
    rng = np.random.default_rng(0)
    s = MinMaxScaler().fit(rng.normal(size=(100, 5)))
    x = rng.normal(size=(3, 7, 5))
    y = s.transform(x)
    assert y.shape == (3, 7, 5)
    np.testing.assert_allclose(s.inverse_transform(y), x, atol=1e-12)


def test_constant_column_half_is_one():
    data = np.array([[1.0, 5.0], [3.0, 5.0]])
    s = MinMaxScaler().fit(data)
    np.testing.assert_array_equal(s.half, [1.0, 1.0])
    np.testing.assert_array_equal(s.constant_columns, [False, True])
    np.testing.assert_array_equal(s.transform(np.array([[2.0, 5.0], [2.0, 5.5]])), [[0.0, 0.0], [0.0, 0.5]])


def test_dict_round_trip_is_json_and_exact():
    s = MinMaxScaler(names=("a", "b")).fit(np.array([[0.1, -3.3], [0.7, 1e-3]]))
    d = json.loads(json.dumps(s.to_dict()))
    t = MinMaxScaler.from_dict(d)
    np.testing.assert_array_equal(t.data_min, s.data_min)
    np.testing.assert_array_equal(t.data_max, s.data_max)
    assert t.names == ("a", "b")


@pytest.mark.parametrize(
    "change, pattern",
    [
        ({"kind": "std"}, "kind 'std'"),
        ({"extra": 1}, r"unknown keys \['extra'\]"),
        ({"data_min": [0.0]}, "expected equal"),
        ({"data_min": [5.0, 0.0]}, r"column 0: min 5\.0 > max"),
        ({"data_max": [1.0, "x"]}, "non-numeric"),
        ({"data_max": [1.0, float("nan")]}, "NaN"),
    ],
)
def test_from_dict_validates(change, pattern):
    d = MinMaxScaler().fit(np.array([[0.0, 0.0], [1.0, 2.0]])).to_dict()
    d.update(change)
    with pytest.raises(DataFormatError, match=pattern):
        MinMaxScaler.from_dict(d)


def test_unfitted_and_bad_input():
    with pytest.raises(DataFormatError, match="not fitted"):
        MinMaxScaler().transform(np.zeros((2, 3)))
    s = MinMaxScaler().fit(np.zeros((2, 3)) + np.arange(3))
    with pytest.raises(DataFormatError, match=r"expected \(\.\.\., 3\)"):
        s.transform(np.zeros((2, 4)))
    with pytest.raises(DataFormatError, match="NaN"):
        MinMaxScaler().fit(np.array([[np.nan]]))


def _flight(x0, rotors):
    n = 4
    x = np.zeros((n, 12)) + x0
    x[:, 0] = np.arange(n) + x0
    u = np.full((n, 4), 400.0 + x0)
    return Flight(np.arange(n) * 0.01, x, u, (u + 10) if rotors else None, {})


def test_fit_flights_uses_only_given_flights():
    train = FlightSet([_flight(0.0, True), _flight(10.0, True)])
    s, u = fit_flights(train, rotor_states=False)
    assert s.dim == 12 and u.dim == 4
    assert s.data_min[0] == 0 and s.data_max[0] == 13
    assert s.data_min[1] == 0 and s.data_max[1] == 10
    np.testing.assert_array_equal(u.data_min, [400] * 4)
    np.testing.assert_array_equal(u.data_max, [410] * 4)
    s16, _ = fit_flights(train, rotor_states=True)
    assert s16.dim == 16 and s16.names[-1] == "rotor4"
    np.testing.assert_array_equal(s16.data_min[12:], [410] * 4)
    with pytest.raises(DataFormatError, match="no measured rotor speeds"):
        fit_flights(FlightSet([_flight(0.0, False)]), rotor_states=True)
