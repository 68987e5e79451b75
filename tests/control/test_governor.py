"""DK-MPC's reference governor and the encoder's trig inputs."""

import numpy as np
import pytest

from dkmpc.control.dkmpc.encoder import FastEncoder
from dkmpc.control.dkmpc.latent_config import LatentMPCConfig
from dkmpc.control.dkmpc.latent_mpc import LatentMPC
from dkmpc.control.dkmpc.shaping import ReferenceGovernor, govern_reference
from dkmpc.errors import ConfigError
from dkmpc.plant.profiles import PELICAN

P = PELICAN
BOUNDS = dict(u_min_rad_s=P.rotor_speed_min_rad_s, u_max_rad_s=P.rotor_speed_max_rad_s)


def test_funnel_widths(km):
    lp, ly = ReferenceGovernor(0.2, 2.0, 0.1, 1.0).limits(4, 0.01)
    np.testing.assert_allclose(lp, [0.2, 0.22, 0.24, 0.26, 0.28])
    np.testing.assert_allclose(ly, [0.1, 0.11, 0.12, 0.13, 0.14])
    cfg = LatentMPCConfig(
        horizon=4, governor_distance_m=0.2, governor_speed_m_s=2.0, governor_yaw_rad=0.1, governor_yaw_rate_rad_s=1.0
    )
    assert LatentMPC(km.hover(), cfg).governor == ReferenceGovernor(0.2, 2.0, 0.1, 1.0)
    assert LatentMPC(km.hover(), LatentMPCConfig(horizon=4, governor_distance_m=None)).governor is None


def test_raw_step_becomes_a_bounded_carrot():
    lim = (np.array([0.3, 0.4, 0.5]), np.array([0.1, 0.2, 0.3]))
    x = np.zeros(12)
    x[:3] = [1.0, 2.0, 3.0]
    ref = np.zeros((3, 12))
    ref[:, :3] = [1.0, 2.0 + 3.0, 3.0 - 4.0]  # 5 m away along (0, 0.6, -0.8)
    ref[:, 5] = [-1.0, 0.15, 0.0]
    out = govern_reference(x, ref, lim)
    np.testing.assert_allclose(out[:, :3] - x[:3], lim[0][:, None] * np.array([0.0, 0.6, -0.8]), atol=1e-12)
    np.testing.assert_allclose(out[:, 5], [-0.1, 0.15, 0.0])  # rows inside the yaw funnel are kept
    assert ref[0, 1] == 5.0  # the caller's window is not modified


def test_reference_inside_the_funnel_is_untouched():
    lim = (np.full(3, 0.3), np.full(3, 0.3))
    ref = np.zeros((3, 12))
    ref[:, 0] = [0.0, 0.1, 0.2]
    assert govern_reference(np.zeros(12), ref, lim) is ref


def test_controller_flies_the_governed_window(km):
    m = km.hover()
    H = 6
    x, ref = np.zeros(12), np.zeros((H + 1, 12))
    ref[:, 0] = 1.0
    gov = LatentMPC(m, LatentMPCConfig(horizon=H, **BOUNDS))
    off = LatentMPC(m, LatentMPCConfig(horizon=H, governor_distance_m=None, **BOUNDS))
    assert gov.governor is not None
    manual = govern_reference(x, ref, gov.governor.limits(H, gov.dt_s))
    assert manual[0, 0] == pytest.approx(0.3)
    np.testing.assert_allclose(gov.compute(x, ref).u, off.compute(x, manual).u, rtol=0, atol=1e-9)
    assert np.max(np.abs(off.compute(x, ref).u - gov.compute(x, ref).u)) > 1.0  # it changes what is asked


@pytest.mark.parametrize(
    "bad", [{"governor_distance_m": 0.0}, {"governor_speed_m_s": -1.0}, {"governor_yaw_rad": float("nan")}]
)
def test_bad_governor_settings(bad):
    with pytest.raises(ConfigError):
        LatentMPCConfig(**bad)


@pytest.mark.parametrize("hidden", [(9, 7), ()])
def test_encoder_with_trig_inputs_matches_numpy_model(km, hidden):
    rng = np.random.default_rng(1)
    base = km.hover(n_features=5, hidden=hidden, rotor_states=True, seed=2)
    w0, b0 = base.encoder_layers[0]
    base.encoder_layers[0] = (np.hstack([w0, rng.normal(size=(w0.shape[0], 6))]), b0)
    base.trig_inputs = (3, 4, 5)
    s = rng.normal(size=(3, 16)) * base.s_half + base.s_center
    enc = FastEncoder(base, max_rows=3)
    for rows in (1, 3):
        out = np.empty((rows, base.latent_dim))
        np.testing.assert_allclose(enc.encode(s[:rows], out), base.encode(s[:rows]), rtol=0, atol=1e-12)
