import dataclasses

import numpy as np
import pytest

from dkmpc.errors import ConfigError
from dkmpc.plant.pelican import PelicanParams


def test_hover_speed_carries_weight():
    p = PelicanParams()
    w = p.hover_speed_rad_s()
    assert 4 * p.k_thrust * w**2 == pytest.approx(p.mass_kg * p.g_m_s2, rel=1e-12)
    assert p.rotor_speed_min_rad_s < w < p.rotor_speed_max_rad_s


def test_allocation_signs():
    p = PelicanParams()
    g = p.allocation_matrix()
    w2 = np.full(4, p.hover_speed_rad_s() ** 2)
    np.testing.assert_allclose(g @ w2, [p.mass_kg * p.g_m_s2, 0, 0, 0], atol=1e-12)
    # faster left rotor (2, +y) rolls right-side down: +Mx; faster rear (3, -x) pitches nose down: +My
    d = np.zeros(4)
    d[1] = 1.0
    assert (g @ d)[1] > 0
    d = np.zeros(4)
    d[2] = 1.0
    assert (g @ d)[2] > 0
    # CW rotors 2 and 4 give +Mz on the body
    assert (g @ np.array([0, 1.0, 0, 1.0]))[3] > 0
    assert (g @ np.array([1.0, 0, 1.0, 0]))[3] < 0


def test_rotorpy_allocation_matches_ours():
    from rotorpy.vehicles.multirotor import Multirotor

    p = PelicanParams()
    m = Multirotor(p.to_rotorpy_dict())
    g = p.allocation_matrix()
    # RotorPy's f_to_TM maps rotor thrusts to [T, M]; ours maps squared speeds
    np.testing.assert_allclose(m.f_to_TM * p.k_thrust, g, rtol=1e-12, atol=1e-15)


def test_validation():
    with pytest.raises(ConfigError, match="mass_kg"):
        PelicanParams(mass_kg=-1.0)
    with pytest.raises(ConfigError, match="hover"):
        PelicanParams(mass_kg=10.0)
    with pytest.raises(ConfigError, match="unknown"):
        PelicanParams.from_dict({"mass": 1.0})
    assert PelicanParams.from_dict({"mass_kg": 1.5}).mass_kg == 1.5
    with pytest.raises(dataclasses.FrozenInstanceError):
        PelicanParams().mass_kg = 2.0
